"""A Hydra callback that creates the run (or sweep) directory itself, so an unwritable location is one clear
line instead of Hydra's traceback (Hydra makes the directory before any task code runs); the checks of the
paths a run writes to and reads from."""

from __future__ import annotations

import os
import sys
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig


def check_writable(path: str, key: str) -> None:
    """Create ``path`` and write a probe file in it; ``ValueError`` naming ``key`` if that fails."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{key}={path} is a file, not a directory; choose a directory with {key}=...")
    try:
        os.makedirs(path, exist_ok=True)
        probe = os.path.join(path, ".write-test")
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as err:
        raise ValueError(f"output directory {path} is not writable ({err.strerror}); choose another with "
                         f"{key}=...") from err


def check_input_file(path: str, key: str) -> None:
    """``ValueError`` naming ``key`` unless ``path`` is an existing file (a run's input: ``checkpoint=``,
    ``data.path``)."""
    if not os.path.exists(path):
        raise ValueError(f"{key}={path} does not exist")
    if os.path.isdir(path):
        raise ValueError(f"{key}={path} is a directory, not a file")


def _exit_unless_writable(path: str, key: str) -> None:
    try:
        check_writable(path, key)
    except ValueError as err:
        sys.exit(f"error: {err}")


class OutputDirCheck(Callback):
    """``hydra.callbacks`` entry: checks ``hydra.run.dir`` (single run) or ``hydra.sweep.dir`` (``-m``)."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        _exit_unless_writable(str(config.hydra.run.dir), "hydra.run.dir")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        _exit_unless_writable(str(config.hydra.sweep.dir), "hydra.sweep.dir")
