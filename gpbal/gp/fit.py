"""Hyper-parameters by maximising the exact marginal log likelihood, trained through Lightning.

Full batch: the "dataset" is one dummy item, so one epoch is one optimiser step on all N points and
Lightning contributes the loop, progress bar and logger. Manual optimisation lets one Trainer run Adam
and then L-BFGS (``optimizer="adam+lbfgs"``) and stop each phase on a plateau of the loss.

Each evaluation of the loss factorises ``K + sigma^2 I``; if that fails we retry with escalating
``gpytorch.settings.cholesky_jitter`` (the level is kept once raised) and raise a ``RuntimeError``
naming the GP and the jitters if the last one fails too. A step that makes the kernel or the loss
non-finite (an L-BFGS line search overshooting into overflow, seen on noisy data) is undone: the best
parameters are restored, the optimiser's history dropped and its step halved, with a RuntimeWarning.
The parameters with the best loss seen are kept at the end, so a bad last step never reaches a
checkpoint.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from typing import Any

import gpytorch
import numpy as np
import pytorch_lightning as pl
import torch
from linear_operator.utils.errors import NanError, NotPSDError
from torch import Tensor
from torch.utils.data import DataLoader, TensorDataset

from gpbal.gp.model import build_model
from gpbal.gp.priors import add_lengthscale_prior, strip_priors
from gpbal.gp.settings import GPFitSettings
from gpbal.gp.trained import EXACT_SIZE, TrainedGP, as_tensor
from gpbal.gp.transforms import Standardizer

__all__ = ["GPFitSettings", "MLLModule", "fit_gp", "mode_patterns", "screen_subset"]


class _Diverged(RuntimeError):
    """The loss or kernel became non-finite at the current hyper-parameters."""


class _CholeskyFailed(RuntimeError):
    """``K + sigma^2 I`` could not be factorised at any jitter."""


class MLLModule(pl.LightningModule):
    """Negative exact marginal log likelihood (per datum, summed over outputs) as a Lightning loss; with a prior
    registered on the model (``GPFitSettings.prior``) GPyTorch adds its log density: the negative log posterior."""

    def __init__(self, model: gpytorch.models.ExactGP, settings: GPFitSettings, name: str) -> None:
        super().__init__()
        self.automatic_optimization = False
        self.model, self.settings, self.name = model, settings, name
        self.mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        self.phases = ["adam", "lbfgs"] if settings.optimizer == "adam+lbfgs" else [settings.optimizer]
        self.phase_epochs = {"adam": settings.max_iter, "lbfgs": settings.lbfgs_max_iter}
        self.phase_index, self.phase_start, self.stale = 0, 0, 0
        self.jitter_level = 0  # index into (default, *settings.jitter)
        self.history: list[float] = []
        self.best_loss, self.best_state = float("inf"), None
        self.divergences = 0
        self.evals_ok = 0  # loss evaluations that factorised (a failed step is undone only after one)

    def configure_optimizers(self) -> list[torch.optim.Optimizer]:
        params = list(self.model.parameters())
        return [
            torch.optim.Adam(params, lr=self.settings.lr),
            torch.optim.LBFGS(
                params, lr=self.settings.lbfgs_lr, max_iter=self.settings.lbfgs_inner_iter,
                history_size=50, line_search_fn="strong_wolfe",
            ),
        ]  # fmt: skip

    def loss(self) -> Tensor:
        """Negative MLL at the current hyper-parameters, escalating the Cholesky jitter on failure."""
        levels = (None, *self.settings.jitter)
        last_err: Exception | None = None
        for level in range(self.jitter_level, len(levels)):
            try:
                with (
                    gpytorch.settings.max_cholesky_size(EXACT_SIZE),
                    gpytorch.settings.cholesky_jitter(double_value=levels[level]),
                ):
                    out = self.model(*self.model.train_inputs)
                    value = -self.mll(out, self.model.train_targets).sum()
            except NanError as err:  # NaN hyper-parameters: more jitter cannot help
                raise _Diverged(str(err)) from err
            except NotPSDError as err:
                last_err = err
                continue
            if not torch.isfinite(value):
                raise _Diverged(f"negative MLL is {float(value)}")
            self.jitter_level = level
            self.evals_ok += 1
            return value
        raise _CholeskyFailed(
            f"GP '{self.name}': Cholesky of K + sigma^2 I failed with every jitter tried "
            f"(default, then {list(self.settings.jitter)}, each x10 x100 by GPyTorch): {last_err}"
        )

    def training_step(self, batch: Any, batch_idx: int) -> Tensor | None:
        opt = self.optimizers()[0 if self.phases[self.phase_index] == "adam" else 1]
        snapshot = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        evals_before = self.evals_ok

        def closure() -> Tensor:
            opt.zero_grad()
            value = self.loss()
            self.manual_backward(value)
            return value

        try:
            # Both optimisers return the loss at the pre-step parameters, i.e. at `snapshot`.
            value = float(opt.step(closure=closure).detach())
        except _Diverged as err:
            self._recover(opt, snapshot, str(err))
            return None
        except _CholeskyFailed as err:
            # a step (often the SAAS prior pulling every lengthscale long) made the kernel numerically rank-deficient:
            # undone like a non-finite step once a factorisable point is known; at the start it is an error
            if self.best_state is None and self.evals_ok == evals_before:  # the step's own start failed
                raise
            self._recover(opt, snapshot, str(err))
            return None
        self.history.append(-value)
        self.log(f"{self.name}/neg_mll", value, prog_bar=True, on_step=False, on_epoch=True)
        self.stale = 0 if value < self.best_loss - self.settings.min_delta else self.stale + 1
        if value < self.best_loss:
            self.best_loss, self.best_state = value, snapshot
        self._maybe_next_phase()
        return torch.tensor(value)

    def _recover(self, opt: Any, snapshot: dict[str, Tensor], why: str) -> None:
        """A step left the finite region (a line search overshooting into overflow, typically): go back
        to the best parameters, forget the optimiser's history, halve its step and carry on; after
        three such events the phase ends."""
        self.divergences += 1
        self.model.load_state_dict(self.best_state if self.best_state is not None else snapshot)
        inner = getattr(opt, "optimizer", opt)
        inner.state.clear()
        for group in inner.param_groups:
            group["lr"] *= 0.5
        phase = self.phases[self.phase_index]
        warnings.warn(
            f"GP '{self.name}': {phase} step diverged at epoch {len(self.history)} ({why[:120]}); "
            "restored the best parameters and halved the step",
            RuntimeWarning,
            stacklevel=2,
        )
        if self.divergences % 3 == 0:
            self.stale = self.settings.patience  # end this phase
        self._maybe_next_phase()

    def finish(self) -> None:
        """Keep the final parameters if they beat the best pre-step ones (the last step is never scored)."""
        try:
            with torch.no_grad():
                final = float(self.loss())
        except _Diverged:
            final = float("inf")
        if final < self.best_loss:
            self.best_loss = final
            self.best_state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
            self.history.append(-final)

    def _maybe_next_phase(self) -> None:
        phase = self.phases[self.phase_index]
        done = len(self.history) - self.phase_start
        if self.stale >= self.settings.patience or done >= self.phase_epochs[phase]:
            if self.phase_index + 1 < len(self.phases):
                self.phase_index, self.phase_start, self.stale = self.phase_index + 1, len(self.history), 0
            else:
                self.trainer.should_stop = True


def fit_gp(
    x: Tensor | np.ndarray,
    y: Tensor | np.ndarray,
    input_names: list[str],
    output_names: list[str],
    settings: GPFitSettings | None = None,
    logger: Any = None,
    name: str | None = None,
) -> TrainedGP:
    """Fit ``p`` independent SE-kernel GPs (one per column of ``y``) by exact marginal likelihood.

    Args:
        x: ``N x d`` raw inputs, columns named by ``input_names``.
        y: ``N x p`` raw targets (a 1-D ``N`` array is taken as ``p = 1``), named by ``output_names``.
        input_names, output_names: column names, lengths ``d`` and ``p``.
        settings: :class:`GPFitSettings` (defaults if None).
        logger: a Lightning logger (or list of them); None/False logs nothing.
        name: label for logs and errors (default: the output names joined by ``+``).

    Returns:
        The :class:`TrainedGP` (eval mode) with the best hyper-parameters seen, ``fit_seconds`` and
        ``mll_history`` (per-epoch MLL per datum, summed over outputs).

    Raises:
        ValueError: on inconsistent shapes/names or non-finite data.
        RuntimeError: if the Cholesky fails at every jitter level, or no finite likelihood was reached.
    """
    settings = GPFitSettings() if settings is None else settings
    if not isinstance(settings, GPFitSettings):
        raise TypeError(f"settings must be a GPFitSettings, got {type(settings).__name__}")
    if torch.as_tensor(y).ndim == 1:
        y = torch.as_tensor(y).reshape(-1, 1)
    xt, yt = as_tensor(x, "GP inputs x"), as_tensor(y, "GP targets y")
    if xt.shape[0] != yt.shape[0] or xt.shape[0] < 2:
        raise ValueError(f"x has {xt.shape[0]} rows and y {yt.shape[0]}: need the same number, at least 2")
    if len(input_names) != xt.shape[1] or len(output_names) != yt.shape[1]:
        raise ValueError(
            f"input_names {list(input_names)} / output_names {list(output_names)} do not match "
            f"x columns {xt.shape[1]} / y columns {yt.shape[1]}"
        )
    for what, names in (("input_names", input_names), ("output_names", output_names)):
        if len(set(names)) != len(names) or not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"{what} must be distinct non-empty strings, got {list(names)}")
    name = name or "+".join(output_names)
    start = time.perf_counter()
    x_t, y_t = Standardizer.from_data(xt), Standardizer.from_data(yt)
    threads = torch.get_num_threads()
    if settings.num_threads is not None:
        torch.set_num_threads(settings.num_threads)
    try:
        many = settings.restarts > 1 or settings.mode_starts
        starts = _screen_starts(xt, yt, x_t, y_t, settings, logger, name) if many else []
        best = _best_start(starts, xt, yt, x_t, y_t, settings, logger, name) if starts else None
        module = _fit_module(xt, yt, x_t, y_t, settings, logger, name, state=best and best.pop("_state"))
    finally:
        torch.set_num_threads(threads)
    for s in starts:
        s.pop("_state", None)
        if best is not None:
            s["chosen"] = s is best
    # the fitted model carries no prior: its state is an ML fit's, the settings name the prior it was fitted under
    model = build_model(x_t(xt), y_t(yt), noise_lower_bound=settings.noise_lower_bound)
    model.load_state_dict(strip_priors(module.best_state))
    model.eval()
    return TrainedGP(
        model=model, x_transform=x_t, y_transform=y_t, train_x=xt, train_y=yt,
        input_names=list(input_names), output_names=list(output_names), name=name,
        fit_seconds=time.perf_counter() - start, mll_history=list(module.history),
        settings=settings.to_dict(), restarts=starts,
    )  # fmt: skip


def screen_subset(n: int, settings: GPFitSettings) -> Tensor | None:
    """Indices (sorted) of the seeded random subset the starts are screened on, or None for the full data
    (``screen_n`` unset or ``n <= screen_n``). Seeded by ``settings.seed``, so a fit is reproducible."""
    if settings.screen_n is None or n <= settings.screen_n:
        return None
    gen = torch.Generator().manual_seed(settings.seed + 7919)  # not the restarts' stream: same starts either way
    return torch.sort(torch.randperm(n, generator=gen)[: settings.screen_n]).values


def _best_start(starts: list[dict], xt: Tensor, yt: Tensor, x_t: Standardizer, y_t: Standardizer,
                settings: GPFitSettings, logger: Any, name: str) -> dict:
    """The start to continue to convergence. Screened on the full data: the best screened one. Screened on a
    subset: the ``screen_keep`` best run ``restart_epochs`` more L-BFGS epochs on the full data (``neg_mll_full``),
    and the best of those."""
    ok = sorted((s for s in starts if s["_state"] is not None), key=lambda s: s["neg_mll"])
    if screen_subset(xt.shape[0], settings) is None:
        return ok[0]
    short = dataclasses.replace(settings, optimizer="lbfgs", lbfgs_max_iter=settings.restart_epochs)
    kept = ok[: settings.screen_keep]
    for s in kept:
        module = _fit_module(xt, yt, x_t, y_t, short, logger, f"{name}[start {s['start']}, full]", state=s["_state"])
        s["neg_mll_full"], s["_state"] = float(module.best_loss), module.best_state
    for s in ok[settings.screen_keep:]:
        s["_state"] = None
    return min(kept, key=lambda s: s["neg_mll_full"])


def _screen_starts(xt: Tensor, yt: Tensor, x_t: Standardizer, y_t: Standardizer, settings: GPFitSettings,
                   logger: Any, name: str) -> list[dict]:
    """Run every start for ``restart_epochs`` L-BFGS epochs; per start its marginal likelihood, lengthscales and
    final state (``_state``, for the continuation of the best).

    With ``settings.screen_n`` below N the starts run on that seeded subset (in the full data's standardised
    units, so a state carries over to the full data) and each records ``screen_n``; its ``neg_mll`` is the
    subset's. A random start whose kernel cannot be factorised at any jitter (seen once in 96 fits at N = 1600)
    is recorded with its error and ``neg_mll = None`` and skipped; start 0, the default initialisation, must
    succeed."""
    short = dataclasses.replace(settings, optimizer="lbfgs", lbfgs_max_iter=settings.restart_epochs)
    subset = screen_subset(xt.shape[0], settings)
    sub = {} if subset is None else {"screen_n": int(subset.numel())}
    if subset is not None:
        xt, yt = xt[subset], yt[subset]
    gen = torch.Generator().manual_seed(settings.seed)
    lo, hi = (math.log(v) for v in settings.restart_lengthscale_range)
    p, d = yt.shape[1], xt.shape[1]
    inits: list[tuple[str | None, Tensor | None]] = [(None, None)]
    inits += [(None, torch.exp(lo + (hi - lo) * torch.rand(p, 1, d, generator=gen, dtype=xt.dtype)))
              for _ in range(settings.restarts - 1)]
    if settings.mode_starts:
        on = 1.0 if settings.init_lengthscale is None else settings.init_lengthscale
        for pattern in mode_patterns(d, settings.max_mode_starts):
            ls = torch.tensor([on if c == "1" else settings.off_lengthscale for c in pattern], dtype=xt.dtype)
            inits.append((pattern, ls.expand(p, 1, d).clone()))
    out = []
    for r, (pattern, init) in enumerate(inits):
        try:
            module = _fit_module(xt, yt, x_t, y_t, short, logger, f"{name}[start {r}]", lengthscale=init)
        except RuntimeError as err:
            if r == 0:
                raise
            out.append({"start": r, "neg_mll": None, "error": str(err)[:200],
                        "lengthscale_std": init.reshape(p, d).tolist(), "_state": None, **sub})
            continue
        ls = module.model.lengthscale.detach()  # the last parameters the short run reached
        out.append({"start": r, "neg_mll": float(module.best_loss), "lengthscale_std": ls.tolist(),
                    "_state": module.best_state, **({"pattern": pattern} if pattern else {}), **sub})
    return out


def mode_patterns(d: int, cap: int) -> list[str]:
    """On/off start patterns over ``d`` inputs (``"1"`` on, ``"0"`` off, input order), at most ``cap``.

    All ``2^d`` when they fit under ``cap``; else all-off, each input alone on, each alone off, all-on (the
    all-on pattern is also start 0's). The order puts the sparse patterns first so a cap keeps them."""
    if 2**d <= cap:
        return [format(k, f"0{d}b") for k in range(2**d)]
    singles_on = ["".join("1" if j == i else "0" for j in range(d)) for i in range(d)]
    singles_off = ["".join("0" if j == i else "1" for j in range(d)) for i in range(d)]
    return (["0" * d, *singles_on, *singles_off, "1" * d])[:cap]


def _fit_module(
    xt: Tensor,
    yt: Tensor,
    x_t: Standardizer,
    y_t: Standardizer,
    settings: GPFitSettings,
    logger: Any,
    name: str,
    lengthscale: Tensor | None = None,
    state: dict[str, Tensor] | None = None,
) -> MLLModule:
    """Build the model in standardised units and run the Lightning loop; returns the finished module.

    ``lengthscale`` (``p x 1 x d``) overrides the initial lengthscales; ``state`` starts from a model state
    (the best of the screened restarts)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(settings.seed)
        model = build_model(
            x_t(xt), y_t(yt), noise_lower_bound=settings.noise_lower_bound,
            init_lengthscale=settings.init_lengthscale, init_outputscale=settings.init_outputscale,
            init_noise=settings.init_noise,
        )  # fmt: skip
        add_lengthscale_prior(model, settings.prior, settings.prior_scale)
        if lengthscale is not None:
            model.covar_module.base_kernel.lengthscale = lengthscale
        if state is not None:
            model.load_state_dict(state)
        model.train()
        module = MLLModule(model, settings, name)
        _run_trainer(module, settings, logger)
        module.finish()
    if module.best_state is None:
        raise RuntimeError(f"GP '{name}': training produced no finite marginal likelihood")
    return module


def _run_trainer(module: MLLModule, settings: GPFitSettings, logger: Any) -> None:
    epochs = sum(module.phase_epochs[p] for p in module.phases)
    trainer = pl.Trainer(
        max_epochs=epochs, accelerator="cpu", devices=1, precision="64-true",
        logger=logger if logger else False, enable_checkpointing=False, enable_model_summary=False,
        enable_progress_bar=settings.progress_bar, log_every_n_steps=1, num_sanity_val_steps=0,
    )  # fmt: skip
    loader = DataLoader(TensorDataset(torch.zeros(1)), batch_size=1)
    with warnings.catch_warnings():
        # One dummy batch per epoch: the worker-count and logging-interval hints do not apply.
        warnings.filterwarnings("ignore", message=".*does not have many workers.*")
        warnings.filterwarnings("ignore", message=".*smaller than the logging interval.*")
        trainer.fit(module, train_dataloaders=loader)
