"""GPPredictor against (7a)-(7b) by hand, GPyTorch's posterior, autograd and finite differences."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gpbal.gp import GPPredictor, TrainedGP
from gpbal.gp.predictor import cholesky_with_jitter

D64 = torch.float64




def make_gp(n: int = 40, d: int = 3, p: int = 2, seed: int = 0) -> TrainedGP:
    """Fixed raw-unit hyper-parameters on inputs of very different scales (exercises the transforms)."""
    g = torch.Generator().manual_seed(seed)
    scale = torch.logspace(-1, 1, d, dtype=D64)
    x = torch.randn(n, d, generator=g, dtype=D64) * scale + 0.5
    y = torch.stack(
        [torch.sin(x @ torch.ones(d, dtype=D64) / scale.sum() * (j + 1)) * (10.0**j) for j in range(p)], -1
    )
    y = y + 0.01 * torch.randn(n, p, generator=g, dtype=D64) + 2.0
    ls = torch.stack([scale * (0.7 + 0.4 * j) for j in range(p)])
    outs = torch.tensor([0.8 * 10.0 ** (2 * j) for j in range(p)], dtype=D64)
    noise = torch.tensor([1e-3 * 10.0 ** (2 * j) for j in range(p)], dtype=D64)
    names = [f"in{i}" for i in range(d)], [f"out{j}" for j in range(p)]
    return TrainedGP.from_hyperparameters(x, y, *names, ls, outs, noise, name="test_gp")


def numpy_posterior(gp: TrainedGP, xq: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray]:
    """(7a)-(7b) in raw units; the zero-mean GP on standardised targets has prior mean y_mean in raw units."""
    params = gp.kernel_params()[gp.output_names[j]]
    ls = np.array([params["lengthscale"][n] for n in gp.input_names])
    sf2, s2 = params["outputscale"], params["noise"]
    x, y = gp.train_x.numpy(), gp.train_y.numpy()[:, j]
    y_mean = gp.y_transform.mean.numpy()[j]

    def k(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        diff = (a[:, None, :] - b[None, :, :]) / ls  # S = diag(1 / l^2)
        return sf2 * np.exp(-0.5 * (diff**2).sum(-1))

    kxx = k(x, x) + s2 * np.eye(len(x))
    ks = k(x, xq)  # N x Q
    mean = y_mean + ks.T @ np.linalg.solve(kxx, y - y_mean)
    var = sf2 - np.einsum("nq,nq->q", ks, np.linalg.solve(kxx, ks))
    return mean, var


def test_posterior_equals_hand_computed_7a_7b() -> None:
    gp = make_gp()
    xq = gp.train_x[:7].numpy() + 0.3 * np.random.default_rng(1).standard_normal((7, 3))
    mean, var = gp.predict(xq)
    for j in range(2):
        m_ref, v_ref = numpy_posterior(gp, xq, j)
        np.testing.assert_allclose(mean[:, j].numpy(), m_ref, rtol=1e-9, atol=1e-12 * np.abs(m_ref).max())
        np.testing.assert_allclose(var[:, j].numpy(), v_ref, rtol=1e-7, atol=1e-12 * params_scale(gp, j))
    _, var_noisy = gp.predict(xq, include_noise=True)
    noise = torch.tensor([gp.kernel_params()[o]["noise"] for o in gp.output_names], dtype=D64)
    torch.testing.assert_close(var_noisy - var, noise.expand_as(var), rtol=1e-10, atol=0)


def params_scale(gp: TrainedGP, j: int) -> float:
    return gp.kernel_params()[gp.output_names[j]]["outputscale"]


def rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(((a - b).abs() / b.abs().clamp_min(1e-300)).max())


@pytest.mark.parametrize("n", [50, 300])
def test_predictor_matches_gpytorch_posterior(n: int) -> None:
    gp = make_gp(n=n, d=5, p=2, seed=n)
    xq = gp.train_x[torch.arange(64) % n] + 0.2 * torch.randn(
        64, 5, dtype=D64, generator=torch.Generator().manual_seed(2)
    )
    for noisy in (False, True):
        mean, var = gp.predictor()(xq, include_noise=noisy)
        mean_ref, var_ref = gp.predict_gpytorch(xq, include_noise=noisy)
        assert rel_err(mean, mean_ref) < 1e-8
        assert rel_err(var, var_ref) < 1e-8


def test_batched_shapes_and_consistency() -> None:
    gp = make_gp()
    pred = gp.predictor()
    xq = torch.randn(4, 6, 3, dtype=D64)
    mean, var, jac = pred.predict_with_jacobian(xq)
    assert mean.shape == (4, 6, 2) and var.shape == (4, 6, 2) and jac.shape == (4, 6, 2, 3)
    flat_mean, flat_var = pred(xq.reshape(-1, 3))
    torch.testing.assert_close(mean.reshape(-1, 2), flat_mean, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(var.reshape(-1, 2), flat_var, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(pred.mean(xq), mean, rtol=1e-12, atol=1e-12)
    m2, j2 = pred.mean_and_jacobian(xq)
    torch.testing.assert_close(j2, jac, rtol=0, atol=0)
    single_mean, _ = pred(xq[0, 0])  # a single d-vector query
    assert single_mean.shape == (2,)
    assert pred.input_names == ["in0", "in1", "in2"] and pred.output_names == ["out0", "out1"]


def test_closed_form_jacobian_equals_autograd() -> None:
    pred = make_gp().predictor()
    xq = torch.randn(5, 3, dtype=D64)
    _, jac = pred.mean_and_jacobian(xq)
    for q in range(5):
        ref = torch.autograd.functional.jacobian(pred.mean, xq[q])  # p x d
        torch.testing.assert_close(jac[q], ref, rtol=1e-10, atol=1e-12)


def test_gradients_match_finite_differences() -> None:
    pred = make_gp(n=15, d=3, p=2).predictor()
    xq = (0.5 + torch.randn(3, 3, dtype=D64)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: pred(x)[0], (xq,))
    assert torch.autograd.gradcheck(lambda x: pred(x)[1], (xq,))
    assert torch.autograd.gradcheck(lambda x: pred.predict_with_jacobian(x)[2], (xq,))


@pytest.mark.parametrize("lowrank", [False, True])
def test_fused_backward_of_mean_jacobian_and_variance_together(lowrank: bool) -> None:
    """The hand-derived backward of gpbal.gp.se_query, with all three outputs feeding one loss, against
    finite differences, for the exact (triangular solve) and the low-rank variance."""
    pred = make_gp(n=15, d=3, p=2).predictor()
    if lowrank:
        pred.use_lowrank_variance(max_rel_error=1e-12)
        assert pred.var_basis is not None
    w = torch.randn(3, 2, 3, dtype=D64)

    def loss(x: torch.Tensor) -> torch.Tensor:
        mean, var, jac = pred.predict_with_jacobian(x)
        return (mean.pow(2) + 3.0 * var).sum(-1) + (w * jac).sum((-1, -2))

    xq = (0.5 + torch.randn(3, 3, dtype=D64)).requires_grad_(True)
    assert torch.autograd.gradcheck(loss, (xq,))


def test_far_from_data_reverts_to_prior() -> None:
    gp = make_gp()
    far = torch.full((1, 3), 1e3, dtype=D64)
    mean, var = gp.predict(far)
    torch.testing.assert_close(mean[0], gp.y_transform.mean, rtol=1e-12, atol=1e-12)
    outs = torch.tensor([gp.kernel_params()[o]["outputscale"] for o in gp.output_names], dtype=D64)
    torch.testing.assert_close(var[0], outs, rtol=1e-12, atol=0)


def test_query_validation() -> None:
    pred = make_gp().predictor()
    with pytest.raises(ValueError, match=r"x 3 \(inputs \['in0', 'in1', 'in2'\]\).*\(5, 4\)"):
        pred(torch.zeros(5, 4, dtype=D64))
    with pytest.raises(ValueError, match="non-finite"):
        make_gp().predict(np.full((2, 3), np.nan))


def test_cholesky_jitter_escalation() -> None:
    singular = torch.ones(2, 4, 4, dtype=D64)
    chol, jitter = cholesky_with_jitter(singular, (1e-10, 1e-6), "gp_x")
    assert jitter == 1e-10 and torch.isfinite(chol).all()
    with pytest.raises(RuntimeError, match=r"gp_x: Cholesky .* jitter up to 0.001"):
        cholesky_with_jitter(-torch.eye(3, dtype=D64), (1e-6, 1e-3), "gp_x")


def test_predictor_is_cached_and_detached() -> None:
    gp = make_gp()
    pred = gp.predictor()
    assert gp.predictor() is pred and isinstance(pred, GPPredictor)
    assert all(not b.requires_grad for b in pred.buffers())


def test_raw_hyperparameters_match_kernel_params() -> None:
    gp = make_gp()
    pred, params = gp.predictor(), gp.kernel_params()
    for j, out in enumerate(gp.output_names):
        ls = torch.tensor([params[out]["lengthscale"][n] for n in gp.input_names], dtype=D64)
        torch.testing.assert_close(pred.raw_lengthscale[j], ls, rtol=1e-12, atol=0)
        assert pred.raw_outputscale[j].item() == pytest.approx(params[out]["outputscale"], rel=1e-12)
        assert pred.raw_noise[j].item() == pytest.approx(params[out]["noise"], rel=1e-12)


def test_score_matches_hand_formulas() -> None:
    gp = make_gp()
    g = torch.Generator().manual_seed(5)
    x_test = gp.train_x[:20] + 0.1 * torch.randn(20, 3, generator=g, dtype=D64)
    y_test = gp.predict(x_test)[0] + torch.randn(20, 2, generator=g, dtype=D64) * torch.tensor([0.05, 5.0])
    score = gp.score(x_test.numpy(), y_test.numpy())
    mean, var = gp.predict(x_test, include_noise=True)
    for j, out in enumerate(gp.output_names):
        e, v, y = (y_test - mean)[:, j].numpy(), var[:, j].numpy(), y_test[:, j].numpy()
        assert score[out]["rmse"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
        assert score[out]["r2"] == pytest.approx(1 - np.sum(e**2) / np.sum((y - y.mean()) ** 2), rel=1e-12)
        assert score[out]["nll"] == pytest.approx(
            np.mean(0.5 * np.log(2 * np.pi * v) + 0.5 * e**2 / v), rel=1e-12
        )
        assert score[out]["coverage_2sigma"] == pytest.approx(np.mean(np.abs(e) <= 2 * np.sqrt(v)))
    with pytest.raises(ValueError, match="y_test shape"):
        gp.score(x_test, y_test[:, :1])


@pytest.mark.parametrize("lowrank", [False, True])
def test_query_without_a_graph_equals_the_differentiable_one(lowrank: bool) -> None:
    """Queries that differentiate nothing take cached factors and no autograd node; the numbers are the same
    as through the fused autograd.Function (mean, Jacobian, variance)."""
    pred = make_gp(n=30, d=3, p=2).predictor()
    if lowrank:
        pred.use_lowrank_variance(max_rel_error=1e-6)
    xq = 0.5 + torch.randn(4, 7, 3, dtype=D64)
    graph = pred.predict_with_jacobian(xq.clone().requires_grad_(True))
    with torch.no_grad():
        plain = pred.predict_with_jacobian(xq)
        mean_only = pred.mean(xq)
    for a, b in zip(graph, plain, strict=True):
        assert not b.requires_grad
        torch.testing.assert_close(a.detach(), b, rtol=1e-12, atol=1e-12)
    # the mean-only query multiplies the kernel block by one column, not 1 + d + r: the BLAS kernel may sum in
    # another order, so equal to rounding, not bit for bit
    torch.testing.assert_close(mean_only, plain[0], rtol=1e-13, atol=1e-14)


def test_large_query_batches_go_in_blocks_with_the_same_numbers(monkeypatch) -> None:
    """A no-graph query larger than the block limit is split into row blocks; the result equals one block."""
    import gpbal.gp.se_query as se_query

    pred = make_gp(n=30, d=3, p=2).predictor()
    pred.use_lowrank_variance(max_rel_error=1e-6)
    xq = 0.5 + torch.randn(50, 3, dtype=D64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        whole = pred.predict_with_jacobian(xq)
        monkeypatch.setattr(se_query, "MAX_BLOCK", 2 * 30 * 7)  # blocks of 7 rows: 8 blocks, the last short
        blocks = pred.predict_with_jacobian(xq)
    # equal to rounding: a 7-row block's matrix products may sum in another order than the 50-row one's (an
    # unseeded draw once gave 1.3e-13 against a 1e-13 tolerance)
    for a, b in zip(whole, blocks, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("lowrank", [False, True])
def test_variance_gradient_is_the_derivative_of_the_variance(lowrank: bool) -> None:
    """The closed-form d var / dx (the MPC's nu term) equals autograd through the fused query."""
    pred = make_gp(n=30, d=3, p=2).predictor()
    if lowrank:
        pred.use_lowrank_variance(max_rel_error=1e-6)
    xq = (0.5 + torch.randn(5, 3, dtype=D64)).requires_grad_(True)
    _, var = pred(xq)
    rows = [torch.autograd.grad(var[:, j].sum(), xq, retain_graph=True)[0] for j in range(2)]
    v, g = pred.variance_and_gradient(xq.detach())
    torch.testing.assert_close(v, var.detach(), rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(g, torch.stack(rows, 1), rtol=1e-9, atol=1e-12)
