"""Experiment logging behind one small interface: Weights & Biases (offline by default: nothing needs the
network; ``wandb sync`` uploads later), a CSV file, or nothing."""

from __future__ import annotations

import csv
import io
import logging
import os
from typing import Any

from gpbal.io import atomic_write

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
    """Appends flattened metrics to ``<dir>/metrics.csv`` (one row per call).

    ``step`` is the given step, else one more than the file's last row. A row with columns the file's header
    lacks rewrites the file under the union of the columns (old rows keep their values, blank in the new
    columns), so a value never lands under another column's name.
    """

    def __init__(self, directory: str, config: dict) -> None:
        self.path = os.path.join(directory, "metrics.csv")
        self.config = config

    def _read(self) -> tuple[list[str], list[dict]]:
        if not os.path.exists(self.path):
            return [], []
        with open(self.path, newline="") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            return list(reader.fieldnames or []), rows

    def log_metrics(self, metrics: dict, step: int | None = None) -> None:
        header, rows = self._read()
        if step is None:
            steps = [int(r["step"]) for r in rows if (r.get("step") or "").lstrip("-").isdigit()]
            step = max(steps) + 1 if steps else 0
        row = {"step": step, **_flatten(metrics)}
        if header and set(row) <= set(header):
            with open(self.path, "a", newline="") as fh:
                csv.DictWriter(fh, fieldnames=header).writerow(row)
            return
        fields = header + [k for k in row if k not in header]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=fields)
        writer.writeheader()
        writer.writerows([*rows, row])
        atomic_write(self.path, lambda fh: fh.write(buf.getvalue().encode()))


class WandbTracker(Tracker):
    """A wandb run in ``<dir>/wandb``, grouped by experiment, with the swept values as config."""

    def __init__(self, directory: str, config: dict, project: str, mode: str, group: str | None,
                 name: str | None, tags: list[str], job_type: str) -> None:
        import wandb

        os.environ.setdefault("WANDB_SILENT", "true")
        self._wandb = wandb
        try:
            self.run = wandb.init(project=project, mode=mode, dir=directory, config=config, group=group,
                                  name=name, tags=tags, job_type=job_type, reinit="finish_previous")
        except Exception as err:  # wandb raises its own types (auth, network, init timeout): one line each
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ValueError(f"wandb could not start a {mode} run ({first}); logger.mode=offline needs no "
                             f"network or key (upload later with `wandb sync`)") from err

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
