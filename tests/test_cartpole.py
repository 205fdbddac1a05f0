"""Cart-pole (Quanser IP02 + long pendulum) against known answers: closed-form linearisation, energy, the
balance manifold, and the EIC's equilibrium."""

import math

import pytest
import torch

from gpbal.control.eic import EICController
from gpbal.robots import make_robot
from gpbal.robots.cartpole import CartPole, CartPoleModel, CartPoleParams, G
from gpbal.sim.engine import simulate
from gpbal.sim.integrators import integrate
from gpbal.trajectories import CompositeSine, Stationary


def random_states(B=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, 4, generator=g)
    x[:, 2] = 0.8 * torch.tanh(x[:, 2])
    return x


def upright_jacobian(model):
    J = torch.autograd.functional.jacobian(lambda x: model.dynamics(x, torch.zeros(1, 1)), torch.zeros(1, 4))
    return J.reshape(4, 4)


def test_registry_builds_the_cartpole():
    robot = make_robot("cartpole", "vendor_gap")
    assert isinstance(robot, CartPole) and robot.m == robot.n == 1
    assert robot.plant.p.M_w == 0.37 and robot.nominal.p.M_w == 0.0


def test_frictionless_upright_poles_closed_form():
    # No damping, no back-EMF: the free cart's double zero pole and +-sqrt(M_t M_p g l / (M_t J_t - (M_p l)^2)).
    p = CartPoleParams(B_eq=0.0, B_p=0.0, k_m=0.0)
    poles = torch.linalg.eigvals(upright_jacobian(CartPoleModel(p))).real.sort().values
    M_t, J_t, ml = p.M_eq + p.M_p, p.J_p + p.M_p * p.l_p**2, p.M_p * p.l_p
    lam = math.sqrt(M_t * ml * G / (M_t * J_t - ml**2))
    assert torch.allclose(poles, torch.tensor([-lam, 0.0, 0.0, lam]), atol=1e-6)
    assert lam == pytest.approx(5.27, abs=0.01)  # by hand: M_t = 0.933, J_t = 0.0330, M_p l_p = 0.0759


def test_damped_linearisation_matches_the_vendor_state_space():
    # Quanser's SIP state-space: D0 q_ddot = [F_V V - B_tot x_dot, M_p g l_p alpha - B_p alpha_dot] with the
    # back-EMF in B_tot = B_eq + k_g^2 k_t k_m / (R_m r_mp^2).
    p = CartPoleParams()
    D0 = torch.tensor([[p.M_eq + p.M_p, p.M_p * p.l_p], [p.M_p * p.l_p, p.J_p + p.M_p * p.l_p**2]])
    B_tot = p.B_eq + p.k_g**2 * p.k_t * p.k_m / (p.R_m * p.r_mp**2)
    stiff = torch.tensor([[0.0, -B_tot, 0.0, 0.0], [0.0, 0.0, p.M_p * G * p.l_p, -p.B_p]])
    A = torch.zeros(4, 4)
    A[0, 1] = A[2, 3] = 1.0
    acc = torch.linalg.solve(D0, stiff)
    A[1], A[3] = acc[0], acc[1]
    assert torch.allclose(upright_jacobian(CartPoleModel(p)), A, atol=1e-9)
    # the lumped cart mass of setup_ip02_sip.m: 0.57 kg + k_g^2 J_m / r_mp^2
    assert p.M_eq == pytest.approx(0.57 + 3.71**2 * 3.9e-7 / 6.35e-3**2, rel=1e-12)


def test_energy_conserved_unforced_frictionless():
    model = CartPoleModel(CartPoleParams(B_eq=0.0, B_p=0.0, k_m=0.0))
    x0 = torch.tensor([[0.0, 0.5, 0.3, -1.0], [0.2, -1.0, 2.5, 3.0]])
    x = integrate(model.dynamics, x0, torch.zeros(2, 1), duration=2.0, substeps=4000)
    assert torch.allclose(model.energy(x), model.energy(x0), rtol=1e-8, atol=1e-10)
    damped = CartPoleModel(CartPoleParams())
    x = integrate(damped.dynamics, x0, torch.zeros(2, 1), duration=1.0, substeps=2000)
    assert bool((damped.energy(x) < damped.energy(x0)).all())


@pytest.mark.parametrize("mismatch", ["none", "vendor_gap", "hardware"])
def test_inverse_alpha_inverts_f_alpha(mismatch):
    model = CartPole(mismatch=mismatch).plant
    x = random_states()
    v = torch.randn(x.shape[0], 1)
    u = model.inverse_alpha(x, v, x.new_zeros(x.shape[0], 0))
    assert torch.allclose(model.f_alpha(x, u), v, atol=1e-8)
    assert torch.allclose(model.inverse_actuation(x[:, 1], model.actuation(x[:, 1], u[:, 0])), u[:, 0], atol=1e-10)


def test_bem_is_the_balance_of_gravity_and_acceleration():
    model = CartPoleModel(CartPoleParams())
    x = random_states()
    z = 3 * torch.randn(x.shape[0], 1)
    a, u_f = model.bem(x, z)
    assert u_f.shape == (x.shape[0], 0)
    xe = x.clone()
    xe[:, 2], xe[:, 3] = a[:, 0], 0.0
    _, _, D3, _, H2 = model._terms(xe)
    assert torch.allclose(D3 * z[:, 0] + H2, torch.zeros_like(H2), atol=1e-12)
    # at that angle, the input that realises x_ddot = z also gives alpha_ddot = 0: a true equilibrium
    u = model.inverse_alpha(xe, torch.zeros(x.shape[0], 1), u_f)
    assert torch.allclose(model.f_theta(xe, u), z, atol=1e-9)


def test_eic_holds_the_balance_equilibrium():
    # Started upright at rest on a stationary reference, the EIC keeps the nominal plant exactly there.
    robot = CartPole()
    ro = simulate(robot, EICController(), Stationary(1), torch.zeros(3, 4), 1.0, progress=False)
    assert abs(ro.state).max() < 1e-12 and abs(ro.u).max() < 1e-12
    # and from a small offset it returns to it
    ro = simulate(robot, EICController(), Stationary(1), torch.tensor([[0.05, 0.0, 0.03, 0.0]]), 10.0,
                  progress=False)
    assert not ro.failed.any()
    assert abs(ro.state[0, -1]).max() < 2e-3


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", ["none", "vendor_gap"])
def test_eic_tracks_the_sine_without_falling(mismatch):
    robot = CartPole(mismatch=mismatch)
    traj = CompositeSine(a1=0.15, w1=2.0, a2=0.0)
    g = torch.Generator().manual_seed(0)
    x0 = torch.tensor([0.02, 0.02, 0.03, 0.05]) * torch.randn(8, 4, generator=g)
    x0[:, 1] += 0.3  # on the reference's initial velocity
    ro = simulate(robot, EICController(), traj, x0, 8.0, progress=False)
    assert not ro.failed.any()
    e = ro.state[..., 0] - ro.reference[..., 0]
    assert float((e**2).mean() ** 0.5) < 0.05


def test_bad_params_and_mismatch_named():
    with pytest.raises(ValueError, match="robot.params.M_p"):
        CartPole(params={"M_p": -1.0})
    with pytest.raises(ValueError, match="unknown key"):
        CartPole(params={"mass": 1.0})
    with pytest.raises(ValueError, match="robot.mismatch='nope'"):
        CartPole(mismatch="nope")
