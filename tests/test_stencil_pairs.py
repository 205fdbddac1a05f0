"""The closed-loop pair diagnostic (:mod:`gpbal.analysis.stencil_pairs`) against known answers: exact positions
keep the plant's gp_theta relation, the pool's short stencil on noisy encoders loses the alpha2_dot slope (errors in
variables), a longer one recovers most of it, and bad input fails before any loop runs."""

import numpy as np
import pytest
import torch

from gpbal.analysis.stencil_pairs import pair_quality, stencil_pairs, table
from gpbal.control.eic import EICController
from gpbal.data.collector_settings import OpenLoopSettings
from gpbal.data.derivatives import midpoint_stencil
from gpbal.robots.furuta import Furuta
from gpbal.sim.initial import initial_states
from gpbal.sim.sensors import Sensor
from gpbal.trajectories import CompositeSine

NOISE = 0.003068  # fig10a's position noise: 2 counts of the 4096-count encoders


@pytest.fixture(scope="module")
def rows():
    torch.set_default_dtype(torch.float64)
    robot, traj = Furuta(), CompositeSine(a1=0.6, w1=1.0, a2=0.4, w2=4.0)
    s0, _ = initial_states(robot, traj, None, 2, [1000])
    data = OpenLoopSettings(position_noise_std=(NOISE, NOISE))
    return stencil_pairs(robot, EICController(), traj, s0, 3.0, 0.02, 0.001, Sensor(1, 1), data, [3, 15],
                         ["alpha", "alpha_ddot"], seed=1000, pairs=("value", "filtered"))


def _row(rows, pairs, w, sensor):
    return next(r for r in rows if (r["pairs"], r["w"], r["sensor"]) == (pairs, w, sensor))


def test_exact_positions_keep_the_plants_relation(rows):
    exact3 = _row(rows, "value", 3, "exact")
    assert exact3["noise_theta"] == 0.0 and exact3["pair_rms_theta"] < 0.02  # rad/s^2, against a 5 rad/s^2 spread
    for ratio in exact3["slope_ratio"].values():
        assert abs(ratio - 1.0) < 0.01


def test_noisy_short_stencil_loses_the_alpha_ddot_slope_and_a_long_one_recovers_it(rows):
    noisy = {r["w"]: r for r in rows if r["sensor"] == "noisy" and r["pairs"] == "value"}
    # w = 3: 10 rad/s^2 of noise on an input whose balanced-loop spread is ~2 -> the slope is attenuated ~100x
    assert noisy[3]["noise_theta"] > 9.0 and abs(noisy[3]["slope_ratio"]["alpha_ddot"]) < 0.1
    # w = 15: 0.17 rad/s^2; the smoothing costs ~10 % of the slope on this loop (0.88 over 4 x 6 s)
    assert noisy[15]["noise_theta"] < 0.2 and 0.75 < noisy[15]["slope_ratio"]["alpha_ddot"] < 1.0
    assert noisy[15]["pair_rms_theta"] < noisy[3]["pair_rms_theta"] / 20
    assert noisy[15]["n"] == 2 * (150 * 2 - 29)  # 2 runs x 3 s at 100 Hz, minus the 30-sample stencil
    assert "| value | 15 | noisy |" in table(rows)


def test_filtered_pairs_keep_the_relation_the_long_stencil_smooths(rows):
    value, filtered = _row(rows, "value", 15, "exact"), _row(rows, "filtered", 15, "exact")
    # the value pairs are off by a (k * alpha - alpha(t_mid)) and lose ~7 % of the alpha_ddot slope at w = 15
    assert value["pair_rms_theta"] > 5 * filtered["pair_rms_theta"]
    assert abs(filtered["slope_ratio"]["alpha_ddot"] - 1) < 0.03 < abs(value["slope_ratio"]["alpha_ddot"] - 1)
    # kappa_alpha = u_d - alpha'': the held input averaged as the label is, instead of u at the midpoint
    kappa = {p: _row(rows, p, 3, "exact")["pair_rms_kappa"] for p in ("value", "filtered")}
    assert kappa["filtered"] < 0.1 * kappa["value"]  # 0.0003 against 0.02 on the 2 x 3 s loop


def test_bad_input_fails_before_any_loop():
    robot = Furuta()
    with pytest.raises(ValueError, match=r"widths \[1\]"):
        stencil_pairs(robot, EICController(), CompositeSine(), torch.zeros(1, 4), 1.0, 0.02, 0.001, Sensor(1, 1),
                      OpenLoopSettings(), [3, 1], ["alpha"])
    with pytest.raises(ValueError, match=r"pairs \['smoothed'\]"):
        stencil_pairs(robot, EICController(), CompositeSine(), torch.zeros(1, 4), 1.0, 0.02, 0.001, Sensor(1, 1),
                      OpenLoopSettings(), [3], ["alpha"], pairs=("value", "smoothed"))


def test_a_collector_without_position_noise_is_quantisation_only():
    robot, traj = Furuta(), CompositeSine(a1=0.6, w1=1.0, a2=0.4, w2=4.0)
    s0, _ = initial_states(robot, traj, None, 1, [1000])
    rows = stencil_pairs(robot, EICController(), traj, s0, 1.0, 0.02, 0.001, Sensor(1, 1), OpenLoopSettings(), [3],
                         ["alpha", "alpha_ddot"])
    q = float(robot.angle_resolution[0])  # 4096 counts/rev: q / sqrt(12) through the stencil
    assert rows[1]["noise_theta"] == pytest.approx(q / np.sqrt(12) * np.linalg.norm(midpoint_stencil(0.01, 3)[2]))
    assert rows[0]["pair_rms_theta"] < rows[1]["pair_rms_theta"]


def test_unknown_theta_inputs_are_named():
    from gpbal.data.dataset import Dataset

    ds = Dataset(robot="furuta", x=np.zeros((3, 5)), y_alpha=np.zeros((3, 1)), y_theta=np.zeros((3, 1)),
                 segment=np.zeros(3, dtype=int), t=np.zeros(3), x_names=Furuta().spec.z_names,
                 y_alpha_names=["kappa_alpha"], y_theta_names=["theta_ddot"])
    with pytest.raises(ValueError, match="alpha_dddot"):
        pair_quality(Furuta(), ds, ["alpha", "alpha_dddot"])


def test_the_cli_composes_an_experiment_and_writes_its_rows(tmp_path, capsys):
    import json

    from gpbal.analysis.stencil_pairs import main

    out = tmp_path / "pairs.json"
    main(["experiment=fig10a", "robot.gp_theta_inputs=[alpha,alpha_ddot]", "--widths", "4", "--runs", "1",
          "--duration", "1", "--pairs", "filtered", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [(r["pairs"], r["w"], r["sensor"]) for r in rows] == [("filtered", 4, "exact"), ("filtered", 4, "noisy")]
    assert list(rows[0]["slope_ratio"]) == ["alpha", "alpha_ddot"] and "| filtered | 4 |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--widths", "1"])
