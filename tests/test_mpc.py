"""MPC against known answers: finite-horizon LQ optimum (Riccati), autograd vs finite differences,
linearised propagation vs Monte Carlo, batched vs separate solves."""

from dataclasses import fields, replace

import pytest
import torch

from gpbal.control.linear import double_integrator, solve_dare
from gpbal.control.models import ControlModel, GPControlModel
from gpbal.control.mpc import GPMPC, MPCSettings
from gpbal.control.settings import ExecutionSettings
from gpbal.control.solvers import LBFGS, GaussNewton
from gpbal.gp import TrainedGP

DT = 0.02


class LinearModel(ControlModel):
    """theta2_dot = K z (m = n = 1, z = [theta1, theta2, alpha1, alpha2, alpha2_dot])."""

    m, n, deterministic = 1, 1, True

    def __init__(self):
        self.K = torch.tensor([[0.0, -0.5, -20.0, -0.3, -0.05]])

    def theta_accel(self, z):
        mean = z @ self.K.T
        return mean, mean.new_zeros(*mean.shape, 1)

    def kappa(self, z):
        return z[..., :1] * 0, z[..., :1] * 0


SOLVER_KEYS = {"max_iter", "history", "gtol", "ftol", "trust_radius", "warm_damping", "gradient", "final_gradient"}
EXECUTION_KEYS = {f.name for f in fields(ExecutionSettings)}


def settings(solver="lbfgs", **kw):
    """``MPCSettings`` of the test problems: the solver by name with its keys, the execution keys, the rest."""
    base = dict(horizon=10, q1=(100.0, 1.0), q2=(0.0, 0.0), q_alpha=(1.0, 0.1), r_w=0.5, nu=0.0,
                alpha_d_max=100.0, max_iter=200, gtol=1e-10)
    base.update(kw)
    cls = {"lbfgs": LBFGS, "gauss_newton": GaussNewton}[solver]
    # Gauss-Newton's autograd gradient and final gradient unless a test asks: the tests' long-standing default
    solver_kw = {"gradient": "autograd", "final_gradient": True} if cls is GaussNewton else {}
    solver_kw.update({k: base.pop(k) for k in SOLVER_KEYS & set(base)})
    if cls is LBFGS and solver_kw.pop("gradient", "autograd") != "autograd":
        raise ValueError("L-BFGS takes its gradient by autograd; the linearised gradient is Gauss-Newton's")
    execution = ExecutionSettings(**{k: base.pop(k) for k in EXECUTION_KEYS & set(base)})
    return MPCSettings(**base, solver=cls(**solver_kw), execution=execution)


def with_execution(s, **kw):
    """``s`` with execution settings ``kw`` replaced."""
    return replace(s, execution=replace(s.execution, **kw))


def extended_system(model):
    F, G = double_integrator(1, DT)
    K = model.K[0]
    A = torch.zeros(4, 4)
    A[:2, :2] = F + G @ K[None, :2]
    A[:2, 2:] = G @ K[None, 2:4]
    A[2:, 2:] = F
    Bm = torch.zeros(4, 1)
    Bm[:2, 0] = (G * K[4])[:, 0]
    Bm[2:, 0] = G[:, 0]
    return A, Bm


def test_lq_problem_reaches_riccati_optimum():
    model = LinearModel()
    s = settings()
    mpc = GPMPC(model, s, DT)
    P = mpc.set_terminal(torch.zeros(5))
    A, Bm = extended_system(model)
    Q = torch.diag(torch.tensor([100.0, 1.0, 1.0, 0.1]))
    R = torch.tensor([[0.5]])
    assert torch.allclose(P, solve_dare(A, Bm, Q, R), rtol=1e-6)
    # Finite-horizon Riccati recursion from the terminal weight: the optimal cost is x0' P0 x0.
    Pk = P
    for _ in range(s.horizon + 1):
        K = torch.linalg.solve(R + Bm.T @ Pk @ Bm, Bm.T @ Pk @ A)
        Pk = Q + A.T @ Pk @ (A - Bm @ K)
    x0 = torch.tensor([[0.3, -0.2, 0.05, 0.1]])
    optimum = float(x0 @ Pk @ x0.T)
    plan = mpc.solve(x0[:, :2], x0[:, 2:], x0[:, 2:], torch.zeros(1, s.horizon + 2, 2), torch.zeros(1, 11, 1))
    assert abs(float(plan.result.cost[0]) - optimum) <= 0.01 * optimum
    assert abs(float(plan.result.cost[0]) - optimum) <= 1e-6 * optimum  # in fact to solver precision


def test_batched_solve_equals_separate_solves():
    model = LinearModel()
    mpc = GPMPC(model, settings(max_iter=15), DT)
    mpc.set_terminal(torch.zeros(5))
    g = torch.Generator().manual_seed(0)
    B = 4
    th, al = torch.randn(B, 2, generator=g), 0.1 * torch.randn(B, 2, generator=g)
    ref = torch.randn(B, 12, 2, generator=g)
    dec0 = torch.randn(B, 11, 1, generator=g)
    together = mpc.solve(th, al, al, ref, dec0)
    for b in range(B):
        alone = mpc.solve(th[b : b + 1], al[b : b + 1], al[b : b + 1], ref[b : b + 1], dec0[b : b + 1])
        assert torch.allclose(alone.w[0], together.w[b], rtol=1e-9, atol=1e-12)
        assert int(alone.result.iterations[0]) == int(together.result.iterations[b])


@pytest.fixture(scope="module")
def gp_model():
    torch.set_default_dtype(torch.float64)
    g = torch.Generator().manual_seed(1)
    x = torch.randn(60, 5, generator=g) * torch.tensor([1.0, 1.0, 0.3, 1.0, 3.0])
    y_t = (torch.sin(x[:, 1:2]) - 20 * x[:, 2:3] + 0.2 * x[:, 4:5]) + 0.05 * torch.randn(60, 1, generator=g)
    y_a = (0.5 * x[:, 4:5] + x[:, 2:3]) + 0.05 * torch.randn(60, 1, generator=g)
    names = ["theta", "theta_dot", "alpha", "alpha_dot", "alpha_ddot"]
    gp_t = TrainedGP.from_hyperparameters(x, y_t, names, ["theta_ddot"], [5.0, 1.5, 0.5, 1.5, 4.0], 30.0, 0.01)
    gp_a = TrainedGP.from_hyperparameters(x, y_a, names, ["kappa_alpha"], [5.0, 2.0, 0.5, 2.0, 4.0], 4.0, 0.01)
    return GPControlModel(gp_t.predictor(), gp_a.predictor(), names, 1, 1)


def test_cost_gradient_matches_finite_differences(gp_model):
    s = settings(horizon=6, nu=5.0, covariance=True, alpha_d_max=0.2, alpha_d_weight=100.0)
    mpc = GPMPC(gp_model, s, DT)
    mpc.set_terminal(torch.zeros(5))
    g = torch.Generator().manual_seed(2)
    th, al = 0.3 * torch.randn(2, 2, generator=g), 0.1 * torch.randn(2, 2, generator=g)
    ref = 0.2 * torch.randn(2, 8, 2, generator=g)
    args = (th, al, al + 0.05, ref)
    f = (2 * torch.randn(2, 7, generator=g)).requires_grad_(True)
    (grad,) = torch.autograd.grad(mpc.cost(f, *args).sum(), f)
    h = 1e-6
    fd = torch.zeros_like(f)
    for j in range(f.shape[1]):
        e = torch.zeros_like(f)
        e[:, j] = h
        fd[:, j] = (mpc.cost(f + e, *args) - mpc.cost(f - e, *args)) / (2 * h)
    assert torch.allclose(grad, fd, rtol=1e-5, atol=1e-6)


def test_linearised_propagation_matches_monte_carlo(gp_model):
    """(27): mean and covariance of theta over 3 steps against 20000 sampled GP rollouts."""
    s = settings(horizon=2, covariance=True)
    mpc = GPMPC(gp_model, s, DT * 5)  # longer steps make the covariance visible
    theta0 = torch.tensor([[0.2, 0.5]])
    ad0 = torch.tensor([[0.02, -0.1]])
    dec = torch.tensor([[[0.5], [-0.3], [0.2]]])
    mu, sigma, ad = mpc.rollout(dec, theta0, ad0, with_cov=True)
    S = 20000
    g = torch.Generator().manual_seed(3)
    th = theta0.expand(S, 2).clone()
    for i in range(3):
        z = torch.cat([th, ad[:, i].expand(S, 2), dec[:, i].expand(S, 1)], dim=1)
        mean, cov = gp_model.theta_accel(z)
        acc = mean + cov[..., 0].sqrt() * torch.randn(S, 1, generator=g)
        th = th @ mpc.Fm.T + acc @ mpc.Gm.T
    emp_mean, emp_cov = th.mean(0), torch.cov(th.T)
    assert torch.allclose(emp_mean, mu[0, -1], atol=4 * emp_cov.diagonal().sqrt().max() / S**0.5 + 1e-6)
    assert torch.allclose(emp_cov, sigma[0, -1], rtol=0.08, atol=1e-7)


def test_settings_validation_names_field():
    with pytest.raises(ValueError, match="controller.horizon"):
        MPCSettings(horizon=0)
    with pytest.raises(ValueError, match="controller.terminal"):
        MPCSettings(terminal="lyap")
    with pytest.raises(ValueError, match="q1"):
        GPMPC(LinearModel(), MPCSettings(q1=(1.0, 1.0, 1.0)), DT)


def test_bikebot_error_frame_expresses_errors_along_the_path():
    from gpbal.robots.bikebot import Bikebot

    psi = torch.tensor([0.0, 0.7, -2.0])
    theta_d = torch.stack([torch.zeros(3), torch.zeros(3), 2 * torch.cos(psi), 2 * torch.sin(psi)], dim=1)
    R = Bikebot().error_frame(theta_d)
    along = torch.stack([torch.cos(psi), torch.sin(psi), torch.cos(psi), torch.sin(psi)], dim=1)
    out = (R @ along.unsqueeze(-1)).squeeze(-1)
    assert torch.allclose(out, torch.tensor([[1.0, 0.0, 1.0, 0.0]] * 3), atol=1e-12)
    assert torch.allclose(R @ R.mT, torch.eye(4).expand(3, 4, 4), atol=1e-12)
    from gpbal.robots.furuta import Furuta

    assert Furuta().error_frame(torch.zeros(2, 2)) is None


def test_heading_frame_jacobian_equals_differences_of_the_full_model():
    """The chain-rule Jacobian (closed-form GP part, differenced frame maps) equals central differences of the
    whole world-frame mean, which query the GP 1 + 4m times."""
    from gpbal.control.models import ControlModel, GPControlModel
    from gpbal.gp import TrainedGP
    from gpbal.robots.bikebot import HeadingFrame

    g = torch.Generator().manual_seed(0)
    z_names = ["X", "Y", "X_dot", "Y_dot", "phi", "phi_dot", "phi_ddot", "v_dot"]
    inputs = z_names[2:]
    x = torch.randn(60, 6, generator=g, dtype=torch.float64)
    x[:, 0] += 2.0
    yt = torch.stack([torch.sin(x[:, 1]) + x[:, 2], x[:, 0] * x[:, 3]], 1)
    ya = (x[:, 2:3] - x[:, 4:5]).clone()
    gp_t = TrainedGP.from_hyperparameters(x, yt, inputs, ["a_t", "a_n"], torch.ones(6), torch.ones(2), 1e-3)
    gp_a = TrainedGP.from_hyperparameters(x, ya, inputs, ["kappa"], torch.ones(6), torch.ones(1), 1e-3)
    model = GPControlModel(gp_t.predictor(), gp_a.predictor(), z_names, 2, 1, frame=HeadingFrame())
    z = torch.randn(5, 8, generator=g, dtype=torch.float64)
    z[:, 2] += 2.0
    mean, cov, jac = model.theta_accel_jac(z)
    mean_ref, cov_ref, jac_ref = ControlModel.theta_accel_jac(model, z)
    assert torch.allclose(mean, mean_ref) and torch.allclose(cov, cov_ref)
    assert jac.shape == (5, 2, 4)
    assert torch.allclose(jac, jac_ref, atol=1e-7, rtol=1e-6), (jac - jac_ref).abs().max()


def test_mean_only_model_call_equals_the_full_one():
    """theta_accel_mean (no variance work) returns the same mean as theta_accel, with and without a frame."""
    from gpbal.control.models import GPControlModel
    from gpbal.gp import TrainedGP
    from gpbal.robots.bikebot import HeadingFrame

    g = torch.Generator().manual_seed(1)
    z_names = ["X", "Y", "X_dot", "Y_dot", "phi", "phi_dot", "phi_ddot", "v_dot"]
    x = torch.randn(40, 6, generator=g, dtype=torch.float64)
    yt = torch.stack([x[:, 1] + x[:, 2], x[:, 0] * x[:, 3]], 1)
    gp_t = TrainedGP.from_hyperparameters(x, yt, z_names[2:], ["a", "b"], torch.ones(6), torch.ones(2), 1e-3)
    gp_a = TrainedGP.from_hyperparameters(x, x[:, 2:3], z_names[2:], ["k"], torch.ones(6), torch.ones(1), 1e-3)
    z = torch.randn(3, 8, generator=g, dtype=torch.float64)
    for frame in (None, HeadingFrame()):
        model = GPControlModel(gp_t.predictor(), gp_a.predictor(), z_names, 2, 1, frame=frame)
        torch.testing.assert_close(model.theta_accel_mean(z), model.theta_accel(z)[0])


@pytest.mark.parametrize("alpha_d_max, input_bound", [(100.0, 0.0), (0.01, 0.0), (100.0, 0.5)])
def test_gauss_newton_matrix_is_the_hessian_of_a_linear_quadratic_problem(alpha_d_max, input_bound):
    """With a linear model every cost term is quadratic in the decisions (the soft bounds piecewise so), so
    ``2 J^T W J`` is the exact Hessian of the cost, bounds active or not."""
    torch.set_default_dtype(torch.float64)
    mpc = GPMPC(LinearModel(), settings(alpha_d_max=alpha_d_max, input_bound=input_bound), DT,
                u_low=torch.tensor([-0.8]), u_high=torch.tensor([1.2]))
    mpc.set_terminal(torch.zeros(5))
    g = torch.Generator().manual_seed(0)
    th, al = torch.randn(2, 2, generator=g), 0.1 * torch.randn(2, 2, generator=g)
    ref, x = torch.randn(2, 12, 2, generator=g), torch.randn(2, 11, generator=g)
    Hgn = mpc.gauss_newton_matrix(x, th, al, al, ref)
    if input_bound:  # the bound on u_d = v + kappa is active on some steps (kappa = 0 here: u_d = w)
        assert bool((x.abs() > 0.5).any())
    for b in range(2):
        def cost(v, b=b):
            return mpc.cost(v[None], th[b : b + 1], al[b : b + 1], al[b : b + 1], ref[b : b + 1]).sum()

        torch.testing.assert_close(Hgn[b], torch.autograd.functional.hessian(cost, x[b]), rtol=1e-9, atol=1e-9)


def test_gauss_newton_reaches_riccati_optimum_in_one_step():
    """On the LQ problem the Gauss-Newton step is the Newton step: one iteration lands on the optimum that
    L-BFGS reaches after many."""
    model = LinearModel()
    x0 = torch.tensor([[0.3, -0.2, 0.05, 0.1]])
    out = {}
    for solver in ("gauss_newton", "lbfgs"):
        mpc = GPMPC(model, settings(solver=solver), DT)
        mpc.set_terminal(torch.zeros(5))
        out[solver] = mpc.solve(x0[:, :2], x0[:, 2:], x0[:, 2:], torch.zeros(1, 12, 2), torch.zeros(1, 11, 1)).result
    gn, lb = out["gauss_newton"], out["lbfgs"]
    assert int(gn.iterations[0]) == 1 and bool(gn.converged[0])
    torch.testing.assert_close(gn.cost, lb.cost, rtol=1e-9, atol=0)
    assert gn.evaluations < lb.evaluations


def test_gauss_newton_matrix_matches_the_jacobian_of_the_rollout_on_a_gp(gp_model):
    """On a nonlinear (GP) model the matrix is ``2 J^T W J`` with ``J`` the rollout's Jacobian: compare against
    autograd's Jacobian of the mean-path residuals, including the implied-input bound (active on some steps)."""
    s = settings(horizon=5, covariance=False, alpha_d_max=100.0, input_bound=0.5)
    mpc = GPMPC(gp_model, s, DT, u_low=torch.tensor([-1.0]), u_high=torch.tensor([1.0]))
    mpc.set_terminal(torch.zeros(5))
    g = torch.Generator().manual_seed(4)
    th, ad = 0.3 * torch.randn(1, 2, generator=g), 0.1 * torch.randn(1, 2, generator=g)
    ref, x = 0.2 * torch.randn(1, 7, 2, generator=g), torch.randn(1, 6, generator=g)
    P = mpc.P_terminal
    L = torch.linalg.cholesky(P)

    def residuals(v):
        theta, _, adp = mpc.rollout(v.reshape(1, -1, 1), th, ad, with_cov=False)
        e = theta - ref
        q1 = torch.sqrt(torch.diagonal(mpc.Q1))
        qa = torch.sqrt(torch.diagonal(mpc.Qa))
        z_end = torch.cat([e[0, -1], adp[0, -1]])
        dec = v.reshape(1, -1, 1)
        # alpha(k) = alpha_dk here, so v(k) = w(k) by (17) and z(i) = (theta(i), alpha_d(i), w(i)) throughout
        z = torch.cat([theta[:, :-1], adp[:, :-1], dec], dim=-1)
        u = z[..., 4:5] + gp_model.kappa_mean(z)  # u_d = v + mu_alpha (16)
        excess = (u - 0.5).clamp_min(0.0) + (-0.5 - u).clamp_min(0.0)  # limits +-1 at input_bound 0.5
        return torch.cat([(q1 * e[0, 1:-1]).flatten(), (qa * adp[0, 1:-1]).flatten(), s.r_w**0.5 * v,
                          L.mT @ z_end, s.input_weight**0.5 * excess.flatten()])

    J = torch.autograd.functional.jacobian(residuals, x[0])
    assert int((residuals(x[0])[-6:] > 0).sum()) >= 2
    torch.testing.assert_close(mpc.gauss_newton_matrix(x, th, ad, ad, ref)[0], 2 * J.T @ J, rtol=1e-6, atol=1e-6)


def test_full_mean_jacobian_matches_differences_with_a_heading_frame():
    """``mean_jacobian`` (closed-form GP part, differenced frame maps) equals differences of the whole model in
    every column of z."""
    from gpbal.control.models import ControlModel
    from gpbal.robots.bikebot import HeadingFrame

    g = torch.Generator().manual_seed(5)
    z_names = ["X", "Y", "X_dot", "Y_dot", "phi", "phi_dot", "phi_ddot", "v_dot"]
    x = torch.randn(50, 6, generator=g, dtype=torch.float64)
    x[:, 0] += 2.0
    yt = torch.stack([torch.sin(x[:, 1]) + x[:, 2], x[:, 0] * x[:, 3]], 1)
    gp_t = TrainedGP.from_hyperparameters(x, yt, z_names[2:], ["a_t", "a_n"], torch.ones(6), torch.ones(2), 1e-3)
    gp_a = TrainedGP.from_hyperparameters(x, x[:, 2:3], z_names[2:], ["k"], torch.ones(6), torch.ones(1), 1e-3)
    model = GPControlModel(gp_t.predictor(), gp_a.predictor(), z_names, 2, 1, frame=HeadingFrame())
    z = torch.randn(4, 8, generator=g, dtype=torch.float64)
    z[:, 2] += 2.0
    mean, jac = model.mean_jacobian(z)
    mean_ref, jac_ref = ControlModel.mean_jacobian(model, z)
    torch.testing.assert_close(mean, mean_ref)
    assert jac.shape == (4, 2, 8)
    torch.testing.assert_close(jac, jac_ref, atol=1e-7, rtol=1e-6)


def test_data_bound_penalises_decisions_outside_the_training_range(gp_model):
    """decision_box is the training range of the decision column; the cost adds weight * excess^2 outside the
    box scaled about its centre, and nothing inside."""
    lo, hi = gp_model.decision_box()
    x_dd = gp_model.gp_theta.train_inputs_raw()[:, 4]
    torch.testing.assert_close(lo, x_dd.min().reshape(1))
    torch.testing.assert_close(hi, x_dd.max().reshape(1))
    base = settings(horizon=3, covariance=False, nu=0.0)
    plain = GPMPC(gp_model, base, DT)
    bounded = GPMPC(gp_model, settings(horizon=3, covariance=False, nu=0.0, data_bound=0.5, input_weight=7.0), DT)
    for mpc in (plain, bounded):
        mpc.set_terminal(torch.zeros(5))
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    dec = torch.stack([mid, mid + 0.2 * half, mid + 0.5 * half + 0.3, mid - 0.5 * half - 0.1]).reshape(1, 4)
    th, al, ref = torch.zeros(1, 2), torch.zeros(1, 2), torch.zeros(1, 5, 2)
    diff = bounded.cost(dec, th, al, al, ref) - plain.cost(dec, th, al, al, ref)
    torch.testing.assert_close(diff, torch.tensor([7.0 * (0.3**2 + 0.1**2)]))
    assert GPMPC(LinearModel(), settings(data_bound=1.0), DT).dec_bounds is None  # no data: no bound


def _random_gn_problems(gp_model, B: int, seed: int, **kw):
    """``B`` random H = 5 problems on the GP model: the MPC and ``theta0, alpha0, ref, x0``."""
    mpc = GPMPC(gp_model, settings(horizon=5, covariance=True, nu=5.0, **kw), DT)
    mpc.set_terminal(torch.zeros(5))
    g = torch.Generator().manual_seed(seed)
    th, al = 0.3 * torch.randn(B, 2, generator=g), 0.1 * torch.randn(B, 2, generator=g)
    return mpc, th, al, 0.2 * torch.randn(B, 7, 2, generator=g), torch.randn(B, 6, generator=g)


@pytest.mark.parametrize("compact", [True, False])
def test_gauss_newton_batched_solve_equals_separate_solves(gp_model, compact):
    """Per-problem damping and stopping: a batch of B problems gives the B separate answers, whether the solver
    passes only the rows still in play or always the whole batch (the compiled path)."""
    from gpbal.control.newton import batched_gauss_newton

    mpc, th, al, ref, x0 = _random_gn_problems(gp_model, B := 3, seed=6, alpha_d_max=0.2, alpha_d_weight=100.0)

    def solve(rows):
        fun = lambda x, r: mpc.cost(x, th[rows][r], al[rows][r], al[rows][r], ref[rows][r])  # noqa: E731
        curv = lambda x, r: mpc.gauss_newton_matrix(x, th[rows][r], al[rows][r], al[rows][r], ref[rows][r])  # noqa: E731
        return batched_gauss_newton(fun, curv, x0[rows], max_iter=6, compact=compact)

    together = solve(torch.arange(B))
    for b in range(B):
        alone = solve(torch.tensor([b]))
        torch.testing.assert_close(alone.x[0], together.x[b], rtol=1e-9, atol=1e-12)
        assert int(alone.iterations[0]) == int(together.iterations[b])


@pytest.mark.parametrize("max_iter", [1, 3])
def test_gauss_newton_without_final_gradient_keeps_the_point_and_saves_a_pass(gp_model, max_iter):
    """``final_gradient=False`` returns the same point and cost; only the diagnostic gradient is skipped."""
    from gpbal.control.newton import batched_gauss_newton

    mpc, th, al, ref, x0 = _random_gn_problems(gp_model, B := 4, seed=7)
    fun = lambda x, r: mpc.cost(x, th[r], al[r], al[r], ref[r])  # noqa: E731
    curv = lambda x, r: mpc.gauss_newton_matrix(x, th[r], al[r], al[r], ref[r])  # noqa: E731
    full = batched_gauss_newton(fun, curv, x0, max_iter=max_iter, final_gradient=True)
    quick = batched_gauss_newton(fun, curv, x0, max_iter=max_iter, final_gradient=False)
    torch.testing.assert_close(quick.x, full.x, rtol=0, atol=0)
    torch.testing.assert_close(quick.cost, full.cost, rtol=1e-12, atol=0)
    torch.testing.assert_close(quick.cost, fun(quick.x, torch.arange(B)).detach(), rtol=1e-12, atol=0)
    assert torch.equal(quick.iterations, full.iterations)
    moved_last = torch.isnan(quick.grad_norm)
    assert bool(moved_last.any())
    assert full.evaluations - quick.evaluations == int(moved_last.sum())


def test_nu_term_options_scale_and_sum_the_variance_of_gp_alpha(gp_model):
    """(33)'s nu-term: nu times gp_alpha's variance at z(0) ("step"), divided by its prior variance sigma_f^2 = 4
    ("prior"), or summed over the plan inputs z(0..H) ("sum"); the cost differences equal those known values."""
    H = 4
    g = torch.Generator().manual_seed(5)
    th, al = 0.3 * torch.randn(3, 2, generator=g), 0.1 * torch.randn(3, 2, generator=g)
    ref, dec = 0.2 * torch.randn(3, H + 2, 2, generator=g), 5 * torch.randn(3, H + 1, generator=g)
    costs = {}
    for key, kw in {"off": {"nu": 0.0}, "step": {}, "prior": {"nu_scale": "prior"}, "sum": {"nu_horizon": "sum"},
                    "both": {"nu_scale": "prior", "nu_horizon": "sum"}}.items():
        mpc = GPMPC(gp_model, settings(horizon=H, covariance=False, **{"nu": 3.0, **kw}), DT)
        mpc.set_terminal(torch.zeros(5))
        costs[key] = mpc.cost(dec, th, al, al + 0.05, ref)
        if key == "sum":
            theta, _, ad = mpc.rollout(dec.reshape(3, -1, 1), th, al + 0.05, with_cov=False)
            z = mpc._plan_inputs(dec.reshape(3, -1, 1), theta[:, :-1], ad[:, :-1], th, al, al + 0.05)
            var = gp_model.kappa(z)[1][..., 0]
    step = costs["step"] - costs["off"]
    assert (step > 0).all()
    torch.testing.assert_close(costs["prior"] - costs["off"], step / 4.0)
    torch.testing.assert_close(step, 3.0 * var[:, 0])
    torch.testing.assert_close(costs["sum"] - costs["off"], 3.0 * var.sum(1))
    torch.testing.assert_close(costs["both"] - costs["off"], 3.0 * var.sum(1) / 4.0)
    with pytest.raises(ValueError, match="nu_scale"):
        settings(nu_scale="relative")


def test_heading_frame_closed_form_jacobians_equal_differences():
    """The heading frame's closed-form Jacobians (of the input map and of the world output) against the
    central-difference defaults of InputFrame, away from standstill."""
    from gpbal.robots.base import InputFrame
    from gpbal.robots.bikebot import HeadingFrame

    frame = HeadingFrame()
    g = torch.Generator().manual_seed(3)
    z = torch.randn(4, 3, 8, generator=g, dtype=torch.float64)
    z[..., 2] += 1.5
    mean = torch.randn(4, 3, 2, generator=g, dtype=torch.float64)
    zf, t_z = frame.to_frame_jacobian(z)
    zf_ref, t_ref = InputFrame.to_frame_jacobian(frame, z)
    torch.testing.assert_close(zf, frame.to_frame(z), rtol=0, atol=0)
    torch.testing.assert_close(t_z, t_ref, rtol=1e-7, atol=1e-8)
    out = frame.theta_from_frame_jacobian(z, mean)
    ref = InputFrame.theta_from_frame_jacobian(frame, z, mean)
    for a, b in zip(out, ref, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("columns", [(2, 4, 5, 6, 7), (2, 3, 4, 5, 6, 7), (0, 2, 4), (1, 3, 7)])
def test_heading_frame_inputs_are_the_rotated_columns(columns):
    """HeadingFrame.inputs (the speed alone when the GP leaves the positions out) equals the columns of the
    full rotation to_frame, to rounding."""
    from gpbal.robots.bikebot import HeadingFrame

    frame = HeadingFrame()
    g = torch.Generator().manual_seed(9)
    z = torch.randn(4, 3, 8, generator=g, dtype=torch.float64)
    z[..., 2] += 1.5
    torch.testing.assert_close(frame.inputs(z, columns), frame.to_frame(z)[..., list(columns)], rtol=1e-14,
                               atol=1e-14)


@pytest.mark.parametrize("outputs", [1, 2])
def test_heading_frame_pull_back_equals_the_chain_rule_through_its_jacobians(outputs):
    """HeadingFrame.pull_back (per-pair rotations, no dense frame Jacobian) against InputFrame's chain rule
    through the frame's two closed-form Jacobians; with a mean (theta2_dot) also the world output."""
    from gpbal.robots.base import InputFrame
    from gpbal.robots.bikebot import HeadingFrame

    frame = HeadingFrame()
    g = torch.Generator().manual_seed(5)
    z = torch.randn(4, 3, 8, generator=g, dtype=torch.float64)
    z[..., 2] += 1.5
    jac_f = torch.randn(4, 3, outputs, 8, generator=g, dtype=torch.float64)
    means = [None] + ([torch.randn(4, 3, 2, generator=g, dtype=torch.float64)] if outputs == 2 else [])
    translation_free = jac_f.clone()
    translation_free[..., :2] = 0.0  # GPs that leave the positions out (the configured inputs)
    for mean in means:
        for jac_in, columns in ((jac_f, None), (translation_free, (2, 3, 4, 5, 6, 7))):
            world, jac = frame.pull_back(z, jac_in, mean, columns=columns)
            world_ref, jac_ref = InputFrame.pull_back(frame, z, jac_in, mean)
            torch.testing.assert_close(jac, jac_ref, rtol=1e-12, atol=1e-12)
            if mean is None:
                assert world is None and world_ref is None
            else:
                torch.testing.assert_close(world, world_ref, rtol=1e-12, atol=1e-12)


def _bikebot_like_model():
    from gpbal.robots.bikebot import HeadingFrame

    g = torch.Generator().manual_seed(7)
    z_names = ["X", "Y", "X_dot", "Y_dot", "phi", "phi_dot", "phi_ddot", "v_dot"]
    x = torch.randn(60, 6, generator=g, dtype=torch.float64)
    x[:, 0] += 2.0
    yt = torch.stack([torch.sin(x[:, 2]) + 0.3 * x[:, 4], x[:, 0] * x[:, 3] - x[:, 5]], 1)
    ya = (x[:, 2:3] - 0.5 * x[:, 4:5]).clone()
    gp_t = TrainedGP.from_hyperparameters(x, yt, z_names[2:], ["a_t", "a_n"], torch.ones(6), torch.ones(2), 1e-3)
    gp_a = TrainedGP.from_hyperparameters(x, ya, z_names[2:], ["k"], torch.ones(6), torch.ones(1), 1e-3)
    return GPControlModel(gp_t.predictor(), gp_a.predictor(), z_names, 2, 1, frame=HeadingFrame())


@pytest.mark.parametrize("bounds", [False, True])
def test_linearised_terms_equal_the_cost_and_its_autograd_gradient(bounds):
    """gauss_newton_terms (one linearised pass, no autograd through the horizon) returns the cost without the
    covariance terms and its exact gradient, soft bounds and nu term included, on a two-output GP model in the
    bikebot's heading frame; its matrix is gauss_newton_matrix."""
    from gpbal.robots.bikebot import Bikebot

    robot = Bikebot()
    model = _bikebot_like_model()
    kw = dict(horizon=6, q1=(100.0, 100.0, 10.0, 10.0), q3=(100.0, 100.0, 10.0, 10.0), nu=3.0, covariance=True,
              gradient="linearised", solver="gauss_newton")
    if bounds:
        kw.update(alpha_d_max=0.05, input_bound=0.3, data_bound=0.5)
    mpc = GPMPC(model, settings(**kw), DT, terminal_frame=robot.error_frame, u_low=robot.u_low, u_high=robot.u_high)
    mpc.set_terminal(torch.tensor([0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
    g = torch.Generator().manual_seed(4)
    th = torch.cat([0.1 * torch.randn(3, 2, generator=g), 1.5 + 0.1 * torch.randn(3, 2, generator=g)], 1)
    al = 0.05 * torch.randn(3, 2, generator=g)
    ref = th[:, None] + 0.05 * torch.randn(3, 8, 4, generator=g)
    x = (1.5 * torch.randn(3, 14, generator=g)).requires_grad_(True)
    cost = mpc.cost(x, th, al, al + 0.02, ref)
    (grad,) = torch.autograd.grad(cost.sum(), x)
    with torch.no_grad():
        value, g_lin, H = mpc.gauss_newton_terms(x.detach(), th, al, al + 0.02, ref)
        H_ref = mpc.gauss_newton_matrix(x.detach(), th, al, al + 0.02, ref)
    if bounds:  # the soft bounds are active at this point: they add to the cost
        plain = GPMPC(model, settings(**{**kw, "alpha_d_max": 100.0, "input_bound": 0.0, "data_bound": 0.0}), DT,
                      terminal_frame=robot.error_frame)
        plain.P_terminal = mpc.P_terminal
        assert bool((cost.detach() > plain.cost(x.detach(), th, al, al + 0.02, ref) + 1.0).all())
    torch.testing.assert_close(value, cost.detach(), rtol=1e-10, atol=1e-9)
    torch.testing.assert_close(g_lin, grad, rtol=1e-10, atol=1e-10 * float(grad.abs().max()))
    torch.testing.assert_close(H, H_ref, rtol=0, atol=0)
    full = GPMPC(model, settings(**{**kw, "gradient": "autograd"}), DT, terminal_frame=robot.error_frame,
                 u_low=robot.u_low, u_high=robot.u_high)
    full.P_terminal = mpc.P_terminal
    assert bool((full.cost(x.detach(), th, al, al + 0.02, ref) > cost.detach()).all())  # + tr(Q Sigma) > 0


def test_linearised_gauss_newton_takes_the_autograd_solvers_steps():
    """On an objective without covariance terms (covariance off) the linearised solver is the autograd one with
    fewer passes: the same iterates, costs and damping."""
    model = _bikebot_like_model()
    from gpbal.robots.bikebot import Bikebot

    robot = Bikebot()
    out = {}
    for grad in ("autograd", "linearised"):
        s = settings(horizon=6, q1=(100.0, 100.0, 10.0, 10.0), q3=(100.0, 100.0, 10.0, 10.0), nu=1.0,
                     covariance=False, gradient=grad, solver="gauss_newton", max_iter=4, input_bound=0.5,
                     damping_trials=1)  # one damping per trial call: the autograd solver's evaluation count
        mpc = GPMPC(model, s, DT, terminal_frame=robot.error_frame, u_low=robot.u_low, u_high=robot.u_high)
        mpc.set_terminal(torch.tensor([0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
        g = torch.Generator().manual_seed(5)
        th = torch.cat([0.1 * torch.randn(3, 2, generator=g), 1.5 + 0.1 * torch.randn(3, 2, generator=g)], 1)
        al = 0.05 * torch.randn(3, 2, generator=g)
        ref = th[:, None] + 0.05 * torch.randn(3, 8, 4, generator=g)
        out[grad] = mpc.solve(th, al, al, ref, torch.zeros(3, 7, 2)).result
    a, b = out["autograd"], out["linearised"]
    assert bool((a.iterations > 0).all())
    torch.testing.assert_close(b.x, a.x, rtol=1e-8, atol=1e-9)
    torch.testing.assert_close(b.cost, a.cost, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(b.damping, a.damping)
    assert b.evaluations == a.evaluations and torch.equal(b.iterations, a.iterations)


def test_linearised_solve_runs_in_inference_mode_and_leaves_only_normal_tensors():
    """The linearised Gauss-Newton solve runs in inference mode (no autograd bookkeeping) with the same iterates as
    under no_grad; its plan, the MPC's caches and the GPs' kernel buffers it created are normal tensors, so the same
    objects still serve an autograd cost and in-place writes afterwards."""
    from gpbal.robots.bikebot import Bikebot

    robot = Bikebot()
    model = _bikebot_like_model()
    s = settings(horizon=6, q1=(100.0, 100.0, 10.0, 10.0), q3=(100.0, 100.0, 10.0, 10.0), nu=1.0,
                 gradient="linearised", solver="gauss_newton", max_iter=3, input_bound=0.5, alpha_d_max=0.05)
    mpc = GPMPC(model, s, DT, terminal_frame=robot.error_frame, u_low=robot.u_low, u_high=robot.u_high)
    mpc.set_terminal(torch.tensor([0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert mpc.runs_in_inference_mode
    g = torch.Generator().manual_seed(5)
    th = torch.cat([0.1 * torch.randn(2, 2, generator=g), 1.5 + 0.1 * torch.randn(2, 2, generator=g)], 1)
    al = 0.05 * torch.randn(2, 2, generator=g)
    ref = th[:, None] + 0.05 * torch.randn(2, 8, 4, generator=g)
    modes = []
    query = model.mean_jacobian
    model.mean_jacobian = lambda *a, **k: (modes.append(torch.is_inference_mode_enabled()), query(*a, **k))[1]
    plan = mpc.solve(th, al, al, ref, torch.zeros(2, 7, 2))
    assert modes and all(modes)
    with torch.no_grad():
        ref_plan = mpc._solve(th, al, al, ref, torch.zeros(2, 7, 2), None, None, mpc.execution_plan(2))
    assert torch.equal(plan.result.x, ref_plan.result.x) and plan.result.evaluations == ref_plan.result.evaluations
    r = plan.result
    for t in (plan.w, plan.u_f, plan.alpha_d, plan.theta, r.x, r.cost, r.grad_norm, r.iterations, r.damping):
        assert not t.is_inference()
    cached = [t for v in mpc._cache.values() for t in (v if isinstance(v, tuple) else (v,))]
    buffers = [b for gp in (model.gp_theta, model.gp_alpha) for b in gp._workspace.values()]
    assert cached and buffers and not any(t.is_inference() for t in cached + buffers)
    x = r.x.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(mpc.cost(x, th, al, al, ref).sum(), x)
    assert bool(torch.isfinite(grad).all())
    plan.w.add_(1.0)
    modes.clear()
    mpc.s = with_execution(s, inference_mode=False)  # for tools that count operations with a Python dispatch mode
    mpc.solve(th, al, al, ref, torch.zeros(2, 7, 2))
    assert modes and not any(modes)


@pytest.mark.parametrize("kw, match", [(dict(max_iter=0, solver="gauss_newton"), "solver.max_iter"),
                                       (dict(gradient="linearised", solver="gauss_newton", nu_horizon="sum"),
                                        "nu_horizon"),
                                       (dict(gradient="exact", solver="gauss_newton"), "solver.gradient")])
def test_linearised_gradient_settings_are_validated(kw, match):
    with pytest.raises(ValueError, match=match):
        settings(**kw)


def test_plan_profile_and_lazy_prediction_equal_the_rollout(gp_model):
    """The returned alpha_d comes from (25b) in closed form and theta from a mean rollout on first access; both
    equal the rollout of the solution."""
    mpc = GPMPC(gp_model, settings(horizon=6, solver="gauss_newton", max_iter=2), DT)
    mpc.set_terminal(torch.zeros(5))
    g = torch.Generator().manual_seed(8)
    th, al = 0.3 * torch.randn(3, 2, generator=g), 0.1 * torch.randn(3, 2, generator=g)
    plan = mpc.solve(th, al, al + 0.03, 0.2 * torch.randn(3, 8, 2, generator=g), torch.zeros(3, 7, 1))
    assert plan._theta is None  # not computed until asked
    theta, _, ad = mpc.rollout(torch.cat([plan.w, plan.u_f], -1), th, al + 0.03, with_cov=False)
    torch.testing.assert_close(plan.alpha_d, ad, rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(plan.theta, theta, rtol=0, atol=0)
