"""Exact Gaussian-process models for gp_alpha (15) and gp_theta (24): fit, predict, checkpoint.

Public entry points: :func:`fit_gp` (with :class:`GPFitSettings`) returns a :class:`TrainedGP`, whose
:meth:`~TrainedGP.predictor` is the control hot path (:class:`GPPredictor`); :func:`save_gp_checkpoint`,
:func:`load_gp_checkpoint` / :func:`load_gp` and :func:`data_hash` persist them.
"""

from gpbal.gp.checkpoint import data_hash, load_gp, load_gp_checkpoint, save_gp_checkpoint
from gpbal.gp.fit import fit_gp
from gpbal.gp.model import BatchIndependentGP, build_model
from gpbal.gp.predictor import GPPredictor
from gpbal.gp.settings import GPFitSettings
from gpbal.gp.trained import TrainedGP
from gpbal.gp.transforms import Standardizer

__all__ = [
    "BatchIndependentGP",
    "GPFitSettings",
    "GPPredictor",
    "Standardizer",
    "TrainedGP",
    "build_model",
    "data_hash",
    "fit_gp",
    "load_gp",
    "load_gp_checkpoint",
    "save_gp_checkpoint",
]
