"""``gpbal-calibrate`` (or ``python -m gpbal.calibrate``): calibrate a robot's hardware twin to the paper's EIC
row (Hydra's Optuna sweeper, ``pip install .[calibrate]``):
``gpbal-calibrate -m calibration=furuta`` (or ``bikebot``); one trial = the EIC on every paper cell of the
robot, ``twin.*`` the twin's parameters (``robot.mismatch=paper_rig``); the sweep minimises
:func:`gpbal.calibration.objective`. One point without ``-m``:
``gpbal-calibrate calibration=furuta +twin.tau_c=0.02``; a study's summary: ``python -m gpbal.calibration DIR``.
"""

import logging
import os

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from gpbal.calibration import check_ranges, eic_cell, objective, register_warm_tpe, summarise
from gpbal.cli import config_dir
from gpbal.io import write_json
from gpbal.sim.sensor_settings import EncoderSettings

log = logging.getLogger("calibrate")
register_warm_tpe()


@hydra.main(version_base=None, config_path=config_dir(), config_name="calibrate")
def main(cfg: DictConfig) -> float:
    """One trial: the EIC on every paper cell of ``cfg.robot`` with the twin ``cfg.twin``; returns the objective."""
    torch.set_num_threads(1)  # small batches: more threads only contend
    plant = {k: float(v) for k, v in OmegaConf.to_container(cfg.twin, resolve=True).items()}
    check_ranges(cfg.robot, plant)
    encoder = EncoderSettings(**OmegaConf.to_container(cfg.encoder, resolve=True))
    cells = [eic_cell(cfg.robot, key, instantiate(traj), plant, cfg.n_runs, cfg.duration, list(cfg.seeds),
                      cfg.sensor, encoder, base=cfg.base) for key, traj in cfg.cells.items()]
    value = objective(cells)
    rows = summarise(cells)
    for r in rows:
        log.info("%s %s: %.3g ± %.2g (paper %.3g ± %.2g), falls %d/%d", r["trajectory"], r["metric"], r["rms"],
                 r["std"], r["paper_mean"], r["paper_std"], r["falls"], r["runs"])
    log.info("objective %.4f (within targets: %s)", value, all(c.within() for c in cells))
    out = HydraConfig.get().runtime.output_dir
    write_json(os.path.join(out, "calibration.json"), {"robot": cfg.robot, "twin": plant, "objective": value,
                                                       "within": all(c.within() for c in cells), "cells": rows})
    return value


if __name__ == "__main__":
    main()
