"""``train.py``: collect (or load) the data pool, summarise it, fit the GPs and write the checkpoint."""

from __future__ import annotations

import logging
import os

import torch
from omegaconf import DictConfig

from gpbal.config.schema import validate
from gpbal.io import write_json
from gpbal.pipeline.common import build_robot, build_tracker, collect_or_load

log = logging.getLogger(__name__)


def run_train(cfg: DictConfig, out_dir: str) -> dict:
    """Collect data for ``cfg.robot`` and write ``dataset.npz`` and ``train_metrics.json`` into ``out_dir``."""
    torch.set_default_dtype(torch.float64)
    validate(cfg)
    robot = build_robot(cfg)
    tracker = build_tracker(cfg, out_dir, job_type="train")
    ds = collect_or_load(cfg, robot, out_dir)
    summary = ds.summary()
    metrics = {"robot": robot.name, "data": summary}
    write_json(os.path.join(out_dir, "train_metrics.json"), metrics)
    tracker.log_metrics({"data": {k: v for k, v in summary.items() if isinstance(v, (int, float))}})
    tracker.finish()
    log.info("data: %d samples, %d segments, mean segment %.2f s", summary["samples"], summary["segments"],
             summary["mean_segment_duration_s"])
    return metrics
