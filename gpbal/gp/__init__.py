"""Exact Gaussian-process models for gp_alpha (15) and gp_theta (24): fit, predict, checkpoint."""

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
    "fit_gp",
]
