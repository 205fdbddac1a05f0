"""Sweep analysis for Theorem 1 and Fig. 10: rank statistics with bootstrap CIs (:mod:`.stats`), convex-hull
contours (:mod:`.hull`), points of a sweep directory (:mod:`.sweep`), trends (:mod:`.trends`), figures
(:mod:`.figures`) and the report written by ``python -m gpbal.compare`` (:mod:`.report`)."""

from gpbal.analysis.report import analyse
from gpbal.analysis.stats import bootstrap_spearman, rankdata, spearman

__all__ = ["analyse", "bootstrap_spearman", "rankdata", "spearman"]
