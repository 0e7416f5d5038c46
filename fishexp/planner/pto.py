"""Projection-based trajectory optimisation (Miller & Murphey), discrete time (SPEC §4 ``pto``).

Each iterate ``(z, w)`` is a feasible trajectory of ``z_{i+1} = F(z_i, w_i)``. One iteration:

1. linearise ``A_i = dF/dz``, ``B_i = dF/dw`` (exact CasADi Jacobians, one mapped call);
2. LQR gains ``K_i`` along the iterate define the projection operator
   ``w_i = mu_i + K_i (alpha_i - z_i)``, ``z_{i+1} = F(z_i, w_i)``, with the rate saturated so
   that inputs and rates stay inside their (barrier-edge) boxes;
3. descent direction ``zeta = (dz, dw)`` minimising ``DJ . zeta + 1/2 <zeta, zeta>`` subject to
   ``dz_{i+1} = A_i dz_i + B_i dw_i``, ``dz_0 = 0``, with the metric either
   ``riccati`` (the paper's ``Q = I``, ``R``; backward Riccati recursion) or ``newton``
   (the exact ergodic Gauss-Newton Hessian, PSD-clipped per-sample blocks and barrier
   Hessians, condensed over the horizon, plus an adaptive Levenberg-Marquardt term). For
   ``newton`` the inputs' and rates' boxes and the (linearised) domain are hard constraints of
   the direction — a small dense QP (CasADi ``conic``, daqp, posed in Cholesky coordinates
   and called through a ``FunctionBuffer``: no numpy-to-``DM`` copies) — because the inputs are
   integrators, so their box holds along the whole trial segment; above
   :data:`QP_MAX_VARIABLES` the barrier alone keeps the bounds;
4. Armijo backtracking on ``gamma`` (expanding past 1 while ``J`` keeps decreasing), each
   trial curve ``(z, w) + gamma zeta`` mapped back onto the dynamics by the projection.

The Newton system is condensed in the *closed-loop* coordinates ``dw = -K dz + dv``: the same
step (a change of variables), but the products of ``A_i - B_i K_i`` stay bounded over long
horizons of the open-loop unstable ``corrected`` fish, where products of ``A_i`` overflow.

The landscape has many local minima (NOTES): without a user guess, ``newton`` starts from the
candidate guesses of :func:`candidate_rates` (the lowest-``J`` ones, fewer on long horizons)
and keeps the best after a few iterations (successive halving, :data:`MULTI_START`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from fishexp.planner.dynamics import Horizon, horizon, lqr_gains
from fishexp.planner.problem import (
    THRUST_INDEX,
    TURN_INDEX,
    Derivatives,
    PlanningError,
    PlanProblem,
    PlanResult,
    _bounds,
    check_finite,
    derivatives,
    objective_parts,
)

Callback = Callable[[dict[str, float]], None]

SATURATE = True  # saturate rates in the projection (inputs and rates stay in their boxes)
CLIP_BLOCKS = True  # clip the ergodic 2x2 blocks PSD (else: shift M to PD)
EXACT_HESSIAN = False  # add the dynamics' second-order term (Lagrangian Hessian)
EXPAND = 4  # at most 2^EXPAND-long steps of the expanding line search
#: From this horizon on, GN_ROUTE "auto" condenses by adjoint sweeps (2.3x faster at N = 600,
#: slower below ~200: numpy's small batched products).
SWEEP_MIN_N = 300
GN_ROUTE = "auto"  # condensing of the Gauss-Newton term: "rows", "hessian", "sweep" or "auto"
CONSTRAINED = True  # hard input/rate/domain bounds in the Newton direction (a QP)
#: Multi-start (newton, no user guess): successive halving over the candidate guesses, as
#: ``(iterations, survivors)`` rounds; the survivor of the last round runs to convergence.
MULTI_START: tuple[tuple[int, int], ...] = ((6, 4), (6, 1))
#: At most this many candidates (in :func:`candidate_rates` order) enter the multi-start, scaled
#: down for long horizons: ``max(MULTI_START_MIN, MULTI_START_MAX * 50 / N)``.
MULTI_START_MAX, MULTI_START_MIN = 8, 1
ARMIJO_SLOPE = 1e-4  # sufficient-decrease fraction of the directional derivative
ARMIJO_SHRINK = 0.5
MAX_BACKTRACKS = 40
REL_CHANGE_TOL = 1e-10  # stop when |J_k - J_{k+1}| <= REL_CHANGE_TOL * |J_k|
LM_INITIAL, LM_MIN, LM_MAX = 1e-3, 1e-12, 1e12  # Levenberg-Marquardt weight (newton)
LM_RETRIES = 4  # consecutive failed line searches (each raising the LM weight) before an error


# --------------------------------------------------------------------------- LQ machinery
def projection_weights(problem: PlanProblem) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal ``Q_proj`` (8) and ``R_proj`` (2) of the projection's LQR, per unit time.

    Default: positions to ~5 % of the short side of the domain, heading to 0.1 rad, inputs to
    10 % of their box, rates to their box width; velocities unweighted (they are observable
    through the positions, and their scale differs 15x between presets).
    """
    if problem.projection_q is not None and problem.projection_r is not None:
        return np.asarray(problem.projection_q, float), np.asarray(problem.projection_r, float)
    ls = 0.05 * min(problem.domain)
    pw = 0.1 * (problem.box.hi - problem.box.lo)
    rw = problem.box.rate_hi - problem.box.rate_lo
    q = np.array([0.0, 0.0, 0.0, ls**-2, ls**-2, 0.1**-2, pw[0] ** -2, pw[1] ** -2])
    r = rw**-2.0
    if problem.projection_q is not None:
        q = np.asarray(problem.projection_q, float)
    if problem.projection_r is not None:
        r = np.asarray(problem.projection_r, float)
    return q, r


def lqr_gains_numpy(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Reference (numpy) implementation of :func:`fishexp.planner.dynamics.lqr_gains`:
    time-varying discrete LQR gains ``K_i`` (``w = -K_i x``) by the backward Riccati
    recursion with stage weights ``Q`` (8x8) and ``R`` (2x2) and terminal weight ``Q``."""
    n = A.shape[0]
    K = np.empty((n, 2, 8))
    P = Q.copy()
    for i in range(n - 1, -1, -1):
        Ai, Bi = A[i], B[i]
        PB = P @ Bi
        Ki = np.linalg.solve(R + Bi.T @ PB, PB.T @ Ai)
        K[i] = Ki
        Acl = Ai - Bi @ Ki
        P = Q + Ai.T @ P @ Acl
        P = 0.5 * (P + P.T)
    return K


def riccati_direction(
    A: np.ndarray, B: np.ndarray, d: Derivatives, Qd: np.ndarray, Rd: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Paper metric: minimise ``a.dz + b.dw + 1/2 sum(dz^T Qd dz + dw^T Rd dw)`` over the
    linearised dynamics by a backward Riccati recursion with linear terms (discrete LQ)."""
    n = A.shape[0]
    a, b = d.gz, d.gw
    P, p = Qd.copy(), a[n].copy()
    kff = np.empty((n, 2))
    kfb = np.empty((n, 2, 8))
    for i in range(n - 1, -1, -1):
        Ai, Bi = A[i], B[i]
        PB = P @ Bi
        Quu = Rd + Bi.T @ PB
        Qux = PB.T @ Ai
        qu = b[i] + Bi.T @ p
        sol = np.linalg.solve(Quu, np.column_stack([qu, Qux]))
        kff[i], kfb[i] = -sol[:, 0], -sol[:, 1:]
        p = a[i] + Ai.T @ p + Qux.T @ kff[i]
        P = Qd + Ai.T @ P @ Ai + Qux.T @ kfb[i]
        P = 0.5 * (P + P.T)
    dz = np.zeros((n + 1, 8))
    dw = np.empty((n, 2))
    for i in range(n):
        dw[i] = kff[i] + kfb[i] @ dz[i]
        dz[i + 1] = A[i] @ dz[i] + B[i] @ dw[i]
    return dz, dw


def newton_system(
    A: np.ndarray,
    B: np.ndarray,
    K: np.ndarray,
    d: Derivatives,
    Rd: np.ndarray,
    lm_z: np.ndarray | None = None,
    lm_w: np.ndarray | None = None,
    Hdyn: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Condensed Newton system in closed-loop coordinates ``dw_i = -K_i dz_i + dv_i``.

    ``dz = S dv``, ``dw = T dv``; returns ``M = S^T H S + T^T Hw T``, ``g = S^T a + T^T b``,
    ``S`` (``(8(N+1), 2N)``) and ``T`` (``(2N, 2N)``). ``H`` = ergodic Hessian on (X, Y) with
    its per-sample 2x2 second-derivative blocks clipped positive semi-definite (the
    Gauss-Newton part ``gn^T gn`` is kept exactly: clipping the eigenvalues of the whole
    Hessian would remove curvature in the gradient's own directions and overshoot) + diagonal
    barrier Hessian; ``Hw`` = ``dt R`` blocks + diagonal rate-barrier Hessian.
    ``(gn S)^T (gn S)`` is only ``(K+1)^2`` rows deep, so no ``2(N+1)``-square Hessian is
    ever formed.

    ``lm_z`` (8) and ``lm_w`` (2) are optional Levenberg-Marquardt diagonal weights added to
    the state and rate Hessians at every sample (a trust region).
    """
    n = A.shape[0]
    m = 2 * n
    Acl = A - B @ K
    S = np.zeros((n + 1, 8, m))
    for i in range(n):
        # Only the first 2i columns of S[i] are non-zero (causality).
        S[i + 1, :, : 2 * i] = Acl[i] @ S[i, :, : 2 * i]
        S[i + 1, :, 2 * i : 2 * i + 2] = B[i]
    T = -(K @ S[:-1])
    T[np.arange(n), 0, 2 * np.arange(n)] += 1.0
    T[np.arange(n), 1, 2 * np.arange(n) + 1] += 1.0
    Sb = S[:, 3:5, :]  # (N+1, 2, m)
    Sxy = Sb.reshape(2 * (n + 1), m)  # rows X0, Y0, X1, Y1, ... as the Hessian
    Tm = T.reshape(m, m)
    Sm = S.reshape(8 * (n + 1), m)
    # Every PSD term as rows of one tall factor X (M = X^T X, one symmetric product):
    # the Gauss-Newton rows, per-sample state blocks (ergodic 2x2 on X, Y clipped PSD +
    # diagonal barrier/LM) and per-interval rate blocks (dt R + barrier + LM).
    hz = d.hz_diag.copy()
    if lm_z is not None:
        hz += lm_z
    cols = sorted({3, 4, *np.flatnonzero(np.any(hz != 0.0, axis=0)).tolist()})
    k = len(cols)
    Q = np.zeros((n + 1, k, k))
    ix, iy = cols.index(3), cols.index(4)
    if CLIP_BLOCKS:
        Q[:, [ix, ix, iy, iy], [ix, iy, ix, iy]] = d.hess_blocks.reshape(n + 1, 4)
    Q[:, np.arange(k), np.arange(k)] += hz[:, cols]
    Hw = np.zeros((n, 2, 2))
    Hw[:] = Rd
    Hw[:, 0, 0] += d.hw_diag[:, 0]
    Hw[:, 1, 1] += d.hw_diag[:, 1]
    if lm_w is not None:
        Hw[:, 0, 0] += lm_w[0]
        Hw[:, 1, 1] += lm_w[1]
    Cw = np.linalg.cholesky(0.5 * (Hw + np.swapaxes(Hw, 1, 2)))
    CT = (np.swapaxes(Cw, 1, 2) @ T).reshape(m, m)
    r, np1 = d.hess_gn.shape[0], 2 * (n + 1)
    # Two exact ways to the same M, by flop count: Gauss-Newton rows gn S in the tall factor
    # (cheap while 2N >> (K+1)^2 fails), or the position Hessian gn^T gn + the clipped 2x2
    # blocks formed first and condensed as Sxy^T H Sxy (cheaper for short horizons).
    rows_cost = r * np1 * m + (r + k * (n + 1) + m) * m * m / 2
    hess_cost = r * np1 * np1 / 2 + 2 * np1 * np1 * m + ((k - 2) * (n + 1) + m) * m * m / 2
    if GN_ROUTE == "sweep" or (GN_ROUTE == "auto" and n >= SWEEP_MIN_N):
        lam, V = np.linalg.eigh(Q)
        Qc = np.einsum("iak,ik,ibk->iab", V, np.maximum(lam, 0.0), V)  # blocks PSD-clipped
        Q8 = np.zeros((n + 1, 8, 8))
        Q8[:, np.array(cols)[:, None], np.array(cols)[None, :]] = Qc
        Hws = 0.5 * (Hw + np.swapaxes(Hw, 1, 2))
        M = _condense_sweep(Acl, B, K, S, Q8, Hws, d.hess_gn)
    elif GN_ROUTE == "hessian" or (GN_ROUTE == "auto" and hess_cost < rows_cost):
        H = d.hess_gn.T @ d.hess_gn
        # Q is block diagonal: the (X, Y) block, then decoupled non-negative diagonal entries;
        # clipping it is clipping the (X, Y) block.
        sel = [ix, iy]
        lxy, Vxy = np.linalg.eigh(Q[:, sel, :][:, :, sel])
        Qxy = np.einsum("iak,ik,ibk->iab", Vxy, np.maximum(lxy, 0.0), Vxy)
        idx = np.arange(n + 1)
        H.reshape(n + 1, 2, n + 1, 2)[idx, :, idx, :] += Qxy
        M = Sxy.T @ (H @ Sxy)
        other = [c for c in cols if c not in (3, 4)]
        if other:
            FSo = np.sqrt(np.maximum(hz[:, other], 0.0))[:, :, None] * S[:, other, :]
            X = np.concatenate([FSo.reshape(-1, m), CT], axis=0)
        else:
            X = CT
        M += X.T @ X
    else:
        lam, V = np.linalg.eigh(Q)
        Fq = V * np.sqrt(np.maximum(lam, 0.0))[:, None, :]  # Q = Fq Fq^T (blocks PSD-clipped)
        FS = (np.swapaxes(Fq, 1, 2) @ S[:, cols, :]).reshape(k * (n + 1), m)
        X = np.concatenate([d.hess_gn @ Sxy, FS, CT], axis=0)
        M = X.T @ X
    if not CLIP_BLOCKS:  # the exact (indefinite) blocks
        Lp, Ln = _split_factor(d.hess_blocks)
        LS = np.einsum("iba,ibm->iam", Lp, Sb).reshape(2 * (n + 1), m)
        M += LS.T @ LS
        LS = np.einsum("iba,ibm->iam", Ln, Sb).reshape(2 * (n + 1), m)
        M -= LS.T @ LS
    if Hdyn is not None:
        # Second-order dynamics term of the Lagrangian Hessian (exact Newton on J o P).
        ZT = np.concatenate([S[:-1], T], axis=1)  # (N, 10, m)
        HZ = np.einsum("ijk,ikm->ijm", Hdyn, ZT)
        M += ZT.reshape(10 * n, m).T @ HZ.reshape(10 * n, m)
    g = Sm.T @ d.gz.reshape(-1) + Tm.T @ d.gw.reshape(-1)
    M = 0.5 * (M + M.T)
    return M, g, Sm, Tm


def _condense_sweep(
    Acl: np.ndarray, B: np.ndarray, K: np.ndarray, S: np.ndarray, Q8: np.ndarray,
    Hw: np.ndarray, gn: np.ndarray,
) -> np.ndarray:
    """``M = S^T Q S + T^T Hw T + (gn Sxy)^T (gn Sxy)`` by backward (adjoint) sweeps, without the
    tall products: ``O(N^2)`` work for the per-sample blocks instead of ``O(N^3)``.

    With ``dz_i = sum_{j<i} Phi(i, j+1) B_j dv_j`` (``Phi`` = products of ``Acl``):
    ``V_k = Q'_k S_k + Acl_k^T V_{k+1}`` (``Q'_k = Q_k + K_k^T Hw_k K_k``) gives the row block
    ``j`` of ``S^T Q' S`` as ``B_j^T V_{j+1}``; ``T = E - K S`` adds ``blockdiag(Hw)`` and the
    cross terms ``-Hw_i K_i S_i`` (and transposes); ``Lambda_k = gn_k E_xy + Lambda_{k+1} Acl_k``
    gives the Gauss-Newton rows ``gn Sxy`` block ``j`` as ``Lambda_{j+1} B_j`` (``O(N K^2)``),
    so only ``(gn S)^T (gn S)`` remains quadratic in ``N``."""
    n = B.shape[0]
    m = 2 * n
    r = gn.shape[0]
    KS = K @ S[:-1]  # (N, 2, m)
    Kt = np.swapaxes(K, 1, 2)
    Qp = Q8.copy()
    Qp[:n] += Kt @ Hw @ K
    # V_k and Lambda_k^T obey the same recursion x_k = f_k + Acl_k^T x_{k+1}: one sweep over
    # the stacked columns [V_k | Lambda_k^T] (8 x (2N + (K+1)^2)).
    F = np.zeros((n + 1, 8, m + r))
    F[:, :, :m] = Qp @ S
    F[:, 3:5, m:] = gn.T.reshape(n + 1, 2, r)
    Acl_t = np.ascontiguousarray(np.swapaxes(Acl, 1, 2))
    W = np.empty((n, 8, m + r))  # W[j] = x_{j+1}
    x = W[n - 1] = F[n]
    for k in range(n - 1, 0, -1):
        x = W[k - 1] = F[k] + Acl_t[k] @ x
    out = np.ascontiguousarray(np.swapaxes(B, 1, 2)) @ W  # (N, 2, m + r)
    M = out[:, :, :m].reshape(m, m)
    GT = out[:, :, m:].reshape(m, r)  # (gn Sxy)^T
    R = (Hw @ KS).reshape(m, m)
    M -= R + R.T
    idx = np.arange(n)
    M.reshape(n, 2, n, 2)[idx, :, idx, :] += Hw
    M += GT @ GT.T
    return M


def _split_factor(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Lp, Ln`` with ``H = Lp Lp^T - Ln Ln^T`` for a stack of symmetric 2x2 blocks."""
    H = 0.5 * (H + np.swapaxes(H, -1, -2))
    lam, V = np.linalg.eigh(H)
    return V * np.sqrt(np.maximum(lam, 0.0))[..., None, :], V * np.sqrt(
        np.maximum(-lam, 0.0))[..., None, :]


def newton_direction(
    A: np.ndarray,
    B: np.ndarray,
    K: np.ndarray,
    d: Derivatives,
    Rd: np.ndarray,
    lm_z: np.ndarray | None = None,
    lm_w: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Unconstrained condensed Newton step (see :func:`newton_system`): ``M dv = -g``."""
    n = A.shape[0]
    M, g, Sm, Tm = newton_system(A, B, K, d, Rd, lm_z, lm_w)
    dv = _pd_solve(M, -g)
    return (Sm @ dv).reshape(n + 1, 8), (Tm @ dv).reshape(n, 2)


_QP_CACHE: dict[tuple[int, int, str, bool], Any] = {}


class _BufferedQP:
    """A cached convex QP solver (CasADi ``conic``) for ``nv`` variables, a dense Hessian and
    ``nc`` dense rows, called through a CasADi ``FunctionBuffer``: the inputs and outputs are
    numpy arrays handed over by ``memoryview`` once, so a call copies no data into CasADi
    (converting a dense numpy array to a ``DM`` costs ~50 ns per entry, more than the solve)."""

    def __init__(self, nv: int, nc: int, solver: str, identity: bool = False) -> None:
        import casadi as ca

        h = ca.Sparsity.diag(nv) if identity else ca.Sparsity.dense(nv, nv)
        sp = {"h": h, "a": ca.Sparsity.dense(nc, nv)}
        opts: dict[str, Any] = {"error_on_fail": False}
        if solver == "qpoases":
            opts.update(printLevel="none", sparse=False)
        self.f = ca.conic("pto_direction", solver, sp, opts)
        self.nv, self.nc = nv, nc
        self.buf, self.eval = self.f.buffer()
        self.arg = {n: np.zeros(self.f.nnz_in(i)) for i, n in enumerate(self.f.name_in())}
        self.arg["h"][:] = 1.0  # the identity unless a dense Hessian is passed
        self.arg["lbx"][:] = -np.inf  # no simple bounds
        self.arg["ubx"][:] = np.inf
        for i, n in enumerate(self.f.name_in()):
            self.buf.set_arg(i, memoryview(self.arg[n]))
        self.res = {n: np.zeros(self.f.nnz_out(i)) for i, n in enumerate(self.f.name_out())}
        for i, n in enumerate(self.f.name_out()):
            self.buf.set_res(i, memoryview(self.res[n]))

    def __call__(
        self, H: np.ndarray | None, g: np.ndarray, C: np.ndarray, lba: np.ndarray,
        uba: np.ndarray,
    ) -> np.ndarray | None:
        """``argmin g.x + 1/2 x^T H x`` s.t. ``lba <= C x <= uba`` (``C`` has at most ``nc``
        rows; the rest are padded free; ``H = None``: the identity of an ``identity``
        solver); ``None`` when the solver fails."""
        a, k = self.arg, C.shape[0]
        if H is not None:
            a["h"][:] = H.reshape(-1)  # symmetric: row- or column-major alike
        a["g"][:] = g
        at = a["a"].reshape(self.nv, self.nc)  # CasADi's column-major nonzeros
        at[:, :k] = C.T
        at[:, k:] = 0.0
        a["lba"][:k], a["lba"][k:] = lba, -np.inf
        a["uba"][:k], a["uba"][k:] = uba, np.inf
        self.eval()
        if not self.buf.stats().get("success", False):
            return None
        return self.res["x"].copy()


def _qp_solver(nv: int, nc: int, solver: str, identity: bool = False) -> _BufferedQP:
    """Cached :class:`_BufferedQP` for ``nv`` variables and ``nc`` rows."""
    key = (nv, nc, solver, identity)
    if key not in _QP_CACHE:
        _QP_CACHE[key] = _BufferedQP(nv, nc, solver, identity)
    return _QP_CACHE[key]


QP_SOLVER = "daqp"


def constrained_direction(
    problem: PlanProblem,
    z: np.ndarray,
    w: np.ndarray,
    M: np.ndarray,
    g: np.ndarray,
    Sm: np.ndarray,
    Tm: np.ndarray,
    hint: np.ndarray | None = None,
) -> np.ndarray | None:
    """Newton step ``dv`` with the (linear) input and rate boxes and the linearised domain as hard
    constraints: ``min g.dv + 1/2 dv^T M dv`` s.t. the barrier edges hold along the step.

    The inputs are integrators (``p_{i+1} = p_i + dt w_i``, exact in the linearisation too), so
    their box is met exactly by every point of the trial segment; the projection then only
    has to absorb second-order deviations. A bound that the iterate already violates is
    relaxed to the current value (the QP stays feasible: ``dv = 0``). ``None`` when the QP
    solver fails. ``hint`` (a boolean array, updated in place) holds the rows to start the
    working set with and receives the rows active at the solution.
    """
    n = problem.n_intervals
    bnd = _bounds(problem)
    S3 = Sm.reshape(n + 1, 8, -1)
    rows, lo, hi = [], [], []
    zi = bnd.z_index
    for j, k in enumerate(zi):
        rows.append(S3[1:, k, :])
        lo.append(np.minimum(bnd.z_lo[j], z[1:, k]) - z[1:, k])
        hi.append(np.maximum(bnd.z_hi[j], z[1:, k]) - z[1:, k])
    T3 = Tm.reshape(n, 2, -1)
    for j in range(2):
        rows.append(T3[:, j, :])
        lo.append(np.minimum(bnd.w_lo[j], w[:, j]) - w[:, j])
        hi.append(np.maximum(bnd.w_hi[j], w[:, j]) - w[:, j])
    C = np.vstack(rows)
    lba, uba = np.concatenate(lo), np.concatenate(hi)
    # Scale the variables (rate-box widths) and the rows (unit norm) for the QP solver.
    rw = problem.box.rate_hi - problem.box.rate_lo
    D = np.tile(rw, n)
    Ms = M * D[:, None] * D[None, :]
    gs = g * D
    Cs = C * D[None, :]
    rn = np.linalg.norm(Cs, axis=1)
    rn[rn == 0] = 1.0
    Cs, lba, uba = Cs / rn[:, None], lba / rn, uba / rn
    # Only the rows that can matter go to the QP solver (the working set): start from the rows
    # violated by the unconstrained step or close to their bound (and those active last
    # time), add any the solution violates, repeat. QP_IDENTITY: in y = L^T x (Ms = L L^T)
    # the Hessian is the identity and only the working rows C L^-T are formed (daqp then
    # skips its own factorisation and its per-row transformation: ~2x faster at N = 200).
    nv = Ms.shape[0]
    Linv = None
    try:
        if QP_IDENTITY:
            Linv = _lower_inverse(np.linalg.cholesky(Ms))
            c = Linv @ gs
            x = -(Linv.T @ c)
        else:
            x = np.linalg.solve(Ms, -gs)
    except np.linalg.LinAlgError:
        return None
    scale = np.maximum(uba - lba, 1e-300)
    cx = Cs @ x
    work = (cx < lba) | (cx > uba) | (np.minimum(-lba, uba) < QP_NEAR * scale)
    if hint is not None and hint.shape == work.shape:
        work |= hint
    tol = 1e-9 * scale
    for _ in range(QP_ROUNDS):
        idx = np.flatnonzero(work)
        if idx.size == 0:
            return D * x
        nc = -(-idx.size // 16) * 16  # padded: few distinct solver shapes
        if Linv is not None:
            sol = _qp_solver(nv, nc, QP_SOLVER, True)(None, c, Cs[idx] @ Linv.T, lba[idx],
                                                      uba[idx])
            if sol is None:
                return None
            x = Linv.T @ sol
        else:
            sol = _qp_solver(nv, nc, QP_SOLVER)(Ms, gs, Cs[idx], lba[idx], uba[idx])
            if sol is None:
                return None
            x = sol
        cx = Cs @ x
        viol = ((cx < lba - tol) | (cx > uba + tol)) & ~work
        if not viol.any():
            if hint is not None and hint.shape == work.shape:
                hint[:] = (cx <= lba + 1e-6 * scale) | (cx >= uba - 1e-6 * scale)
            return D * x
        work |= viol
    return None


#: Larger condensed systems use the barrier alone (unconstrained step): a dense QP with
#: ~1200 variables and hundreds of active rows costs ~1 s per solve.
QP_MAX_VARIABLES = 400
SINGLE_THREAD_MAX_N = 200  # one BLAS thread up to this horizon (small products)
QP_NEAR = 0.2  # rows whose slack is below this fraction of their range join the working set
QP_ROUNDS = 6
QP_IDENTITY = True  # solve the QP in Cholesky coordinates (identity Hessian)
QP_HINT = False  # start the working set with the rows active at the previous direction


def _lower_inverse(L: np.ndarray) -> np.ndarray:
    """Inverse of a lower-triangular matrix by 2x2 block recursion,
    ``[[A, 0], [C, D]]^-1 = [[A^-1, 0], [-D^-1 C A^-1, D^-1]]``: matrix products only (~n^3/3
    flops, ~8x fewer than a general ``inv``; numpy has no triangular inverse)."""
    n = L.shape[0]
    if n <= 64:
        return np.linalg.inv(L)
    h = n // 2
    Ai, Di = _lower_inverse(L[:h, :h]), _lower_inverse(L[h:, h:])
    out = np.zeros_like(L)
    out[:h, :h], out[h:, h:] = Ai, Di
    out[h:, :h] = -Di @ (L[h:, :h] @ Ai)
    return out


def _pd_solve(M: np.ndarray, rhs: np.ndarray, assume_pd: bool = False) -> np.ndarray:
    """Solve ``M x = rhs`` for a (numerically) positive definite ``M``, adding a growing
    diagonal shift until a Cholesky factorisation succeeds. ``assume_pd`` (``M`` is PD by
    construction) tries a plain LU solve first. numpy has no triangular solve, so the
    factorisation only certifies definiteness; the solve is one LU."""
    if assume_pd:
        try:
            x = np.linalg.solve(M, rhs)
            if np.all(np.isfinite(x)) and float(x @ rhs) > 0.0:
                return x
        except np.linalg.LinAlgError:
            pass
    scale = max(float(np.max(np.abs(np.diag(M)))), 1e-300)
    shift = 0.0
    for _ in range(12):
        Ms = M + shift * np.eye(M.shape[0])
        try:
            np.linalg.cholesky(Ms)
        except np.linalg.LinAlgError:
            shift = max(10.0 * shift, 1e-12 * scale)
            continue
        return np.linalg.solve(Ms, rhs)
    raise PlanningError("pto: the condensed Newton matrix could not be made positive definite")


# --------------------------------------------------------------------------- initial guess
def _ramp_rates(problem: PlanProblem, target: np.ndarray) -> np.ndarray:
    """Rates that drive the inputs from ``z0`` to ``target`` as fast as the rate box allows
    (with the barrier margin), then hold them."""
    n, dt = problem.n_intervals, problem.dt
    m = problem.barrier_margin
    rw = problem.box.rate_hi - problem.box.rate_lo
    rlo = problem.box.rate_lo + 2 * m * rw
    rhi = problem.box.rate_hi - 2 * m * rw
    p = problem.z0[6:8].copy()
    w = np.zeros((n, 2))
    for i in range(n):
        if np.array_equal(p, target):  # arrived: the remaining rates are exactly zero
            break
        w[i] = np.clip((target - p) / dt, rlo, rhi)
        p = p + dt * w[i]
    return w


def candidate_rates(problem: PlanProblem) -> list[np.ndarray]:
    """Constant-turn candidates — inputs ramped to a grid of (thrust, turn) targets inside the
    box — then the zero rates. The landscape has many local minima (NOTES): a cheap
    multi-start of the initial guess pays for itself. Ordered by priority for the multi-start:
    low thrust first and, per thrust, the tightest turns first (the best plans found spiral
    around the peak with the turn input bang-bang on its bounds)."""
    box, m = problem.box, problem.barrier_margin
    lo, hi = box.lo + 2 * m * (box.hi - box.lo), box.hi - 2 * m * (box.hi - box.lo)
    ti, fi = TURN_INDEX[problem.inputs], THRUST_INDEX[problem.inputs]
    cands = []
    turns = [lo[ti] + f * (hi[ti] - lo[ti]) for f in (0.0, 1.0, 0.15, 0.85, 0.3, 0.7, 0.5)]
    p0 = problem.z0[6:8]
    thrusts = sorted({float(np.clip(p0[fi], lo[fi], hi[fi])), *(
        lo[fi] + f * (hi[fi] - lo[fi]) for f in (0.0, 0.02, 0.1, 0.3))})
    for th in thrusts:
        for tu in turns:
            target = np.empty(2)
            target[ti], target[fi] = tu, th
            cands.append(_ramp_rates(problem, target))
    cands.append(np.zeros((problem.n_intervals, 2)))
    return cands


def initial_guess(problem: PlanProblem, hz: Horizon) -> tuple[np.ndarray, np.ndarray]:
    """The user's rates if given, else the lowest-J candidate of :func:`candidate_rates`."""
    if problem.initial_rates is not None:
        w = np.asarray(problem.initial_rates, float)
        return hz.rollout(problem.z0, w), w
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    for w in candidate_rates(problem):
        z = hz.rollout(problem.z0, w)
        if not np.all(np.isfinite(z)):
            continue
        J = objective_parts(problem, z, w).objective
        if np.isfinite(J) and (best is None or J < best[0]):
            best = (J, z, w)
    if best is None:
        raise PlanningError("pto: every initial guess gives a non-finite trajectory")
    return best[1], best[2]


# --------------------------------------------------------------------------- the iteration
def _record(it: int, parts: Any, step: float, dder: float) -> dict[str, float]:
    return {
        "iteration": it,
        "objective": parts.objective,
        "ergodic_metric": parts.ergodic_metric,
        "control_effort": parts.control_effort,
        "step": step,
        "dir_derivative": dder,
    }


class _Context:
    """What every run of one problem shares: dynamics, weights, limits."""

    def __init__(self, problem: PlanProblem) -> None:
        self.problem = problem
        n = self.n = problem.n_intervals
        self.hz = horizon(problem.model, problem.inputs, problem.dt, problem.substeps, n)
        dt = problem.dt
        self.Rd = dt * problem.control_weight
        qp, rp = projection_weights(problem)
        self.Qp, self.Rp = dt * np.diag(qp), dt * np.diag(rp)
        self.Qd = dt * np.eye(8)  # paper metric: Q = I on the state
        # Levenberg-Marquardt shape (box-normalised inputs and rates).
        self.lm_shape_p = (problem.box.hi - problem.box.lo) ** -2.0
        self.lm_shape_w = (problem.box.rate_hi - problem.box.rate_lo) ** -2.0
        bnd = _bounds(problem)
        ni = 2 if problem.domain_barrier else 0  # input entries follow X, Y in the bounds
        self.limits = np.concatenate([bnd.z_lo[ni:], bnd.z_hi[ni:], bnd.w_lo, bnd.w_hi])

    def project(self, alpha: np.ndarray, mu: np.ndarray, K: np.ndarray):
        # The paper's metric ignores the bounds, so its steps cross them by a lot and a
        # saturated projection would no longer follow the direction: barrier only there.
        saturate = SATURATE and self.problem.descent == "newton"
        return self.hz.project(self.problem.z0, alpha, mu, K, self.limits if saturate else None)


class _Run:
    """One PTO descent from one initial guess, advanced an iteration at a time."""

    def __init__(self, ctx: _Context, z: np.ndarray, w: np.ndarray) -> None:
        self.ctx = ctx
        self.z, self.w = z, w
        self.parts = objective_parts(ctx.problem, z, w)
        self.history = [_record(0, self.parts, 0.0, float("nan"))]
        self.lm = LM_INITIAL
        self.done: str | None = None  # stopping message once finished
        self.converged = False
        self.error: PlanningError | None = None
        self.retries = 0  # consecutive line-search failures (newton: LM raised each time)
        self.active: np.ndarray | None = None  # QP rows active at the last direction (QP_HINT)

    @property
    def objective(self) -> float:
        return self.parts.objective

    def _finish(self, converged: bool, message: str) -> None:
        self.converged, self.done = converged, message

    def _newton(self, A, B, K, d) -> tuple[np.ndarray, np.ndarray, float]:
        ctx, problem, n = self.ctx, self.ctx.problem, self.ctx.n
        check_finite("pto ergodic Hessian", d.hess_gn, d.hess_blocks)
        Hdyn = None
        if EXACT_HESSIAN:
            mu = np.empty((n, 8))  # multiplier of step i's output z_{i+1}
            mu[n - 1] = d.gz[n]
            for i in range(n - 1, 0, -1):
                mu[i - 1] = d.gz[i] - K[i].T @ d.gw[i] + (A[i] - B[i] @ K[i]).T @ mu[i]
            Hdyn = ctx.hz.lagrangian_hessians(self.z, self.w, mu)
        if Hdyn is None and CLIP_BLOCKS:
            # Positive definite by construction: the LM term goes straight into the system.
            lm_z = np.zeros(8)
            lm_z[6:8] = self.lm * ctx.lm_shape_p
            M, g, Sm, Tm = newton_system(A, B, K, d, ctx.Rd, lm_z, self.lm * ctx.lm_shape_w)
        else:
            M0, g, Sm, Tm = newton_system(A, B, K, d, ctx.Rd, None, None, Hdyn)
            Sp = Sm.reshape(n + 1, 8, -1)[:, 6:8, :].reshape(2 * (n + 1), -1)
            Dlm = Sp.T @ (np.tile(ctx.lm_shape_p, n + 1)[:, None] * Sp) + Tm.T @ (
                np.tile(ctx.lm_shape_w, n)[:, None] * Tm
            )
            while True:  # raise the LM weight until the model is positive definite
                M = M0 + self.lm * Dlm
                try:
                    np.linalg.cholesky(M)
                    break
                except np.linalg.LinAlgError:
                    self.lm = min(max(self.lm * 10.0, 1e-6), LM_MAX)
                    if self.lm >= LM_MAX:
                        break
        dv = None
        if CONSTRAINED and 2 * n <= QP_MAX_VARIABLES:
            if QP_HINT and self.active is None:
                self.active = np.zeros(n * (len(_bounds(problem).z_index) + 2), bool)
            hint = self.active if QP_HINT else None
            dv = constrained_direction(problem, self.z, self.w, M, g, Sm, Tm, hint)
        if dv is None:
            dv = _pd_solve(M, -g, assume_pd=Hdyn is None and CLIP_BLOCKS)
        pred = -float(g @ dv + 0.5 * dv @ M @ dv)
        return (Sm @ dv).reshape(n + 1, 8), (Tm @ dv).reshape(n, 2), pred

    def iterate(self) -> None:
        """One PTO iteration (no-op once finished); failures end the run with ``error``."""
        if self.done is not None:
            return
        try:
            self._iterate()
        except PlanningError as e:
            self.error = e
            self._finish(False, str(e))

    def _iterate(self) -> None:
        ctx, problem = self.ctx, self.ctx.problem
        z, w, parts = self.z, self.w, self.parts
        it = len(self.history)
        A, B = ctx.hz.linearize(z, w)
        newton = problem.descent == "newton"
        d = derivatives(problem, z, w, hessian=newton)
        check_finite("pto linearisation", A, B, d.gz, d.gw)
        K = lqr_gains(A, B, ctx.Qp, ctx.Rp)
        if newton:
            dz, dw, pred = self._newton(A, B, K, d)
        else:
            dz, dw = riccati_direction(A, B, d, ctx.Qd, ctx.Rd)
            pred = float("nan")
        check_finite("pto descent direction", dz, dw)
        dder = float(np.sum(d.gz * dz) + np.sum(d.gw * dw))
        if abs(dder) < problem.tolerance:
            self._finish(True, f"|DJ.zeta| = {abs(dder):.3g} < tolerance")
            return
        if dder > 0:
            raise PlanningError(
                f"pto: not a descent direction (DJ.zeta = {dder:.3g}) at iteration {it}"
            )
        gamma, accepted = 1.0, None
        for _ in range(MAX_BACKTRACKS):
            zt, wt = ctx.project(z + gamma * dz, w + gamma * dw, K)
            if np.all(np.isfinite(zt)) and np.all(np.isfinite(wt)):
                pt = objective_parts(problem, zt, wt)
                if np.isfinite(pt.objective) and (
                    pt.objective <= parts.objective + ARMIJO_SLOPE * gamma * dder
                ):
                    accepted = (zt, wt, pt)
                    break
            gamma *= ARMIJO_SHRINK
        if accepted is not None and gamma >= 0.999 and EXPAND > 0 and newton:
            # Expanding line search: along directions of negative or small curvature the PD
            # model under-steps (actual decrease ~ twice the predicted one); try longer steps
            # while they keep decreasing J.
            for _ in range(EXPAND):
                g2 = 2.0 * gamma
                zt, wt = ctx.project(z + g2 * dz, w + g2 * dw, K)
                if not (np.all(np.isfinite(zt)) and np.all(np.isfinite(wt))):
                    break
                pt = objective_parts(problem, zt, wt)
                if not (np.isfinite(pt.objective) and pt.objective < accepted[2].objective):
                    break
                gamma, accepted = g2, (zt, wt, pt)
        if accepted is None:
            # Near a stationary point rounding alone can defeat Armijo: that is convergence.
            if abs(dder) <= 1e-8 * max(abs(parts.objective), 1e-300):
                self._finish(True, "line search at rounding level")
                return
            if newton and self.retries < LM_RETRIES:
                # Shorter, better-modelled steps: raise the LM weight and try again.
                self.retries += 1
                self.lm = min(max(self.lm * 100.0, 1e-3), LM_MAX)
                return
            raise PlanningError(
                f"pto: the line search cannot decrease J at iteration {it} "
                f"(J = {parts.objective:.6g}, DJ.zeta = {dder:.3g})"
            )
        if newton:
            # Trust-region bookkeeping on the ratio of actual to predicted decrease.
            rho = (parts.objective - accepted[2].objective) / max(pred, 1e-300)
            if gamma >= 0.999 and rho > 0.75:  # (gamma > 1: expanded)
                self.lm = max(self.lm / 4.0, LM_MIN)
            elif not (gamma >= 0.999 and rho > 0.25):
                self.lm = min(self.lm * (4.0 if gamma < 0.1 else 2.0), LM_MAX)
        self.retries = 0
        J_old = parts.objective
        self.z, self.w, self.parts = accepted
        self.history.append(_record(it, self.parts, gamma, dder))
        if gamma >= 0.999 and abs(J_old - self.parts.objective) <= REL_CHANGE_TOL * abs(J_old):
            self._finish(True, "relative objective change below 1e-10")


def _starts(
    ctx: _Context, by_priority: bool = False, limit: int | None = None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Distinct finite initial guesses (the user's only, when given): lowest objective first,
    or in the priority order of :func:`candidate_rates` (``by_priority``, the multi-start;
    then only the first ``limit`` distinct ones are simulated)."""
    problem = ctx.problem
    if problem.initial_rates is not None:
        w = np.asarray(problem.initial_rates, float)
        return [(ctx.hz.rollout(problem.z0, w), w)]
    scored = []
    for w in candidate_rates(problem):
        if by_priority and limit is not None and len(scored) >= limit:
            break
        if by_priority and any(np.array_equal(w, s[3]) for s in scored):
            continue  # a duplicate (e.g. a zero-turn target = the zero rates)
        z = ctx.hz.rollout(problem.z0, w)
        if not np.all(np.isfinite(z)):
            continue
        J = objective_parts(problem, z, w).objective
        if np.isfinite(J):
            scored.append((J, len(scored), z, w))
    if not by_priority:
        scored.sort(key=lambda s: (s[0], s[1]))
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for _, _, z, w in scored:  # drop duplicates (e.g. a zero-turn target = the zero rates)
        if not any(np.array_equal(w, w2) for _, w2 in out):
            out.append((z, w))
    return out


def solve_pto(problem: PlanProblem, callback: Callback | None = None) -> PlanResult:
    """Run PTO on ``problem`` with its ``descent`` metric; see the module docstring.

    With the ``newton`` metric and no user guess, the descent starts from every candidate
    guess (:func:`candidate_rates`) and keeps the best ones after a few iterations
    (:data:`MULTI_START`); the returned history is that of the winning start.
    """
    from fishexp.planner._blas import single_thread

    if problem.n_intervals > SINGLE_THREAD_MAX_N:  # big dense products: threads pay off
        return _solve_pto(problem, callback)
    with single_thread():
        return _solve_pto(problem, callback)


def _solve_pto(problem: PlanProblem, callback: Callback | None = None) -> PlanResult:
    t_build = time.perf_counter()
    ctx = _Context(problem)
    build_time = time.perf_counter() - t_build

    t0 = time.perf_counter()
    n_starts = problem.starts or min(
        MULTI_START_MAX, max(MULTI_START_MIN, round(MULTI_START_MAX * 50 / problem.n_intervals))
    )
    multi = problem.descent == "newton" and problem.initial_rates is None and n_starts > 1
    # One start: the lowest-J candidate (as riccati and direct); several: by priority.
    starts = _starts(ctx, by_priority=multi, limit=n_starts if multi else None)
    if not starts:
        raise PlanningError("pto: every initial guess gives a non-finite trajectory")
    check_finite("pto initial guess", *starts[0])
    if multi:
        starts = starts[:n_starts]
        multi = len(starts) > 1
    runs = [_Run(ctx, z, w) for z, w in (starts if multi else starts[:1])]
    if multi:
        for iters, keep in MULTI_START:
            for r in runs:
                for _ in range(min(iters, problem.max_iterations - len(r.history) + 1)):
                    r.iterate()
            ok = [r for r in runs if r.error is None] or runs
            runs = sorted(ok, key=lambda r: r.objective)[:keep]
    run = runs[0]
    reported = 0

    def report() -> None:
        nonlocal reported
        if callback is not None:
            for h in run.history[reported:]:
                callback(h)
        reported = len(run.history)

    report()
    while run.done is None and len(run.history) <= problem.max_iterations:
        run.iterate()
        report()
    message = run.done or f"maximum iterations ({problem.max_iterations}) reached"
    result = PlanResult(
        t=problem.t, z=run.z, w=run.w, history=run.history, converged=run.converged,
        message=message, solve_time_s=time.perf_counter() - t0, build_time_s=build_time,
        objective=run.objective, ergodic_metric=run.parts.ergodic_metric,
        control_effort=run.parts.control_effort, barrier=run.parts.barrier,
        method=f"pto-{problem.descent}",
    )
    if run.error is not None:
        run.error.result = result
        raise run.error
    return result
