"""gpbal: Gaussian-process-based control of underactuated balance robots.

Implements Chen, Yi & Song, "Gaussian-Process-Based Control of Underactuated Balance Robots With
Guaranteed Performance" as a batched PyTorch codebase. See README.md for the map from the paper to code.
"""

__version__ = "0.1.0"


def load_gp(path: str, robot: str | None = None) -> dict:
    """The two GPs of a checkpoint, ``{"gp_alpha": TrainedGP, "gp_theta": TrainedGP}``.

    Each has ``predict(x) -> (mean, var)`` in raw units and ``kernel_params()``. A missing, truncated or
    foreign file, or a checkpoint made for another robot than ``robot``, raises a clear error.
    """
    from gpbal.gp import load_gp as _load

    return _load(path, robot=robot)
