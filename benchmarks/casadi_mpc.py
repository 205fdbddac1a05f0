"""The mean-only GP-MPC problem of :class:`gpbal.control.mpc.GPMPC` written in CasADi and solved with IPOPT.

Same problem as ``GPMPC`` with ``MPCSettings(covariance=False, nu=0)``: decision ``w(k..k+H)`` (and ``u_f``),
single shooting through the double integrators (26) driven by the GP posterior mean (7a), cost

    sum_{i=0..H} [ e(i)' Q1 e(i) + alpha_d(i)' Qa alpha_d(i) + r_w |w(i)|^2 + r_uf |u_f(i)|^2 ]
      + [e(H+1), alpha_d(H+1)]' P [e(H+1), alpha_d(H+1)] + alpha_dk' Q2 alpha_dk
      + alpha_d_weight * sum_{i=0..H+1} max(|alpha_d1(i)| - alpha_d_max, 0)^2

with ``P`` the MPC's terminal weight (``GPMPC.P_terminal``). The SE-kernel mean is rebuilt from the predictor's
buffers (scaled training inputs, ``alpha``, outputscale, the input standardisation and lengthscales folded into
``query_scale``, the output standardisation), so it is the same function, not a re-fit. The covariance (27b) and
the ``nu`` term are left out: they need the GP variance ``k** - |L^-1 k|^2`` and its Jacobian inside the NLP,
an ``N x N`` triangular solve per stage that CasADi would expand into ``N^2`` scalar nodes.

``casadi`` is an optional dependency (``pip install -e .[bench]``).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
import torch

from gpbal.control.linear import double_integrator


def gp_mean_expr(predictor, x):
    """CasADi expression of the predictor's posterior mean (raw units, ``p``-vector) at raw input ``x`` (``d``)."""
    train = predictor.train_scaled.detach().cpu().numpy()  # p x N x d
    train_sq = predictor.train_sq.detach().cpu().numpy()  # p x N
    alpha = predictor.alpha.detach().cpu().numpy()  # p x N
    sf = predictor.outputscale.detach().cpu().numpy()
    x_mean = predictor.x_mean.detach().cpu().numpy()
    qs = predictor.query_scale.detach().cpu().numpy()  # p x d
    y_mean = predictor.y_mean.detach().cpu().numpy()
    y_std = predictor.y_std.detach().cpu().numpy()
    outs = []
    for j in range(alpha.shape[0]):
        s = (x - ca.DM(x_mean)) * ca.DM(qs[j])  # d
        sq = ca.DM(train_sq[j]) + ca.dot(s, s) - 2 * ca.mtimes(ca.DM(train[j]), s)  # N
        k = sf[j] * ca.exp(-0.5 * sq)
        outs.append(ca.dot(ca.DM(alpha[j]), k) * y_std[j] + y_mean[j])
    return ca.vertcat(*outs)


class CasadiMPC:
    """IPOPT on the mean-only GP-MPC problem of ``mpc`` (a :class:`~gpbal.control.mpc.GPMPC` with
    ``covariance=False``, ``nu=0``; no terminal frame), one problem per :meth:`solve` call.

    Args:
        mpc: the torch MPC (its model, settings, dt and ``P_terminal`` are read, nothing is changed).
        symbolic: ``"MX"`` (matrix graph; default) or ``"SX"`` (scalar graph).
        ipopt_options: extra IPOPT options (``{"tol": 1e-8}`` etc.; ``print_level`` 0 by default).
    """

    def __init__(self, mpc, symbolic: str = "MX", ipopt_options: dict | None = None) -> None:
        if mpc.with_cov or mpc.s.nu > 0 or mpc.terminal_frame is not None:
            raise ValueError("CasadiMPC reproduces the mean-only problem: MPCSettings(covariance=False, nu=0), "
                             "no terminal frame")
        if mpc.P_terminal is None:
            raise RuntimeError("call mpc.set_terminal first")
        model, s = mpc.model, mpc.s
        if getattr(model, "frame", None) is not None:
            raise ValueError("CasadiMPC does not support GP input frames")
        m, n, H1 = model.m, model.n, s.horizon + 1
        self.m, self.n, self.H1 = m, n, H1
        Sym = ca.MX if symbolic == "MX" else ca.SX
        dec = Sym.sym("dec", H1 * m)  # row-major (H+1) x m, as GPMPC's flat decision
        theta0, alpha_dk = Sym.sym("theta0", 2 * m), Sym.sym("alpha_dk", 2 * n)
        ref = Sym.sym("ref", (H1 + 1) * 2 * m)  # row-major (H+2) x 2m
        Fm, Gm = (ca.DM(t.numpy()) for t in double_integrator(m, mpc.dt))
        Fn, Gn = (ca.DM(t.numpy()) for t in double_integrator(n, mpc.dt))
        Q1 = ca.DM(np.diag(s.q1))
        Qa = ca.DM(np.diag(s.q_alpha))
        Q2 = ca.DM(np.diag(s.q2))
        P = ca.DM(mpc.P_terminal.detach().cpu().numpy())
        idx = [int(i) for i in model.idx_theta]
        gp = model.gp_theta

        def soft(ad):
            return ca.sumsqr(ca.fmax(ca.fabs(ad[:n]) - s.alpha_d_max, 0))

        mu, ad = theta0, alpha_dk
        J = ca.bilin(Q2, alpha_dk, alpha_dk) + s.alpha_d_weight * soft(ad)
        for i in range(H1):
            u = dec[i * m : (i + 1) * m]
            w, u_f = u[:n], u[n:]
            e = mu - ref[i * 2 * m : (i + 1) * 2 * m]
            J += ca.bilin(Q1, e, e) + ca.bilin(Qa, ad, ad) + s.r_w * ca.sumsqr(w)
            if m > n:
                J += s.r_uf * ca.sumsqr(u_f)
            z = ca.vertcat(mu, ad, w, u_f) if m > n else ca.vertcat(mu, ad, w)
            acc = gp_mean_expr(gp, ca.vertcat(*[z[j] for j in idx]))
            mu = ca.mtimes(Fm, mu) + ca.mtimes(Gm, acc)
            ad = ca.mtimes(Fn, ad) + ca.mtimes(Gn, w)
            J += s.alpha_d_weight * soft(ad)
        z_end = ca.vertcat(mu - ref[H1 * 2 * m :], ad)
        J += ca.bilin(P, z_end, z_end)
        par = ca.vertcat(theta0, alpha_dk, ref)
        self.cost_fn = ca.Function("mpc_cost", [dec, par], [J])
        opts = {"print_time": 0, "ipopt.print_level": 0, "ipopt.sb": "yes"}
        for k, v in (ipopt_options or {}).items():
            opts[f"ipopt.{k}"] = v
        t0 = time.perf_counter()
        self.solver = ca.nlpsol("gpmpc", "ipopt", {"x": dec, "p": par, "f": J}, opts)
        self.build_seconds = time.perf_counter() - t0

    @staticmethod
    def params(theta0: torch.Tensor, alpha_dk: torch.Tensor, ref: torch.Tensor) -> np.ndarray:
        """Parameter vector of one problem (``theta0`` 2m, ``alpha_dk`` 2n, ``ref`` (H+2) x 2m)."""
        return np.concatenate([theta0.detach().numpy().ravel(), alpha_dk.detach().numpy().ravel(),
                               ref.detach().numpy().ravel()])

    def cost(self, dec: np.ndarray, theta0, alpha_dk, ref) -> float:
        """The CasADi cost of one flat decision vector (``(H+1) m``) on one problem."""
        return float(self.cost_fn(np.asarray(dec, dtype=float).ravel(), self.params(theta0, alpha_dk, ref)))

    def solve(self, theta0, alpha_dk, ref, dec0: np.ndarray | None = None) -> dict:
        """Solve one problem; returns ``{"x", "cost", "seconds", "iterations", "status", "success"}``."""
        x0 = np.zeros(self.H1 * self.m) if dec0 is None else np.asarray(dec0, dtype=float).ravel()
        p = self.params(theta0, alpha_dk, ref)
        t0 = time.perf_counter()
        sol = self.solver(x0=x0, p=p)
        seconds = time.perf_counter() - t0
        st = self.solver.stats()
        return {"x": np.asarray(sol["x"]).ravel(), "cost": float(sol["f"]), "seconds": seconds,
                "iterations": int(st.get("iter_count", -1)), "status": str(st.get("return_status", "")),
                "success": bool(st.get("success", False))}
