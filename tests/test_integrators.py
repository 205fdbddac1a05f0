"""RK4 and Euler converge at their orders (a harmonic oscillator has a closed-form solution)."""

import math

import torch

from gpbal.sim.integrators import euler_step, integrate, rk4_step


def oscillator(s, u):
    return torch.stack([s[:, 1], -4.0 * s[:, 0] + u[:, 0]], dim=1)


def error(step, n):
    s0 = torch.tensor([[1.0, 0.0]])
    s = integrate(oscillator, s0, torch.zeros(1, 1), duration=1.0, substeps=n, step=step)
    return abs(float(s[0, 0]) - math.cos(2.0))


def test_rk4_fourth_order():
    e1, e2 = error(rk4_step, 50), error(rk4_step, 100)
    assert 3.8 < math.log2(e1 / e2) < 4.2


def test_euler_first_order():
    e1, e2 = error(euler_step, 2000), error(euler_step, 4000)
    assert 0.9 < math.log2(e1 / e2) < 1.1
