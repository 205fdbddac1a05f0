"""A fitted GP with its transforms: raw-unit prediction, hyper-parameter report, held-out scores."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gpytorch
import numpy as np
import torch
from torch import Tensor

from gpbal.gp.model import BatchIndependentGP, build_model
from gpbal.gp.predictor import GPPredictor, checked_noise_scale
from gpbal.gp.transforms import Standardizer

__all__ = ["TrainedGP", "as_tensor"]

# Exact Cholesky inference at every size: GPyTorch's default switches to CG/Lanczos above N = 800.
EXACT_SIZE = 10**9


def as_tensor(a: Tensor | np.ndarray, what: str, ndim: int = 2) -> Tensor:
    """Convert to a float64 CPU tensor of ``ndim`` dims with finite entries, or raise naming ``what``."""
    t = torch.as_tensor(a).detach()
    if t.ndim != ndim or not (t.is_floating_point() or t.dtype in (torch.int32, torch.int64)):
        raise ValueError(f"{what} must be a {ndim}-D real array, got shape {tuple(t.shape)} dtype {t.dtype}")
    t = t.to(dtype=torch.float64, device="cpu")
    if not bool(torch.isfinite(t).all()):
        bad = int((~torch.isfinite(t)).sum())
        raise ValueError(f"{what} has {bad} non-finite entries (NaN/inf)")
    return t


@dataclass
class TrainedGP:
    """Model + transforms + the raw training data, as returned by :func:`gpbal.gp.fit.fit_gp`.

    Attributes:
        model: :class:`BatchIndependentGP` in standardised units (eval mode).
        x_transform, y_transform: input and output :class:`Standardizer`.
        train_x: ``N x d`` raw training inputs; train_y: ``N x p`` raw targets.
        input_names, output_names: column names (``d`` and ``p``).
        name: label used in logs and error messages (e.g. ``"gp_alpha"``).
        fit_seconds: wall time of the fit; mll_history: per-epoch marginal log likelihood per datum
            (summed over outputs, standardised units).
        settings: the fit settings as a plain dict.
        restarts: per marginal-likelihood start (``GPFitSettings.restarts > 1``): ``start``, ``neg_mll`` (per
            datum, after the screening epochs) and ``lengthscale_std`` (``p x d``, standardised); empty for one start.
        noise_scale: ``p x N`` factors on the noise variance per training sample when the samples have different
            noise levels (:func:`~gpbal.training.with_hypers_of`; the GPyTorch ``model`` then holds only the
            base level, and every query goes through :meth:`predictor`); None: one level.
    """

    model: BatchIndependentGP
    x_transform: Standardizer
    y_transform: Standardizer
    train_x: Tensor
    train_y: Tensor
    input_names: list[str]
    output_names: list[str]
    name: str = "gp"
    fit_seconds: float = 0.0
    mll_history: list[float] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    restarts: list[dict[str, Any]] = field(default_factory=list)
    noise_scale: Tensor | None = None
    _predictor: GPPredictor | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.model.eval()
        if self.noise_scale is not None:
            self.noise_scale = checked_noise_scale(self.noise_scale, self.train_y.shape[1], self.train_x.shape[0],
                                                   self.name)

    @classmethod
    def from_hyperparameters(
        cls,
        x: Tensor | np.ndarray,
        y: Tensor | np.ndarray,
        input_names: list[str],
        output_names: list[str],
        lengthscale: Tensor | np.ndarray,
        outputscale: Tensor | np.ndarray,
        noise: Tensor | np.ndarray,
        name: str = "gp",
        noise_lower_bound: float = 1e-6,
        noise_scale: Tensor | np.ndarray | None = None,
    ) -> TrainedGP:
        """A GP with given raw-unit hyper-parameters and no training (tests, hand-built models).

        Args:
            x: ``N x d`` raw inputs; y: ``N x p`` raw targets.
            input_names, output_names: column names.
            lengthscale: ``p x d`` (or ``d``, shared) lengthscales in input units.
            outputscale: ``p`` signal variances, noise: ``p`` noise variances, in output units squared.
            name: label for messages.
            noise_lower_bound: standardised noise floor of the likelihood constraint.
            noise_scale: ``p x N`` (or ``N``) factors on ``noise`` per sample; None: one noise level.
        """
        xt, yt = as_tensor(x, "x"), as_tensor(y, "y")
        p, d = yt.shape[1], xt.shape[1]
        if len(input_names) != d or len(output_names) != p:
            raise ValueError(
                f"names {input_names}/{output_names} do not match x {tuple(xt.shape)}, y {tuple(yt.shape)}"
            )
        x_t, y_t = Standardizer.from_data(xt), Standardizer.from_data(yt)
        y_var = y_t.std.pow(2)
        ls = torch.as_tensor(lengthscale, dtype=torch.float64).expand(p, d) / x_t.std
        out_s = torch.as_tensor(outputscale, dtype=torch.float64).expand(p) / y_var
        nz = torch.as_tensor(noise, dtype=torch.float64).expand(p) / y_var
        model = build_model(x_t(xt), y_t(yt), noise_lower_bound=noise_lower_bound)
        model.covar_module.base_kernel.lengthscale = ls.reshape(p, 1, d)
        model.covar_module.outputscale = out_s
        model.likelihood.noise = nz.reshape(p, 1).clamp_min(noise_lower_bound * (1 + 1e-9))
        return cls(model, x_t, y_t, xt, yt, list(input_names), list(output_names), name=name, noise_scale=noise_scale)

    @property
    def noise_lower_bound(self) -> float:
        return float(self.model.likelihood.noise_covar.raw_noise_constraint.lower_bound.reshape(-1)[0])

    # ---------------------------------------------------------------------------------- prediction
    def predictor(self) -> GPPredictor:
        """The cached control-side predictor (built on first use)."""
        if self._predictor is None:
            with torch.inference_mode(False):  # kept for every later query, whichever grad mode asks first
                self._predictor = GPPredictor.from_hyperparameters(
                    self.model.train_inputs[0][0], self.model.train_targets.mT,
                    self.model.lengthscale.detach(), self.model.outputscale.detach(), self.model.noise.detach(),
                    self.x_transform, self.y_transform, self.input_names, self.output_names, name=self.name,
                    noise_scale=self.noise_scale,
                )  # fmt: skip
        return self._predictor

    def predict(self, x: Tensor | np.ndarray, include_noise: bool = False) -> tuple[Tensor, Tensor]:
        """Posterior mean and variance in raw units.

        Args:
            x: ``Q x d`` raw inputs, columns in ``input_names`` order.
            include_noise: add the observation noise to the variance.

        Returns:
            ``(mean, var)``, each ``Q x p``.
        """
        xt = as_tensor(x, f"{self.name} query x")
        with torch.no_grad():
            return self.predictor()(xt, include_noise=include_noise)

    def predict_gpytorch(self, x: Tensor, include_noise: bool = False) -> tuple[Tensor, Tensor]:
        """Reference posterior through GPyTorch's own prediction path (slow; for tests and benchmarks).

        Args:
            x: ``Q x d`` raw inputs.
            include_noise: return ``likelihood(model(x))`` instead of ``model(x)``.

        Returns:
            ``(mean, var)``, each ``Q x p`` raw units.
        """
        if self.noise_scale is not None:
            raise ValueError(f"{self.name}: the GPyTorch model holds one noise level, this GP has one per sample "
                             "(noise_scale); query it through predict() / predictor()")
        z = self.x_transform(as_tensor(x, f"{self.name} query x"))
        p = len(self.output_names)
        with torch.no_grad(), gpytorch.settings.max_cholesky_size(EXACT_SIZE):
            dist = self.model(z.expand(p, *z.shape))
            if include_noise:
                dist = self.model.likelihood(dist)
            mean, var = dist.mean.mT, dist.variance.mT
        return self.y_transform.inverse(mean), var * self.y_transform.std.pow(2)

    # ---------------------------------------------------------------------------------- reporting
    def kernel_params(self) -> dict[str, dict[str, Any]]:
        """Hyper-parameters per output in raw units.

        Returns:
            ``{output_name: {"input_names": [...], "lengthscale": {input_name: l}, "outputscale": s_f^2,
            "noise": s^2}}``; lengthscales in the input's units, variances in the output's units squared.
        """
        ls = (self.model.lengthscale * self.x_transform.std).detach()
        y_var = self.y_transform.std.pow(2)
        out_s, noise = (self.model.outputscale * y_var).detach(), (self.model.noise * y_var).detach()
        return {
            name: {
                "input_names": list(self.input_names),
                "lengthscale": {inp: float(ls[j, i]) for i, inp in enumerate(self.input_names)},
                "outputscale": float(out_s[j]),
                "noise": float(noise[j]),
            }
            for j, name in enumerate(self.output_names)
        }

    def score(self, x_test: Tensor | np.ndarray, y_test: Tensor | np.ndarray) -> dict[str, dict[str, float]]:
        """Held-out accuracy per output.

        Args:
            x_test: ``Q x d`` raw inputs; y_test: ``Q x p`` raw targets.

        Returns:
            ``{output_name: {"rmse", "r2", "nll", "coverage_2sigma", "n"}}``; ``nll`` is the mean Gaussian
            negative log predictive density with noise, ``coverage_2sigma`` the fraction of targets within
            two predictive standard deviations (noise included).
        """
        yt = as_tensor(y_test, f"{self.name} y_test")
        if yt.shape[1] != len(self.output_names) or yt.shape[0] != torch.as_tensor(x_test).shape[0]:
            raise ValueError(
                f"{self.name}: y_test shape {tuple(yt.shape)} does not match x_test rows "
                f"{torch.as_tensor(x_test).shape[0]} x {len(self.output_names)} outputs"
            )
        mean, var = self.predict(x_test, include_noise=True)
        err = yt - mean
        sse = err.pow(2).sum(0)
        sst = (yt - yt.mean(0)).pow(2).sum(0)
        nll = 0.5 * (torch.log(2 * math.pi * var) + err.pow(2) / var)
        cover = (err.abs() <= 2.0 * var.sqrt()).double()
        return {
            name: {
                "rmse": float(torch.sqrt(sse[j] / yt.shape[0])),
                "r2": float(1.0 - sse[j] / sst[j]) if sst[j] > 0 else float("nan"),
                "nll": float(nll[:, j].mean()),
                "coverage_2sigma": float(cover[:, j].mean()),
                "n": int(yt.shape[0]),
            }
            for j, name in enumerate(self.output_names)
        }

    # ---------------------------------------------------------------------------------- persistence
    def to_state(self) -> dict[str, Any]:
        """Tensors and plain containers only, so ``torch.load(weights_only=True)`` can read it back."""
        return {
            "name": self.name,
            "input_names": list(self.input_names),
            "output_names": list(self.output_names),
            "train_x": self.train_x.detach().clone(),
            "train_y": self.train_y.detach().clone(),
            "x_transform": {k: v.clone() for k, v in self.x_transform.state_dict().items()},
            "y_transform": {k: v.clone() for k, v in self.y_transform.state_dict().items()},
            "model": {k: v.detach().clone() for k, v in self.model.state_dict().items()},
            "noise_lower_bound": self.noise_lower_bound,
            "fit_seconds": float(self.fit_seconds),
            "mll_history": [float(v) for v in self.mll_history],
            "settings": dict(self.settings),
            "restarts": [dict(r) for r in self.restarts],
            **({} if self.noise_scale is None else {"noise_scale": self.noise_scale.detach().clone()}),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> TrainedGP:
        """Rebuild from :meth:`to_state` output (raises ``KeyError``/``RuntimeError`` on a bad state)."""
        train_x, train_y = state["train_x"].to(torch.float64), state["train_y"].to(torch.float64)
        x_t, y_t = Standardizer(train_x.shape[1]), Standardizer(train_y.shape[1])
        x_t.load_state_dict(state["x_transform"])
        y_t.load_state_dict(state["y_transform"])
        model = build_model(x_t(train_x), y_t(train_y), noise_lower_bound=float(state["noise_lower_bound"]))
        model.load_state_dict(state["model"], strict=True)
        return cls(
            model=model, x_transform=x_t, y_transform=y_t, train_x=train_x, train_y=train_y,
            input_names=list(state["input_names"]), output_names=list(state["output_names"]),
            name=str(state["name"]), fit_seconds=float(state["fit_seconds"]),
            mll_history=list(state["mll_history"]), settings=dict(state["settings"]),
            restarts=list(state.get("restarts", [])), noise_scale=state.get("noise_scale"),
        )  # fmt: skip

    def input_relevance(self) -> dict[str, dict[str, dict[str, float]]]:
        """How much each input moves each output's kernel across the training data.

        Returns:
            ``{output: {input: {"ratio", "swing"}}}``: ``ratio`` is the standardised lengthscale over the input's
            range in the standardised training data (``max - min``); ``swing`` the prior standard deviation of
            ``f(z + r e_i) - f(z)`` across that range ``r``, ``sigma_f sqrt(2 (1 - exp(-r^2 / (2 l^2))))``, in
            standard deviations of the output's data. A lengthscale long against the range still carries a
            slope of ``sigma_f r / l`` when the signal variance is large: Furuta gp_theta's theta_dot at
            ``l = 37`` (ratio 9.8) swings 0.24 standard deviations, an input that is on.
        """
        z = self.x_transform(self.train_x)
        rng = (z.max(0).values - z.min(0).values).clamp_min(1e-12)
        ls = self.model.lengthscale.detach()
        sf = self.model.outputscale.detach().sqrt()
        swing = sf[:, None] * torch.sqrt(2.0 * -torch.expm1(-(rng / ls).pow(2) / 2))
        return {out: {inp: {"ratio": float(ls[j, i] / rng[i]), "swing": float(swing[j, i])}
                      for i, inp in enumerate(self.input_names)} for j, out in enumerate(self.output_names)}

    def input_modes(self, off_below: float = 0.1) -> dict[str, dict[str, str]]:
        """Which inputs each output's kernel uses: ``{output: {input: "on" | "off"}}``.

        An input is "off" when its :meth:`input_relevance` swing is below ``off_below`` (10 % of the output's
        standard deviation across the input's whole data range): the GP is then nearly constant in it. A fixed
        cut-off on the lengthscale ignores both the input's range and the signal variance (the former rule,
        standardised lengthscale > 20, called Furuta gp_theta's theta_dot / alpha_dot at 37 / 26 "off" while
        they swing 0.24 / 0.35 output standard deviations, ratio 9.8 / 6.7; the better-likelihood mode has them
        at 0.035 / 0.008; an input a synthetic target ignores ends at 0.06). The marginal likelihood of noisy
        Furuta data has optima that differ exactly in which inputs are on, so this names the mode a fit landed in.
        """
        rel = self.input_relevance()
        return {out: {inp: "off" if v["swing"] < off_below else "on" for inp, v in per.items()}
                for out, per in rel.items()}

    def log_marginal_likelihood(self) -> list[float]:
        """Exact log marginal likelihood per datum of each output's GP on its training data (standardised units,
        no prior): the data term a MAP fit traded against its prior. With ``noise_scale``, of ``K + diag(noise)``
        through the predictor's factor."""
        if self.noise_scale is not None:
            pred = self.predictor()
            y = self.model.train_targets.reshape(pred.num_outputs, -1)
            n = y.shape[-1]
            logdet = 2.0 * torch.log(torch.diagonal(pred.chol, dim1=-2, dim2=-1)).sum(-1)
            value = -0.5 * ((y * pred.alpha).sum(-1) + logdet + n * math.log(2 * math.pi)) / n
            return [float(v) for v in value.reshape(-1)]
        model = self.model
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        model.train()
        try:
            with torch.no_grad(), gpytorch.settings.max_cholesky_size(EXACT_SIZE):
                value = mll(model(*model.train_inputs), model.train_targets)
        finally:
            model.eval()
        return [float(v) for v in value.reshape(-1)]
