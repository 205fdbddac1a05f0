"""Marginal-likelihood fitting: convergence, recovery of a known function, settings validation, jitter."""

from __future__ import annotations

import glob
import math
import os

import pytest
import torch

from gpbal.gp import GPFitSettings, fit_gp

D64 = torch.float64
#: one start, no on/off patterns: the single-start fit these tests are about (the default adds both)
ONE = {"restarts": 1, "mode_starts": False}
QUIET = GPFitSettings(progress_bar=False, **ONE)




def known_function(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 3, generator=g, dtype=D64) * torch.tensor([4.0, 4.0, 40.0], dtype=D64) - 2.0
    f = torch.sin(1.5 * x[:, 0] + x[:, 1]) + 0.03 * x[:, 2]
    return x, (f + 0.05 * torch.randn(n, generator=g, dtype=D64)).reshape(-1, 1)


@pytest.fixture(scope="module")
def fitted():
    x, y = known_function(300, seed=0)
    return fit_gp(x, y, ["a", "b", "c"], ["f"], QUIET, name="gp_known")


def test_marginal_likelihood_rises(fitted) -> None:
    hist = fitted.mll_history
    assert len(hist) >= 2
    assert hist[-1] > hist[0] + 0.5
    assert max(hist) - hist[-1] < 1e-3  # ends at (or next to) the best value seen
    assert fitted.fit_seconds > 0


def test_known_function_is_recovered(fitted) -> None:
    x_test, y_test = known_function(500, seed=1)
    score = fitted.score(x_test, y_test)["f"]
    assert score["r2"] > 0.95, score
    assert 0.85 <= score["coverage_2sigma"] <= 0.99, score
    assert score["rmse"] < 0.1 and score["n"] == 500
    params = fitted.kernel_params()["f"]
    assert params["input_names"] == ["a", "b", "c"]
    # Raw-unit lengthscales: c spans 10x the range of a and b with a 10x weaker slope.
    assert params["lengthscale"]["c"] > 5 * params["lengthscale"]["a"]
    assert 1e-3 < params["noise"] < 1e-2  # true noise variance 2.5e-3


@pytest.mark.parametrize("optimizer", ["adam", "adam+lbfgs"])
def test_other_optimizers_run(optimizer: str) -> None:
    x, y = known_function(80, seed=3)
    gp = fit_gp(
        x,
        y,
        ["a", "b", "c"],
        ["f"],
        GPFitSettings(optimizer=optimizer, max_iter=40, lr=0.1, progress_bar=False, **ONE),
    )
    assert gp.mll_history[-1] > gp.mll_history[0]
    assert gp.settings["optimizer"] == optimizer


def test_multi_output_and_csv_logger(tmp_path) -> None:
    from pytorch_lightning.loggers import CSVLogger

    x, y = known_function(60, seed=4)
    y2 = torch.cat([y, 10 * x[:, :1] ** 2], dim=1)
    logger = CSVLogger(str(tmp_path), name="gp")
    gp = fit_gp(x, y2, ["a", "b", "c"], ["f", "g"], GPFitSettings(lbfgs_max_iter=3, progress_bar=False, **ONE),
                logger=logger, name="gp_theta")  # fmt: skip
    mean, var = gp.predict(x[:5])
    assert mean.shape == (5, 2) and var.shape == (5, 2) and (var > 0).all()
    assert set(gp.kernel_params()) == {"f", "g"}
    metrics = glob.glob(os.path.join(str(tmp_path), "gp", "*", "metrics.csv"))
    assert metrics and "gp_theta/neg_mll" in open(metrics[0]).readline()


@pytest.mark.parametrize(
    "field, value",
    [
        ("optimizer", "sgd"),
        ("max_iter", 0),
        ("max_iter", 2.5),
        ("lr", -1.0),
        ("lbfgs_max_iter", 0),
        ("lbfgs_lr", float("nan")),
        ("patience", True),
        ("min_delta", -1.0),
        ("seed", -3),
        ("init_lengthscale", 0.0),
        ("noise_lower_bound", 0.0),
        ("init_noise", 1e-9),
        ("jitter", ()),
        ("jitter", (1e-4, 1e-6)),
        ("progress_bar", "yes"),
        ("num_threads", 0),
    ],
)
def test_bad_settings_name_the_field(field: str, value) -> None:
    with pytest.raises(ValueError, match=rf"GPFitSettings\.{field}"):
        GPFitSettings(**{field: value})


def test_settings_from_dict() -> None:
    s = GPFitSettings.from_dict({"optimizer": "adam", "jitter": [1e-6, 1e-3]})
    assert s.jitter == (1e-6, 1e-3) and s.to_dict()["jitter"] == [1e-6, 1e-3]
    with pytest.raises(ValueError, match="unknown GPFitSettings field.*'lerning_rate'"):
        GPFitSettings.from_dict({"lerning_rate": 0.1})


def test_bad_data_rejected() -> None:
    x, y = known_function(20, seed=5)
    with pytest.raises(ValueError, match=r"input_names \['a', 'b'\]"):
        fit_gp(x, y, ["a", "b"], ["f"], QUIET)
    with pytest.raises(ValueError, match="distinct"):
        fit_gp(x, y, ["a", "a", "c"], ["f"], QUIET)
    x_bad = x.clone()
    x_bad[3, 1] = float("nan")
    with pytest.raises(ValueError, match="GP inputs x has 1 non-finite"):
        fit_gp(x_bad, y, ["a", "b", "c"], ["f"], QUIET)
    with pytest.raises(ValueError, match="rows"):
        fit_gp(x, y[:10], ["a", "b", "c"], ["f"], QUIET)


def _fail_cholesky(monkeypatch, failures: int | None) -> list[float]:
    """Make the first ``failures`` Cholesky calls (all, if None) report failure; return the jitters seen."""
    real = torch.linalg.cholesky_ex
    seen: list[float] = []
    calls = {"n": 0}

    def fake(a, *args, **kwargs):
        calls["n"] += 1
        seen.append(float(a.diagonal(dim1=-2, dim2=-1).max()))
        chol, info = real(a, *args, **kwargs)
        if failures is None or calls["n"] <= failures:
            info = torch.ones_like(info)
        return chol, info

    monkeypatch.setattr(torch.linalg, "cholesky_ex", fake)
    return seen


def test_cholesky_failure_raises_naming_gp_and_jitter(monkeypatch) -> None:
    x, y = known_function(30, seed=6)
    _fail_cholesky(monkeypatch, failures=None)
    settings = GPFitSettings(jitter=(1e-6, 1e-3), progress_bar=False, **ONE)
    with pytest.raises(RuntimeError, match=r"GP 'gp_alpha': Cholesky .* \[1e-06, 0.001\]"):
        fit_gp(x, y, ["a", "b", "c"], ["f"], settings, name="gp_alpha")


def test_cholesky_failure_escalates_then_succeeds(monkeypatch) -> None:
    x, y = known_function(30, seed=6)
    # GPyTorch tries 1 + cholesky_max_tries (3) factorisations per level: fail the default level only.
    _fail_cholesky(monkeypatch, failures=4)
    gp = fit_gp(x, y, ["a", "b", "c"], ["f"], GPFitSettings(lbfgs_max_iter=2, progress_bar=False, **ONE))
    assert gp.mll_history[-1] > gp.mll_history[0]


def test_divergent_step_is_recovered(monkeypatch) -> None:
    import gpbal.gp.fit as fit_module

    real = fit_module.MLLModule.loss
    calls = {"n": 0}

    def flaky(self):
        calls["n"] += 1
        if calls["n"] == 3:  # inside the first L-BFGS line search
            raise fit_module._Diverged("negative MLL is nan")
        return real(self)

    monkeypatch.setattr(fit_module.MLLModule, "loss", flaky)
    x, y = known_function(40, seed=7)
    with pytest.warns(RuntimeWarning, match="GP 'f': lbfgs step diverged at epoch 0.*restored the best"):
        gp = fit_gp(x, y, ["a", "b", "c"], ["f"], GPFitSettings(lbfgs_max_iter=4, progress_bar=False, **ONE))
    assert all(torch.isfinite(torch.tensor(gp.mll_history)))
    assert gp.mll_history[-1] > gp.mll_history[0]


def test_num_threads_is_restored() -> None:
    x, y = known_function(30, seed=8)
    torch.set_num_threads(2)
    try:
        settings = GPFitSettings(num_threads=1, lbfgs_max_iter=2, progress_bar=False, **ONE)
        fit_gp(x, y, ["a", "b", "c"], ["f"], settings)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)


def test_restarts_keep_the_best_start_and_name_the_mode() -> None:
    """Three starts are screened and recorded; the kept fit is at least as likely as the best screened start
    (it continues that start); an input the target ignores is switched off, the others on."""
    g = torch.Generator().manual_seed(7)
    x = torch.rand(150, 3, generator=g, dtype=D64) * 4.0 - 2.0
    y = (torch.sin(1.5 * x[:, 0] + x[:, 1]) + 0.05 * torch.randn(150, generator=g, dtype=D64)).reshape(-1, 1)
    settings = GPFitSettings(progress_bar=False, restarts=3, restart_epochs=2, mode_starts=False)
    gp = fit_gp(x, y, ["a", "b", "c"], ["f"], settings, name="gp_restarts")
    assert [r["start"] for r in gp.restarts] == [0, 1, 2]
    best_screened = min(r["neg_mll"] for r in gp.restarts)
    assert max(gp.mll_history) >= -best_screened - 1e-9
    assert gp.input_modes()["f"] == {"a": "on", "b": "on", "c": "off"}
    assert len({tuple(r["lengthscale_std"][0]) for r in gp.restarts}) == 3  # distinct starts
    with pytest.raises(ValueError, match="restart_lengthscale_range"):
        GPFitSettings(restart_lengthscale_range=(3.0, 1.0))


def test_a_start_that_cannot_be_factorised_is_recorded_and_skipped(monkeypatch) -> None:
    """A random restart whose kernel fails at every jitter does not end the fit: it is kept in ``restarts`` with
    its error, and the best of the other starts is continued."""
    import gpbal.gp.fit as fit_module

    real = fit_module._fit_module

    def failing_second_start(*args, **kwargs):
        if str(args[6]).endswith("[start 1]"):
            raise RuntimeError("Cholesky of K + sigma^2 I failed with every jitter tried")
        return real(*args, **kwargs)

    monkeypatch.setattr(fit_module, "_fit_module", failing_second_start)
    x, y = known_function(80, seed=4)
    gp = fit_gp(x, y, ["a", "b", "c"], ["f"], GPFitSettings(progress_bar=False, restarts=3, restart_epochs=2,
                                                                   mode_starts=False))
    assert gp.restarts[1]["neg_mll"] is None and "Cholesky" in gp.restarts[1]["error"]
    assert gp.restarts[0]["neg_mll"] is not None and gp.restarts[2]["neg_mll"] is not None


def test_a_step_into_an_unfactorisable_kernel_is_undone(monkeypatch) -> None:
    """A line search that lands where K + sigma^2 I fails at every jitter (the SAAS prior pulling every lengthscale
    long on near-noiseless cart-pole data) is undone like a non-finite step, not the end of the fit."""
    import gpbal.gp.fit as fit_module

    real, calls = fit_module.MLLModule.loss, {"n": 0}

    def flaky(self):
        calls["n"] += 1
        if calls["n"] == 4:
            raise fit_module._CholeskyFailed("GP 'f': Cholesky of K + sigma^2 I failed with every jitter tried")
        return real(self)

    monkeypatch.setattr(fit_module.MLLModule, "loss", flaky)
    x, y = known_function(60, seed=2)
    with pytest.warns(RuntimeWarning, match="Cholesky"):
        gp = fit_gp(x, y, ["a", "b", "c"], ["f"], GPFitSettings(progress_bar=False, lbfgs_max_iter=5, **ONE))
    assert gp.mll_history and all(math.isfinite(v) for v in gp.mll_history)
