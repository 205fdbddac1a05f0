"""Per-sample noise levels (``noise_scale``) and the group noise fit, against closed forms: the predictor's
posterior is that of ``K + diag(sigma^2 scale)``, its low-rank variance matches the exact one, the likelihood is
the Gaussian's, the checkpoint state keeps the levels, and the marginal-likelihood factor recovers a known
noise ratio."""

import math

import pytest
import torch

from gpbal.gp.noise_groups import group_noise_scale
from gpbal.gp.trained import TrainedGP
from gpbal.theory.gp_constants import information_gain

LS, SF2 = 0.8, 1.5


def _data(n_a: int = 150, n_b: int = 150, std_a: float = 0.5, std_b: float = 0.05, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n_a + n_b, 1, generator=g, dtype=torch.float64) * 6 - 3
    std = torch.cat([torch.full((n_a,), std_a), torch.full((n_b,), std_b)]).double()
    y = (torch.sin(2 * x[:, 0]) + std * torch.randn(n_a + n_b, generator=g, dtype=torch.float64))[:, None]
    return x, y, torch.arange(n_a + n_b) >= n_a


def _gp(x, y, noise, scale=None):
    return TrainedGP.from_hyperparameters(x, y, ["x"], ["y"], torch.tensor([[LS]]), torch.tensor([SF2]),
                                          torch.tensor([noise]), name="toy", noise_scale=scale)


def _closed_form(x, y, xs, diag):
    k = lambda a, b: SF2 * torch.exp(-0.5 * (a - b.T) ** 2 / LS**2)  # noqa: E731
    A = k(x, x) + torch.diag(diag)
    ks, mu = k(xs, x), y[:, 0].mean()  # the GP is zero-mean on the standardised targets
    return mu + ks @ torch.linalg.solve(A, y[:, 0] - mu), SF2 - (ks * torch.linalg.solve(A, ks.T).T).sum(-1)


def test_the_predictor_is_the_posterior_of_the_per_sample_noise():
    x, y, group = _data()
    scale = torch.where(group, 0.01, 1.0)
    gp = _gp(x, y, 0.25, scale)
    xs = torch.linspace(-3, 3, 41, dtype=torch.float64)[:, None]
    mean, var = gp.predict(xs)
    m_ref, v_ref = _closed_form(x, y, xs, 0.25 * scale)
    torch.testing.assert_close(mean[:, 0], m_ref, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(var[:, 0], v_ref, rtol=1e-7, atol=1e-10)
    _, var_noisy = gp.predict(xs, include_noise=True)  # a query's noise is the base level
    torch.testing.assert_close(var_noisy[:, 0] - var[:, 0], torch.full((41,), 0.25, dtype=torch.float64))
    # the low-rank variance on the whitened kernel agrees with the exact one
    pred = gp.predictor()
    info = pred.use_lowrank_variance(max_rel_error=1e-3)
    _, var_lr = pred(xs)
    assert info["max_rel_error"] <= 1e-3 and torch.allclose(var_lr[:, 0], v_ref, rtol=2e-3, atol=1e-9)


def test_one_level_spelt_out_per_sample_is_the_one_level_gp():
    x, y, _ = _data()
    xs = torch.linspace(-3, 3, 11, dtype=torch.float64)[:, None]
    plain, ones = _gp(x, y, 0.25), _gp(x, y, 0.25, torch.ones(x.shape[0]))
    for a, b in zip(plain.predict(xs), ones.predict(xs), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    assert ones.log_marginal_likelihood() == pytest.approx(plain.log_marginal_likelihood(), rel=1e-9)
    torch.testing.assert_close(information_gain(ones.predictor()), information_gain(plain.predictor()))


def test_likelihood_and_state_keep_the_levels():
    x, y, group = _data()
    scale = torch.where(group, 0.01, 1.0)
    gp = _gp(x, y, 0.25, scale)
    y_t = gp.y_transform(y)[:, 0]  # standardised, as the GP's targets
    cov = SF2 * torch.exp(-0.5 * (x - x.T) ** 2 / LS**2) + torch.diag(0.25 * scale)
    cov = cov / gp.y_transform.std.pow(2)
    ref = torch.distributions.MultivariateNormal(torch.zeros(x.shape[0], dtype=torch.float64), cov).log_prob(y_t)
    assert gp.log_marginal_likelihood()[0] == pytest.approx(float(ref) / x.shape[0], rel=1e-9)
    back = TrainedGP.from_state(gp.to_state())
    torch.testing.assert_close(back.noise_scale, gp.noise_scale)
    torch.testing.assert_close(back.predict(x[:5])[0], gp.predict(x[:5])[0])
    with pytest.raises(ValueError, match="one per sample"):
        gp.predict_gpytorch(x[:5])
    with pytest.raises(ValueError, match="noise_scale must be finite and > 0"):
        _gp(x, y, 0.25, torch.where(group, 0.0, 1.0))


def test_the_group_factor_recovers_a_known_noise_ratio():
    x, y, group = _data(std_a=0.5, std_b=0.05)
    gp = _gp(x, y, 0.25)  # the pool's level, as the first fit's
    scale, info = group_noise_scale(gp, group)
    assert info[0]["noise_std"] == pytest.approx(0.5) and 0.04 < info[0]["group_noise_std"] < 0.065
    assert info[0]["log_lik_gain"] > 0.5  # nats per datum over the one level
    assert (scale[0, ~group] == 1).all() and (scale[0, group] == info[0]["factor"]).all()
    # and the own level brings the mean closer to the function than the one level does
    xs = torch.linspace(-2.5, 2.5, 51, dtype=torch.float64)[:, None]
    err = lambda g: float((g.predict(xs)[0][:, 0] - torch.sin(2 * xs[:, 0])).pow(2).mean().sqrt())  # noqa: E731
    assert err(_gp(x, y, 0.25, scale)) < 0.6 * err(gp)
    with pytest.raises(ValueError, match="both groups present"):
        group_noise_scale(gp, torch.ones(x.shape[0], dtype=torch.bool))
    with pytest.raises(ValueError, match="already has per-sample noise"):
        group_noise_scale(_gp(x, y, 0.25, scale), group)
    assert math.isfinite(info[0]["factor"])
