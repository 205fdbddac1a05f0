"""The continuous model gap: the plant interpolates / extrapolates the mismatch preset's departure."""

import pytest

from gpbal.robots import make_robot
from gpbal.robots.furuta import FURUTA_MISMATCH


def test_gap_scales_the_preset_departure():
    vg = FURUTA_MISMATCH["vendor_gap"]
    for g in (0.0, 0.5, 1.5):
        p = make_robot("furuta", "vendor_gap", gap=g).plant.p
        assert p.eta == pytest.approx(1.0 + g * (vg["eta"] - 1.0), rel=1e-12)
        assert p.J_eq == pytest.approx(g * vg["J_eq"], rel=1e-12)
        assert p.B_eq == pytest.approx(g * vg["B_eq"], rel=1e-12)
        assert p.tau_c == 0.0 and p.m_p == 0.127  # untouched by the preset: untouched by the gap
    assert make_robot("furuta", "vendor_gap", gap=0.0).plant.p == make_robot("furuta").nominal.p
    assert make_robot("furuta", "vendor_gap", gap=1.0).plant.p == make_robot("furuta", "vendor_gap").plant.p
    assert make_robot("furuta", "vendor_gap", gap=1.0).mismatch == "vendor_gap g=1"


def test_plant_overrides_are_separate_axes_and_label_the_plant():
    robot = make_robot("furuta", "vendor_gap", gap=0.5, plant={"tau_c": 0.01, "delay_s": 0.02})
    assert robot.plant.p.tau_c == 0.01 and robot.delay_s == 0.02
    assert robot.nominal.p.tau_c == 0.0  # the EIC's model does not learn of it
    assert robot.mismatch == "vendor_gap g=0.5,tau_c=0.01,delay_s=0.02"
    cp = make_robot("cartpole", "vendor_gap", gap=1.5)
    assert cp.plant.p.M_w == pytest.approx(1.5 * 0.37)


def test_bad_gap_and_plant_keys_named():
    with pytest.raises(ValueError, match="robot.gap"):
        make_robot("furuta", "vendor_gap", gap=-0.5)
    with pytest.raises(ValueError, match="unknown key.*'friction'"):
        make_robot("furuta", "vendor_gap", plant={"friction": 0.1})
    with pytest.raises(ValueError, match="robot.params.eta"):
        make_robot("furuta", "vendor_gap", gap=3.0)  # eta = 1 - 3 x 0.379 < 0
