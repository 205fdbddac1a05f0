"""Constants of the robust auxiliary input r (22), estimated from the GP and its training data.

rho(e, theta) = (c0 + c1 ||e|| + c2 ||e||^2 + ||beta^T Sigma_alpha^{1/2}||) / lambda_min(A_kappa) (Appendix I-A).

Estimators (documented; each is an estimate, not a certificate):

- ``lambda_min(A_kappa)``: ``A_kappa = I + d kappa / d v``; we take ``d mu_alpha / d alpha2_dot`` (closed-form GP
  Jacobian) at every training input and the smallest eigenvalue of ``I + J`` over them.
- ``c2``: the Taylor remainder of kappa in its ``alpha2_dot`` argument is bounded by ``1/2 sup |d^2 mu / d a^2|
  delta^2``; we take half the largest second derivative over the training inputs (central differences of
  the closed-form Jacobian). ``c0 = c1 = 0``: the remainder of a first-order expansion has no constant or
  linear part.
- ``beta``: Lemma 1's ``sqrt(2 ||f||_k^2 + 300 gamma ln^3((N+1)/delta))`` is orders of magnitude too large to
  use as a gain (it would saturate every input); the controller uses the *calibrated* beta, the ``1 - delta``
  quantile of ``|y - mu| / sigma`` over the GP's own training points (leave-nothing-out, so optimistic). The
  theorem's beta is reported separately by :mod:`gpbal.theory.bounds`.
"""

from __future__ import annotations

import torch

from gpbal.control.models import ControlModel, GPControlModel
from gpbal.control.mpc import MPCSettings
from gpbal.control.robust import RobustTerm, lemma2_matrices


def a_kappa_min(model: GPControlModel, z: torch.Tensor) -> float:
    """``min_z lambda_min(I + d mu_alpha / d alpha2_dot)`` over inputs ``z`` (``N x d_z``); n = 1 case and
    diagonal case take the smallest diagonal entry."""
    m, n = model.m, model.n
    col = 2 * m + 2 * n  # first alpha2_dot column of z
    gp = model.gp_alpha
    zz = model.gp_inputs(z, "gp_alpha")
    _, jac = gp.mean_and_jacobian(zz)
    names = gp.input_names
    jcols = [names.index(model.z_names[col + i]) for i in range(n) if model.z_names[col + i] in names]
    if not jcols:
        return 1.0  # gp_alpha ignores alpha2_dot: A_kappa = I
    J = jac[..., jcols]  # N x n x n
    return float(torch.linalg.eigvals(torch.eye(n, dtype=J.dtype) + J).real.min())


def second_derivative_bound(model: GPControlModel, z: torch.Tensor, h: float = 1e-4) -> float:
    """``max |d^2 mu_alpha / d alpha2_dot^2|`` over ``z`` by central differences of the mean."""
    m, n = model.m, model.n
    col = 2 * m + 2 * n
    best = 0.0
    for i in range(n):
        dz = torch.zeros_like(z)
        dz[:, col + i] = h
        k0 = model.kappa(z)[0]
        d2 = (model.kappa(z + dz)[0] - 2 * k0 + model.kappa(z - dz)[0]) / h**2
        best = max(best, float(d2.abs().max()))
    return best


def calibrated_beta(model: GPControlModel, z: torch.Tensor, y: torch.Tensor, delta: float) -> float:
    """``1 - delta`` quantile of the standardised residuals ``|y - mu| / sqrt(var + noise)`` at ``z``."""
    mean, var = model.gp_alpha(model.gp_inputs(z, "gp_alpha"), include_noise=True)
    ratio = ((y - mean).abs() / var.sqrt()).max(dim=-1).values
    return float(torch.quantile(ratio, 1 - delta))


def robust_term_for(model: ControlModel, settings: MPCSettings, cfg, robot, train_x: torch.Tensor,
                    train_y: torch.Tensor) -> RobustTerm:
    """Build r (22) with every constant estimated from gp_alpha's training data.

    Args:
        model: the GP control model; settings: MPC settings (the inverse-dynamics gains);
        cfg: ``controller.robust`` (``delta``, ``xi``); robot: the robot (``n``);
        train_x: ``N x d_alpha`` gp_alpha's raw training inputs (its own columns); train_y: ``N x n`` targets.
    """
    if not isinstance(model, GPControlModel):
        raise ValueError("controller.robust needs a GP model (the oracle has no model error to bound)")
    z_train = train_x.new_zeros(train_x.shape[0], len(model.z_names))
    z_train[:, model.idx_alpha] = train_x
    lam = a_kappa_min(model, z_train)
    if lam <= 0:
        raise ValueError(f"lambda_min(A_kappa) = {lam:.3g} <= 0 on the training data: (21) does not hold")
    c2 = 0.5 * second_derivative_bound(model, z_train)
    beta = calibrated_beta(model, z_train, train_y, cfg.delta)
    _, _, P, _, _ = lemma2_matrices(settings.k_p, settings.k_d, settings.eps, robot.n)
    return RobustTerm(P, robot.n, 0.0, 0.0, c2, beta, lam, cfg.xi, variance=lambda z: model.kappa(z)[1])
