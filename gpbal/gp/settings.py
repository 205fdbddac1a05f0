"""Typed settings for GP hyper-parameter fitting (plain dataclass; the pipeline maps its config onto it)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

__all__ = ["GPFitSettings"]

_OPTIMIZERS = ("adam", "lbfgs", "adam+lbfgs")
_PRIORS = ("none", "saas")  # gpbal.gp.priors.PRIORS (kept here so settings import no GPyTorch)


@dataclass(frozen=True)
class GPFitSettings:
    """How to maximise the marginal likelihood.

    Attributes:
        optimizer: ``"lbfgs"``, ``"adam"`` or ``"adam+lbfgs"`` (Adam, then L-BFGS from where it stopped).
            Measured on four synthetic d = 5 targets (smooth, wiggly, noisy, near-linear) x 3 seeds x
            N = 200, 800: L-BFGS alone (lengthscale init 1) matched Adam(100 epochs, lr 0.1) + L-BFGS in
            held-out R^2 and coverage in all 24 cases, with the MLL per datum within 5e-3 (within 2e-2
            on the near-linear target, whose lengthscales run off to infinity), in about half the time.
            Adam alone (lr 0.1, 1000 epochs) had not converged (0.2 nats/datum short). Hence the default.
        max_iter: maximum Adam epochs (one full-batch step each).
        lr: Adam learning rate (hyper-parameters are in log-ish raw-parameter space).
        lbfgs_max_iter: maximum L-BFGS epochs; each runs ``lbfgs_inner_iter`` L-BFGS iterations.
        lbfgs_inner_iter: L-BFGS iterations per epoch (strong-Wolfe line search).
        lbfgs_lr: L-BFGS initial step length.
        patience: epochs without an improvement larger than ``min_delta`` that end a phase.
        min_delta: improvement of the negative MLL per datum that counts as progress.
        seed: seed for the (forked) torch RNG during the fit.
        init_lengthscale: initial ARD lengthscale in standardised units (None: 1).
        init_outputscale: initial signal variance (standardised).
        init_noise: initial noise variance (standardised).
        noise_lower_bound: ``GreaterThan`` bound on the noise variance (standardised).
        jitter: escalating Cholesky jitters tried after GPyTorch's default fails.
        progress_bar: show Lightning's progress bar.
        restarts: marginal-likelihood starts (default 4 with ``mode_starts`` and ``screen_n = 300``: chosen over one
            start by the project's GP closed-loop cells, docs/results/fit_default.md). Start 0 begins at
            ``init_lengthscale``; the others at ARD
            lengthscales drawn log-uniformly in ``restart_lengthscale_range`` (standardised units), aimed at
            the modes seen on noisy Furuta data: an input switched on (lengthscale ~1-3) or off (~1e6); they
            often miss the "off" one (``mode_starts`` starts there on purpose). Each start runs
            ``restart_epochs`` L-BFGS epochs; the one with the best marginal likelihood is then run to convergence.
            Every start's likelihood and lengthscales are kept in ``TrainedGP.restarts``.
        restart_epochs: L-BFGS epochs of each start before the best is chosen.
        restart_lengthscale_range: ``(low, high)`` of the random starts' lengthscales (standardised).
        prior: hyper-parameter prior of a MAP fit (:mod:`gpbal.gp.priors`): ``"none"`` (maximum marginal
            likelihood) or ``"saas"`` (half-Cauchy on every inverse squared lengthscale, SAAS). With a prior every
            objective below (screening, ``mll_history``) is the log posterior per datum.
        prior_scale: the half-Cauchy scale ``tau`` of ``"saas"`` (standardised inputs; 0.1 as SAAS).
        mode_starts: add starts that begin each input on (lengthscale ``init_lengthscale``) or off
            (``off_lengthscale``): all ``2^d`` patterns when ``2^d <= max_mode_starts``, else all-on, all-off,
            each input alone off, each alone on (``2 d + 2``, cut at ``max_mode_starts``). Random starts near
            "on" never reach the "off" basin of an input whose two modes have close likelihoods (Furuta gp_theta,
            N = 400: theta_dot / alpha_dot on at 37 / 26 standardised, off 4e-4 nats per datum better). Every
            pattern shares one pattern for all ``p`` outputs of the GP; the best summed objective wins.
        max_mode_starts: cap on the pattern starts.
        screen_n: screen the starts on a seeded random subset of this many training points (None, or
            N <= ``screen_n``: on the full data), then run the ``screen_keep`` best ``restart_epochs`` more
            epochs on the full data and continue the best of those. A start's cost is cubic in N, and which
            basin a start falls into shows on a few hundred points: Furuta gp_theta (fig10a's pool, N = 400,
            draw 0), 20 starts (4 random, 16 patterns) screened on 300 points end "off" at the full-data
            screening's -log ML (0.31926 per datum).
        screen_keep: starts continued on the full data after a subset screening (the best by the subset's
            objective).
        off_lengthscale: standardised lengthscale of an "off" input at its start (the kernel then changes by
            5e-6 across +-3 standard deviations; its gradient is too weak for L-BFGS to bring it on unless
            the data demand it).
        num_threads: torch intra-op threads during the fit (restored afterwards); None leaves torch's
            setting. The fit's ops are small: on 2 busy cores 1 thread fitted N = 50 in 0.3 s against 8 s
            with 2 (every small op waits for a descheduled OpenMP thread).
    """

    optimizer: str = "lbfgs"
    max_iter: int = 500
    lr: float = 0.05
    lbfgs_max_iter: int = 30
    lbfgs_inner_iter: int = 20
    lbfgs_lr: float = 1.0
    patience: int = 10
    min_delta: float = 1e-6
    seed: int = 0
    init_lengthscale: float | None = None
    init_outputscale: float = 1.0
    init_noise: float = 0.05
    noise_lower_bound: float = 1e-6
    jitter: tuple[float, ...] = (1e-6, 1e-4, 1e-2)
    progress_bar: bool = True
    restarts: int = 4
    restart_epochs: int = 3
    restart_lengthscale_range: tuple[float, float] = (0.3, 30.0)
    num_threads: int | None = 1
    prior: str = "none"
    prior_scale: float = 0.1
    mode_starts: bool = True
    max_mode_starts: int = 16
    off_lengthscale: float = 1000.0
    screen_n: int | None = 300
    screen_keep: int = 2

    def __post_init__(self) -> None:
        if self.optimizer not in _OPTIMIZERS:
            raise ValueError(f"GPFitSettings.optimizer must be one of {_OPTIMIZERS}, got {self.optimizer!r}")
        if self.prior not in _PRIORS:
            raise ValueError(f"GPFitSettings.prior must be one of {_PRIORS}, got {self.prior!r}")
        if not isinstance(self.mode_starts, bool):
            raise ValueError(f"GPFitSettings.mode_starts must be a bool, got {self.mode_starts!r}")
        for name in ("max_iter", "lbfgs_max_iter", "lbfgs_inner_iter", "patience", "restarts", "restart_epochs",
                     "max_mode_starts", "screen_keep"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"GPFitSettings.{name} must be a positive int, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"GPFitSettings.seed must be a non-negative int, got {self.seed!r}")
        for name in ("lr", "lbfgs_lr", "init_outputscale", "init_noise", "noise_lower_bound", "prior_scale",
                     "off_lengthscale"):
            _positive(name, getattr(self, name))
        if self.screen_n is not None and (
            isinstance(self.screen_n, bool) or not isinstance(self.screen_n, int) or self.screen_n < 2
        ):
            raise ValueError(f"GPFitSettings.screen_n must be None or an int >= 2, got {self.screen_n!r}")
        if self.init_lengthscale is not None:
            _positive("init_lengthscale", self.init_lengthscale)
        if not _real(self.min_delta) or self.min_delta < 0:
            raise ValueError(f"GPFitSettings.min_delta must be a finite number >= 0, got {self.min_delta!r}")
        if self.init_noise <= self.noise_lower_bound:
            raise ValueError(
                f"GPFitSettings.init_noise={self.init_noise} must exceed "
                f"noise_lower_bound={self.noise_lower_bound}"
            )
        jit = tuple(self.jitter) if isinstance(self.jitter, (list, tuple)) else None
        if not jit or not all(_real(j) and j > 0 for j in jit) or list(jit) != sorted(jit):
            raise ValueError(
                "GPFitSettings.jitter must be a non-empty increasing tuple of positive numbers, "
                f"got {self.jitter!r}"
            )
        object.__setattr__(self, "jitter", tuple(float(j) for j in jit))
        rng = tuple(self.restart_lengthscale_range) if isinstance(self.restart_lengthscale_range, (list, tuple)) else ()
        if len(rng) != 2 or not all(_real(v) and v > 0 for v in rng) or not rng[0] < rng[1]:
            raise ValueError("GPFitSettings.restart_lengthscale_range must be (low, high) with 0 < low < high, "
                             f"got {self.restart_lengthscale_range!r}")
        object.__setattr__(self, "restart_lengthscale_range", (float(rng[0]), float(rng[1])))
        if self.num_threads is not None and (
            isinstance(self.num_threads, bool)
            or not isinstance(self.num_threads, int)
            or self.num_threads < 1
        ):
            raise ValueError(
                f"GPFitSettings.num_threads must be None or a positive int, got {self.num_threads!r}"
            )
        if not isinstance(self.progress_bar, bool):
            raise ValueError(f"GPFitSettings.progress_bar must be a bool, got {self.progress_bar!r}")

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> GPFitSettings:
        """Build from a plain mapping (e.g. a config section); an unknown key raises naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown GPFitSettings field(s) {unknown}; known: {sorted(known)}")
        kwargs = dict(values)
        for key in ("jitter", "restart_lengthscale_range"):
            if key in kwargs and isinstance(kwargs[key], list):
                kwargs[key] = tuple(kwargs[key])
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (tuples as lists) for checkpoints and trackers."""
        out = asdict(self)
        out["jitter"] = list(self.jitter)
        out["restart_lengthscale_range"] = list(self.restart_lengthscale_range)
        return out


def _real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _positive(name: str, value: Any) -> None:
    if not _real(value) or value <= 0:
        raise ValueError(f"GPFitSettings.{name} must be a finite number > 0, got {value!r}")
