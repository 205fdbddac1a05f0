"""Compare GP fit options on one robot's pool: held-out error and the error along a closed-loop path.

The held-out split scores a fit on more of the data it was drawn from (open-loop falls, dithered trials); a
balance controller runs where that data is thin (near upright, slow), and there the modes of the likelihood
differ most. So beside the held-out RMSE each fit is scored against the plant's true functions at the inputs
a closed loop visited (``rollouts.npz`` of an ``evaluate`` run, e.g. the EIC's, which uses no GP, so the path
does not depend on the fit being scored)::

    python -m gpbal.analysis.fit_compare --path <run>/rollouts.npz --n 100 400 1600 --draws 0 1 \\
        --out fit_compare.json -- experiment=fig10a

Options compared (``--options``): ``ml`` (one start, no prior, no patterns), ``ml4`` (4 restarts), ``modes``
(4 restarts and the on/off start patterns, screened on 300 points), ``saas`` (the SAAS prior, 4 restarts),
``saas_modes`` (both); ``modes_full`` / ``saas_modes_full`` screen the starts on all N. Everything after ``--``
is a Hydra override of the ``evaluate`` config (robot, data, experiment), as on the command line.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from gpbal.gp import GPFitSettings
from gpbal.io import write_json

__all__ = ["OPTIONS", "compare_fits", "path_inputs", "summarise"]

_ML = {"prior": "none", "mode_starts": False, "screen_n": None}
#: name -> GPFitSettings fields on top of the config's ``gp.fit`` (each option spells out the fields that tell the
#: options apart, so an option means the same fit whatever the defaults are)
OPTIONS: dict[str, dict[str, Any]] = {
    "ml": {**_ML, "restarts": 1},
    "ml4": {**_ML, "restarts": 4},
    "modes": {**_ML, "restarts": 4, "mode_starts": True, "screen_n": 300},
    "saas": {**_ML, "restarts": 4, "prior": "saas"},
    "saas_modes": {"restarts": 4, "prior": "saas", "mode_starts": True, "screen_n": 300},
    "modes_full": {**_ML, "restarts": 4, "mode_starts": True},
    "saas_modes_full": {"restarts": 4, "prior": "saas", "mode_starts": True, "screen_n": None},
}


def path_inputs(robot, npz_path: str) -> torch.Tensor:
    """``S x (3m+2n)`` GP inputs ``z`` at the not-yet-fallen samples of a recorded closed-loop batch."""
    from gpbal.sim.engine import Rollout
    from gpbal.theory.estimate import _z_from_rollout

    with np.load(npz_path) as f:
        data = {k: f[k] for k in f.files}
    info = {k[5:]: v for k, v in data.items() if k.startswith("info_")}
    ro = Rollout(**{k: v for k, v in data.items() if not k.startswith("info_")}, info=info)
    z = _z_from_rollout(robot, ro)[ro.valid_mask()]
    return torch.as_tensor(z, dtype=torch.float64)


def compare_fits(robot, ds, base: GPFitSettings, options: list[str], ns: list[int], draws: list[int], n_test: int,
                 z_path: torch.Tensor, inputs: list[str] | dict[str, list[str] | None] | None = None,
                 frame: str | None = None,
                 on_row: Callable[[list[dict]], None] | None = None) -> list[dict]:
    """One row per (option, N, draw): held-out RMSE per GP output, mean / max path error per GP, the modes, the
    data log likelihood per datum and the fit time. ``on_row(rows)`` after each (a long comparison stopped
    part-way keeps what it finished)."""
    from gpbal.control.models import GPControlModel
    from gpbal.theory.estimate import path_gp_errors
    from gpbal.training import fit_control_gps

    rows = []
    for name in options:
        settings = GPFitSettings(**{**base.to_dict(), "progress_bar": False, **OPTIONS[name]})
        for n in ns:
            for d in draws:
                start = time.perf_counter()
                gps, metrics = fit_control_gps(robot, ds, n, n_test, d, inputs, frame, settings)
                model = GPControlModel.from_gps(gps, robot, frame=metrics["split"]["frame"], variance="exact",
                                                mean="exact")
                path = path_gp_errors(model, robot, z_path)
                rows.append({
                    "option": name, "n_train": n, "draw": d, "fit_seconds": time.perf_counter() - start,
                    "heldout_rmse": {g: {o: v["rmse"] for o, v in metrics[g]["heldout"].items()} for g in gps},
                    "path_error_mean": {g: path[f"gp_error_path_{g[3:]}"]["mean"] for g in gps},
                    "path_error_max": {g: path[f"gp_error_path_{g[3:]}"]["max"] for g in gps},
                    "modes": {g: gp.input_modes() for g, gp in gps.items()},
                    "log_ml_per_datum": {g: gp.log_marginal_likelihood() for g, gp in gps.items()},
                    "gp_fit_seconds": {g: gp.fit_seconds for g, gp in gps.items()},
                })
                if on_row is not None:
                    on_row(rows)
    return rows


def _geo(values: list[float]) -> float:
    v = [x for x in values if x > 0 and math.isfinite(x)]
    return float(np.exp(np.mean(np.log(v)))) if v else float("nan")


def summarise(rows: list[dict]) -> str:
    """Markdown: per option and N the geometric means over draws of each GP's held-out RMSE and path error."""
    gps = sorted(rows[0]["path_error_mean"]) if rows else []
    head = ["option", "N"] + [f"{g} held-out RMSE" for g in gps] + [f"{g} path error" for g in gps] + ["fit s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for opt in dict.fromkeys(r["option"] for r in rows):
        for n in sorted({r["n_train"] for r in rows if r["option"] == opt}):
            sel = [r for r in rows if r["option"] == opt and r["n_train"] == n]
            held = [_geo([float(np.linalg.norm(list(r["heldout_rmse"][g].values()))) for r in sel]) for g in gps]
            path = [_geo([r["path_error_mean"][g] for r in sel]) for g in gps]
            secs = float(np.mean([r["fit_seconds"] for r in sel]))
            lines.append("| " + " | ".join([opt, str(n)] + [f"{v:.4g}" for v in held + path] + [f"{secs:.0f}"]) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--path", required=True, help="rollouts.npz of a closed-loop run on this robot")
    parser.add_argument("--n", type=int, nargs="+", default=[100, 400, 1600])
    parser.add_argument("--draws", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--options", nargs="+", default=list(OPTIONS), choices=list(OPTIONS))
    parser.add_argument("--out", default="fit_compare.json")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the evaluate config (after --)")
    args = parser.parse_args(argv)
    if not os.path.exists(args.path):
        parser.error(f"--path {args.path} does not exist")
    from omegaconf import OmegaConf

    from gpbal.config.compose import compose_config
    from gpbal.pipeline.common import build_robot, collect_or_load, gp_input_columns

    torch.set_default_dtype(torch.float64)
    cfg = compose_config("evaluate", args.overrides)
    robot = build_robot(cfg)
    if cfg.data.seed is None:
        cfg.data.seed = int(cfg.get("seed", 0))
    ds = collect_or_load(cfg, robot, None, progress=False)
    base = GPFitSettings.from_dict({**OmegaConf.to_container(cfg.gp.fit, resolve=True),
                                    "seed": int(cfg.gp.fit.seed if cfg.gp.fit.seed is not None else cfg.seed)})
    z = path_inputs(robot, args.path)
    def save(rows: list[dict]) -> None:
        write_json(args.out, {"overrides": args.overrides, "path": args.path, "path_samples": int(z.shape[0]),
                              "rows": rows})

    rows = compare_fits(robot, ds, base, args.options, args.n, args.draws, int(cfg.data.n_test), z,
                        gp_input_columns(cfg), cfg.gp.frame, on_row=save)
    save(rows)
    print(summarise(rows))


if __name__ == "__main__":
    main()
