"""Resumable run directories: a point is skipped only when it is complete and was made by the same config.

A run directory holds, besides its outputs, ``run_config.yaml`` (the resolved config that produced them,
written atomically with ``results.json``) and ``complete.json`` (written last, after every output: figures
and the experiment-log record included). On a rerun into the directory:

- complete, stored config equal to the new one (keys in :data:`RUN_INDEPENDENT` aside): skipped, and the
  ``.hydra`` files Hydra has just overwritten are put back, so the directory still says what produced it;
- stored config different: an error naming the first differing keys (the ``.hydra`` files put back as
  well), unless forced;
- anything else (interrupted, or written before configs were stored): run again from the start.
"""

from __future__ import annotations

import json
import logging
import os
from typing import Any

from omegaconf import DictConfig, OmegaConf

from gpbal.io import atomic_write, write_json

log = logging.getLogger(__name__)

CONFIG_FILE = "run_config.yaml"
MARKER_FILE = "complete.json"
#: how a run is shown, logged or scheduled, not what it computes: left out of the comparison
RUN_INDEPENDENT = ("logger", "eval.progress", "eval.skip_existing", "eval.threads", "gp.fit.progress_bar",
                   "gp.fit.num_threads", "cache_dir")
_HYDRA_FILES = ("config.yaml", "overrides.yaml")


def run_config(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config of a run without the :data:`RUN_INDEPENDENT` keys (a plain nested dict)."""
    c = OmegaConf.to_container(cfg, resolve=True)
    for dotted in RUN_INDEPENDENT:
        *parents, leaf = dotted.split(".")
        node = c
        for p in parents:
            node = node.get(p) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(leaf, None)
    return c


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def differing_keys(stored: dict, new: dict) -> list[str]:
    """Dotted keys whose values differ between two nested configs (sorted), e.g. ``["controller.mpc.nu"]``."""
    a, b = _flat(stored), _flat(new)
    return sorted(k for k in set(a) | set(b) if a.get(k, "<absent>") != b.get(k, "<absent>"))


def stored_config(out_dir: str) -> dict | None:
    """The ``run_config.yaml`` of a run directory, or None."""
    path = os.path.join(out_dir, CONFIG_FILE)
    if not os.path.exists(path):
        return None
    return OmegaConf.to_container(OmegaConf.load(path))


def should_skip(out_dir: str, config: dict, force: bool) -> bool:
    """True when ``out_dir`` holds a complete run of ``config``; raises ``ValueError`` when it holds a run of
    another config and ``force`` is False. Before a run that will go ahead, the old marker is removed, so
    an interrupted rerun never looks complete."""
    stored = stored_config(out_dir)
    marker = os.path.join(out_dir, MARKER_FILE)
    if stored is not None and not force:
        diff = differing_keys(stored, config)
        if diff:
            shown = ", ".join(f"{k}: {_flat(stored).get(k, '<absent>')!r} -> {_flat(config).get(k, '<absent>')!r}"
                              for k in diff[:3])
            more = f" (+{len(diff) - 3} more)" if len(diff) > 3 else ""
            if os.path.exists(marker):  # the directory keeps saying what produced its results
                _restore_hydra_files(out_dir, marker)
            raise ValueError(f"{out_dir} holds a run of a different config ({shown}{more}); use another "
                             f"hydra.sweep.dir / hydra.run.dir, or eval.skip_existing=false to replace it")
        if os.path.exists(marker):
            _restore_hydra_files(out_dir, marker)
            return True
        log.warning("%s: interrupted run of this config (no %s): running it again", out_dir, MARKER_FILE)
    elif stored is None and os.path.exists(os.path.join(out_dir, "results.json")) and not force:
        log.warning("%s: results.json without a stored %s (or interrupted): running it again", out_dir, CONFIG_FILE)
    if os.path.exists(marker):
        os.remove(marker)
    return False


def write_run_config(out_dir: str, config: dict) -> None:
    """Store the config that produced the outputs (atomically; call right after ``results.json``)."""
    text = OmegaConf.to_yaml(OmegaConf.create(config)).encode()
    atomic_write(os.path.join(out_dir, CONFIG_FILE), lambda fh: fh.write(text))


def mark_complete(out_dir: str, outputs: list[str]) -> None:
    """Write the completion marker (last): the outputs and a copy of the ``.hydra`` files of this run."""
    hydra = {}
    for name in _HYDRA_FILES:
        path = os.path.join(out_dir, ".hydra", name)
        if os.path.exists(path):
            with open(path) as fh:
                hydra[name] = fh.read()
    write_json(os.path.join(out_dir, MARKER_FILE), {"outputs": sorted(outputs), "hydra": hydra})


def _restore_hydra_files(out_dir: str, marker: str) -> None:
    with open(marker) as fh:
        saved = json.load(fh).get("hydra", {})
    for name, text in saved.items():
        data = text.encode()
        atomic_write(os.path.join(out_dir, ".hydra", name), lambda fh, d=data: fh.write(d))
