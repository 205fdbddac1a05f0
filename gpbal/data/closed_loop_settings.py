"""Settings of the closed-loop data step (``data.closed_loop``), without torch: the config schema types the node
with :class:`ClosedLoopData`, so a bad value fails at validation, before the pool is collected.

Off by default (``fraction = 0``): a config that does not set it trains on the open-loop pool alone, and its cache
key, checkpoint and stored run config are those it had before the step existed (:func:`strip_if_off`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["ADDED_FIELDS", "HYPERS", "NOISE", "PAIRS", "ClosedLoopData", "split_counts", "strip_if_off",
           "without_unset"]


@dataclass
class ClosedLoopData:
    """After a first fit on the open-loop points, add samples of the balanced closed loop and refit.

    The training set keeps its size: of the ``N = data.n_train`` points, ``N - n_closed`` are the first open-loop
    points of the draw (the nested training sets of ``data.split_seed``) and ``n_closed = round(N * fraction)``
    are drawn from the closed loop of the GP controller built from the fit on those open-loop points alone.

    Args:
        fraction: share of the ``N`` training points taken from the closed loop, in ``[0, 1)``; 0: off.
        n_runs: closed-loop runs (one batch), started from initial states drawn with ``seed``.
        duration: seconds per run.
        seed: initial states, the controller's sensor noise, the data sensor's noise and which samples are kept;
            must differ from the evaluation's ``eval.seeds`` (the training runs would start where the evaluated
            ones start).
        trajectory: the reference tracked (a trajectory node with ``_target_``); None: the run's own
            ``trajectory`` (an evaluate config's; a train config has none and must give one).
        diff_half_width: the closed-loop samples' derivative stencil half width ``w`` (``2 w`` samples, >= 2);
            None: the pool's (``data.collector.diff_half_width``). The balanced loop's accelerations are small
            (Furuta, fig10a: std 1.2 rad/s^2 for alpha_ddot, 4.8 for theta_ddot) against what the pool's
            60 ms stencil makes of the encoder noise (10 rad/s^2 each,
            :func:`~gpbal.data.derivatives.stencil_noise_std`), so at the pool's stencil the closed-loop
            alpha_ddot *input* is mostly noise; a longer stencil trades a smoothing the loop's slow motion
            tolerates for that noise. w = 10 (0.47 rad/s^2): on fig10a with ``hypers="first"`` its theta
            was better than the pool's stencil's at 8 of 12 paired points (alpha at 11), 6.9 against 21.5 deg at
            N = 50. Default 20 (0.08 rad/s^2), with ``pairs="filtered"`` and ``noise="fit"`` (below).
        hypers: the refit's hyper-parameters. ``"first"`` (default): the first fit's (marginal likelihood on
            the open-loop points alone), the union only conditioned on, so every sample counts with the pool's
            noise level; ``"refit"``: marginal likelihood on the union (one noise level for both sources). The
            union is heteroscedastic, and the refit explains the closed-loop samples with short lengthscales or
            a collapsed noise: at ``w = 10`` gp_alpha's noise std fell from ~0.2 to 0.03 at 5 of 15 points
            (one with all 16 runs fallen), at ``w = 3`` gp_theta's lengthscales shrank 10x. On fig10a the
            closed-loop data tracked at 0.59x the open-loop arm's theta with ``first`` (w = 10, 8 draws) and
            worse than the open-loop arm with ``refit`` (w = 3, 3 draws; docs/results/fig10a_arms.md).
        pairs: how the closed-loop samples' inputs come out of their stencil. ``"value"`` (the pool's): the
            fit's value and slope at the midpoint, the input held there. ``"filtered"``: every signal and the
            held input through the acceleration stencil's own averaging kernel
            (:func:`~gpbal.data.derivatives.filtered_midpoints`), so linear relations between them hold exactly
            (the default).
            The label is such an average, so the value pairs are off by ``a (k * alpha - alpha(t_mid))``, which
            grows with the window: on fig10a's EIC loop the gp_theta pairs' error on exact positions is 0.07 /
            0.21 rad/s^2 at ``w = 10 / 20`` (value) against 0.009 / 0.03 (filtered), and the alpha_ddot slope they
            carry 0.97 / 0.90 of the plant's against 1.00 / 1.03 (``gpbal.analysis.stencil_pairs``).
        noise: with ``hypers="first"``, the closed-loop samples' noise. ``"pool"``: the first fit's, the level of
            the open-loop pool (fig10a gp_theta: ~16 rad/s^2, while the closed-loop labels at ``w = 10`` carry
            ~0.7), so the union's posterior along the path averages them as pool samples. ``"fit"`` (the
            default): their own, one factor per output on the first fit's noise variance by marginal likelihood
            with its kernel kept (:func:`~gpbal.gp.noise_groups.group_noise_scale`). The defaults together
            (w = 20, filtered, fit) against w = 10 with value pairs on the pool's noise, fig10a with gp_theta's
            inputs off, 8 draws: theta better at 39 of 48 paired points (median ratio 0.68), alpha at 36 (0.76),
            path GP errors 3-10x lower, 2.2-2.7 deg at every N (docs/results/fig10a_arms.md; the Furuta only).
    """

    fraction: float = 0.0
    n_runs: int = 4
    duration: float = 10.0
    seed: int = 1000
    trajectory: Any = None
    diff_half_width: int | None = 20
    hypers: str = "first"
    pairs: str = "filtered"
    noise: str = "fit"

    def __post_init__(self) -> None:
        if isinstance(self.fraction, bool) or not isinstance(self.fraction, (int, float)) \
                or not 0 <= self.fraction < 1:
            raise ValueError(f"data.closed_loop.fraction must be in [0, 1), got {self.fraction!r} (the first fit "
                             "needs open-loop points; 0 turns the closed-loop data off)")
        if isinstance(self.n_runs, bool) or not isinstance(self.n_runs, int) or self.n_runs < 1:
            raise ValueError(f"data.closed_loop.n_runs must be an integer >= 1, got {self.n_runs!r}")
        if not (isinstance(self.duration, (int, float)) and math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"data.closed_loop.duration must be a finite number > 0, got {self.duration!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"data.closed_loop.seed must be a non-negative integer, got {self.seed!r}")
        w = self.diff_half_width
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or w < 2):
            raise ValueError(f"data.closed_loop.diff_half_width must be null (the pool's) or an integer >= 2 "
                             f"(a cubic fit needs more than 4 samples), got {w!r}")
        if self.hypers not in HYPERS:
            raise ValueError(f"data.closed_loop.hypers must be one of {list(HYPERS)}, got {self.hypers!r}")
        if self.pairs not in PAIRS:
            raise ValueError(f"data.closed_loop.pairs must be one of {list(PAIRS)}, got {self.pairs!r}")
        if self.noise not in NOISE:
            raise ValueError(f"data.closed_loop.noise must be one of {list(NOISE)}, got {self.noise!r}")
        if self.noise == "fit" and self.hypers != "first":
            raise ValueError(f"data.closed_loop.noise=fit keeps the first fit's kernel and fits the closed-loop "
                             f"samples' own noise on it: it needs data.closed_loop.hypers=first, got {self.hypers!r}")

    @property
    def on(self) -> bool:
        return self.fraction > 0

    def check_counts(self, n_train: int, samples_per_run: int, min_open: int, key: str = "data.n_train") -> None:
        """``ValueError`` unless ``n_train`` points split into at least ``min_open`` open-loop points and a
        closed-loop share the runs can supply (``samples_per_run`` each when none falls)."""
        n_open, n_closed = split_counts(n_train, self.fraction)
        if n_open < min_open:
            raise ValueError(f"data.closed_loop.fraction={self.fraction:g} of {key}={n_train} leaves {n_open} "
                             f"open-loop points for the first fit (< {min_open}): lower the fraction or raise {key}")
        if n_closed > self.n_runs * samples_per_run:
            raise ValueError(f"data.closed_loop: {n_closed} closed-loop points wanted ({key}={n_train} x fraction "
                             f"{self.fraction:g}) but {self.n_runs} runs of {self.duration:g} s give at most "
                             f"{self.n_runs * samples_per_run}: raise data.closed_loop.n_runs or duration")


def split_counts(n_train: int, fraction: float) -> tuple[int, int]:
    """``(n_open, n_closed)`` with ``n_open + n_closed = n_train`` and ``n_closed = round(n_train * fraction)``."""
    n_closed = int(round(n_train * fraction))
    return n_train - n_closed, n_closed


def strip_if_off(config: dict) -> dict:
    """``config`` (a plain run or checkpoint config, changed in place and returned) without ``data.closed_loop``
    when the step is off, so configs that do not use it keep their cache keys and stored run configs."""
    data = config.get("data")
    if isinstance(data, dict) and "closed_loop" in data:
        node = data["closed_loop"] or {}
        if not node.get("fraction"):
            data.pop("closed_loop")
        else:
            data["closed_loop"] = without_unset(node)
    return config


def without_unset(node: dict) -> dict:
    """``node`` (a plain ``data.closed_loop``) without the fields added after the step that hold the value the
    step had before them (``diff_half_width: None``, the pool's stencil; ``hypers: refit``; ``pairs: value``;
    ``noise: pool``), so the records made before them keep their keys and a record at today's defaults (20,
    first, filtered, fit) keys them."""
    return {k: v for k, v in node.items() if not (k in ADDED_FIELDS and v == ADDED_FIELDS[k])}


#: the refit's hyper-parameters (:attr:`ClosedLoopData.hypers`)
HYPERS = ("refit", "first")
#: the fields added after the step, at the step's behaviour before them (not today's defaults); a record holds
#: one only when it differs from that, and then it is an arm of its own (``gpbal.analysis.sweep.Point.arm``)
ADDED_FIELDS = {"diff_half_width": None, "hypers": "refit", "pairs": "value", "noise": "pool"}
#: the closed-loop samples' noise with ``hypers="first"`` (:attr:`ClosedLoopData.noise`)
NOISE = ("pool", "fit")
#: how a GP pair's inputs are taken from the stencil (:attr:`ClosedLoopData.pairs`,
#: ``gpbal.data.collect.rollout_to_dataset(pairs=...)``); here, not in the numpy module, so the config checks
#: import no numpy
PAIRS = ("value", "filtered")
