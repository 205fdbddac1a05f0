"""GP checkpoints: one ``torch.save`` file of tensors and plain containers (safe ``weights_only`` loading).

Layout (format ``gpbal.gp_checkpoint``, version 1)::

    {"format": "gpbal.gp_checkpoint", "format_version": 1, "gpbal_version": str, "robot": str,
     "config": dict, "data_hash": str, "gps": {key: TrainedGP.to_state()}, "checksum": str}

``checksum`` is a SHA-256 over robot, config, data hash and GP states, checked on load.

The file is written to a temporary file in the target directory and moved into place with
``os.replace``, so readers never see a half-written checkpoint.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import zipfile
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import numpy as np
import torch

from gpbal.gp.trained import TrainedGP
from gpbal.io import atomic_write

__all__ = ["FORMAT", "FORMAT_VERSION", "GPCheckpoint", "data_hash", "load_gp", "load_gp_checkpoint", "read_checkpoint",
           "save_gp_checkpoint"]

FORMAT = "gpbal.gp_checkpoint"
FORMAT_VERSION = 1
_TOP_KEYS = ("format", "format_version", "gpbal_version", "robot", "config", "data_hash", "gps", "checksum")
_CHECKED_KEYS = ("robot", "config", "data_hash", "gps")


def data_hash(*arrays: np.ndarray | torch.Tensor) -> str:
    """SHA-256 over the arrays' dtype, shape and bytes, in order (hex digest).

    Dtype and shape are hashed too, so e.g. an ``N x 2`` and a ``2N`` array of the same bytes differ.
    """
    h = hashlib.sha256()
    for i, a in enumerate(arrays):
        arr = a.detach().cpu().numpy() if isinstance(a, torch.Tensor) else np.asarray(a)
        if arr.dtype == object:
            raise ValueError(f"data_hash argument {i} has dtype object; pass numeric arrays")
        arr = np.ascontiguousarray(arr)
        h.update(f"{arr.dtype.str}{arr.shape};".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def _digest(value: Any, h: Any = None) -> str:
    """SHA-256 of a nested payload: torch's zip reader does not verify CRCs, so a flipped byte in a
    tensor would otherwise load silently as a wrong hyper-parameter."""
    h = hashlib.sha256() if h is None else h
    if isinstance(value, torch.Tensor):
        arr = np.ascontiguousarray(value.detach().cpu().numpy())
        h.update(f"T{arr.dtype.str}{arr.shape};".encode())
        h.update(arr.tobytes())
    elif isinstance(value, dict):
        h.update(f"D{len(value)};".encode())
        for k in sorted(value, key=str):
            h.update(f"K{k!r};".encode())
            _digest(value[k], h)
    elif isinstance(value, (list, tuple)):
        h.update(f"L{len(value)};".encode())
        for v in value:
            _digest(v, h)
    else:
        h.update(f"V{value!r};".encode())
    return h.hexdigest()


def _check_plain(value: Any, where: str) -> None:
    """Raise unless ``value`` is made of what ``weights_only`` loading accepts."""
    if value is None or isinstance(value, (bool, int, float, str, torch.Tensor)):
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, (str, int)):
                raise ValueError(f"{where}: key {k!r} is a {type(k).__name__}; only str/int keys are allowed")
            _check_plain(v, f"{where}.{k}")
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
        return
    raise ValueError(
        f"{where} is a {type(value).__name__}; checkpoint config must hold plain containers only "
        "(convert e.g. an OmegaConf node with OmegaConf.to_container(resolve=True))"
    )


def _version() -> str:
    """The installed gpbal's version; a source tree that was never installed has none."""
    try:
        return metadata.version("gpbal")
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass
class GPCheckpoint:
    """A checkpoint read once: its GPs and what they were made from.

    Attributes:
        path: the file.
        robot: robot the data came from.
        gps: ``{key: TrainedGP}``.
        config: the plain config the GPs were produced with (``gp.frame`` among it).
        data_hash: :func:`data_hash` of the training data.
        gpbal_version: the version that wrote the file.
    """

    path: str
    robot: str
    gps: dict[str, TrainedGP]
    config: dict
    data_hash: str
    gpbal_version: str


def save_gp_checkpoint(
    path: str | os.PathLike, gps: dict[str, TrainedGP], robot: str, config: dict, data_hash: str
) -> None:
    """Write the GPs, robot name, config and data hash to ``path`` atomically.

    Args:
        path: destination file (its directory is created).
        gps: named GPs, e.g. ``{"gp_alpha": ..., "gp_theta": ...}``.
        robot: robot the data came from.
        config: plain (JSON-like) configuration used to produce the GPs.
        data_hash: :func:`data_hash` of the training data.
    """
    if not isinstance(robot, str) or not robot:
        raise ValueError(f"robot must be a non-empty string, got {robot!r}")
    if not isinstance(gps, dict) or not gps or not all(isinstance(g, TrainedGP) for g in gps.values()):
        raise ValueError(
            f"gps must be a non-empty dict of TrainedGP, got {type(gps).__name__} {list(gps or [])}"
        )
    if not isinstance(config, dict):
        raise ValueError(f"config must be a dict, got {type(config).__name__}")
    _check_plain(config, "config")
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "gpbal_version": _version(),
        "robot": robot,
        "config": config,
        "data_hash": str(data_hash),
        "gps": {str(k): g.to_state() for k, g in gps.items()},
    }
    payload["checksum"] = _digest({k: payload[k] for k in _CHECKED_KEYS})
    atomic_write(os.fspath(path), lambda fh: torch.save(payload, fh))


def read_gp_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load and validate the raw payload (no models built). Errors name ``path`` and the problem."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"GP checkpoint not found: {path}")
    if not os.path.isfile(path):
        raise ValueError(f"{path} is not a GP checkpoint file (it is a directory or special file)")
    if not zipfile.is_zipfile(path):
        # torch.save writes a zip archive; anything else is truncated, corrupt, legacy or not torch at all.
        raise ValueError(
            f"{path} is not a readable torch file (truncated, corrupt or foreign): not a torch zip archive"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        detail = str(err).split("WeightsUnpickler error:")[-1].strip().split("\n")[0][:200]
        raise ValueError(
            f"{path} is not a gpbal GP checkpoint: it holds objects a weights-only load refuses ({detail})"
        ) from None
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError, KeyError) as err:
        raise ValueError(
            f"{path} is not a readable torch file (truncated, corrupt or foreign): {err}"
        ) from err
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        tag = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(
            f"{path} is a torch file but not a gpbal GP checkpoint (format tag {tag!r}, want {FORMAT!r})"
        )
    if payload.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path}: GP checkpoint format version {payload.get('format_version')!r} is not supported "
            f"(this gpbal reads version {FORMAT_VERSION})"
        )
    missing = [k for k in _TOP_KEYS if k not in payload]
    if missing or not isinstance(payload["gps"], dict) or not payload["gps"]:
        raise ValueError(f"{path}: GP checkpoint is incomplete (missing {missing or ['gps entries']})")
    if _digest({k: payload[k] for k in _CHECKED_KEYS}) != payload["checksum"]:
        raise ValueError(
            f"{path}: GP checkpoint is corrupt (checksum mismatch: contents changed after saving)"
        )
    return payload


def read_checkpoint(path: str | os.PathLike, robot: str | None = None) -> GPCheckpoint:
    """Read and rebuild a checkpoint written by :func:`save_gp_checkpoint`, reading the file once.

    Args:
        path: checkpoint file.
        robot: if given, the checkpoint's robot must match.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: truncated/corrupt/foreign file, unsupported version, robot mismatch or a bad GP entry.
    """
    payload = read_gp_checkpoint(path)
    if robot is not None and payload["robot"] != robot:
        raise ValueError(f"{os.fspath(path)}: GP checkpoint is for robot {payload['robot']!r}, expected {robot!r}")
    gps = {}
    for key, state in payload["gps"].items():
        try:
            gps[key] = TrainedGP.from_state(state)
        except (KeyError, RuntimeError, TypeError, ValueError, AttributeError) as err:
            raise ValueError(f"{os.fspath(path)}: GP entry {key!r} cannot be rebuilt: {err!r}") from err
    return GPCheckpoint(os.fspath(path), payload["robot"], gps, payload["config"], payload["data_hash"],
                        payload["gpbal_version"])


def load_gp_checkpoint(path: str | os.PathLike, expected_robot: str | None = None) -> dict[str, TrainedGP]:
    """The GPs of a checkpoint, ``{key: TrainedGP}`` predicting identically to the saved ones
    (:func:`read_checkpoint` for the rest of the file)."""
    return read_checkpoint(path, expected_robot).gps


def load_gp(path: str | os.PathLike, robot: str | None = None) -> dict[str, TrainedGP]:
    """The two GPs of a pipeline checkpoint, ``{"gp_alpha": TrainedGP, "gp_theta": TrainedGP}``.

    Each has ``predict(x) -> (mean, var)`` in raw units and ``kernel_params()``. A missing, truncated or
    foreign file, a checkpoint without both GPs, or one made for another robot than ``robot`` raises a
    clear error.
    """
    gps = load_gp_checkpoint(path, expected_robot=robot)
    missing = [k for k in ("gp_alpha", "gp_theta") if k not in gps]
    if missing:
        raise ValueError(f"{os.fspath(path)}: GP checkpoint lacks {missing} (has {sorted(gps)})")
    return gps
