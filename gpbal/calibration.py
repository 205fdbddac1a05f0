"""Calibration of a robot's hardware twin (``robot.mismatch=paper_rig``) to the paper's EIC row.

The objective sees only EIC runs, with the EIC's own gains (``Robot.eic_gains``): the twin's parameters move, the
baseline does not, and no learning controller is looked at. Each cell of the paper's table (Table I: composite
sine and square wave; Table II: straight line, sinusoid, circle) is evaluated in the paper's statistic
(:func:`gpbal.metrics.pooled_metrics`: RMS ± std of ``|e(t)|`` over time and runs) and compared in log space with
the paper's, each term scaled by its tolerance (mean within 15 %, ± within 30 %): a cell term <= 1 meets its
target. A fall is a hard penalty: any fallen run adds :data:`FALL_FLOOR` (more than any fall-free trial's
distance) plus :data:`FALL_PENALTY` per fallen fraction, so a trial that falls never beats one that does not, and
among falling trials fewer falls rank better. ``gpbal-calibrate`` (Hydra's Optuna sweeper) minimises the sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpbal.control.eic import EICController
from gpbal.metrics import pooled_metrics
from gpbal.paper import PAPER
from gpbal.robots import make_robot
from gpbal.sim.engine import simulate
from gpbal.sim.initial import initial_states
from gpbal.sim.sensor_settings import EncoderSettings
from gpbal.sim.sensors import make_sensor
from gpbal.trajectories import Trajectory

#: tolerances of the targets: the mean within 15 %, the ± within 30 % of the paper's
MEAN_TOL, STD_TOL = 0.15, 0.30
#: objective cost of a trial with any fallen run (the paper's rig never fell): above every fall-free trial's distance
#: (a cell term is 100 where a statistic is missing; the trials' distances were 5-110)
FALL_FLOOR = 1000.0
#: further cost per fallen fraction of the runs, so that TPE sees fewer falls as better
FALL_PENALTY = 1000.0


@dataclass
class CellResult:
    """One EIC cell on the twin: pooled statistic per metric, falls, and the paper's numbers."""

    trajectory: str
    stats: dict[str, dict[str, float]]
    falls: int
    runs: int
    paper: dict[str, tuple[float, float]]

    def terms(self) -> dict[str, float]:
        """``{"<metric>.mean": z, "<metric>.std": z}``: squared log-ratio over squared log-tolerance (<= 1 met)."""
        out = {}
        for name, (p_mean, p_std) in self.paper.items():
            s = self.stats.get(name, {})
            for kind, ours, target, tol in (("mean", s.get("rms"), p_mean, MEAN_TOL),
                                            ("std", s.get("std"), p_std, STD_TOL)):
                if ours is None or not (math.isfinite(ours) and ours > 0):
                    out[f"{name}.{kind}"] = 100.0
                else:
                    out[f"{name}.{kind}"] = (math.log(ours / target) / math.log(1 + tol)) ** 2
        return out

    def within(self) -> bool:
        """All targets met and no fall."""
        return self.falls == 0 and all(v <= 1.0 for v in self.terms().values())


def eic_cell(robot_name: str, trajectory_key: str, trajectory: Trajectory, plant: dict, n_runs: int,
             duration: float, seeds: list[int], sensor: str = "encoder", encoder: EncoderSettings | None = None,
             dt: float = 0.02, plant_dt: float = 0.001, base: str = "none") -> CellResult:
    """Evaluate the EIC on one trajectory, on the plant ``base`` (the vendor model by default: a trial's twin is
    exactly its parameters ``plant``) with the plant and rig overrides ``plant``.

    The rig's random effects (disturbances, bias, noise) are seeded with ``seeds[0]`` unless ``plant`` sets
    ``seed``, as the sensor is: runs on other seeds than the evaluation's (``eval.seeds``, the rig's seed 0) are
    other realisations of the twin, not the evaluation's own.
    """
    robot = make_robot(robot_name, base, plant={"seed": seeds[0], **plant})
    s0, _ = initial_states(robot, trajectory, None, n_runs, seeds)
    sens = make_sensor(sensor, robot.m, robot.n, robot.angle_resolution, dt, encoder, seed=seeds[0])
    ro = simulate(robot, EICController(), trajectory, s0, duration, dt=dt, plant_dt=plant_dt, sensor=sens,
                  progress=False)
    paper = PAPER[robot_name][(trajectory_key, "eic")]
    return CellResult(trajectory_key, pooled_metrics(robot, ro), int(ro.failed.sum()), int(s0.shape[0]), paper)


def objective(cells: list[CellResult]) -> float:
    """Mean tolerance-scaled squared log error over every cell and metric, plus the fall penalty (any fall:
    ``FALL_FLOOR + FALL_PENALTY * fallen fraction``)."""
    terms = [v for c in cells for v in c.terms().values()]
    falls = sum(c.falls for c in cells)
    return float(np.mean(terms)) + fall_cost(falls, sum(c.runs for c in cells))


def fall_cost(falls: int, runs: int) -> float:
    """The objective's fall term: 0 without a fall, else ``FALL_FLOOR + FALL_PENALTY * falls / runs``."""
    return FALL_FLOOR + FALL_PENALTY * falls / max(1, runs) if falls else 0.0


def rescore(rows: list[dict]) -> float:
    """:func:`objective` of a recorded trial (its :func:`summarise` rows, one per cell and metric): an earlier
    study's trials scored by the current objective, so a study that continues it compares like with like."""
    terms = []
    for r in rows:
        cell = CellResult(r["trajectory"], {r["metric"]: {"rms": r["rms"], "std": r["std"]}}, r["falls"], r["runs"],
                          {r["metric"]: (r["paper_mean"], r["paper_std"])})
        terms += cell.terms().values()
    cells = {r["trajectory"]: r for r in rows}.values()  # one row per metric: count each cell's falls once
    return float(np.mean(terms)) + fall_cost(sum(r["falls"] for r in cells), sum(r["runs"] for r in cells))


def check_ranges(robot_name: str, plant: dict) -> None:
    """Raise ``ValueError`` naming a parameter outside the twin's physical range (``Robot.twin_ranges``)."""
    ranges = make_robot(robot_name).twin_ranges
    for key, value in plant.items():
        if key not in ranges:
            continue
        lo, hi, _ = ranges[key]
        if not (lo - 1e-12 <= float(value) <= hi + 1e-12):
            raise ValueError(f"twin parameter {key}={value} is outside its physical range [{lo}, {hi}]")


def summarise(cells: list[CellResult]) -> list[dict]:
    """JSON-ready rows: ours against the paper's per cell and metric."""
    rows = []
    for c in cells:
        for name, (p_mean, p_std) in c.paper.items():
            s = c.stats.get(name, {})
            rows.append({"trajectory": c.trajectory, "metric": name, "rms": s.get("rms"), "std": s.get("std"),
                         "paper_mean": p_mean, "paper_std": p_std, "falls": c.falls, "runs": c.runs})
    return rows




def study_summary(root: str, prior: str | None = None) -> tuple[dict, str]:
    """A calibration sweep's trials (each ``<root>/<n>/calibration.json``), best first: ``(json, markdown)``.

    ``prior``: the summary JSON of the study this one continued (``hydra.sweeper.sampler.prior``); its trials are
    listed too, numbered ``p<n>`` and valued by the current objective (:func:`rescore`). The cell table is the best
    trial's without a fall in as many runs per cell as this study's trials ran (the twin ``paper_rig`` takes: the
    paper's rig never fell), or the best trial's if none.
    """
    import json
    import os

    trials: list[dict] = []
    for name in sorted(os.listdir(root), key=lambda s: (len(s), s)):
        path = os.path.join(root, name, "calibration.json")
        if os.path.exists(path):
            with open(path) as fh:
                trial = {"trial": int(name) if name.isdigit() else name, **json.load(fh)}
            overrides = os.path.join(root, name, ".hydra", "overrides.yaml")
            if os.path.exists(overrides):  # the swept values, sensor settings included
                from omegaconf import OmegaConf

                for item in OmegaConf.load(overrides):
                    key, _, value = str(item).partition("=")
                    if key.startswith("+encoder."):
                        trial["twin"][key[1:]] = float(value)
            trials.append(trial)
    if not trials:
        raise ValueError(f"no calibration.json under {root}")
    new = len(trials)
    if prior is not None:
        with open(prior) as fh:
            trials += [{**t, "trial": f"p{t['trial']}", "objective": rescore(t["cells"])}
                       for t in json.load(fh)["trials"]]
    best = min(trials, key=lambda t: t["objective"])
    # fall-free: no fall at this study's check size (a continued study's smaller checks do not count)
    size = min(r["runs"] for t in trials[:new] for r in t["cells"])
    upright = [t for t in trials if sum(r["falls"] for r in t["cells"][::2]) == 0
               and min(r["runs"] for r in t["cells"]) >= size]
    chosen = min(upright, key=lambda t: t["objective"]) if upright else best
    keys = sorted({k for t in trials for k in t["twin"]})
    lines = [f"{new} trials" + (f" after the {len(trials) - new} of the study continued (p<n>)" if prior else "")
             + f"; best: trial {best['trial']}, objective {best['objective']:.3f}; "
             + (f"best without a fall in {size} runs per cell: trial {chosen['trial']}, objective "
                f"{chosen['objective']:.3f}" if upright else f"no trial without a fall in {size} runs per cell")
             + f" (a term <= 1 meets its target; within all targets: {chosen['within']})", "",
             "| trial | objective | falls/runs | " + " | ".join(keys) + " |", "|---|---|---|" + "---|" * len(keys)]
    for t in sorted(trials, key=lambda t: t["objective"]):
        cells = t["cells"][::2]  # one row per metric: count each cell once
        falls, runs = sum(r["falls"] for r in cells), sum(r["runs"] for r in cells)
        lines.append(f"| {t['trial']} | {t['objective']:.3f} | {falls}/{runs} | "
                     + " | ".join(f"{t['twin'].get(k, float('nan')):.4g}" for k in keys) + " |")
    best = chosen
    lines += ["", f"Trial {best['trial']} against the paper (pooled statistic: RMS ± std of |e(t)|; distance: the "
              "objective's terms, <= 1 meets the target):", "",
              "| trajectory | metric | twin | paper | mean / paper | ± / paper | distance (mean, ±) | falls |",
              "|---|---|---|---|---|---|---|---|"]
    for r in best["cells"]:
        if r["rms"] is None:  # every run fell
            ours = ["all fell", "—", "—", "—"]
        else:
            dm, ds = (math.log(r["rms"] / r["paper_mean"]) / math.log(1 + MEAN_TOL)) ** 2, \
                (math.log(r["std"] / r["paper_std"]) / math.log(1 + STD_TOL)) ** 2
            ours = [f"{r['rms']:.3g} ± {r['std']:.2g}", f"{r['rms'] / r['paper_mean']:.2f}",
                    f"{r['std'] / r['paper_std']:.2f}", f"{dm:.2f}, {ds:.2f}"]
        lines.append(f"| {r['trajectory']} | {r['metric']} | {ours[0]} | {r['paper_mean']} ± {r['paper_std']} | "
                     f"{ours[1]} | {ours[2]} | {ours[3]} | {r['falls']}/{r['runs']} |")
    return {"trials": trials, "best": best}, "\n".join(lines) + "\n"


def calibration_preset(calibration: str) -> dict:
    """``conf/calibration/<calibration>.yaml`` as a plain dict, merged over the presets its ``defaults`` list
    names (``bikebot_refine`` extends ``bikebot``): its ``robot`` and ``hydra.sweeper.params``, the search space,
    read without composing a Hydra config (the sampler is built inside the sweeper)."""
    import os

    from omegaconf import OmegaConf

    from gpbal.cli import config_dir

    path = os.path.join(config_dir(), "calibration", f"{calibration}.yaml")
    if not os.path.isfile(path):
        raise ValueError(f"calibration={calibration!r}: no {path}")
    own = OmegaConf.load(path)
    parents = [d for d in own.get("defaults", []) if isinstance(d, str) and d != "_self_"]
    merged = OmegaConf.merge(*[OmegaConf.create(calibration_preset(d)) for d in parents],
                             {k: v for k, v in own.items() if k != "defaults"})
    return OmegaConf.to_container(merged)


def _search_space(calibration: str) -> dict:
    """The Optuna distributions of a calibration preset's ``hydra.sweeper.params``, by parameter name."""
    from hydra_plugins.hydra_optuna_sweeper._impl import create_params_from_overrides

    space = calibration_preset(calibration)["hydra"]["sweeper"]["params"]
    dists, _ = create_params_from_overrides([f"{k}={v}" for k, v in space.items()])
    return dists


def _inside(distribution, value) -> bool:
    """Whether ``value`` is a point of an Optuna ``distribution`` (a choice not among its choices is not)."""
    try:
        return bool(distribution._contains(distribution.to_internal_repr(value)))
    except ValueError:
        return False


def prior_trials(calibration: str, prior: str) -> list:
    """A finished study's trials (``prior``: a :func:`study_summary` JSON) as Optuna trials in the search space of
    the preset ``calibration`` (``hydra.sweeper.params``), valued by the current objective (:func:`rescore`); a
    parameter the earlier study did not search is left out of its trials (TPE samples it from the trials that
    have it); a trial with a value outside the preset's ranges is left out.
    """
    import json

    import optuna

    dists = _search_space(calibration)
    with open(prior) as fh:
        trials = json.load(fh)["trials"]
    out = []
    for t in trials:
        values = {("+" + k if k.startswith("encoder.") else "+twin." + k): v for k, v in t["twin"].items()}
        params = {k: v for k, v in values.items() if k in dists}
        if not all(_inside(dists[k], v) for k, v in params.items()):
            continue  # outside this preset's search space (a refinement's sub-ranges): not one of its points
        out.append(optuna.trial.create_trial(params=params, distributions={k: dists[k] for k in params},
                                             value=rescore(t["cells"])))
    return out


def enqueued_points(calibration: str, points: list[dict]) -> list[dict]:
    """Study points to try first (``hydra.sweeper.sampler.enqueue``), as Optuna params of the preset
    ``calibration``'s search space: each point's twin parameters, the ones it leaves out taken from the robot's
    current ``paper_rig`` preset (so ``[{alpha_bias_std: 0.02}]`` is the preset with a larger roll bias, ``[{}]``
    the preset itself).

    Raises:
        ValueError: a point names a parameter the study does not search, or sets one outside its physical range.
    """
    from gpbal.robots import robot_definition

    dists = _search_space(calibration)
    robot = calibration_preset(calibration)["robot"]
    preset = robot_definition(robot).mismatch.get("paper_rig", {})
    names = [k.removeprefix("+twin.") for k in dists if k.startswith("+twin.")]
    out = []
    for point in points:
        point = {str(k): v for k, v in dict(point).items()}
        unknown = sorted(k for k in point if k not in names)
        if unknown:
            raise ValueError(f"hydra.sweeper.sampler.enqueue: {unknown} not searched by calibration={calibration} "
                             f"(searched: {sorted(names)})")
        values = {k: point.get(k, preset.get(k)) for k in names}
        values = {k: v for k, v in values.items() if v is not None}
        check_ranges(robot, values)
        out.append({"+twin." + k: v for k, v in values.items()})
    return out


def warm_tpe_sampler(calibration: str, prior: str | None = None, enqueue: list | None = None, **tpe_kwargs):
    """Hydra's Optuna sweeper's ``sampler`` (``conf/calibration/*.yaml``): TPE, on a study that starts with the
    trials of an earlier study ``prior`` (``hydra.sweeper.sampler.prior=docs/results/twin_calibration_furuta.json``;
    none: plain TPE), so a new sweep continues it: the sweeper keeps studies in memory, and the trials are added
    before the first sample. ``calibration``: the preset whose search space the trials are read in.
    ``enqueue``: points the study tries next, before TPE's own (:func:`enqueued_points`; Optuna's
    ``enqueue_trial``): a candidate found outside the study, e.g. a one-effect probe, enters it as a trial.
    """
    import os

    import optuna

    if prior is not None and not os.path.isfile(prior):
        raise ValueError(f"hydra.sweeper.sampler.prior={prior!r} is not a file (a study_summary JSON)")
    points = enqueued_points(calibration, list(enqueue)) if enqueue else []
    if prior is None and not points:
        return optuna.samplers.TPESampler(**tpe_kwargs)

    class WarmTPESampler(optuna.samplers.TPESampler):
        added = False

        def infer_relative_search_space(self, study, trial):
            # the first ask's trial exists already: enqueued points become the next trials
            if not self.added:
                self.added = True
                for t in prior_trials(calibration, prior) if prior is not None else []:
                    study.add_trial(t)
                for params in points:
                    study.enqueue_trial(params)
            return super().infer_relative_search_space(study, trial)

    return WarmTPESampler(**tpe_kwargs)


def register_warm_tpe() -> None:
    """Register ``hydra/sweeper/sampler=warm_tpe``: the sweeper's TPE settings plus :func:`warm_tpe_sampler`'s."""
    from hydra.core.config_store import ConfigStore
    from hydra_plugins.hydra_optuna_sweeper.config import TPESamplerConfig

    @dataclass
    class WarmTPESamplerConfig(TPESamplerConfig):
        _target_: str = "gpbal.calibration.warm_tpe_sampler"
        calibration: str = "furuta"
        prior: str | None = None
        enqueue: Any = None  # a list of {twin parameter: value} points, tried first

    ConfigStore.instance().store(group="hydra/sweeper/sampler", name="warm_tpe", node=WarmTPESamplerConfig,
                                 provider="gpbal")


if __name__ == "__main__":
    # python -m gpbal.calibration SWEEP_DIR [PRIOR_JSON [OUT_JSON]]: the markdown; OUT_JSON the summary to continue
    # ("" as PRIOR_JSON: a study that continued none)
    import sys

    from gpbal.io import write_json

    summary, text = study_summary(sys.argv[1], (sys.argv[2] or None) if len(sys.argv) > 2 else None)
    if len(sys.argv) > 3:
        write_json(sys.argv[3], summary)
    print(text)
