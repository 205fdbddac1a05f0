"""Learning-curve analysis of nested-data sweeps: known power laws give their slope and rho, the draw bootstrap
covers the truth, and the fixed-structure bound moves with the GP terms only."""

import numpy as np
import pytest

from gpbal.analysis.learning_curve import bound_with_fixed_structure, curves, draw_bootstrap, learning_trends
from gpbal.analysis.sweep import Point

NS = [50, 100, 200, 400, 800, 1600]


def point(draw: int, n: int, theta_err: float, fell: int = 0, theorem1: dict | None = None) -> Point:
    runs = 4
    failed = np.arange(runs) < fell
    per_run = {"steady_rmse_theta_deg": [theta_err] * runs, "steady_rmse_alpha_deg": [0.1 * theta_err] * runs}
    res = {"robot": "furuta", "trajectory": "CompositeSine", "controller": "gpmpc", "per_run": per_run,
           "theorem1": theorem1 or {"gp_error_path_alpha": {"mean": theta_err / 10}}}
    return Point(dir=f"d{draw}_n{n}", results=res, n_train=n, nu=1.0, split_seed=draw,
                 e_ss=np.where(failed, np.inf, theta_err / 57.3), failed=failed)


def test_power_law_gives_its_slope_and_rho():
    """err = c_d N^-0.4 with a draw-level factor c_d: slope -0.4 exactly, rho -1 per draw; pooled rho < -0.8 and
    the bootstrap CIs contain the truth."""
    rng = np.random.default_rng(0)
    pts = [point(d, n, c * n**-0.4) for d, c in enumerate(np.exp(0.2 * rng.standard_normal(8))) for n in NS]
    c = curves(pts)
    assert c.draws == list(range(8)) and c.ns == NS
    tr = {(t["x"], t["y"]): t for t in learning_trends(c, n_boot=300)}
    t = tr[("N", "steady_rmse_theta")]
    assert t["rho_per_draw_median"] == pytest.approx(-1.0) and t["draws_with_negative_rho"] == "8/8"
    assert t["rho"] < -0.8 and t["rho_ci"][1] < 0
    assert t["slope"] == pytest.approx(-0.4, abs=0.05)
    assert t["slope_ci"][0] <= -0.4 <= t["slope_ci"][1]
    assert tr[("N", "gp_error_path_alpha")]["rho"] < -0.8


def test_falls_rank_worst_and_leave_the_slope():
    """A point where most runs fell is +inf: it ranks worst in rho but is left out of the log-log fit."""
    x = np.array([[50.0, 100.0, 200.0, 400.0]])
    y = np.array([[np.inf, 2.0, 1.0, 0.5]])
    out = draw_bootstrap(x, y, n_boot=50)
    assert out["rho"] == pytest.approx(-1.0)
    assert out["slope"] == pytest.approx(-1.0)


def test_bound_with_fixed_structure_moves_with_the_gp_terms_only():
    base = {"m": 1, "n": 1, "dt": 0.02, "horizon": 27, "k_p": 5.0, "k_d": 6.0, "eps": 0.1, "q1_min": 10.0,
            "q1_max": 1000.0, "q3_max": 2000.0, "r_max": 1.0, "nu": 1.0, "sigma_kappa_max_sq": 1.0,
            "sigma_f_max_sq": 10.0, "e_alpha_gp": 1.0, "e_theta_gp": 1.0, "c0": 0.0, "c1": 0.0, "c2": 1.0,
            "L2": 50.0, "L3": 5.0, "alpha_d_max_sq": 1.0, "w_d_max": 5.0, "u_fd_max": 0.0, "zeta": None}
    pts = [point(0, n, 1.0, theorem1={"inputs": {**base, "e_theta_gp": e, "L2": 50.0 * (1 + i)}})
           for i, (n, e) in enumerate(zip(NS[:3], [3.0, 2.0, 1.0], strict=True))]
    b = bound_with_fixed_structure(pts)
    vals = [b[p.dir] for p in pts]
    assert all(v is not None and np.isfinite(v) for v in vals)
    assert vals[0] > vals[1] > vals[2]  # larger GP error, larger bound; the differing L2 plays no part


def test_mode_pattern_writes_each_gps_inputs_on_or_off_in_kernel_order():
    from gpbal.analysis.sweep import mode_pattern

    modes = {"gp_theta": {"theta_ddot": {"theta_dot": "off", "alpha": "on", "alpha_dot": "off", "alpha_ddot": "on"}},
             "gp_alpha": {"kappa_alpha": {"theta_dot": "on", "alpha": "on", "alpha_dot": "on", "alpha_ddot": "on"}}}
    assert mode_pattern(modes) == "theta 0101 / alpha 1111"
    two = {"gp_theta": {"X_ddot": {"a": "on", "b": "off"}, "Y_ddot": {"a": "off", "b": "on"}}}
    assert mode_pattern(two) == "theta 10,01"
    assert mode_pattern(None) is None and mode_pattern({}) is None


def test_modes_table_counts_draws_per_pattern_and_takes_their_median_error():
    from gpbal.analysis.report import modes_markdown

    rows = [{"n_train": 400, "split_seed": s, "gp_modes": m, "rmse_theta_deg": e, "rmse_theta_deg_std": 0.1}
            for s, m, e in [(0, "theta 0101", 2.0), (1, "theta 0101", 4.0), (2, "theta 1111", 15.0)]]
    md = modes_markdown(rows)
    assert "| 400 | theta 0101 | 2/3 (0, 1) | 3 |" in md and "| 400 | theta 1111 | 1/3 (2) | 15 |" in md
    assert modes_markdown(rows[:2]) == ""  # one pattern: nothing to compare
