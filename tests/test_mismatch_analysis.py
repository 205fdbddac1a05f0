"""The model-gap report on synthetic results with known medians."""

import json
import os

import numpy as np
import pytest

from gpbal.analysis.mismatch import degradation, fall_summary, gap_rows, is_gap_sweep, overtake_gap, parse_gap
from gpbal.compare import compare


def result(controller, g, theta, failed=None, axes=""):
    theta = np.asarray(theta, dtype=float)
    failed = np.zeros(theta.size, bool) if failed is None else np.asarray(failed)
    return {"robot": "furuta", "controller": controller, "trajectory": "CompositeSine",
            "mismatch": f"vendor_gap g={g:g}{axes}", "n_runs": int(theta.size), "n_failed": int(failed.sum()),
            "metrics": {"rmse_theta_deg": {"mean": float(theta[~failed].mean()) if (~failed).any() else float("nan"),
                                           "std": 0.0},
                        "rmse_alpha_deg": {"mean": 1.0, "std": 0.0}},
            "per_run": {"rmse_theta_deg": theta.tolist(), "rmse_alpha_deg": [1.0] * theta.size,
                        "failed": failed.tolist()}}


def sweep():
    # EIC degrades with g (median 2 + 4 g); GP stays at 3: GP below the EIC from g = 0.5 on.
    out = []
    for g in (0.0, 0.5, 1.0, 1.5):
        out.append(result("eic", g, [1 + 4 * g, 2 + 4 * g, 3 + 4 * g], failed=[False, False, g == 1.5]))
        out.append(result("gpmpc", g, [2.0, 3.0, 4.0]))
    return out


def test_parse_gap():
    assert parse_gap("vendor_gap g=0.25,tau_c=0.01") == ("vendor_gap", 0.25, "tau_c=0.01")
    assert parse_gap("vendor_gap") is None
    assert is_gap_sweep(sweep()) and not is_gap_sweep([result("eic", 0.5, [1.0])])


def test_rows_pool_replicates_and_skip_falls():
    rows = gap_rows(sweep() + [result("gpmpc", 1.5, [10.0, 10.0])])  # a second seed of one point
    eic15 = next(r for r in rows if r["controller"] == "eic" and r["g"] == 1.5)
    assert eic15["falls"] == 1 and eic15["theta_median"] == pytest.approx(7.5)  # the fallen run left out
    gp15 = next(r for r in rows if r["controller"] == "gpmpc" and r["g"] == 1.5)
    assert gp15["runs"] == 5 and gp15["theta_median"] == pytest.approx(4.0)
    assert gp15["theta_q25"] == pytest.approx(3.0) and gp15["theta_q75"] == pytest.approx(10.0)


def test_overtake_gap():
    rows = gap_rows(sweep())
    assert overtake_gap(rows, "gpmpc") == 0.5
    assert overtake_gap([r for r in rows if r["g"] == 0.0], "gpmpc") is None


def test_degradation():
    rows = gap_rows(sweep())
    # EIC median 2 at g = 0 and, with the fallen run left out, 7.5 at g = 1.5; GP control flat at 3.
    assert degradation(rows, "eic") == pytest.approx((1.5, 7.5, 3.75))
    assert degradation(rows, "gpmpc") == pytest.approx((1.5, 3.0, 1.0))
    assert degradation([r for r in rows if r["g"] > 0], "eic") is None  # no g = 0 point
    assert degradation(rows, "oracle") is None
    # every run falling at the last gap: the degradation is read at the last gap with a median
    allfell = gap_rows(sweep() + [result("eic", 2.0, [1.0, 1.0], failed=[True, True])])
    assert degradation(allfell, "eic") == pytest.approx((1.5, 7.5, 3.75))
    assert fall_summary(allfell, "eic") == "g = 1.5: 1/3, g = 2: 2/2" and fall_summary(allfell, "gpmpc") == ""


def test_compare_writes_the_mismatch_report(tmp_path):
    for i, r in enumerate(sweep() + [result("eic", 2.0, [1.0, 1.0], failed=[True, True])]):  # one all-fallen point
        d = tmp_path / f"{i}"
        d.mkdir()
        (d / "results.json").write_text(json.dumps(r))
    md = compare(str(tmp_path), figures=True, theorem1=False)
    assert "Model-gap sweep" in md and "gpmpc below the EIC (rmse_theta_deg median) from g = 0.5 on." in md
    assert "eic: rmse_theta_deg 7.5 at g = 1.5 (3.75x g = 0)" in md and "falls at g = 1.5: 1/3, g = 2: 2/2." in md
    assert (tmp_path / "mismatch.md").exists() and (tmp_path / "mismatch.csv").exists()
    assert any(f.startswith("fig_mismatch_furuta") for f in os.listdir(tmp_path))


def test_robust_share_recovers_r_from_the_rollout(tmp_path):
    from omegaconf import OmegaConf

    from gpbal.analysis.mismatch import robust_share

    k_p, k_d, eps = 5.0, 5.0, 0.1
    OmegaConf.save(OmegaConf.create({"controller": {"mpc": {"k_p": k_p, "k_d": k_d, "eps": eps}}}),
                   tmp_path / "run_config.yaml")
    rng = np.random.default_rng(0)
    B, T = 3, 7
    measured = rng.normal(size=(B, T, 4))
    alpha_d = rng.normal(size=(B, T, 2))
    w = rng.normal(size=(B, T, 1))
    e = measured[..., 2:] - alpha_d
    v0 = w - (k_d / eps) * e[..., 1:] - (k_p / eps**2) * e[..., :1]
    r = 0.01 * v0  # |r| / |v| = 0.01 / 1.01 at every step
    r[2] = 10 * v0[2]  # a fallen run with a large r: left out
    np.savez(tmp_path / "rollouts.npz", measured=measured, alpha_d=alpha_d, info_w=w, info_v=v0 + r,
             failed=np.array([False, False, True]))
    assert robust_share(str(tmp_path)) == pytest.approx(0.01 / 1.01)
    assert robust_share(str(tmp_path / "missing")) is None
