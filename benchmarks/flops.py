"""FLOP accounting for the GP-MPC cost: analytic counts, a measuring dispatch mode, and the machine's GEMM peak.

Conventions (the usual ones; every figure in the benchmarks' JSON uses them):

- GEMM ``(m x k) @ (k x n)``: ``2 m n k`` (a multiply-add is two flops), also for ``bmm``/``baddbmm``
  (``torch.utils.flop_counter`` counts the same way and ignores the ``baddbmm`` add).
- Triangular solve with an ``N x N`` factor and ``K`` right-hand sides: ``N^2 K``.
- Element-wise op: one flop per output element (``exp`` included); reduction: one flop per input element.
- Data movement (``cat``, ``index``, ``diag_embed``, ``expand``, ``where`` masks) counts zero.

Analytic counts (:func:`gp_query_flops`, :func:`mpc_cost_flops`) describe the algorithm the MPC cost needs, by
category: ``gp_kernel`` (the ``Q x N`` SE kernel block, shared by mean, variance and Jacobian), ``gp_mean``,
``gp_variance`` (exact: ``N^2 Q`` per output for the triangular solve; low rank: ``2 N r Q``), ``gp_jacobian``
(as the fused query executes them: the log-kernel product has inner dimension ``d + 2``)
and ``other`` (rollout of the double integrators, the covariance propagation (27b), the cost sums).
The backward pass is counted as follows: every dense GP product has one constant operand (training inputs,
``alpha``, the Cholesky factor or the low-rank basis), so its backward is exactly one product of the same size
(1x forward; the triangular solve's backward is one solve with ``L^T``); products of two variables in the
covariance propagation cost 2x; element-wise backward is estimated at 1x its forward (measured 0.9-1.05x with
the fused SE-query backward of gpbal/gp/se_query.py). :class:`OpCounter`
measures what is actually executed, forward and backward (aten level, ``TorchDispatchMode``): dense ops through
``torch.utils.flop_counter``'s formulas plus ``linalg_solve_triangular``, element-wise ops by their
``pointwise`` tag, and reductions; :func:`flop_counter_mode_dense` runs PyTorch's own ``FlopCounterMode``
(with a triangular-solve formula added) as a second opinion on the dense part.
"""

from __future__ import annotations

import math
import statistics
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode, flop_registry

aten = torch.ops.aten
CATEGORIES = ("gp_kernel", "gp_mean", "gp_variance", "gp_jacobian", "other")


# ------------------------------------------------------------------------------------------------ analytic
@dataclass(frozen=True)
class GPShape:
    """Sizes of one :class:`~gpbal.gp.predictor.GPPredictor`: ``N`` training points, ``d`` inputs, ``p`` outputs,
    ``rank`` of the low-rank variance basis (``None``: exact variance by triangular solve)."""

    N: int
    d: int
    p: int = 1
    rank: int | None = None

    @classmethod
    def of(cls, predictor) -> GPShape:
        basis = getattr(predictor, "var_basis", None)
        return cls(int(predictor.alpha.shape[-1]), predictor.num_inputs, predictor.num_outputs,
                   None if basis is None else int(basis.shape[-1]))


def _zero() -> dict[str, dict[str, int]]:
    return {c: {"dense": 0, "elementwise": 0} for c in CATEGORIES}


def _add(acc: dict, other: dict, times: int = 1) -> dict:
    for c in other:
        for k in other[c]:
            acc[c][k] += times * other[c][k]
    return acc


def gp_query_flops(g: GPShape, Q: int, variance: bool = True, jacobian: bool = False) -> dict[str, dict[str, int]]:
    """Forward flops of one predictor call on ``Q`` raw queries, by category and kind (``dense``/``elementwise``),
    as the fused query of gpbal/gp/se_query.py executes it.

    The log-kernel block is one product with inner dimension ``d + 2`` (the squared norms and ``log s_f`` ride
    along as two extra columns), then one in-place ``exp``; mean, Jacobian (``jacobian=True``) and low-rank
    variance are the columns of one product of the block with ``[alpha, alpha X, W]``: ``2 p Q N`` for the mean,
    ``2 p Q N d`` for the Jacobian, ``2 p Q N r`` for the variance.
    """
    N, d, p = g.N, g.d, g.p
    f = _zero()
    # standardise and scale the query (Qd + pQd), |s|^2 (2pQd), log-kernel product (2pQN(d+2)), exp (pQN)
    f["gp_kernel"]["dense"] = 2 * p * Q * N * (d + 2)
    f["gp_kernel"]["elementwise"] = Q * d + 3 * p * Q * d + p * Q * N
    f["gp_mean"]["dense"] = 2 * p * Q * N
    f["gp_mean"]["elementwise"] = 2 * p * Q
    if jacobian:  # the [alpha X] columns, then - mu s and the raw-unit scaling
        f["gp_jacobian"]["dense"] = 2 * p * Q * N * d
        f["gp_jacobian"]["elementwise"] = 4 * p * Q * d
    if variance:
        if g.rank is None:  # L^-1 k (N^2 Q per output), then squares and their sum over N
            f["gp_variance"]["dense"] = p * N * N * Q
            f["gp_variance"]["elementwise"] = 2 * p * Q * N
        else:  # k @ W (2 N r Q per output), squares and their sum over r
            f["gp_variance"]["dense"] = 2 * p * Q * N * g.rank
            f["gp_variance"]["elementwise"] = 2 * p * Q * g.rank
        f["gp_variance"]["elementwise"] += 3 * p * Q + p  # outputscale -, clamp, * y_std^2 (and y_std^2)
    return f


def mpc_cost_flops(gp_theta: GPShape, gp_alpha: GPShape, B: int, horizon: int, m: int, n: int,
                   covariance: bool = True, nu: bool = True, rollout_variance: bool | None = None) -> dict:
    """Analytic flops of one MPC cost evaluation (forward) and of its gradient (backward) for ``B`` problems.

    Args:
        gp_theta, gp_alpha: predictor sizes; B: problems; horizon: ``H`` (``H + 1`` rollout steps).
        m, n: robot dimensions; covariance: (27b) and ``tr(Q Sigma)``; nu: the ``nu ||Sigma_alpha(k)||`` term.
        rollout_variance: whether the mean-only rollout (``covariance=False``) evaluates the GP variance anyway
            (``GPControlModel.theta_accel`` returns it); default: same as ``covariance`` (the algorithm's need).

    Returns:
        ``{"forward": {category: {"dense", "elementwise"}}, "backward": {...}, "forward_total", "backward_total",
        "total"}`` (``total`` = forward + backward = one L-BFGS function-and-gradient evaluation).
    """
    H1, s, a = horizon + 1, 2 * m, 2 * n
    if rollout_variance is None:
        rollout_variance = covariance
    fwd, bwd = _zero(), _zero()
    step = gp_query_flops(gp_theta, B, variance=covariance or rollout_variance, jacobian=covariance)
    _add(fwd, step, H1)
    if nu:
        _add(fwd, gp_query_flops(gp_alpha, B, variance=True))
    o = fwd["other"]
    # per step: mu F^T + acc G^T, alpha_d F_n^T + w G_n^T
    o["dense"] += H1 * B * (2 * s * s + 2 * m * s + 2 * a * a + 2 * n * a)
    o["elementwise"] += H1 * B * (s + a)
    if covariance:  # A = F + G J, A Sigma A^T, G Sigma_gp G^T
        o["dense"] += H1 * B * (2 * s * m * s + 2 * (2 * s**3) + 2 * s * m * m + 2 * s * m * s)
        o["elementwise"] += H1 * B * (s * s + s * s)
    # cost: e, e Q1 e, ad Qa ad, inputs, terminal, alpha_dk Q2 alpha_dk, soft bound, tr(Q Sigma)
    o["dense"] += B * (2 * H1 * s * s + 2 * H1 * a * a + 2 * (s + a) ** 2 + 2 * a * a)
    o["elementwise"] += B * ((H1 + 1) * s + 2 * H1 * s + 2 * H1 * a + 3 * H1 * m + 2 * (s + a) + 2 * a
                             + 5 * (H1 + 1) * n + 6)
    if covariance:
        o["dense"] += B * 2 * (H1 + 1) * s * s
    if nu:  # v(k) of (17), the variance's max and its weight
        o["elementwise"] += B * (4 * n + 6 + 2 * n)
    # backward: dense GP products 1x (one constant operand; the kernel's below); covariance products of two
    # variables 2x;
    # element-wise 1x (an estimate)
    for c in CATEGORIES:
        bwd[c]["dense"] = fwd[c]["dense"]
        bwd[c]["elementwise"] = fwd[c]["elementwise"]
    # the kernel's backward is one product (c k) @ [X, 1]: inner dimension d + 1 against the forward's d + 2
    bwd["gp_kernel"]["dense"] = H1 * 2 * gp_theta.p * B * gp_theta.N * (gp_theta.d + 1)
    if nu:
        bwd["gp_kernel"]["dense"] += 2 * gp_alpha.p * B * gp_alpha.N * (gp_alpha.d + 1)
    if covariance:
        bwd["other"]["dense"] += H1 * B * 2 * (2 * s**3)
    ft = sum(v for c in fwd.values() for v in c.values())
    bt = sum(v for c in bwd.values() for v in c.values())
    return {"forward": fwd, "backward": bwd, "forward_total": ft, "backward_total": bt, "total": ft + bt}


def summarise(flops: dict) -> dict:
    """Flat per-category totals of :func:`mpc_cost_flops`'s output (forward + backward and their kinds)."""
    out = {f"forward_{c}": sum(flops["forward"][c].values()) for c in CATEGORIES}
    out["forward_total"] = flops["forward_total"]
    out["backward_total"] = flops["backward_total"]
    out["forward_dense"] = sum(flops["forward"][c]["dense"] for c in CATEGORIES)
    out["backward_dense"] = sum(flops["backward"][c]["dense"] for c in CATEGORIES)
    out["total"] = flops["total"]
    return out


# ------------------------------------------------------------------------------------------------ measured
def _shape(t) -> tuple[int, ...]:
    return tuple(t.shape)


def _trsm_flops(a, b, *args, left: bool = True, **kwargs) -> int:
    """``linalg_solve_triangular(A, B)``: ``N^2 K`` per batch entry (``N x N`` factor, ``K`` right-hand sides)."""
    a_shape, b_shape = _shape(a), _shape(b)
    N = a_shape[-1]
    K = b_shape[-1] if left else b_shape[-2]
    batch = math.prod(torch.broadcast_shapes(a_shape[:-2], b_shape[:-2]))
    return batch * N * N * K


DENSE = {aten.mm, aten.addmm, aten.bmm, aten.baddbmm}
TRSM = {aten.linalg_solve_triangular, aten.triangular_solve}
REDUCTIONS = {aten.sum, aten.mean, aten.amax, aten.amin, aten.max, aten.min, aten.norm, aten.linalg_vector_norm,
              aten.prod}


class OpCounter(TorchDispatchMode):
    """Count executed flops at the aten level (forward, and backward when the gradient is taken inside).

    Attributes:
        gemm, trsm, elementwise, reduction: flops by kind; by_op: flops per aten op name;
        calls: calls per op name.
    """

    def __init__(self) -> None:
        super().__init__()
        self.gemm = self.trsm = self.elementwise = self.reduction = 0
        self.by_op: Counter = Counter()
        self.calls: Counter = Counter()
        #: every aten operation dispatched, flops or not (views too): what a small-batch step costs
        self.ops = 0

    @property
    def dense(self) -> int:
        return self.gemm + self.trsm

    @property
    def total(self) -> int:
        return self.gemm + self.trsm + self.elementwise + self.reduction

    def summary(self) -> dict:
        return {"gemm": self.gemm, "trsm": self.trsm, "dense": self.dense, "elementwise": self.elementwise,
                "reduction": self.reduction, "total": self.total}

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        self.ops += 1
        packet = func._overloadpacket
        flops, kind = 0, None
        if packet in DENSE:
            flops, kind = flop_registry[packet](*args, **kwargs, out_val=out), "gemm"
        elif packet in TRSM:
            if packet is aten.triangular_solve:  # (B, A) argument order
                flops = _trsm_flops(args[1], args[0])
            else:
                flops = _trsm_flops(args[0], args[1], **{k: v for k, v in kwargs.items() if k == "left"})
            kind = "trsm"
        elif packet in REDUCTIONS and isinstance(args[0], torch.Tensor):
            flops, kind = args[0].numel(), "reduction"
        elif torch.Tag.pointwise in func.tags:
            res = out[0] if isinstance(out, (tuple, list)) else out
            if isinstance(res, torch.Tensor) and res.is_floating_point():
                flops, kind = res.numel(), "elementwise"
        if kind is not None:
            setattr(self, kind, getattr(self, kind) + int(flops))
            self.by_op[packet.__name__] += int(flops)
            self.calls[packet.__name__] += 1
        return out


def count_flops(fn: Callable[[], object]) -> OpCounter:
    """Run ``fn`` once under an :class:`OpCounter` and return the counter."""
    with OpCounter() as counter:
        fn()
    return counter


def flop_counter_mode_dense(fn: Callable[[], object]) -> int:
    """Dense flops of ``fn`` by PyTorch's ``FlopCounterMode`` (GEMMs) plus a triangular-solve formula."""

    def trsm(a_shape, b_shape, *args, out_shape=None, left=True, **kwargs) -> int:
        N = a_shape[-1]
        K = b_shape[-1] if left else b_shape[-2]
        return math.prod(torch.broadcast_shapes(a_shape[:-2], b_shape[:-2])) * N * N * K

    mode = FlopCounterMode(display=False, custom_mapping={aten.linalg_solve_triangular: trsm})
    with mode:
        fn()
    return int(mode.get_total_flops())


# ------------------------------------------------------------------------------------------------ peak
def gemm_peak(dtype: torch.dtype, threads: int, n: int = 2048, repeats: int = 7) -> dict:
    """Measured GEMM rate: median over ``repeats`` of an ``n x n`` by ``n x n`` ``torch.mm`` (``2 n^3`` flops).

    Returns ``{"dtype", "threads", "n", "gflops_median", "gflops_max"}``; the thread count is restored afterwards.
    """
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        g = torch.Generator().manual_seed(0)
        a = torch.randn(n, n, generator=g, dtype=dtype)
        b = torch.randn(n, n, generator=g, dtype=dtype)
        c = torch.empty(n, n, dtype=dtype)
        torch.mm(a, b, out=c)  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            torch.mm(a, b, out=c)
            times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(old)
    flops = 2 * n**3
    return {"dtype": str(dtype).replace("torch.", ""), "threads": threads, "n": n,
            "gflops_median": flops / statistics.median(times) / 1e9, "gflops_max": flops / min(times) / 1e9}


def machine_peaks(threads: tuple[int, ...], n: int = 2048, repeats: int = 7) -> dict[str, dict]:
    """:func:`gemm_peak` for float32 and float64 at each thread count, keyed ``"float64_t1"`` etc."""
    out = {}
    for dtype in (torch.float32, torch.float64):
        for t in threads:
            r = gemm_peak(dtype, t, n, repeats)
            out[f"{r['dtype']}_t{t}"] = r
    return out


def dispatch_overhead(ops: int = 2000, bursts: int = 15) -> dict[str, float]:
    """Wall time of one small tensor operation (``us``): a ``4 x 4`` float64 matmul and an in-place scale, in
    ``bursts`` runs of ``ops`` each, one thread. Small-batch control steps (B = 1) cost their number of tensor
    operations, so their latency scales with this, not with the GEMM peak; it moves 2x within minutes on a
    shared host (4.7-10.8 us measured), so benchmarks record it beside their B = 1 figures."""
    a = torch.randn(4, 4, dtype=torch.float64)
    per_op = []
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(bursts):
            x = a
            t0 = time.perf_counter()
            for _ in range(ops // 2):
                x = (x @ a).mul_(0.1)
            per_op.append((time.perf_counter() - t0) / ops * 1e6)
    finally:
        torch.set_num_threads(old)
    return {"us_median": round(statistics.median(per_op), 3), "us_min": round(min(per_op), 3),
            "us_max": round(max(per_op), 3), "bursts": bursts, "ops_per_burst": ops}


def load_average() -> list[float]:
    """1, 5 and 15 minute load averages (``os.getloadavg``), for the JSON: other jobs share the cores."""
    import os

    return [round(v, 2) for v in os.getloadavg()]
