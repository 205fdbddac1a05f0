"""The SAAS MAP fit and the on/off restart patterns: the prior's log density in closed form, the objective
GPyTorch optimises, and an input a target ignores ending "off"."""

from __future__ import annotations

import math

import gpytorch
import pytest
import torch
from scipy.stats import halfcauchy

from gpbal.gp import GPFitSettings, TrainedGP, build_model, fit_gp
from gpbal.gp.fit import mode_patterns
from gpbal.gp.priors import add_lengthscale_prior, saas_log_density

D64 = torch.float64


def test_saas_log_density_is_the_half_cauchy_of_the_inverse_squared_lengthscale():
    ls = torch.tensor([0.5, 1.0, 3.0, 37.0], dtype=D64)
    expected = sum(halfcauchy.logpdf(1.0 / v**2, scale=0.1) for v in ls.tolist())
    assert float(saas_log_density(ls, 0.1)) == pytest.approx(expected, rel=1e-12)
    # l = 1: log(2 / (0.1 pi)) - log(101), by hand
    assert float(saas_log_density(torch.ones(1, dtype=D64), 0.1)) == pytest.approx(
        math.log(20 / math.pi) - math.log(101.0), rel=1e-12)


def test_the_fit_objective_is_the_log_posterior_per_datum():
    """GPyTorch's MLL with the prior registered is the data term plus the SAAS log density over N."""
    g = torch.Generator().manual_seed(0)
    x, y = torch.randn(30, 3, generator=g, dtype=D64), torch.randn(30, 1, generator=g, dtype=D64)
    values = []
    for prior in ("none", "saas"):
        model = build_model(x, y)
        add_lengthscale_prior(model, prior, 0.1)
        model.covar_module.base_kernel.lengthscale = torch.tensor([[[0.7, 2.0, 30.0]]], dtype=D64)
        model.train()
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        values.append(float(mll(model(*model.train_inputs), model.train_targets).sum()))
    log_prior = float(saas_log_density(torch.tensor([0.7, 2.0, 30.0], dtype=D64), 0.1))
    assert values[1] - values[0] == pytest.approx(log_prior / 30, rel=1e-10)
    with pytest.raises(ValueError, match="'horseshoe'"):
        add_lengthscale_prior(build_model(x, y), "horseshoe", 0.1)


def _correlated_nuisance(seed: int = 4, n: int = 80) -> tuple[torch.Tensor, torch.Tensor]:
    """y = sin(1.5 a) + 0.5 b + noise; c = a + noise is irrelevant but correlated with a, so the likelihood has
    an optimum that uses it (ML lands there on this draw)."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 3, generator=g, dtype=D64) * 4.0 - 2.0
    x[:, 2] = x[:, 0] + 0.5 * torch.randn(n, generator=g, dtype=D64)
    y = torch.sin(1.5 * x[:, 0]) + 0.5 * x[:, 1] + 0.1 * torch.randn(n, generator=g, dtype=D64)
    return x, y.reshape(-1, 1)


def test_saas_with_mode_starts_switches_an_irrelevant_input_off():
    x, y = _correlated_nuisance()
    ml = fit_gp(x, y, ["a", "b", "c"], ["f"], GPFitSettings(progress_bar=False, restarts=4, mode_starts=False))
    assert ml.input_modes()["f"]["c"] == "on"  # the ML optimum uses the nuisance input
    settings = GPFitSettings(progress_bar=False, prior="saas", mode_starts=True, restart_epochs=2, restarts=1)
    gp = fit_gp(x, y, ["a", "b", "c"], ["f"], settings)
    assert gp.input_modes()["f"] == {"a": "on", "b": "on", "c": "off"}
    assert gp.input_relevance()["f"]["c"]["swing"] < 0.05
    chosen = [r for r in gp.restarts if r.get("chosen")]
    assert len(chosen) == 1 and len(gp.restarts) == 1 + 8  # start 0 and the 2^3 patterns
    assert gp.settings["prior"] == "saas"
    # the MAP fit trades likelihood for the prior: its data term is at most the ML optimum's
    assert gp.log_marginal_likelihood()[0] <= ml.log_marginal_likelihood()[0] + 1e-9
    # the fitted model carries no prior, so its state round-trips as an ML fit's does
    back = TrainedGP.from_state(gp.to_state())
    torch.testing.assert_close(back.predict(x[:5])[0], gp.predict(x[:5])[0])


def test_mode_patterns():
    assert mode_patterns(2, 16) == ["00", "01", "10", "11"]
    assert len(set(mode_patterns(4, 16))) == 16
    six = mode_patterns(6, 16)
    assert len(six) == 14 and six[0] == "000000" and six[-1] == "111111"
    assert mode_patterns(6, 5) == ["000000", "100000", "010000", "001000", "000100"]


def test_prior_settings_are_checked():
    with pytest.raises(ValueError, match="prior must be one of"):
        GPFitSettings(prior="lognormal")
    with pytest.raises(ValueError, match="prior_scale"):
        GPFitSettings(prior_scale=0.0)
    with pytest.raises(ValueError, match="mode_starts"):
        GPFitSettings(mode_starts=1)


def test_screening_on_a_subset_runs_the_starts_there_and_keeps_the_full_data_optimum(monkeypatch):
    """``screen_n``: the 1 + 3 random + 8 pattern starts run on 50 of 200 points; only ``screen_keep`` of them and
    the continuation see all 200, and the fit ends where the full-data screening ends (same mode, same likelihood)."""
    import gpbal.gp.fit as fit_mod

    g = torch.Generator().manual_seed(0)
    x = torch.rand(200, 3, generator=g, dtype=D64) * 4.0 - 2.0
    x[:, 2] = x[:, 0] + 0.5 * torch.randn(200, generator=g, dtype=D64)
    y = (torch.sin(1.5 * x[:, 0]) + 0.5 * x[:, 1] + 0.1 * torch.randn(200, generator=g, dtype=D64)).reshape(-1, 1)
    base = dict(progress_bar=False, restarts=4, mode_starts=True)
    full = fit_gp(x, y, ["a", "b", "c"], ["f"], GPFitSettings(**base))
    sizes: list[int] = []
    inner = fit_mod._fit_module
    monkeypatch.setattr(fit_mod, "_fit_module", lambda xt, *a, **k: sizes.append(xt.shape[0]) or inner(xt, *a, **k))
    gp = fit_gp(x, y, ["a", "b", "c"], ["f"], GPFitSettings(**base, screen_n=50, screen_keep=2))
    assert sizes == [50] * 12 + [200] * 3  # 12 starts on the subset, 2 kept + the continuation on all 200
    assert all(r["screen_n"] == 50 for r in gp.restarts)
    kept = [r for r in gp.restarts if "neg_mll_full" in r]
    assert len(kept) == 2 and [r for r in gp.restarts if r["chosen"]] == [min(kept, key=lambda r: r["neg_mll_full"])]
    assert max(r["neg_mll"] for r in kept) <= min(r["neg_mll"] for r in gp.restarts if r not in kept)
    assert gp.input_modes() == full.input_modes() and gp.input_modes()["f"]["c"] == "off"
    assert gp.log_marginal_likelihood()[0] == pytest.approx(full.log_marginal_likelihood()[0], abs=1e-5)


def test_screen_subset_is_seeded_and_only_below_n():
    from gpbal.gp.fit import screen_subset

    s = GPFitSettings(screen_n=30, seed=3)
    a, b = screen_subset(100, s), screen_subset(100, s)
    assert torch.equal(a, b) and a.numel() == 30 and torch.equal(a, torch.sort(a).values) and len(set(a.tolist())) == 30
    assert not torch.equal(a, screen_subset(100, GPFitSettings(screen_n=30, seed=4)))
    assert screen_subset(30, s) is None and screen_subset(100, GPFitSettings()) is None
    with pytest.raises(ValueError, match="screen_n"):
        GPFitSettings(screen_n=1)
    with pytest.raises(ValueError, match="screen_keep"):
        GPFitSettings(screen_keep=0)
