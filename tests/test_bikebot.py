"""Bikebot (Appendix II.B): known answers for the model, the coordinate maps and EIC in closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import Tensor

from gpbal.control.eic import EICController
from gpbal.robots.bikebot import BIKEBOT_MISMATCH, Bikebot, BikebotModel, BikebotParams, G
from gpbal.sim.engine import Rollout, simulate
from gpbal.sim.integrators import integrate, rk4_step
from gpbal.trajectories import Circle, Sinusoid, StraightLine, Trajectory


def random_x(B: int, gen: torch.Generator, speed: tuple[float, float] = (0.5, 4.0)) -> Tensor:
    """``B x 6`` paper-coordinate states: any position/heading, forward speed, roll within +-30 deg."""
    u = lambda lo, hi: lo + (hi - lo) * torch.rand(B, generator=gen)  # noqa: E731
    psi, v = u(-math.pi, math.pi), u(*speed)
    return torch.stack(
        [u(-5, 5), u(-5, 5), v * torch.cos(psi), v * torch.sin(psi), u(-0.5, 0.5), u(-1, 1)], dim=1
    )


def initial_states(
    robot: Bikebot,
    traj: Trajectory,
    B: int,
    seed: int,
    pos: float = 0.2,
    head_deg: float = 3.0,
    roll_deg: float = 2.0,
) -> Tensor:
    """``B x 6`` internal states on the reference at t = 0 (heading along its velocity, upright), perturbed
    uniformly by ``+-pos`` m in X and Y, ``+-head_deg`` in heading and ``+-roll_deg`` in roll."""
    gen = torch.Generator().manual_seed(seed)
    ref = traj(torch.zeros(B, 1))
    s = robot.from_x(torch.cat([ref.pos[:, 0], ref.vel[:, 0], torch.zeros(B, 2)], dim=1))
    d = lambda scale: scale * (2 * torch.rand(B, generator=gen) - 1)  # noqa: E731
    s[:, 0] += d(pos)
    s[:, 1] += d(pos)
    s[:, 2] += d(math.radians(head_deg))
    s[:, 4] += d(math.radians(roll_deg))
    return s


def rmse(ro: Rollout) -> tuple[np.ndarray, np.ndarray]:
    """Per-run position RMSE (m) and roll RMSE of ``phi - phi_e`` (deg), ``B`` each."""
    pos = np.linalg.norm(ro.state[..., :2] - ro.reference[..., :2], axis=-1)
    roll = np.degrees(ro.state[..., 4] - ro.alpha_d[..., 0])
    return np.sqrt((pos**2).mean(1)), np.sqrt((roll**2).mean(1))


# -- parameters, presets, robot --------------------------------------------------------------------------
def test_defaults_and_robot_attributes():
    p = BikebotParams()
    assert p.J_t == pytest.approx(33.1 * 0.532**2 + 2.29)
    robot = Bikebot()
    assert (robot.name, robot.m, robot.n, robot.x_dim) == ("bikebot", 2, 1, 6)
    assert robot.spec.x_names == ["X", "Y", "X_dot", "Y_dot", "phi", "phi_dot"]
    assert robot.fall_angle == pytest.approx(math.radians(60))
    assert torch.all(robot.angle_resolution > 0) and robot.angle_resolution.numel() == 3
    assert torch.equal(robot.u_high, torch.tensor([0.6, 3.0])) and torch.equal(robot.u_low, -robot.u_high)
    assert robot.delay_s == 0.0


def test_mismatch_presets():
    assert {"none", "vendor_gap"} <= set(BIKEBOT_MISMATCH)
    robot = Bikebot("vendor_gap")
    assert robot.nominal.p == BikebotParams()  # the vendor model never sees the gap
    assert robot.plant.p.h_b > robot.nominal.p.h_b and robot.plant.p.steer_offset != 0
    assert robot.delay_s == 0.02
    assert Bikebot("vendor_gap", params={"l": 1.0}).plant.p.l == 1.0  # overrides reach both models


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mismatch": "nope"}, "robot.mismatch='nope' unknown for bikebot"),
        ({"params": {"mass": 3.0}}, "unknown key for bikebot"),
        ({"params": {"h_b": -0.1}}, r"robot.params.h_b must be > 0, got -0.1"),
        ({"params": {"steer_max": 2.0}}, r"robot.params.steer_max must be in \(0, pi/2\)"),
        ({"params": {"J_b": float("nan")}}, r"robot.params.J_b must be a finite number"),
    ],
)
def test_bad_configuration_is_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Bikebot(**kwargs)


# -- coordinates -----------------------------------------------------------------------------------------
def test_to_x_from_x_round_trip():
    gen = torch.Generator().manual_seed(0)
    robot = Bikebot()
    x = random_x(64, gen)
    torch.testing.assert_close(robot.to_x(robot.from_x(x)), x, rtol=0, atol=1e-12)
    s = robot.from_x(x)
    assert (s[:, 3] > 0).all() and (s[:, 2].abs() <= math.pi).all()
    torch.testing.assert_close(robot.from_x(robot.to_x(s)), s, rtol=0, atol=1e-12)


# -- model ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mismatch", ["none", "vendor_gap"])
def test_f_theta_f_alpha_match_finite_differences_of_dynamics(mismatch):
    """Paper-coordinate accelerations = d/dt to_x(s(t)) of the internal plant, by central differences."""
    gen = torch.Generator().manual_seed(1)
    robot = Bikebot(mismatch)
    model = robot.plant
    x = random_x(32, gen)
    u = torch.stack([0.5 * (2 * torch.rand(32, generator=gen) - 1), 2 * torch.rand(32, generator=gen) - 1], 1)
    s = robot.from_x(x)
    h = 1e-4
    x_dot = (
        robot.to_x(rk4_step(model.dynamics, s, u, h)) - robot.to_x(rk4_step(model.dynamics, s, u, -h))
    ) / (2 * h)
    torch.testing.assert_close(x_dot[:, :2], x[:, 2:4], rtol=0, atol=1e-7)
    torch.testing.assert_close(x_dot[:, 2:4], model.f_theta(x, u), rtol=0, atol=1e-6)
    torch.testing.assert_close(x_dot[:, 4:5], x[:, 5:6], rtol=0, atol=1e-7)
    torch.testing.assert_close(x_dot[:, 5:6], model.f_alpha(x, u), rtol=0, atol=1e-6)


def test_f_theta_is_the_paper_formula():
    gen = torch.Generator().manual_seed(2)
    p = BikebotParams()
    model = BikebotModel(p)
    x = random_x(16, gen)
    u = torch.stack([0.4 * torch.rand(16, generator=gen) - 0.2, torch.randn(16, generator=gen)], 1)
    psi, v, phi = torch.atan2(x[:, 3], x[:, 2]), x[:, 2:4].norm(dim=1), x[:, 4]
    k = v**2 * math.cos(p.caster) / (p.l * torch.cos(phi)) * torch.tan(u[:, 0])
    expect = torch.stack(
        [u[:, 1] * torch.cos(psi) - torch.sin(psi) * k, u[:, 1] * torch.sin(psi) + torch.cos(psi) * k], 1
    )
    torch.testing.assert_close(model.f_theta(x, u), expect, rtol=1e-12, atol=1e-12)


def test_kappa_alpha_is_the_paper_formula():
    """Appendix II.B: kappa = atan((m h g l sin phi - J_t l phi_dd) / (m h v^2 cos caster)) - phi_dd."""
    gen = torch.Generator().manual_seed(3)
    p = BikebotParams()
    model = BikebotModel(p)
    x = random_x(64, gen)
    phi_dd = 3 * torch.randn(64, 1, generator=gen)
    u_f = torch.randn(64, 1, generator=gen)
    v2 = (x[:, 2:4] ** 2).sum(1, keepdim=True)
    mh = p.m_b * p.h_b
    paper = torch.atan(
        (mh * G * p.l * torch.sin(x[:, 4:5]) - p.J_t * p.l * phi_dd) / (mh * v2 * math.cos(p.caster))
    )
    torch.testing.assert_close(model.kappa_alpha(x, phi_dd, u_f), paper - phi_dd, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("mismatch", ["none", "vendor_gap"])
def test_inverse_alpha_inverts_f_alpha(mismatch):
    gen = torch.Generator().manual_seed(4)
    model = Bikebot(mismatch).plant
    x = random_x(64, gen)
    v = 3 * torch.randn(64, 1, generator=gen)
    u_f = torch.randn(64, 1, generator=gen)
    u_d = model.inverse_alpha(x, v, u_f)
    torch.testing.assert_close(model.f_alpha(x, torch.cat([u_d, u_f], 1)), v, rtol=1e-9, atol=1e-9)


def test_standstill_is_finite():
    """v_c = 0: heading atan2(0, 0) = 0, the speed floor keeps the steering inversion finite."""
    robot = Bikebot()
    model = robot.nominal
    x = torch.tensor([[1.0, 2.0, 0.0, 0.0, 0.1, 0.0]])
    u = torch.tensor([[0.3, 1.0]])
    z_f = torch.tensor([[0.5, -0.2]])
    outs = [
        model.f_theta(x, u),
        model.f_alpha(x, u),
        model.inverse_alpha(x, torch.ones(1, 1), u[:, 1:]),
        *model.bem(x, z_f),
        robot.from_x(x),
    ]
    assert all(torch.isfinite(o).all() for o in outs)


# -- balance equilibrium manifold --------------------------------------------------------------------------
@pytest.mark.parametrize("params", [{}, {"h_b": 0.9, "m_b": 80.0, "l": 0.8, "caster": 0.4, "J_b": 5.0}])
def test_bem_circle_known_answer(params):
    """Steady turn of radius R at speed v: tan phi_e = v^2 / (g R), u_f = 0, whatever the parameters."""
    model = Bikebot(params=params).nominal
    R = torch.tensor([2.0, 3.8, 3.8, 10.0, 25.0, 3.8])
    v = torch.tensor([1.0, 2.0, 3.0, 4.0, 6.0, 2.0])
    psi = torch.tensor([0.0, 0.7, -2.0, 3.0, 1.2, -0.4])
    turn = torch.tensor([1.0, 1.0, 1.0, -1.0, 1.0, -1.0])  # +1 counter-clockwise, -1 clockwise
    zeros = torch.zeros_like(R)
    x = torch.stack([zeros, zeros, v * torch.cos(psi), v * torch.sin(psi), zeros, zeros], 1)
    a_n = turn * v**2 / R  # centripetal: along the left normal (-sin psi, cos psi) for a left turn
    z_f = torch.stack([-a_n * torch.sin(psi), a_n * torch.cos(psi)], 1)
    phi_e, u_f = model.bem(x, z_f)
    torch.testing.assert_close(torch.tan(phi_e[:, 0]), turn * v**2 / (G * R), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(u_f[:, 0], zeros, rtol=0, atol=1e-12)
    assert phi_e.shape == (6, 1) and u_f.shape == (6, 1)


def test_bem_is_an_equilibrium_that_realises_z_f():
    """At phi = phi_e the steering that holds phi_dd = 0 gives exactly theta2_dot = z_f."""
    gen = torch.Generator().manual_seed(5)
    model = Bikebot(params={"caster": 0.3, "h_b": 0.7}).nominal
    x = random_x(64, gen)
    z_f = torch.randn(64, 2, generator=gen)
    phi_e, u_f = model.bem(x, z_f)
    x_e = x.clone()
    x_e[:, 4:5] = phi_e
    u_d = model.inverse_alpha(x_e, torch.zeros(64, 1), u_f)
    u = torch.cat([u_d, u_f], 1)
    torch.testing.assert_close(model.f_alpha(x_e, u), torch.zeros(64, 1), rtol=0, atol=1e-10)
    torch.testing.assert_close(model.f_theta(x_e, u), z_f, rtol=1e-9, atol=1e-10)


# -- open loop ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_uncontrolled_bike_falls_towards_its_lean(sign):
    """Steering held straight: gravity makes upright unstable, phi_dd(0) = m h g sin phi / J_t, same sign."""
    robot = Bikebot()
    p = robot.params
    phi0 = sign * math.radians(2.0)
    s0 = torch.tensor([[0.0, 0.0, 0.0, 2.0, phi0, 0.0]])
    u = torch.zeros(1, 2)
    acc0 = robot.plant.dynamics(s0, u)[0, 5]
    assert acc0.item() == pytest.approx(p.m_b * p.h_b * G * math.sin(phi0) / p.J_t, rel=1e-12)
    s_half = integrate(robot.plant.dynamics, s0, u, 0.5, 500)
    s_one = integrate(robot.plant.dynamics, s_half, u, 0.5, 500)
    assert sign * s_one[0, 4] > sign * s_half[0, 4] > 2 * abs(phi0)
    s_fall = integrate(robot.plant.dynamics, s_one, u, 1.0, 1000)
    assert robot.failed(robot.to_x(s_fall)).item()
    # With the fork straight the bike keeps its heading; the speed is untouched.
    assert s_fall[0, 2].item() == pytest.approx(0.0, abs=1e-12) and s_fall[0, 3].item() == pytest.approx(2.0)


# -- EIC in closed loop -----------------------------------------------------------------------------------
TRAJS = {
    "line": (StraightLine(), 10.0),
    "sine": (Sinusoid(amplitude=0.4), 10.0),
    "circle": (Circle(radius=3.8, speed=2.0), 16.0),
}


@pytest.mark.parametrize("mismatch", ["none", "vendor_gap"])
@pytest.mark.parametrize("name", list(TRAJS))
def test_eic_tracks_without_falling(name, mismatch):
    traj, duration = TRAJS[name]
    robot = Bikebot(mismatch)
    s0 = initial_states(robot, traj, 8, seed=0)
    ro = simulate(
        robot, EICController(), traj, s0, duration, dt=0.02, plant_dt=0.001, progress=False
    )
    assert not ro.failed.any()
    pos, roll = rmse(ro)
    # Simulation, ideal sensors: far inside the paper's hardware EIC numbers (0.6-0.9 m, 2.3-4.1 deg).
    assert pos.max() < 0.3 and roll.max() < 2.5
    final = ro.state[:, -1]
    assert np.abs(final[:, :2] - ro.reference[:, -1, :2]).max() < 0.1  # converged onto the reference
    if name == "circle":
        v, R = traj.speed, traj.radius
        steady = ro.state[:, ro.t >= duration - 4.0, 4].mean()
        assert steady == pytest.approx(math.atan(v**2 / (G * R)), rel=0.1)


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", ["none", "vendor_gap"])
@pytest.mark.parametrize("name", list(TRAJS))
def test_eic_larger_perturbations_long_runs(name, mismatch):
    """16 runs x 20 s from 0.3 m, 5 deg heading, 3 deg roll off the reference: no falls, tight steady roll."""
    traj, _ = TRAJS[name]
    robot = Bikebot(mismatch)
    s0 = initial_states(robot, traj, 16, seed=1, pos=0.3, head_deg=5.0, roll_deg=3.0)
    ro = simulate(robot, EICController(), traj, s0, 20.0, dt=0.02, plant_dt=0.001, progress=False)
    assert not ro.failed.any()
    if name == "circle":
        steady = ro.state[:, ro.t >= 15.0, 4].mean()
        assert steady == pytest.approx(math.atan(traj.speed**2 / (G * traj.radius)), rel=0.02)
