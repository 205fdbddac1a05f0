"""The MPC's settings: the problem (horizon, the weights of the cost (33), its soft bounds and variance terms), the
solver (its own dataclass, :mod:`gpbal.control.solvers`) and how a solve executes (:class:`ExecutionSettings`,
which changes speed, never the iterates). Each default stands here once; ``conf/controller/gpmpc.yaml`` and the
robots' ``mpc:`` blocks set only what they change."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from gpbal.control.blocks import CostBlock
from gpbal.control.solvers import LBFGS, Solver

#: keys that moved out of ``controller.mpc`` (old name -> new place), for a clear error
MOVED = {
    **{k: f"controller.solver.{k} (with controller/solver=...) or robot.mpc.solver.{k} (the robot's solver)"
       for k in ("max_iter", "history", "gtol", "ftol", "trust_radius", "warm_damping", "gradient", "final_gradient")},
    **{k: f"controller.mpc.execution.{k}" for k in ("parallel_rollout_max_batch", "damping_trials",
                                                      "inference_mode", "compile", "compile_cache_dir")},
    "solver": "controller/solver=gauss_newton | lbfgs, or a controller.solver node with _target_ a "
              "gpbal.control.solvers.Solver",
}


@dataclass
class ExecutionSettings:
    """How one solve runs: batch regime, grad mode, compilation. None of these changes the iterates.

    Attributes:
        parallel_rollout_max_batch: a linearised Gauss-Newton trial of at most this many problems rolls its mean
            path out across the whole horizon at once (Newton's method from the linearisation's prediction, two
            model queries instead of ``H+1`` one after another; :mod:`gpbal.control.parallel_rollout`); larger
            batches, where the model's arithmetic and not the number of calls is the cost, stay sequential
            (bikebot circle, one warm-started solve: 218 against 248 ms at B = 4, 621 against 373 ms at B = 16).
            0: off.
        damping_trials: with a parallel rollout, the Levenberg-Marquardt dampings one line-search step tries
            together (``lam`` and the rejection rule's next ones; a problem takes the step the one-at-a-time rule
            would), so a rejected step costs extra rows of one call, not another call; larger batches try one.
            Bikebot B = 1 circle, median control step: 1: 44-48 ms, 2: 38-48, 3: 33-48, 4: 43-46.
        inference_mode: run the linearised Gauss-Newton solve (eager; it never differentiates) in
            ``torch.inference_mode``: the bikebot's B = 1 step 10-19 % faster, the same iterates bit for bit.
            ``False`` for tools that intercept operations with a Python dispatch mode (``FlopCounterMode``, op
            counters), which miss the products ``matmul`` dispatches in inference mode.
        compile: compile the cost (forward + backward) with torch.compile: ~10x faster per evaluation at B = 96
            after a one-off compile of ~90 s (oracle Furuta, H = 27); fixed shapes (no compaction).
        compile_cache_dir: directory for Inductor's compiled artefacts when ``compile``, so later processes load
            instead of recompiling; None: torch's default. TORCHINDUCTOR_CACHE_DIR, when set by the user, wins.
    """

    parallel_rollout_max_batch: int = 4
    damping_trials: int = 3
    inference_mode: bool = True
    compile: bool = False
    compile_cache_dir: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.damping_trials, int) or self.damping_trials < 1:
            raise ValueError(f"controller.mpc.execution.damping_trials must be an integer >= 1, "
                             f"got {self.damping_trials!r}")
        if not isinstance(self.parallel_rollout_max_batch, int) or self.parallel_rollout_max_batch < 0:
            raise ValueError(f"controller.mpc.execution.parallel_rollout_max_batch must be an integer >= 0 (0: off), "
                             f"got {self.parallel_rollout_max_batch!r}")


@dataclass
class CostWeights:
    """The weights of the cost (33) and of its soft bounds (diagonal weights as lists); each robot's ``mpc:`` node
    sets the ones it changes (``conf/robot/*.yaml``, schema built from this class).

    Attributes:
        q1: ``2m`` diagonal of ``Q1`` on ``[e_theta1, e_theta2]``.
        q2: ``2n`` diagonal of ``Q2`` on ``alpha_dk``.
        q_alpha: ``2n`` stage weight on ``alpha_d(i)`` (also the Riccati state weight).
        q3: ``2m`` diagonal of the paper's ``Q3`` (used when ``terminal == "given"``).
        r_w, r_uf: input weights ``R`` on ``w`` and ``u_f``.
        nu: weight of ``||Sigma_alpha(k)||`` (33).
        alpha_d_max, alpha_d_weight: soft bound on ``|alpha_d1|`` (rad) and its weight.
        input_bound: soft bound on the inputs the plan implies, as a fraction of the actuator limits (0: off).
            ``u_d(i) = v(i) + mu_alpha(z(i))`` (16) with ``v(0)`` from (17) and ``v(i) = w(i)`` later (the plan
            assumes alpha follows alpha_d), and ``u_f(i)`` itself. Without it the bikebot MPC plans turns the
            steering cannot hold (it does not know the limit), see README "Design decisions".
        data_bound: soft bound on the decisions ``w``, ``u_f`` to the range the GPs were trained on, scaled about
            its centre (1: the data's own box; 0: off; no effect on the oracle). On the bikebot circle a
            converged Gauss-Newton plan used w = 5.3 rad/s^2 against data in [-2.4, 2.2].
        input_weight: weight of the soft input and data bounds (squared excess).
    """

    q1: tuple = (1000.0, 10.0)
    q2: tuple = (100.0, 100.0)
    q_alpha: tuple = (1.0, 0.1)
    q3: tuple = (1000.0, 100.0)
    r_w: float = 1.0
    r_uf: float = 1.0
    nu: float = 1.0
    alpha_d_max: float = 0.5
    alpha_d_weight: float = 1e4
    input_bound: float = 0.0
    data_bound: float = 0.0
    input_weight: float = 1e4

    def __post_init__(self) -> None:
        self._check_weights()

    def check_dimensions(self, m: int, n: int) -> None:
        """The weight diagonals' lengths against a robot with ``m`` inputs and ``n`` balance coordinates (``2m``
        entries for ``q1``, ``q3``; ``2n`` for ``q2``, ``q_alpha``): the MPC checks it, and so does the config
        check before anything is built."""
        if len(self.q1) != 2 * m or len(self.q3) != 2 * m:
            raise ValueError(f"controller.q1 / q3 need 2m = {2 * m} entries, got {list(self.q1)} / {list(self.q3)}")
        if len(self.q2) != 2 * n or len(self.q_alpha) != 2 * n:
            raise ValueError(f"controller.q2 / q_alpha need 2n = {2 * n} entries, got {list(self.q2)} / "
                             f"{list(self.q_alpha)}")

    def _check_weights(self) -> None:
        for name in ("q1", "q2", "q_alpha", "q3"):
            if any(v < 0 for v in getattr(self, name)):
                raise ValueError(f"controller.{name} must be >= 0, got {list(getattr(self, name))}")
        if not (self.data_bound >= 0 and math.isfinite(self.data_bound)):
            raise ValueError(f"controller.data_bound must be a finite number >= 0, got {self.data_bound}")
        if not 0.0 <= self.input_bound <= 1.0:
            raise ValueError(f"controller.input_bound is a fraction of the actuator limits in [0, 1], "
                             f"got {self.input_bound}")
        for name in ("r_w", "r_uf", "nu", "alpha_d_weight", "input_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"controller.{name} must be >= 0, got {getattr(self, name)}")
        if not self.alpha_d_max > 0:
            raise ValueError(f"controller.alpha_d_max must be > 0, got {self.alpha_d_max}")


@dataclass
class MPCSettings(CostWeights):
    """The MPC problem: its cost's weights (:class:`CostWeights`, whose fields it has), horizon, variance terms and
    inverse-dynamics gains, its solver and its execution.

    Attributes:
        horizon: ``H``; the plan has ``H + 1`` inputs and predicts ``H + 2`` states.
        nu_scale: ``"raw"`` (33) as printed, ``Sigma_alpha`` in ``kappa_alpha``'s units squared; ``"prior"``
            divides it by gp_alpha's prior variance ``sigma_f^2`` so ``nu`` is dimensionless and transfers
            between robots and data sets.
        nu_horizon: ``"step"`` (33): only ``Sigma_alpha`` at step ``k``, where ``w(k)`` is applied;
            ``"sum"``: summed over the plan's inputs ``z(0..H)`` (ties the whole plan to the data).
        terminal: ``"riccati"`` (extended-state DARE) or ``"given"`` (``q3`` on ``e_theta``).
        covariance: propagate (27b) and add the ``tr(Q Sigma)`` terms (solvers that differentiate by autograd).
        covariance_form: ``exact``: the first-order propagation ``(F + G J) Sigma (F + G J)^T + G Sigma_gp G^T``;
            ``paper``: (27b) as printed, ``F Sigma F^T + G (J Sigma J^T + Sigma_gp) G^T``, which drops the cross
            terms ``F Sigma J^T G^T`` (27 % low against Monte Carlo after 3 steps in tests/test_mpc.py).
        solver: a :class:`~gpbal.control.solvers.Solver` (``GaussNewton``, ``LBFGS`` or one of your own).
        execution: :class:`ExecutionSettings`.
        cost_blocks: further weighted residual blocks (:class:`gpbal.control.blocks.CostBlock`) added to the cost.
        k_p, k_d, eps: the inverse-dynamics gains of (17), needed for ``v(k)`` in the nu-term and the implied
            inputs.
    """

    horizon: int = 27
    nu_scale: str = "raw"
    nu_horizon: str = "step"
    terminal: str = "riccati"
    covariance: bool = True
    covariance_form: str = "exact"
    solver: Any = field(default_factory=LBFGS)
    execution: ExecutionSettings = field(default_factory=ExecutionSettings)
    cost_blocks: tuple = ()
    k_p: float = 5.0
    k_d: float = 5.0
    eps: float = 0.1

    @property
    def weights(self) -> CostWeights:
        """The cost's weights alone."""
        return CostWeights(**{f.name: getattr(self, f.name) for f in fields(CostWeights)})

    def __post_init__(self) -> None:
        self._check_choices()
        self._check_weights()
        for name in ("eps", "k_p", "k_d"):
            if not getattr(self, name) > 0:
                raise ValueError(f"controller.{name} must be > 0, got {getattr(self, name)}")

    def _check_choices(self) -> None:
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"controller.horizon must be an integer >= 1, got {self.horizon!r}")
        if not isinstance(self.solver, Solver):
            raise ValueError(f"controller.mpc.solver must be a solver (solve(problem, x0, warm), linearised), got "
                             f"{self.solver!r}; pick one with controller/solver=gauss_newton | lbfgs")
        bad = [b for b in self.cost_blocks if not isinstance(b, CostBlock)]
        if bad:
            raise ValueError(f"controller.mpc.cost_blocks must be cost blocks (weight, residual, jacobian), got {bad}")
        if not isinstance(self.execution, ExecutionSettings):
            raise ValueError(f"controller.mpc.execution must be ExecutionSettings, got {self.execution!r}")
        for name, value, choices in (("covariance_form", self.covariance_form, ("exact", "paper")),
                                     ("nu_scale", self.nu_scale, ("raw", "prior")),
                                     ("nu_horizon", self.nu_horizon, ("step", "sum")),
                                     ("terminal", self.terminal, ("riccati", "given"))):
            if value not in choices:
                raise ValueError(f"controller.{name}={value!r}; choose " + " or ".join(repr(c) for c in choices))
        if self.solver.linearised and self.nu_horizon != "step":
            raise ValueError("controller.mpc.solver.gradient='linearised' differentiates the nu term at step k only; "
                             f"got controller.nu_horizon={self.nu_horizon!r}")
