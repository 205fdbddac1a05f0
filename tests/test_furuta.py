"""Furuta pendulum against known answers (Appendix II.A, Quanser's linear model)."""

import math

import pytest
import torch

from gpbal.robots.furuta import Furuta, FurutaModel, FurutaParams, G
from gpbal.sim.integrators import integrate


def random_states(B=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, 4, generator=g)
    x[:, 2] = 0.8 * torch.tanh(x[:, 2])
    return x


def test_energy_conserved_unforced_frictionless():
    model = FurutaModel(FurutaParams(d_r=0.0, d_p=0.0, k_m=0.0))  # no damping, no back-EMF: tau(V=0) = 0
    x0 = torch.tensor([[0.0, 2.0, 0.3, -1.0], [1.0, -1.0, 2.5, 3.0]])
    u = torch.zeros(2, 1)
    x = integrate(model.dynamics, x0, u, duration=2.0, substeps=4000)
    e0, e1 = model.energy(x0), model.energy(x)
    assert torch.allclose(e1, e0, rtol=1e-7, atol=1e-9)


def test_damping_dissipates_energy():
    model = FurutaModel(FurutaParams())
    x0 = torch.tensor([[0.0, 2.0, 2.0, -1.0]])
    x = integrate(model.dynamics, x0, torch.zeros(1, 1), duration=1.0, substeps=2000)
    assert model.energy(x) < model.energy(x0)


def test_upright_linearisation_poles():
    robot = Furuta()
    J = torch.autograd.functional.jacobian(lambda x: robot.plant.dynamics(x, torch.zeros(1, 1)), torch.zeros(1, 4))
    poles = torch.linalg.eigvals(J.reshape(4, 4)).real.sort().values
    expected = torch.tensor([-48.4, -5.86, 0.0, 7.06])
    assert torch.allclose(poles, expected, rtol=1e-3, atol=5e-3)  # published to 3 significant digits


def test_f_theta_and_kappa_match_appendix_formulas():
    model = FurutaModel(FurutaParams())
    p = model.p
    x = random_states()
    V = 3 * torch.randn(x.shape[0], 1, generator=torch.Generator().manual_seed(1))
    th_d, al, al_d = x[:, 1], x[:, 2], x[:, 3]
    s, c = torch.sin(al), torch.cos(al)
    D1 = p.m_p * p.l_r**2 + 0.25 * p.m_p * p.l_p**2 * s**2 + p.J_r
    D2 = p.J_p + 0.25 * p.m_p * p.l_p**2
    D3 = -0.5 * p.m_p * p.l_p * p.l_r * c
    # The paper's H1 carries the back-EMF term and its u is the motor torque k_g k_t V / R_m.
    H1 = (0.5 * p.m_p * p.l_p**2 * th_d * al_d * s * c + 0.5 * p.m_p * p.l_p * p.l_r * al_d**2 * s
          + p.d_r * th_d + p.k_g**2 * p.k_t * p.k_m / p.R_m * th_d)
    H2 = -0.25 * p.m_p * p.l_p**2 * c * s * th_d**2 + p.d_p * al_d - 0.5 * p.m_p * p.l_p * G * s
    u_tau = p.k_g * p.k_t / p.R_m * V[:, 0]
    det = D1 * D2 - D3**2
    f_theta_paper = (D2 * u_tau - H1 * D2 + D3 * H2) / det
    assert torch.allclose(model.f_theta(x, V)[:, 0], f_theta_paper, rtol=1e-10, atol=1e-10)

    a2dot = model.f_alpha(x, V)
    kappa_paper_tau = H1 - ((D3 + det) * a2dot[:, 0] + H2 * D1) / D3  # torque units: u_tau - alpha2_dot
    assert torch.allclose(kappa_paper_tau + a2dot[:, 0], u_tau, rtol=1e-9, atol=1e-9)
    kappa = model.kappa_alpha(x, a2dot, x.new_zeros(x.shape[0], 0))
    assert torch.allclose(kappa + a2dot, V, rtol=1e-9, atol=1e-9)  # kappa_alpha = u_d - alpha2_dot (volts)


@pytest.mark.parametrize("mismatch", ["none", "vendor_gap", "hardware"])
def test_inverse_alpha_inverts_f_alpha(mismatch):
    model = Furuta(mismatch=mismatch).plant
    x = random_states()
    v = torch.randn(x.shape[0], 1)
    u = model.inverse_alpha(x, v, x.new_zeros(x.shape[0], 0))
    assert torch.allclose(model.f_alpha(x, u), v, atol=1e-8)


def test_bem_root_satisfies_equilibrium():
    model = FurutaModel(FurutaParams())
    p = model.p
    x = random_states()
    z = torch.randn(x.shape[0], 1)
    a, u_f = model.bem(x, z)
    assert u_f.shape == (x.shape[0], 0)
    xe = x.clone()
    xe[:, 2], xe[:, 3] = a[:, 0], 0.0
    _, _, D3, _, H2 = model._terms(xe)
    assert torch.allclose(D3 * z[:, 0] + H2, torch.zeros_like(H2), atol=1e-10)
    # theta_dot = 0: the closed form tan(alpha_e) = -l_r z / g
    x0 = torch.zeros(1, 4)
    assert math.isclose(float(model.bem(x0, torch.tensor([[2.0]]))[0]), math.atan(-p.l_r * 2.0 / G), rel_tol=1e-12)


def test_bad_params_and_mismatch_named():
    with pytest.raises(ValueError, match="robot.params.m_p"):
        Furuta(params={"m_p": -1.0})
    with pytest.raises(ValueError, match="unknown key"):
        Furuta(params={"mass": 1.0})
    with pytest.raises(ValueError, match="robot.mismatch='nope'"):
        Furuta(mismatch="nope")
