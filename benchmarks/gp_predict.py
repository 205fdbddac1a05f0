"""GPPredictor vs GPyTorch's posterior: accuracy (float64) and speed; prints one JSON object.

For N = 200 and 800 training points, d = 5 inputs, p = 1 output (a GP fitted by marginal likelihood on
a smooth test function):

- largest relative difference of the predictor's mean and latent variance against GPyTorch's
  ``model(x)`` on queries near the data (scale-relative, and element-wise),
- median wall time of GPyTorch's own prediction call (``model(x).mean`` and ``.variance`` under
  ``no_grad``, caches warm) and of ``GPPredictor`` for Q = 1 and Q = 28 * 256 queries, and the speed-up,
- the predictor's time with the closed-form Jacobian, and forward + backward through mean and variance
  (what the MPC does),
- the fit time of the N = 800 GP, ``os.cpu_count()`` and torch's thread count.

Usage: ``python benchmarks/gp_predict.py [--threads T] [--repeats R]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable

import gpytorch
import torch

from gpbal.gp import GPFitSettings, TrainedGP, fit_gp

D = 5
Q_VALUES = (1, 28 * 256)


def make_data(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, D, generator=g, dtype=torch.float64) * torch.tensor([0.5, 2.0, 0.3, 5.0, 1.0])
    y = torch.sin(2 * x[:, 0] + 0.5 * x[:, 1]) + 0.3 * x[:, 2] * x[:, 4] + 0.05 * x[:, 3]
    return x, (y + 0.02 * torch.randn(n, generator=g, dtype=torch.float64)).reshape(-1, 1)


def median_seconds(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up: GPyTorch builds its prediction caches on the first call
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def gpytorch_call(gp: TrainedGP, z: torch.Tensor) -> Callable[[], object]:
    def run() -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad(), gpytorch.settings.max_cholesky_size(10**9):
            out = gp.model(z)
            return out.mean, out.variance

    return run


def bench_one(n: int, repeats: int) -> tuple[dict, float]:
    x, y = make_data(n, seed=n)
    gp = fit_gp(x, y, [f"x{i}" for i in range(D)], ["y"], GPFitSettings(progress_bar=False), name=f"bench{n}")
    pred = gp.predictor()
    g = torch.Generator().manual_seed(1)
    out: dict = {"N": n, "d": D, "p": 1}
    for q in Q_VALUES:
        xq = x[torch.randint(0, n, (q,), generator=g)] + 0.1 * torch.randn(
            q, D, generator=g, dtype=torch.float64
        )
        mean_ref, var_ref = gp.predict_gpytorch(xq)
        with torch.no_grad():
            mean, var = pred(xq)
        for what, a, b in (("mean", mean, mean_ref), ("var", var, var_ref)):
            # Scale-relative (max |diff| / max |ref|) is the meaningful figure for the mean, which crosses
            # zero; the element-wise ratio is reported too and blows up exactly at those crossings.
            out[f"Q{q}_max_rel_diff_{what}"] = float((a - b).abs().max() / b.abs().max())
            out[f"Q{q}_max_elementwise_rel_diff_{what}"] = float(((a - b).abs() / b.abs()).max())
        reps = repeats if q == 1 else max(3, repeats // 20)
        z = gp.x_transform(xq).expand(1, q, D)
        t_gpy = median_seconds(gpytorch_call(gp, z), reps)
        with torch.no_grad():
            t_pred = median_seconds(lambda xq=xq: pred(xq), reps)
            t_jac = median_seconds(lambda xq=xq: pred.predict_with_jacobian(xq), reps)
        xg = xq.clone().requires_grad_(True)

        def fwd_bwd(xg: torch.Tensor = xg) -> None:
            m, v = pred(xg)
            (m.sum() + v.sum()).backward()

        t_bwd = median_seconds(fwd_bwd, reps)
        out.update({
            f"Q{q}_gpytorch_ms": 1e3 * t_gpy,
            f"Q{q}_predictor_ms": 1e3 * t_pred,
            f"Q{q}_speedup": t_gpy / t_pred,
            f"Q{q}_predictor_with_jacobian_ms": 1e3 * t_jac,
            f"Q{q}_predictor_fwd_bwd_ms": 1e3 * t_bwd,
        })  # fmt: skip
    return out, gp.fit_seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--repeats", type=int, default=200, help="timed repeats at Q = 1 (fewer at large Q)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    results, fit_seconds = [], {}
    for n in (200, 800):
        row, fit_s = bench_one(n, args.repeats)
        results.append(row)
        fit_seconds[n] = fit_s
    print(json.dumps({
        "benchmark": "gp_predict",
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "gpytorch": gpytorch.__version__,
        "fit_seconds_N800": fit_seconds[800],
        "fit_seconds_N200": fit_seconds[200],
        "results": results,
    }, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
