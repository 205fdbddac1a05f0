"""Resumable run directories: a point is skipped only when it is complete and was made by the same config.

A run directory holds, besides its outputs, ``run_config.yaml`` (the resolved config that produced them,
written atomically with ``results.json``) and ``complete.json`` (written last, after every output: figures
and the experiment-log record included). On a rerun into the directory:

- complete, stored config equal to the new one (keys in :data:`RUN_INDEPENDENT` aside): skipped, and the
  ``.hydra`` files Hydra has just overwritten are put back, so the directory still says what produced it;
- stored config different: an error naming the first differing keys (the ``.hydra`` files put back as
  well), unless forced;
- anything else (interrupted, a damaged output or marker, or written before configs were stored): run again
  from the start.

A run that goes ahead first removes the outputs a previous run left (the declared output patterns and what
the old marker lists), so a forced rerun with fewer outputs (``eval.figures=false``) never leaves old
figures beside new results. Training directories declare their outputs too; one that holds outputs but no
stored config (written before configs were stored) is refused rather than overwritten: a fitted GP is
expensive, and what produced it is unknown.
"""

from __future__ import annotations

import glob
import json
import logging
import os
from typing import Any

from omegaconf import DictConfig, OmegaConf

from gpbal.data.closed_loop_settings import strip_if_off
from gpbal.io import atomic_write, write_json

log = logging.getLogger(__name__)

CONFIG_FILE = "run_config.yaml"
MARKER_FILE = "complete.json"
#: how a run is shown, logged or scheduled, not what it computes: left out of the comparison
#: (``paths``: where a run writes and where its GP cache lives; the cache is keyed by what determines the GPs)
RUN_INDEPENDENT = ("logger", "paths", "eval.progress", "eval.skip_existing", "skip_existing", "eval.threads",
                   "gp.fit.progress_bar", "gp.fit.num_threads")
#: what each pipeline writes into its run directory (glob patterns)
EVALUATE_OUTPUTS = ("results.json", "rollouts.npz", "fig_*.png", "metrics.csv")
TRAIN_OUTPUTS = ("dataset.npz", "gp.ckpt", "train_metrics.json", "metrics.csv")
_HYDRA_FILES = ("config.yaml", "overrides.yaml")


def run_config(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config of a run without the :data:`RUN_INDEPENDENT` keys (a plain nested dict)."""
    c = strip_if_off(OmegaConf.to_container(cfg, resolve=True))  # an unused data.closed_loop changes no run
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
    """The ``run_config.yaml`` of a run directory, or None (also, with a warning naming it, when unreadable)."""
    path = os.path.join(out_dir, CONFIG_FILE)
    if not os.path.exists(path):
        return None
    try:
        stored = OmegaConf.to_container(OmegaConf.load(path))
    except Exception as err:  # a truncated or foreign YAML file: omegaconf / yaml raise many kinds
        log.warning("%s is not readable (%s): running the point again", path, str(err).split("\n")[0])
        return None
    if not isinstance(stored, dict):
        log.warning("%s does not hold a config: running the point again", path)
        return None
    return stored


def _intact(out_dir: str, marker: str) -> bool:
    """Whether the marker is readable and every output it lists exists (a ``.json`` one readable JSON)."""
    try:
        with open(marker) as fh:
            outputs = json.load(fh)["outputs"]
        for name in outputs:
            path = os.path.join(out_dir, name)
            if name.endswith(".json"):
                with open(path) as fh:
                    json.load(fh)
            elif not os.path.exists(path):
                raise FileNotFoundError(path)
    except (OSError, ValueError, KeyError, TypeError) as err:
        log.warning("%s: a complete run whose outputs are damaged (%s): running it again", out_dir,
                    str(err).split("\n")[0])
        return False
    return True


def _listed_outputs(marker: str) -> list[str]:
    try:
        with open(marker) as fh:
            return [str(n) for n in json.load(fh).get("outputs", [])]
    except (OSError, ValueError, AttributeError):
        return []


def clear_outputs(out_dir: str, patterns: tuple[str, ...]) -> list[str]:
    """Remove what a previous run left in ``out_dir``: files matching ``patterns``, those the marker lists,
    the stored config and the marker (last). Returns the removed names."""
    marker = os.path.join(out_dir, MARKER_FILE)
    names = set(_listed_outputs(marker)) | {CONFIG_FILE}
    for pattern in patterns:
        names |= {os.path.basename(p) for p in glob.glob(os.path.join(glob.escape(out_dir), pattern))}
    removed = []
    for name in sorted(names) + [MARKER_FILE]:
        path = os.path.join(out_dir, name)
        if os.path.isfile(path):
            os.remove(path)
            removed.append(name)
    return removed


def should_skip(out_dir: str, config: dict, force: bool, outputs: tuple[str, ...] = EVALUATE_OUTPUTS,
                force_key: str = "eval.skip_existing", refuse_unknown: bool = False) -> bool:
    """True when ``out_dir`` holds a complete, intact run of ``config``; raises ``ValueError`` when it holds a
    run of another config and ``force`` is False (``force_key=false`` is named as the way to replace it).
    Before a run that will go ahead, the previous run's ``outputs`` (glob patterns), its stored config and
    the marker are removed, so an interrupted rerun never looks complete and no stale output stays.
    ``refuse_unknown``: outputs without a stored config are an error too (unless forced)."""
    stored = stored_config(out_dir)
    marker = os.path.join(out_dir, MARKER_FILE)
    old = [n for p in outputs for n in glob.glob(os.path.join(glob.escape(out_dir), p))]
    if stored is not None and not force:
        diff = differing_keys(stored, config)
        if diff:
            shown = ", ".join(f"{k}: {_flat(stored).get(k, '<absent>')!r} -> {_flat(config).get(k, '<absent>')!r}"
                              for k in diff[:3])
            more = f" (+{len(diff) - 3} more)" if len(diff) > 3 else ""
            if os.path.exists(marker):  # the directory keeps saying what produced its results
                _restore_hydra_files(out_dir, marker)
            raise ValueError(f"{out_dir} holds a run of a different config ({shown}{more}); use another "
                             f"hydra.sweep.dir / hydra.run.dir, or {force_key}=false to replace it")
        if os.path.exists(marker) and _intact(out_dir, marker):
            _restore_hydra_files(out_dir, marker)
            return True
        if not os.path.exists(marker):
            log.warning("%s: interrupted run of this config (no %s): running it again", out_dir, MARKER_FILE)
    elif stored is None and old and not force:
        if refuse_unknown:
            raise ValueError(f"{out_dir} holds outputs ({', '.join(sorted(os.path.basename(p) for p in old))}) "
                             f"of a run whose config is not stored; use another hydra.run.dir, or "
                             f"{force_key}=false to replace them")
        log.warning("%s: outputs without a stored %s (or interrupted): running it again", out_dir, CONFIG_FILE)
    removed = clear_outputs(out_dir, outputs)
    if removed:
        log.info("%s: removed the previous run's %s", out_dir, ", ".join(removed))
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
    try:
        with open(marker) as fh:
            saved = json.load(fh).get("hydra", {})
    except (OSError, ValueError, AttributeError):
        return
    for name, text in saved.items():
        data = text.encode()
        atomic_write(os.path.join(out_dir, ".hydra", name), lambda fh, d=data: fh.write(d))
