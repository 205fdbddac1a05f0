"""Experiment tracking behind one small interface: Weights & Biases (offline by default: nothing needs the
network; ``wandb sync`` uploads later), a CSV file, or nothing."""

from __future__ import annotations

import csv
import logging
import os
from typing import Any

log = logging.getLogger(__name__)


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "/"))
        else:
            out[key] = v
    return out


class Tracker:
    """No-op tracker (``logger=none``); base class."""

    def log_metrics(self, metrics: dict, step: int | None = None) -> None:
        """Log a (nested) dict of scalars."""

    def log_figures(self, paths: dict[str, str]) -> None:
        """Log PNG files by name."""

    def finish(self) -> None:
        """Flush and close."""


class CSVTracker(Tracker):
    """Appends flattened metrics to ``<dir>/metrics.csv`` (one row per call)."""

    def __init__(self, directory: str, config: dict) -> None:
        self.path = os.path.join(directory, "metrics.csv")
        self.config = config

    def log_metrics(self, metrics: dict, step: int | None = None) -> None:
        row = {"step": step, **_flatten(metrics)}
        new = not os.path.exists(self.path)
        with open(self.path, "a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)


class WandbTracker(Tracker):
    """A wandb run in ``<dir>/wandb``, grouped by experiment, with the swept values as config."""

    def __init__(self, directory: str, config: dict, project: str, mode: str, group: str | None,
                 name: str | None, tags: list[str], job_type: str) -> None:
        import wandb

        os.environ.setdefault("WANDB_SILENT", "true")
        self._wandb = wandb
        self.run = wandb.init(project=project, mode=mode, dir=directory, config=config, group=group,
                              name=name, tags=tags, job_type=job_type, reinit="finish_previous")

    def log_metrics(self, metrics: dict, step: int | None = None) -> None:
        self.run.log(_flatten(metrics), step=step)

    def log_figures(self, paths: dict[str, str]) -> None:
        self.run.log({f"figures/{k}": self._wandb.Image(p) for k, p in paths.items()})

    def finish(self) -> None:
        self.run.finish()


def make_tracker(kind: str, directory: str, config: dict, project: str = "gpbal", mode: str = "offline",
                 group: str | None = None, name: str | None = None, tags: list[str] | None = None,
                 job_type: str = "evaluate") -> Tracker:
    """Tracker of ``kind`` (``wandb``, ``csv`` or ``none``) writing under ``directory``."""
    if kind == "none":
        return Tracker()
    if kind == "csv":
        return CSVTracker(directory, config)
    if kind == "wandb":
        return WandbTracker(directory, config, project, mode, group, name, list(tags or []), job_type)
    raise ValueError(f"logger.kind={kind!r} unknown; choose wandb, csv or none")
