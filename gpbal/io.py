"""Atomic file writes: results are written to a temporary file in the same directory and renamed, so an
interrupted run never leaves a partial ``results.json`` and never corrupts an existing one. The file gets
the mode ``open()`` would give it (``0666`` less the umask)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from typing import IO, Any

import numpy as np


def _umask() -> int:
    mask = os.umask(0)  # the only portable way to read it is to set it
    os.umask(mask)
    return mask


def atomic_write(path: str, write: Callable[[IO[bytes]], None]) -> None:
    """Call ``write(fh)`` on a temporary file next to ``path``, then atomically rename it to ``path``."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=os.path.basename(path))
    # mkstemp makes the file 0600; give it the mode open() would (0666 less the umask): a shared results
    # directory stays readable by whoever the umask allows
    os.fchmod(fd, 0o666 & ~_umask())
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return None if math.isnan(f) or math.isinf(f) else f
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def write_json(path: str, data: dict) -> None:
    """Write ``data`` as indented JSON atomically (NaN/inf become ``null``)."""
    text = json.dumps(_jsonable(data), indent=2, sort_keys=False).encode()
    atomic_write(path, lambda fh: fh.write(text))


def write_npz(path: str, arrays: dict[str, np.ndarray]) -> None:
    """Write a compressed ``.npz`` atomically."""
    atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))
