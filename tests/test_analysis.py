"""Theorem 1 / Fig. 10 analysis on known answers: Spearman by hand, bootstrap CIs, convex hulls, and the whole
report on a synthetic sweep directory written in the pipeline's formats."""

import json
import math
import os

import numpy as np
import pytest
from omegaconf import OmegaConf

from gpbal.analysis.hull import convex_hull, monotone_chain, polygon_area
from gpbal.analysis.stats import bootstrap_spearman, distribution, pooled_mean_stat, rankdata, spearman
from gpbal.compare import main as compare_main
from gpbal.io import write_json, write_npz
from gpbal.metrics import aggregate

DEG = 180 / math.pi


def test_rankdata_averages_ties_and_ranks_inf_last():
    assert rankdata([10, 20, 20, 30]).tolist() == [1, 2.5, 2.5, 4]
    assert rankdata([np.inf, 1.0, np.inf, 0.5]).tolist() == [3.5, 2, 3.5, 1]
    assert rankdata([[3, 1, 2], [1, 1, 1]]).tolist() == [[3, 1, 2], [2, 2, 2]]


def test_spearman_hand_examples():
    assert spearman([1, 2, 3, 4], [1, 8, 27, 64]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [5, 3, 2, 0]) == pytest.approx(-1.0)
    # no ties: 1 - 6 sum d^2 / (n (n^2 - 1)) with d = (-1, 1, -1, 1, 0): 1 - 24/120
    assert spearman([1, 2, 3, 4, 5], [2, 1, 4, 3, 5]) == pytest.approx(0.8)
    # ties in y: ranks (1, 2.5, 2.5, 4) against (1, 2, 3, 4): 4.5 / sqrt(5 * 4.5)
    assert spearman([1, 2, 3, 4], [1, 2, 2, 3]) == pytest.approx(3 / math.sqrt(10))
    assert np.isnan(spearman([1, 2, 3], [7, 7, 7]))  # no variation: undefined, not 0


def test_spearman_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, y = rng.integers(0, 5, 12).astype(float), rng.integers(0, 4, 12).astype(float)  # many ties
        if np.ptp(x) == 0 or np.ptp(y) == 0:
            continue
        assert spearman(x, y) == pytest.approx(stats.spearmanr(x, y).statistic, abs=1e-12)


def test_bootstrap_ci_contains_true_rho_and_is_seeded():
    rng = np.random.default_rng(0)
    centres = [2.0, 1.0, 4.0, 3.0, 5.0]  # population medians: true rho against x = 1..5 is 0.8
    runs = [c + 2.5 * rng.standard_normal(64) for c in centres]  # noisy enough to swap neighbours
    a = bootstrap_spearman([1, 2, 3, 4, 5], runs, n_boot=500, seed=7)
    assert a["ci_low"] <= 0.8 <= a["ci_high"] and a["ci_low"] < a["ci_high"]
    assert a["n_boot"] == 500 and a["n_points"] == 5 and 0 < a["n_valid"] <= 500
    assert a == bootstrap_spearman([1, 2, 3, 4, 5], runs, n_boot=500, seed=7)
    assert a != bootstrap_spearman([1, 2, 3, 4, 5], runs, n_boot=500, seed=8)
    mono = [10 - 2 * p + 0.3 * rng.standard_normal(64) for p in range(4)]  # decreasing in x: rho = -1
    b = bootstrap_spearman([200, 400, 600, 800], mono, n_boot=300, seed=0)
    assert b["rho"] == -1.0 and b["ci_low"] == -1.0 and b["ci_high"] <= 1.0


def test_bootstrap_resamples_within_points_only():
    # every run of a point equal: no replicate can move a point's median, so the CI collapses onto rho
    runs = [np.full(5, v) for v in (3.0, 1.0, 2.0, 4.0)]
    out = bootstrap_spearman([1, 2, 3, 4], runs, n_boot=50, seed=1)
    assert out["rho"] == out["ci_low"] == out["ci_high"] == pytest.approx(0.4)
    assert bootstrap_spearman([1, 2], runs[:2])["rho"] is None  # two points: no trend statistic


def test_bootstrap_resamples_replicate_points():
    # two training draws per N, each with identical runs: only the draw can move a setting's median
    x = [200, 200, 400, 400, 800, 800]
    runs = [np.full(8, v) for v in (5.0, 3.0, 4.0, 3.5, 1.0, 2.0)]
    flat = bootstrap_spearman(x, runs, n_boot=400, seed=3, resample_replicates=False)
    two = bootstrap_spearman(x, runs, n_boot=400, seed=3)
    assert flat["rho"] == two["rho"] == flat["ci_low"] == flat["ci_high"]  # runs alone: a degenerate CI
    # a replicate where N = 200 is filled by the 3.0 draw twice and N = 400 by 4.0 twice: rho(x, y) with
    # y = (3, 3, 4, 4, 1, 1) is -0.5; the all-ordered draw (5, 5, 3.5, 3.5, 1, 1) gives -1: both must be inside
    assert two["ci_low"] == pytest.approx(-1.0) and two["ci_high"] >= -0.5 > two["rho"]
    same = [np.full(8, v) for v in (5.0, 5.0, 4.0, 4.0, 1.0, 1.0)]  # identical replicates: nothing to resample
    s = bootstrap_spearman(x, same, n_boot=100, seed=0)
    assert s["ci_low"] == s["ci_high"] == s["rho"] == pytest.approx(-1.0)
    unique = bootstrap_spearman([1, 2, 3, 4], runs[:4], n_boot=50, seed=1)
    assert unique == bootstrap_spearman([1, 2, 3, 4], runs[:4], n_boot=50, seed=1, resample_replicates=False)


def test_pooled_mean_and_distribution():
    a = np.array([[[2.0, 1.0], [6.0, 3.0]]])  # (sum, count) per run: (2 + 6) / (1 + 3)
    assert pooled_mean_stat(a).tolist() == [2.0]
    d = distribution(np.array([1.0, 2.0, 3.0, 4.0, np.inf, np.nan]))
    assert (d["median"], d["q25"], d["q75"], d["iqr"], d["n"]) == (2.5, 1.75, 3.25, 1.5, 4)
    assert distribution(np.array([np.nan]))["median"] is None


def test_convex_hull_known_sets():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [0.5, 1.5], [1, 0], [2, 1]], dtype=float)
    for hull in (monotone_chain(square), convex_hull(square)):
        assert sorted(map(tuple, hull)) == [(0, 0), (0, 2), (2, 0), (2, 2)]  # interior and edge points dropped
        x, y = hull[:, 0], hull[:, 1]
        assert 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) == pytest.approx(4.0)  # CCW: > 0
    assert polygon_area(convex_hull(square)) == pytest.approx(4.0)
    line = np.array([[0, 0], [1, 1], [3, 3], [2, 2]], dtype=float)
    assert sorted(map(tuple, convex_hull(line))) == [(0, 0), (3, 3)]  # Qhull fails on it: fallback
    assert convex_hull(np.array([[1.0, 2.0]])).tolist() == [[1.0, 2.0]]
    assert convex_hull(np.zeros((0, 2))).shape == (0, 2)
    rng = np.random.default_rng(1)
    cloud = rng.standard_normal((300, 2))
    assert sorted(map(tuple, monotone_chain(cloud))) == sorted(map(tuple, convex_hull(cloud)))


# ---- a synthetic sweep in the pipeline's formats -----------------------------------------------------------

T, DT = 8, 0.02  # steady_fraction 0.25 -> the last 2 samples


def write_point(root, name, controller, n_train, nu, e_ss, sigma=None, bound=None, steady=None, cfg_n=None):
    """A point directory: results.json, .hydra/config.yaml, rollouts.npz. ``e_ss`` None marks a fall (at
    t = 0.1 s); ``sigma`` per-run Sigma_alpha; ``steady`` per-run ``2 x 2`` (e_theta, e_alpha) in rad at the
    last two samples."""
    d = os.path.join(root, name)
    B = len(e_ss)
    failed = np.array([v is None for v in e_ss])
    e = np.array([np.nan if v is None else v for v in e_ss])
    per_run = {"rmse_theta_deg": np.linspace(1, 2, B), "rmse_alpha_deg": np.full(B, 0.5), "e_ss": e,
               "e_ss_theta1": 0.5 * e, "e_ss_alpha1": 0.1 * e}
    t = np.arange(T) * DT
    fail_time = np.where(failed, 0.1, np.nan)
    valid = t[None] < np.where(failed, 0.1, np.inf)[:, None]
    s = np.where(valid, np.asarray(sigma if sigma is not None else np.ones(B), float)[:, None], 999.0)
    res = {"robot": "furuta", "controller": controller, "trajectory": "CompositeSine", "mismatch": "none",
           "n_runs": B, "n_failed": int(failed.sum()), "metrics": aggregate(per_run, failed),
           "per_run": {**per_run, "seed": [0] * B, "failed": failed.tolist()},
           "controller_info": {"n_train": n_train} if n_train else {}}
    if n_train:
        res["mpc"] = {"sigma_alpha": {"mean": float(s[valid].mean())}}  # as evaluate.controller_diagnostics
        res["theorem1"] = {"e_ss_bound": bound, "condition_46_holds": bound is not None,
                           "fraction_within_bound": None, "gp_error_bound_alpha": {"max": 1000.0 / n_train}}
    write_json(os.path.join(d, "results.json"), res)
    cfg = {"data": {"n_train": cfg_n or n_train or 800, "split_seed": 0}, "eval": {"steady_fraction": 0.25},
           "controller": {"name": controller, **({"mpc": {"nu": nu}} if nu is not None else {})}}
    os.makedirs(os.path.join(d, ".hydra"))
    OmegaConf.save(OmegaConf.create(cfg), os.path.join(d, ".hydra", "config.yaml"))
    state, alpha_d = np.zeros((B, T, 4)), np.full((B, T, 2), 0.3)  # errors relative to a non-zero alpha_d
    state[..., 2] = 0.3
    if steady is not None:
        state[:, -2:, 0] += np.asarray(steady)[:, :, 0]
        state[:, -2:, 2] += np.asarray(steady)[:, :, 1]
    write_npz(os.path.join(d, "rollouts.npz"), {
        "t": t, "state": state, "measured": state, "reference": np.zeros((B, T, 2)), "alpha_d": alpha_d,
        "u": np.zeros((B, T, 1)), "failed": failed, "fail_time": fail_time, "info_sigma_alpha": s[..., None]})
    return d


@pytest.fixture()
def fig10a(tmp_path):
    root = tmp_path / "fig10a"
    corners = [[[0.01, 0.01], [0.02, 0.01]], [[0.02, 0.02], [0.01, 0.02]], [[0.015, 0.015]] * 2, [[0.012, 0.018]] * 2]
    write_point(root, "0_n200", "gpmpc", 200, 1.0, [0.5, 0.6, 0.7, None], sigma=[3, 3, 3, 3])
    write_point(root, "1_n400", "gpmpc", 400, 1.0, [0.3, 0.4, 0.5, 0.6], sigma=[2, 2, 2, 2], bound=0.45)
    write_point(root, "2_n800", "gpmpc", 800, 1.0, [0.1, 0.2, 0.3, 0.4], sigma=[1, 1, 2, 2], bound=0.35,
                steady=corners)
    write_point(root, "eic", "eic", None, None, [0.9, 1.0, 1.1, 1.2])
    return root


def test_fig10a_sweep_report(fig10a):
    assert compare_main([str(fig10a), "--no-figures", "--n-boot", "200"]) == 0  # detected: N varies
    rep = json.loads((fig10a / "theorem1.json").read_text())
    (g,) = rep["groups"]
    pts = {p["dir"]: p for p in g["points"]}
    assert [p["dir"] for p in g["points"]] == ["eic", "0_n200", "1_n400", "2_n800"]  # reference first
    assert (pts["0_n200"]["e_ss_median"], pts["0_n200"]["falls"]) == (0.6, 1)  # over the runs that stood
    assert pts["1_n400"]["e_ss_median"] == pytest.approx(0.45) and pts["1_n400"]["e_ss_iqr"] == pytest.approx(0.15)
    assert pts["2_n800"]["e_ss_p95"] == pytest.approx(0.385)
    assert pts["1_n400"]["within_bound"] == 0.5 and pts["2_n800"]["within_bound"] == 0.75
    assert pts["0_n200"]["within_bound"] is None and pts["0_n200"]["condition_46_holds"] is False
    assert pts["0_n200"]["sigma_alpha_mean"] == 3.0 and pts["2_n800"]["sigma_alpha_mean"] == 1.5
    assert pts["eic"]["n_train"] is None and pts["eic"]["e_ss_median"] == pytest.approx(1.05)
    side = 0.01 * DEG  # the N = 800 steady samples span a 0.01 rad square; the other runs lie inside
    assert pts["2_n800"]["contour_area"] == pytest.approx(side**2)
    assert sorted(map(tuple, np.round(pts["2_n800"]["contour"], 9))) == sorted(
        map(tuple, np.round(DEG * np.array([[0.01, 0.01], [0.02, 0.01], [0.02, 0.02], [0.01, 0.02]]), 9)))
    tr = {t["name"]: t for t in g["trends"]}
    assert tr["e_ss_vs_n_train"]["rho"] == -1.0 and tr["e_ss_vs_n_train"]["n_points"] == 3
    assert -1.0 <= tr["e_ss_vs_n_train"]["ci_low"] <= tr["e_ss_vs_n_train"]["ci_high"] <= 1.0
    assert tr["e_ss_vs_n_train"]["n_boot"] == 200
    # the position parts (Fig. 10(a)'s axes) are ranked too: here 0.5 and 0.1 x e_ss, the same order
    assert tr["e_ss_theta1_vs_n_train"]["rho"] == tr["e_ss_alpha1_vs_n_train"]["rho"] == -1.0
    assert "‖e_θ1‖" in tr["e_ss_theta1_vs_n_train"]["y"]
    assert tr["e_ss_vs_bound"]["rho"] is None and "1/3" in tr["e_ss_vs_bound"]["note"]
    assert tr["e_ss_vs_gp_error_alpha"]["rho"] == 1.0  # error bound 1000/N falls with N, as e_ss does
    assert "sigma_alpha_vs_nu" not in tr and g["nu_choice"] == []
    md = (fig10a / "theorem1.md").read_text()
    assert "condition (46) fails" in md and "| eic |" in md
    header = (fig10a / "theorem1.csv").read_text().splitlines()[0].split(",")
    assert {"n_train", "nu", "e_ss_median", "e_ss_bound", "within_bound", "sigma_alpha_mean"} <= set(header)


def test_fig10b_nu_choice_and_sigma_trend(tmp_path):
    root = tmp_path / "fig10b"
    write_point(root, "a", "gpmpc", 200, 0.0, [0.5, 0.6, 0.7, 0.8], sigma=[3e-4, 3e-4, 3.2e-4, 3e-4])
    write_point(root, "b", "gpmpc", 200, 10.0, [0.2, 0.3, 0.4, 0.5], sigma=[2e-4, 2e-4, 2e-4, 2.1e-4])
    write_point(root, "c", "gpmpc", 200, 100.0, [0.1, None, None, 0.2], sigma=[1e-4, 1e-4, 1.1e-4, 1e-4])
    from gpbal.analysis import analyse
    from gpbal.compare import load_results

    md = analyse(str(root), load_results(str(root)), figures=True, n_boot=100)  # without compare's overlays
    (g,) = json.loads((root / "theorem1.json").read_text())["groups"]
    (choice,) = g["nu_choice"]
    assert (choice["best_nu"], choice["smallest_failing_nu"]) == (10.0, 100.0)
    assert choice["best_e_ss_median"] == pytest.approx(0.35)
    assert [lv["falls"] for lv in choice["levels"]] == [0, 0, 2]
    tr = {t["name"]: t for t in g["trends"]}
    s = tr["sigma_alpha_vs_nu"]
    assert s["rho"] == -1.0 and s["ci_low"] == s["ci_high"] == -1.0  # levels far apart: every replicate agrees
    assert "e_ss_vs_n_train" not in tr
    assert "best (lowest median e_ss, no falls) nu = 10" in md
    assert os.path.exists(root / "fig10_contours_furuta_none_CompositeSine.png")
    assert os.path.exists(root / "fig_e_ss_vs_bound_furuta_none_CompositeSine.png")


def test_no_sweep_no_report_unless_forced(tmp_path):
    root = tmp_path / "table"
    write_point(root, "gp", "gpmpc", 800, 1.0, [0.1, 0.2, 0.3])
    write_point(root, "eic", "eic", None, None, [0.4, 0.5, 0.6])
    assert compare_main([str(root), "--no-figures"]) == 0
    assert (root / "table.md").exists() and not (root / "theorem1.md").exists()
    assert compare_main([str(root), "--no-figures", "--theorem1"]) == 0  # forced: points, no trend to compute
    (g,) = json.loads((root / "theorem1.json").read_text())["groups"]
    assert [p["e_ss_median"] for p in g["points"]] == [0.5, 0.2] and g["trends"] == []


def test_checkpoint_size_wins_over_config_and_is_noted(tmp_path):
    root = tmp_path / "s"
    write_point(root, "a", "gpmpc", 800, 1.0, [0.1, 0.2, 0.3], cfg_n=200)  # checkpoint=... trained on 800
    write_point(root, "b", "gpmpc", 400, 1.0, [0.3, 0.4, 0.5])
    assert compare_main([str(root), "--no-figures"]) == 0
    rep = json.loads((root / "theorem1.json").read_text())
    assert [p["n_train"] for p in rep["groups"][0]["points"]] == [400, 800]
    assert any("data.n_train=200 but its GP was trained on 800" in n for n in rep["notes"])


def test_fit_compare_summary_is_the_geometric_mean_over_draws():
    from gpbal.analysis.fit_compare import OPTIONS, summarise

    rows = [{"option": "saas_modes", "n_train": 400, "draw": d, "fit_seconds": 2.0,
             "heldout_rmse": {"gp_alpha": {"k": h}}, "path_error_mean": {"gp_alpha": e}}
            for d, (h, e) in enumerate([(1.0, 0.1), (4.0, 0.4)])]
    md = summarise(rows)
    assert "| saas_modes | 400 | 2 | 0.2 | 2 |" in md
    assert OPTIONS["saas_modes"] == {"restarts": 4, "prior": "saas", "mode_starts": True, "screen_n": 300}
