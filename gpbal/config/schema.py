"""Structured configs (dataclasses) behind ``conf/``: Hydra checks every key against these, so a misspelt key
fails at composition naming the key, and :func:`validate` rejects out-of-range values (naming them) before
any simulation starts.

Groups whose options take different fields (controller, trajectory, data collector, gp) are typed per option
(``*Config`` classes registered under the group); the top level only fixes their presence.

Seeds: the top-level ``seed`` is the root of every random draw of a run. ``data.seed`` (pool collection,
the collector's sensor noise included), ``data.split_seed`` (training subset), ``gp.fit.seed`` (fit
initialisation and restarts) and ``eval.seeds`` (initial conditions, evaluation sensor noise) default to
None, meaning derived: each takes the root seed's value (``eval.seeds`` becomes ``[seed]``); each can be set
on its own. ``results.json`` records the effective values under ``seeds`` (:mod:`gpbal.config.seeds`).
``eval.seed`` is an error pointing to ``seed``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from gpbal.config.checks import check_finite, check_ranges, fit_settings_class
from gpbal.control.settings import CostWeights, ExecutionSettings, MPCSettings  # torch-free, as .solvers
from gpbal.control.solvers import LBFGS, GaussNewton
from gpbal.data.closed_loop_settings import ClosedLoopData
from gpbal.data.collector_settings import MIN_TRAIN_POINTS
from gpbal.sim.sensor_settings import EncoderSettings

#: fewer GP training points than this are not a model of anything (5-9 inputs per GP)

# The absolute working directory, for paths.root_dir: registered on import so that Hydra's launcher
# processes, which unpickle the task and import this module, resolve it too.
OmegaConf.register_new_resolver("gpbal.cwd", os.getcwd, replace=True)
# ``${gpbal.or:${experiment},evaluate}``: the value, or the fallback when it is null (oc.select falls back only
# when the key is missing, and ``experiment: null`` is present): an ad-hoc sweep's directory is not ``None/``
OmegaConf.register_new_resolver("gpbal.or", lambda value, default: default if value is None else value,
                                replace=True)


#: longest sweep-point directory name kept whole (file systems stop at 255 bytes; the job number goes in front)
DIRNAME_MAX = 200


def short_dirname(name: str, limit: int = DIRNAME_MAX) -> str:
    """``name`` (Hydra's ``override_dirname``) if it fits in ``limit`` bytes, else its head and a hash of the whole
    (``...~<12 hex>``): a sweep over several long overrides otherwise fails at its first job with "File name too
    long". The point's overrides stay in its ``.hydra/overrides.yaml`` and ``run_config.yaml``."""
    if len(name.encode()) <= limit:
        return name
    digest = hashlib.sha256(name.encode()).hexdigest()[:12]
    return name.encode()[: limit - 13].decode(errors="ignore") + "~" + digest


OmegaConf.register_new_resolver("gpbal.dirname", short_dirname, replace=True)


def _positive(prefix: str, **values: float) -> None:
    for name, value in values.items():
        if value is None or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{prefix}.{name} must be a finite number > 0, got {value!r}")


def _robot_mpc_schema() -> type:
    """The schema of a robot's ``mpc:`` node, built from the library's classes so each default stands once: the
    cost's weights (:class:`~gpbal.control.settings.CostWeights`; the four weight diagonals have no default: every
    robot gives its own), the inverse-dynamics gains of (17) (``MPCSettings``) and the robot's solver node
    (``_target_`` a :class:`gpbal.control.solvers.Solver` and the fields it changes: the measured best on the
    robot, which ``controller=gpmpc`` uses unless ``controller/solver=...`` picks one)."""
    defaults = {f.name: f.default for f in dataclasses.fields(MPCSettings)}
    diagonals = ("q1", "q2", "q_alpha", "q3")
    spec: list = [(k, list[float], field(default=MISSING)) for k in diagonals]
    spec += [(f.name, float, field(default=f.default)) for f in dataclasses.fields(CostWeights)
             if f.name not in diagonals]
    spec += [(k, float, field(default=defaults[k])) for k in ("k_p", "k_d", "eps")]
    spec.append(("solver", Any, field(default_factory=lambda: {"_target_": "gpbal.control.solvers.LBFGS"})))
    cls = dataclasses.make_dataclass("RobotMPC", spec)
    # importable by name: a sweep's workers (hydra/launcher=joblib) unpickle the schema by reference; under the
    # module make_dataclass gives it (``types`` before Python 3.12) cloudpickle copied the class by value, and
    # the copy "is not a subclass of RobotMPC" when the worker merges it into the config it composed
    cls.__module__ = __name__
    return cls


#: a robot's ``mpc:`` node (see :func:`_robot_mpc_schema`)
RobotMPC = _robot_mpc_schema()


#: RobotConfig's per-GP input fields, by GP: the one list the fit, the precheck and the cache key read
GP_INPUT_FIELDS = {"gp_alpha": "gp_alpha_inputs", "gp_theta": "gp_theta_inputs"}


@dataclass
class RobotConfig:
    name: str = MISSING
    mismatch: str = "none"
    params: dict[str, float] = field(default_factory=dict)
    #: std of the initial-condition perturbation in paper coordinates (2m+2n), about the reference at t = 0;
    #: null: the robot's own (``Robot.x0_std``)
    x0_std: list[float] | None = None
    mpc: RobotMPC = field(default_factory=RobotMPC)
    #: GP input columns (names from the dataset); null: the robot's own (``Robot.gp_inputs``, which drop what
    #: the physics ignores; the paper feeds all of theta)
    gp_inputs: list[str] | None = None
    #: one GP's own input columns, replacing ``gp_inputs`` for it alone (null: ``gp_inputs``). Beyond the
    #: paper, which feeds both GPs the same theta: e.g. gp_theta without theta_dot / alpha_dot, the inputs the
    #: Furuta's theta_ddot barely depends on near upright (docs/design.md, "Per-GP inputs")
    gp_alpha_inputs: list[str] | None = None
    gp_theta_inputs: list[str] | None = None
    #: scale of the mismatch preset's departure from the nominal model (1: the preset; 0: the nominal plant;
    #: null: the preset, unlabelled)
    gap: float | None = None
    #: plant-only parameter overrides applied after the scaling (plus ``delay_s``), e.g. {tau_c: 0.01}
    plant: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from gpbal.robots import ROBOTS  # the registry is the one list of robots

        if self.name not in ROBOTS:
            raise ValueError(f"robot.name={self.name!r} unknown; choose from {list(ROBOTS)}")
        if self.x0_std is not None and any((not math.isfinite(s)) or s < 0 for s in self.x0_std):
            raise ValueError(f"robot.x0_std entries must be >= 0, got {list(self.x0_std)}")


@dataclass
class EICConfig:
    """:class:`~gpbal.control.eic.EICController`'s arguments; a gain left null is the robot's own
    (``Robot.eic_gains``), so the gains have one source, the robot class."""

    _target_: str = "gpbal.control.eic.EICController"
    name: str = "eic"
    k0: float | None = None
    k1: float | None = None
    k_p: float | None = None
    k_d: float | None = None
    eps: float | None = None
    feedforward: bool = True
    fd_step: float = 0.01

    def __post_init__(self) -> None:
        gains = {k: getattr(self, k) for k in ("k0", "k1", "k_p", "k_d", "eps") if getattr(self, k) is not None}
        _positive("controller", fd_step=self.fd_step, **gains)


@dataclass
class RobustConfig:
    """Auxiliary input r of (22); constants estimated from the GP and data (gpbal/theory)."""

    enabled: bool = False
    delta: float = 0.05  # Lemma 1 confidence: the bound holds with probability >= 1 - delta
    xi: float = 0.1  # boundary layer of (22)

    def __post_init__(self) -> None:
        if not 0 < self.delta < 1:
            raise ValueError(f"controller.robust.delta must be in (0, 1), got {self.delta}")
        _positive("controller.robust", xi=self.xi)


@dataclass
class LearningConfig:
    """GP inverse dynamics + MPC (``model: gp``) or the same with the plant's analytic model (``oracle``)."""

    name: str = "gpmpc"
    model: str = "gp"
    mpc: Any = MISSING  # a gpbal.control.settings.MPCSettings node (_target_), validated by MPCSettings itself
    #: a gpbal.control.solvers.Solver node (controller/solver=gauss_newton | lbfgs); None: the robot's
    #: (robot.mpc.solver)
    solver: Any = None
    robust: RobustConfig = field(default_factory=RobustConfig)
    #: GP variance on the control path: exact (Cholesky solve, N^2 per query) or lowrank (top eigenpairs of K,
    #: rank chosen so the relative error stays below variance_tol on the data region)
    variance: str = "lowrank"
    variance_tol: float = 1e-3
    #: GP mean (and its Jacobian) on the control path: exact (all N training inputs per query) or reduced (r of
    #: them, Nystrom projection of the exact mean, r chosen so the error stays below mean_tol output standard
    #: deviations on the data region; bikebot r = 16 / 128, Furuta 128 / 256 of 800, docs/design.md)
    mean: str = "reduced"
    mean_tol: float = 1e-5

    def __post_init__(self) -> None:
        if self.model not in ("gp", "oracle"):
            raise ValueError(f"controller.model={self.model!r} unknown; choose 'gp' or 'oracle'")
        if self.variance not in ("exact", "lowrank"):
            raise ValueError(f"controller.variance={self.variance!r} unknown; choose 'exact' or 'lowrank'")
        if self.mean not in ("exact", "reduced"):
            raise ValueError(f"controller.mean={self.mean!r} unknown; choose 'exact' or 'reduced'")
        _positive("controller", variance_tol=self.variance_tol, mean_tol=self.mean_tol)


@dataclass
class SimConfig:
    dt: float = 0.02  # control period (paper: 50 Hz)
    plant_dt: float = 0.001  # RK4 step (>= 1 kHz)
    sensor: str = "ideal"  # ideal | encoder
    #: the encoder pipeline: quantisation, white noise (own seed), velocity filter and its rate
    encoder: EncoderSettings = field(default_factory=EncoderSettings)

    def __post_init__(self) -> None:
        _positive("sim", dt=self.dt, plant_dt=self.plant_dt)
        if self.plant_dt > 0.001 + 1e-12:
            raise ValueError(f"sim.plant_dt={self.plant_dt} is coarser than 1 kHz; use <= 0.001")
        ratio = self.dt / self.plant_dt
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"sim.dt={self.dt} is not a whole multiple of sim.plant_dt={self.plant_dt}")
        if self.sensor not in ("ideal", "encoder"):
            raise ValueError(f"sim.sensor={self.sensor!r} unknown; choose 'ideal' or 'encoder'")
        if self.encoder.rate is not None:
            ratio = 1.0 / (self.encoder.rate * self.plant_dt)
            if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise ValueError(f"sim.encoder.rate={self.encoder.rate} Hz: its period is not a whole multiple "
                                 f"of sim.plant_dt={self.plant_dt}")


@dataclass
class EvalSettings:
    n_runs: int = 8
    duration: float = 20.0
    #: seeds (initial-condition draws) per configuration; runs = n_runs x len(seeds) in one batch; None: the
    #: run's root ``seed`` alone (gpbal.config.seeds)
    seeds: list[int] | None = None
    #: not a setting: present only so that ``eval.seed=...`` fails pointing to the root ``seed``
    seed: int | None = None
    #: the steady-state error e_ss is the largest ||e|| over this final fraction of a run
    steady_fraction: float = 0.25
    progress: bool = True
    figures: bool = True
    #: torch intra-op threads for the closed loop; 1 by default: the closed loop's ops are small, and on 2 busy
    #: cores they ran 10-25x slower with 2 threads
    threads: int = 1
    #: keep freed memory in the process heap (glibc; gpbal.runtime): large batches stop paying page faults for
    #: every fresh tensor (bikebot B = 1024: 359 -> 555 robot-steps/s); the resident size stays at its peak
    retain_memory: bool = True
    #: a finished point (its results.json exists in the run directory) is not run again: re-running a sweep
    #: with the same hydra.sweep.dir resumes it
    skip_existing: bool = True
    #: estimate Theorem 1's constants and bound for GP controllers (results.json "theorem1")
    theorem1: bool = True
    #: Lemma 1 confidence: each GP error bound holds with probability >= 1 - delta per output
    delta: float = 0.05

    def __post_init__(self) -> None:
        if not isinstance(self.n_runs, int) or self.n_runs < 1:
            raise ValueError(f"eval.n_runs must be an integer >= 1, got {self.n_runs!r}")
        _positive("eval", duration=self.duration)
        if not 0 < self.steady_fraction <= 1:
            raise ValueError(f"eval.steady_fraction must be in (0, 1], got {self.steady_fraction}")
        if self.seed is not None:
            raise ValueError(f"eval.seed={self.seed} does nothing: the run's seed is the top-level `seed` "
                             f"(e.g. seed={self.seed}); several initial-condition draws in one batch: eval.seeds")
        if self.seeds is not None and not self.seeds:
            raise ValueError("eval.seeds must name at least one seed")
        if self.seeds is not None and len(set(self.seeds)) < len(self.seeds):
            twice = sorted({s for s in self.seeds if list(self.seeds).count(s) > 1})
            raise ValueError(f"eval.seeds={list(self.seeds)} repeats {twice}: a repeated seed draws the same "
                             "initial conditions again (duplicate runs counted twice); list each seed once")
        if not 0 < self.delta < 1:
            raise ValueError(f"eval.delta must be in (0, 1), got {self.delta}")
        if not isinstance(self.threads, int) or self.threads < 1:
            raise ValueError(f"eval.threads must be an integer >= 1, got {self.threads!r}")


@dataclass
class DataConfig:
    collector: Any = MISSING  # an OpenLoopCollector / TrackingTrialsCollector node with _target_
    #: pool collection (pushes, initial states, the collector's sensor noise); None: the root ``seed``
    seed: int | None = None
    n_train: int = 800
    n_test: int = 400
    #: which segments form the training subset; None: the root ``seed``
    split_seed: int | None = None
    #: reuse a previously written dataset.npz instead of collecting
    path: str | None = None
    #: closed-loop training data (gpbal.data.closed_loop): off unless ``data.closed_loop.fraction > 0``
    closed_loop: ClosedLoopData = field(default_factory=ClosedLoopData)

    def __post_init__(self) -> None:
        if not isinstance(self.n_train, int) or self.n_train < MIN_TRAIN_POINTS:
            raise ValueError(f"data.n_train must be an integer >= {MIN_TRAIN_POINTS}, got {self.n_train!r}")
        if not isinstance(self.n_test, int) or self.n_test < 1:
            raise ValueError(f"data.n_test must be an integer >= 1, got {self.n_test!r}")


@dataclass
class LoggerConfig:
    kind: str = "wandb"  # wandb | csv | none
    project: str = "gpbal"
    mode: str = "offline"  # wandb mode; offline by default, nothing needs the network
    #: W&B entity (user or team); None: the account's default
    entity: str | None = None
    #: None: one group per sweep (experiment, sweep directory), none for a single run
    group: str | None = None
    #: added to the run's own tags (robot, controller, trajectory, mismatch, experiment)
    tags: list[str] = field(default_factory=list)
    #: None: a readable name from the robot, controller, trajectory and mismatch
    name: str | None = None
    notes: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("wandb", "csv", "none"):
            raise ValueError(f"logger.kind={self.kind!r} unknown; choose wandb, csv or none")
        if self.mode not in ("offline", "online", "disabled"):
            raise ValueError(f"logger.mode={self.mode!r} unknown; choose offline, online or disabled")


@dataclass
class GPConfig:
    #: GPFitSettings fields (validated by GPFitSettings.from_dict, which names an unknown key)
    fit: dict[str, Any] = field(default_factory=dict)
    #: symmetry frame of the GPs; null: the robot's own (``Robot.gp_frame``: heading on the bikebot)
    frame: str | None = None
    #: ``fit``: hyper-parameters by marginal likelihood on the point's own training set; ``fixed``: those of the
    #: reference GP (same pool and GP settings, ``reference_n_train`` points of draw ``reference_split_seed``,
    #: fitted and cached once) conditioned on the point's data, so an N sweep measures data, not fit luck
    hypers: str = "fit"
    reference_n_train: int = 1600
    reference_split_seed: int = 0

    def __post_init__(self) -> None:
        GPFitSettings = fit_settings_class()
        if self.frame not in (None, "none", "heading"):
            raise ValueError(f"gp.frame={self.frame!r} unknown; choose 'none' or 'heading'")
        if self.hypers not in ("fit", "fixed"):
            raise ValueError(f"gp.hypers={self.hypers!r} unknown; choose 'fit' or 'fixed'")
        if not isinstance(self.reference_n_train, int) or self.reference_n_train < 2:
            raise ValueError(f"gp.reference_n_train must be an integer >= 2, got {self.reference_n_train!r}")
        fit = {k: v for k, v in self.fit.items() if not (k == "seed" and v is None)}  # None: derived
        try:
            GPFitSettings.from_dict(fit)
        except (TypeError, ValueError) as err:
            raise ValueError(f"gp.fit: {err}") from err


@dataclass
class PathsConfig:
    """Where runs write (``conf/paths``), as lightning-hydra-template's ``paths`` group: every output path
    resolves against ``root_dir``, by default the directory the command is started from."""

    root_dir: str = "${gpbal.cwd:}"
    #: single runs: ``<log_dir>/<train|evaluate>/<robot>/<time>``
    log_dir: str = "${paths.root_dir}/outputs"
    #: sweeps (``-m``): ``<sweep_dir>/<experiment>/<time>``
    sweep_dir: str = "${paths.root_dir}/multirun"
    #: GPs that gpbal-evaluate trains itself, keyed by a hash of the data + GP config
    cache_dir: str = "${paths.log_dir}/cache"


@dataclass
class RunConfig:
    """What train and evaluate configs share."""

    robot: RobotConfig = MISSING
    data: DataConfig = MISSING
    sim: SimConfig = field(default_factory=SimConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    gp: GPConfig = field(default_factory=GPConfig)
    paths: PathsConfig = field(default_factory=PathsConfig)
    #: root of every random draw of the run; sub-seeds left None derive from it (gpbal.config.seeds)
    seed: int = 0
    experiment: str | None = None


@dataclass
class TrainConfig(RunConfig):
    #: a finished training run of the same config in the run directory is not run again, and one of another
    #: config is an error naming the differing keys; false: replace it
    skip_existing: bool = True


@dataclass
class EvaluateConfig(RunConfig):
    controller: Any = MISSING
    trajectory: Any = MISSING
    eval: EvalSettings = field(default_factory=EvalSettings)
    checkpoint: str | None = None


#: the ConfigStore entries: the two primary configs and one schema per group
SCHEMAS: dict[str, type] = {
    "train_schema": TrainConfig, "evaluate_schema": EvaluateConfig, "robot_schema": RobotConfig,
    "eic_schema": EICConfig, "learning_schema": LearningConfig, "sim_schema": SimConfig,
    "logger_schema": LoggerConfig, "data_schema": DataConfig, "gp_schema": GPConfig, "paths_schema": PathsConfig,
}


def _target_node(cls: type) -> dict:
    """``{"_target_": cls, field: default, ...}``: a Hydra node made from a settings dataclass, so its defaults stand
    in the dataclass alone and every field is a key the command line can set."""
    return {"_target_": f"{cls.__module__}.{cls.__qualname__}",
            **{f.name: getattr(cls(), f.name) for f in dataclasses.fields(cls)}}


def solver_schemas() -> dict[str, dict]:
    """The ``controller/solver`` presets' base nodes (:func:`_target_node` of each solver dataclass), so a preset
    sets only what it changes and ``controller.solver.max_iter=2`` finds its key."""
    return {"gauss_newton": _target_node(GaussNewton), "lbfgs": _target_node(LBFGS)}


def register_configs() -> None:
    """Register the schemas with Hydra's ConfigStore (called by the entry points and the config tests)."""
    # Stored at the top level, not in the groups they type: a group's stored entries are options Hydra offers
    # (``robot=robot_schema`` in its error lists and --help); a group file pulls its schema in with
    # ``- /robot_schema@_here_``.
    cs = ConfigStore.instance()
    for name, node in SCHEMAS.items():
        cs.store(name=name, node=node)
    for name, node in solver_schemas().items():
        cs.store(name=f"{name}_schema", node=node)
    # a real group (controller/execution=default): ExecutionSettings' fields as controller.mpc.execution.*
    cs.store(group="controller/execution", name="default", node=_target_node(ExecutionSettings))


def validate(cfg: DictConfig) -> Any:
    """Check every value of a composed config; raises ``ValueError`` naming the first bad one.

    Every float anywhere (trajectory and controller parameters included) must be finite; converting to the
    dataclass objects runs each schema's ``__post_init__``; cross-field and range checks follow. Needs no
    torch import, so the entry points call it first. Returns the typed object.
    """
    try:
        check_finite(OmegaConf.to_container(cfg, resolve=True))
        obj = OmegaConf.to_object(cfg)
    except Exception as err:  # omegaconf wraps errors raised in __post_init__
        cause = err.__cause__ or err
        raise ValueError(str(cause).split("\n")[0]) from err
    check_ranges(cfg, obj)
    return obj
