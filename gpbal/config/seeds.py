"""One root seed per run: every random draw of a run derives from the top-level ``seed``.

Sub-seeds and what they drive (each ``None`` = derive from the root, each individually overridable):

=================  ==================  ==============================================================
key                ``results.json``    random draws
=================  ==================  ==============================================================
``seed``           ``seeds.root``      the global torch RNG (anything not listed below)
``data.seed``      ``seeds.data``      pool collection: pushes, initial states, the collector's sensor noise
``data.split_seed``  ``seeds.split``   which segments form the training / held-out subsets
``gp.fit.seed``    ``seeds.fit``       fit initialisation and marginal-likelihood restarts
``eval.seeds``     ``seeds.eval``      initial-condition draws (one batch of ``eval.n_runs`` per entry) and
                                       the evaluation sensor's noise (first entry)
=================  ==================  ==============================================================

Derivation: a sub-seed left ``None`` takes the root seed's value (``eval.seeds`` becomes ``[seed]``). Each
stream has its own generator, so sharing the integer does not make one stream repeat another's role, and
``seed=0`` reproduces every result made while all sub-seeds were fixed at 0. A Fig. 10 sweep varies
``data.split_seed`` with everything else fixed; ``seed=0,1,2`` varies all streams at once.
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig, open_dict


def _check(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return value


def effective_seeds(cfg: DictConfig) -> dict[str, Any]:
    """The seeds a run uses: ``{"root", "data", "split", "fit"[, "eval"]}`` (``eval`` a list, evaluate only).

    Args:
        cfg: a composed train or evaluate config (sub-seeds may be ``None``).
    """
    root = _check("seed", cfg.get("seed", 0))

    def sub(name: str, value: Any) -> int:
        return root if value is None else _check(name, value)

    seeds: dict[str, Any] = {
        "root": root,
        "data": sub("data.seed", cfg.data.get("seed")),
        "split": sub("data.split_seed", cfg.data.get("split_seed")),
        "fit": sub("gp.fit.seed", cfg.gp.fit.get("seed")),
    }
    if "eval" in cfg:
        given = cfg.eval.get("seeds")
        seeds["eval"] = [root] if given is None else [_check("eval.seeds entries", int(s)) for s in given]
    return seeds


def resolve_seeds(cfg: DictConfig) -> dict[str, Any]:
    """Write the effective seeds into ``cfg`` (in place) and return them (as :func:`effective_seeds`).

    Everything downstream (collector, split, fit, initial conditions, the GP cache key, the stored run
    config) then reads concrete integers, so two configs that differ only in how a seed was given (derived
    or spelt out) are the same run.
    """
    seeds = effective_seeds(cfg)
    with open_dict(cfg):
        cfg.data.seed = seeds["data"]
        cfg.data.split_seed = seeds["split"]
        cfg.gp.fit.seed = seeds["fit"]
        if "eval" in seeds:
            cfg.eval.seeds = list(seeds["eval"])
    return seeds
