"""The PTO ``newton`` direction in ``O(N)``: Riccati recursion + Woodbury on the low-rank ergodic term.

The Newton model of one PTO iteration is the linear-quadratic problem

    min  a.dz + b.dw + 1/2 sum_i (dz_i^T Q_i dz_i + dw_i^T R_i dw_i) + 1/2 |G E dz|^2
    s.t. dz_{i+1} = A_i dz_i + B_i dw_i,   dz_0 = 0,

with ``Q_i`` the per-sample blocks (ergodic 2x2 second derivatives on ``(X, Y)`` clipped PSD,
diagonal barrier and Levenberg-Marquardt terms), ``R_i = dt R`` + rate barrier + LM, and the
Gauss-Newton part of the ergodic Hessian ``G^T G`` (``G = hess_gn``: ``(K+1)^2`` rows, one per
harmonic, over the ``2(N+1)`` positions ``E dz``). Everything but ``G^T G`` is stage-wise, so a
backward Riccati recursion solves it in ``O(N)``; the ``r = (K+1)^2``-rank coupling is handled by
duality (Woodbury): with ``lam = G E dz``,

    dz(lam)  = LQ solution with the linear term  a + E^T G^T lam,
    lam      = G E dz(lam)   <=>   (I + W) lam = G E dz(0),   W = G E H0^{-1} E^T G^T  (PSD),

so one Riccati factorisation, ``r + 1`` right-hand sides swept backward (``O(N r)``), the
``r x r`` capacitance ``I + W`` (``O(N r^2)``) and one forward roll-out of the linearised
dynamics give the exact Newton step (dynamically consistent whatever the rounding in ``W``); the
mismatch ``G E dz - lam`` is refined away with the same capacitance.

No ``2N``-square matrix is formed: memory ``O(N r)``, work ``O(N r^2 + r^3)`` per iteration (the
dense routes of :mod:`fishexp.planning.condensing` are ``O(N^2 r + N^3)``). The input bounds are
kept by the saturated projection and the barrier (no QP). Hook: ``pto._Run._newton`` from
``StructuredOptions.min_n`` intervals on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fishexp.planning.buffered import BufferedFunction
from fishexp.planning.dynamics import _compiled
from fishexp.planning.options import StructuredOptions
from fishexp.planning.problem import Derivatives, PlanningError

#: Compiled one-step functions (per ``jit``) and their mapped horizons (per ``(kind, N, jit)``).
_STEP_CACHE: dict[tuple[str, bool], Any] = {}
_MAP_CACHE: dict[tuple[str, int, bool], BufferedFunction] = {}


def _factor_function() -> Any:
    """One backward Riccati step with stage weights and a cross term,
    ``(P, A, B, Q, R, S) -> (P_prev, Kf, Quu^{-1})`` for the stage cost
    ``1/2 [x; u]^T [[Q, S^T], [S, R]] [x; u]``: ``Quu = R + B^T P B``, ``Qux = S + B^T P A``,
    ``Kf = -Quu^{-1} Qux``, ``P_prev = Q + A^T P A + Qux^T Kf`` (``S = 0`` here)."""
    import casadi as ca

    P, A, Q = ca.SX.sym("P", 8, 8), ca.SX.sym("A", 8, 8), ca.SX.sym("Q", 8, 8)
    B, R, S = ca.SX.sym("B", 8, 2), ca.SX.sym("R", 2, 2), ca.SX.sym("S", 2, 8)
    PB = ca.mtimes(P, B)
    Quu = R + ca.mtimes(B.T, PB)
    Quu = 0.5 * (Quu + Quu.T)
    det = Quu[0, 0] * Quu[1, 1] - Quu[0, 1] * Quu[1, 0]
    Sinv = ca.vertcat(ca.horzcat(Quu[1, 1], -Quu[0, 1]), ca.horzcat(-Quu[1, 0], Quu[0, 0])) / det
    Qux = S + ca.mtimes(PB.T, A)
    Kf = -ca.mtimes(Sinv, Qux)
    Pn = Q + ca.mtimes(A.T, ca.mtimes(P, A)) + ca.mtimes(Qux.T, Kf)
    Pn = 0.5 * (Pn + Pn.T)
    return ca.Function("lq_factor_step_s", [P, A, B, Q, R, S], [Pn, Kf, Sinv],
                       ["P", "A", "B", "Q", "R", "S"], ["Pn", "Kf", "Sinv"])


def _forward_function() -> Any:
    """``(x, A, b) -> A x + b`` (8 states)."""
    import casadi as ca

    x, A, b = ca.SX.sym("x", 8), ca.SX.sym("A", 8, 8), ca.SX.sym("b", 8)
    return ca.Function("lq_forward_step", [x, A, b], [ca.mtimes(A, x) + b], ["x", "A", "b"], ["xn"])


def _step(kind: str, jit: bool) -> tuple[Any, float]:
    """The one-step function ``kind`` (``"factor"`` or ``"forward"``), compiled with ``jit``
    (disk-cached; the VM when compiling fails), and the seconds spent compiling now."""
    if (kind, jit) in _STEP_CACHE:
        return _STEP_CACHE[(kind, jit)], 0.0
    f = _factor_function() if kind == "factor" else _forward_function()
    seconds = 0.0
    if jit:
        compiled, seconds = _compiled((f.name(), 1), [f])
        f = compiled[0] if compiled is not None else f
    _STEP_CACHE[(kind, jit)] = f
    return f, seconds


def _mapped(kind: str, n: int, jit: bool) -> BufferedFunction:
    key = (kind, n, jit)
    if key not in _MAP_CACHE:
        step, _ = _step(kind, jit)
        _MAP_CACHE[key] = BufferedFunction(step.mapaccum(f"lq_{kind}", n))
    return _MAP_CACHE[key]


def prepare(n: int, jit: bool) -> float:
    """Build (and with ``jit`` compile, disk-cached) the functions of a horizon of ``n``
    intervals; the seconds spent compiling now (0 when cached)."""
    seconds = _step("factor", jit)[1] + _step("forward", jit)[1]
    _mapped("factor", n, jit)
    _mapped("forward", n, jit)
    return seconds


@dataclass
class LQFactor:
    """Riccati factorisation of the stage-wise LQ problem: feedback ``Kf`` (``(N, 2, 8)``),
    ``Quu^{-1}`` (``(N, 2, 2)``), the closed loop ``Acl = A + B Kf`` and ``B``."""

    Kf: np.ndarray
    Sinv: np.ndarray
    Acl: np.ndarray
    B: np.ndarray


def lq_factor(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, jit: bool) -> LQFactor:
    """Backward Riccati recursion for stage weights ``Q`` (``(N+1, 8, 8)``, terminal ``Q_N``) and
    ``R`` (``(N, 2, 2)``): one compiled ``mapaccum`` call. Raises :class:`PlanningError` unless
    every ``Quu_i`` is positive definite (then the quadratic is positive definite on the
    dynamics)."""
    n = A.shape[0]
    f = _mapped("factor", n, jit)
    Ar = np.concatenate(A[::-1], axis=1)
    Br = np.concatenate(B[::-1], axis=1)
    Qr = np.concatenate(Q[n - 1::-1], axis=1)
    Rr = np.concatenate(R[::-1], axis=1)
    _, Kf, Sinv = f(Q[n], Ar, Br, Qr, Rr, np.zeros((2, 8 * n)))
    Kf = np.asarray(Kf).reshape(2, n, 8).transpose(1, 0, 2)[::-1].copy()
    Sinv = np.asarray(Sinv).reshape(2, n, 2).transpose(1, 0, 2)[::-1].copy()
    if not (np.all(np.isfinite(Kf)) and np.all(np.isfinite(Sinv))):
        raise PlanningError("pto: the structured Riccati factorisation is not finite")
    det = Sinv[:, 0, 0] * Sinv[:, 1, 1] - Sinv[:, 0, 1] * Sinv[:, 1, 0]
    if np.any(Sinv[:, 0, 0] <= 0) or np.any(det <= 0):
        raise PlanningError("pto: the structured LQ model is not positive definite")
    return LQFactor(Kf, Sinv, A + B @ Kf, B)


def forward(Acl: np.ndarray, Bk: np.ndarray, jit: bool) -> np.ndarray:
    """States of ``x_{i+1} = Acl_i x_i + Bk_i`` from ``x_0 = 0`` (``(N+1, 8)``): one compiled
    ``mapaccum`` call (a single-right-hand-side sweep is pure loop overhead in Python)."""
    n = Acl.shape[0]
    xs = _mapped("forward", n, jit)(np.zeros(8), np.concatenate(Acl, axis=1), Bk.T)[0]
    out = np.zeros((n + 1, 8))
    out[1:] = np.asarray(xs).T
    return out


def stage_weights(
    d: Derivatives, Rd: np.ndarray, lm_z: np.ndarray | None, lm_w: np.ndarray | None,
    clip: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """``Q_i`` (``(N+1, 8, 8)``: ergodic 2x2 blocks on (X, Y), clipped PSD with ``clip``, +
    diagonal barrier/LM) and ``R_i`` (``(N, 2, 2)``: ``dt R`` + rate barrier + LM), as the dense
    routes build them."""
    if d.hess_blocks is None:
        raise ValueError("the structured direction needs the ergodic Hessian blocks")
    n1 = d.gz.shape[0]
    Q = np.zeros((n1, 8, 8))
    blk = 0.5 * (d.hess_blocks + np.swapaxes(d.hess_blocks, 1, 2))
    if clip:
        lam, V = np.linalg.eigh(blk)
        Q[:, 3:5, 3:5] = np.einsum("iak,ik,ibk->iab", V, np.maximum(lam, 0.0), V)
    else:
        Q[:, 3:5, 3:5] = blk
    hz = d.hz_diag.copy()
    if lm_z is not None:
        hz += lm_z
    Q[:, np.arange(8), np.arange(8)] += hz
    if d.hz_cross is not None:  # the u barrier's coupling of p1, p2 (its full Gauss-Newton block)
        Q[:, 6, 7] += d.hz_cross
        Q[:, 7, 6] += d.hz_cross
    R = np.empty((n1 - 1, 2, 2))
    R[:] = 0.5 * (Rd + Rd.T)
    R[:, 0, 0] += d.hw_diag[:, 0]
    R[:, 1, 1] += d.hw_diag[:, 1]
    if lm_w is not None:
        R[:, 0, 0] += lm_w[0]
        R[:, 1, 1] += lm_w[1]
    return Q, R


def newton_direction(
    A: np.ndarray,
    B: np.ndarray,
    d: Derivatives,
    Rd: np.ndarray,
    lm_z: np.ndarray | None,
    lm_w: np.ndarray | None,
    options: StructuredOptions,
    jit: bool,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The (unconstrained) Newton step ``(dz, dw)`` of the model above and its predicted
    decrease ``-(g.zeta + 1/2 zeta^T H zeta)``; see the module docstring.

    The capacitance comes from the backward sweep alone: for linear terms ``l1, l2`` the LQ
    value function gives ``l1^T H0^{-1} l2 = sum_i qu_i(l1)^T Quu_i^{-1} qu_i(l2)`` with
    ``qu_i = b_i + B_i^T p_{i+1}`` the sweep's control gradients, so with
    ``Y_i = chol(Quu_i^{-1})^T qu_i`` over the ``r`` rows of ``G`` (and the gradient),
    ``W = Y^T Y`` and ``G E dz(0) = -Y^T y_0``. The multipliers enter the step linearly
    (``kff = kff_0 + sum_k lam_k kff_k``), so one forward roll-out remains."""
    if d.hess_gn is None or d.hess_blocks is None:
        raise ValueError("structured newton_direction needs the ergodic Hessian factors")
    n = A.shape[0]
    G = d.hess_gn  # (r, 2(N+1)), columns X0, Y0, X1, ...
    r = G.shape[0]
    Q, R = stage_weights(d, Rd, lm_z, lm_w, clip=options.clip_blocks)
    fac = lq_factor(A, B, Q, R, jit)
    Kf, Sinv, Acl = fac.Kf, fac.Sinv, fac.Acl
    # Backward sweep, r + 1 right-hand sides: column 0 the gradient (gz, gw), columns 1.. the
    # rows of G on (X, Y). p_i = a_i + Acl_i^T p_{i+1} + Kf_i^T b_i, qu_i = b_i + B_i^T p_{i+1}.
    m = r + 1
    aXY = np.empty((n + 1, 2, m))
    aXY[:, :, 0] = d.gz[:, 3:5]
    aXY[:, :, 1:] = G.T.reshape(n + 1, 2, r)
    gz_other = d.gz.copy()
    gz_other[:, 3:5] = 0.0
    # One product a step, [B_i^T; Acl_i^T] p_{i+1}, into two alternating buffers (the next
    # step reads this one): the same numbers as two products; newton_direction 13-16% faster at
    # K = 4, N = 300 (the first search stage), 2-5% at K = 20, N = 1200.
    BAT = np.concatenate([np.swapaxes(B, 1, 2), np.swapaxes(Acl, 1, 2)], axis=1)  # (N, 10, 8)
    qu = np.empty((n, 2, m))
    p = np.zeros((8, m))
    p[3:5] = aXY[n]
    p[:, 0] += gz_other[n]
    add0 = gz_other[:n] + np.einsum("iba,ib->ia", Kf, d.gw)  # a_i (off X, Y) + Kf_i^T b_i
    bufs = (np.empty((10, m)), np.empty((10, m)))
    for i in range(n - 1, -1, -1):
        buf = bufs[i & 1]
        np.matmul(BAT[i], p, out=buf)
        qu[i] = buf[:2]
        p = buf[2:]
        p[3:5] += aXY[i]
        p[:, 0] += add0[i]
    qu[:, :, 0] += d.gw
    # Y_i = Lc_i^T qu_i with Sinv_i = Lc_i Lc_i^T.
    Lc = np.linalg.cholesky(0.5 * (Sinv + np.swapaxes(Sinv, 1, 2)))
    Y = (np.swapaxes(Lc, 1, 2) @ qu).reshape(2 * n, m)
    Yr = Y[:, 1:]
    C = Yr.T @ Yr
    ge0 = -(Yr.T @ Y[:, 0])
    C[np.diag_indices(r)] += 1.0  # I + W: symmetric positive definite by construction

    def csolve(v: np.ndarray) -> np.ndarray:
        try:
            x = np.linalg.solve(C, v)
        except np.linalg.LinAlgError as exc:
            raise PlanningError("pto: the structured capacitance matrix is singular") from exc
        if not np.all(np.isfinite(x)):
            raise PlanningError("pto: the structured capacitance solve is not finite")
        return x

    kff_all = -(Sinv @ qu)  # (N, 2, m): feed-forward of every right-hand side
    lam = csolve(ge0)
    coef = np.empty(m)
    coef[0] = 1.0
    for _ in range(max(options.refine, 0) + 1):
        coef[1:] = lam
        kff = kff_all @ coef  # (N, 2)
        dz = forward(Acl, np.einsum("iab,ib->ia", B, kff), jit)
        res = G @ dz[:, 3:5].reshape(-1) - lam
        if np.linalg.norm(res) <= options.refine_tol * max(float(np.linalg.norm(lam)), 1e-300):
            break
        lam = lam + csolve(res)
    dw = kff + np.einsum("iab,ib->ia", Kf, dz[:-1])
    gxy = G @ dz[:, 3:5].reshape(-1)
    quad = (np.einsum("ia,iab,ib->", dz, Q, dz) + np.einsum("ia,iab,ib->", dw, R, dw)
            + float(gxy @ gxy))
    lin = float(np.sum(d.gz * dz) + np.sum(d.gw * dw))
    return dz, dw, -(lin + 0.5 * quad)
