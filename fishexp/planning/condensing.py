"""The Newton system of PTO condensed over the horizon (SPEC §4 ``newton``).

In the closed-loop coordinates ``dw_i = -K_i dz_i + dv_i`` the state and rate perturbations are
linear in ``dv``: ``dz = S dv``, ``dw = T dv``. Condensing gives ``M = S^T H S + T^T Hw T`` and
``g = S^T a + T^T b`` over ``2N`` unknowns. The products of ``A_i - B_i K_i`` stay bounded over
long horizons of the open-loop unstable ``corrected`` fish, where products of ``A_i`` overflow.
Three exact routes reach the same ``M`` (they differ only in cost): ``rows`` (a tall factor
with the Gauss-Newton rows ``gn S``), ``hessian`` (the position Hessian formed first, cheaper on
short horizons) and ``sweep`` (adjoint sweeps, ``O(N^2)`` block work, for long horizons).
"""

from __future__ import annotations

import numpy as np

from fishexp.planning.options import Condensing
from fishexp.planning.problem import Derivatives


def closed_loop_sensitivities(
    A: np.ndarray, B: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``S`` (``(N+1, 8, 2N)``: ``dz_i`` per ``dv``) and ``T`` (``(N, 2, 2N)``: ``dw_i`` per ``dv``)."""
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
    return S, T


def choose_route(route: Condensing, n: int, n_rows: int, n_state_cols: int, sweep_min_n: int) -> str:
    """The concrete route of ``route`` (``"auto"``: by horizon and flop count)."""
    if route != "auto":
        return route
    if n >= sweep_min_n:
        return "sweep"
    m, np1, k = 2 * n, 2 * (n + 1), n_state_cols
    rows_cost = n_rows * np1 * m + (n_rows + k * (n + 1) + m) * m * m / 2
    hess_cost = n_rows * np1 * np1 / 2 + 2 * np1 * np1 * m + ((k - 2) * (n + 1) + m) * m * m / 2
    return "hessian" if hess_cost < rows_cost else "rows"


def newton_system(
    A: np.ndarray,
    B: np.ndarray,
    K: np.ndarray,
    d: Derivatives,
    Rd: np.ndarray,
    lm_z: np.ndarray | None = None,
    lm_w: np.ndarray | None = None,
    route: Condensing = "auto",
    sweep_min_n: int = 300,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Condensed Newton system: ``M``, ``g``, ``S`` (``(8(N+1), 2N)``) and ``T`` (``(2N, 2N)``).

    ``H`` = ergodic Hessian on (X, Y) with its per-sample 2x2 second-derivative blocks clipped
    positive semi-definite (the Gauss-Newton part ``gn^T gn`` is kept exactly: clipping the
    eigenvalues of the whole Hessian would remove curvature in the gradient's own directions and
    overshoot) + diagonal barrier Hessian (and, with the u box on ``u(alpha)``, that barrier's
    ``p1, p2`` coupling ``Derivatives.hz_cross``: without it the Newton model of the paper
    problem is wrong wherever the box is active, 94 iterations instead of 47); ``Hw`` = ``dt R``
    blocks + diagonal rate-barrier Hessian. ``(gn S)^T (gn S)`` is only ``(K+1)^2`` rows deep, so
    no ``2(N+1)``-square Hessian is formed on the ``rows`` and ``sweep`` routes. ``lm_z`` (8) and
    ``lm_w`` (2) are optional Levenberg-Marquardt diagonal weights added at every sample (a trust
    region).
    """
    if d.hess_gn is None or d.hess_blocks is None:
        raise ValueError("newton_system needs the ergodic Hessian factors")
    n = A.shape[0]
    m = 2 * n
    S, T = closed_loop_sensitivities(A, B, K)
    Sxy = S[:, 3:5, :].reshape(2 * (n + 1), m)  # rows X0, Y0, X1, Y1, ... as the Hessian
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
    Q[:, [ix, ix, iy, iy], [ix, iy, ix, iy]] = d.hess_blocks.reshape(n + 1, 4)
    Q[:, np.arange(k), np.arange(k)] += hz[:, cols]
    if d.hz_cross is not None and np.any(d.hz_cross):  # the u barrier's coupling of p1, p2
        i6, i7 = cols.index(6), cols.index(7)
        Q[:, i6, i7] += d.hz_cross
        Q[:, i7, i6] += d.hz_cross
    Hw = np.zeros((n, 2, 2))
    Hw[:] = Rd
    Hw[:, 0, 0] += d.hw_diag[:, 0]
    Hw[:, 1, 1] += d.hw_diag[:, 1]
    if lm_w is not None:
        Hw[:, 0, 0] += lm_w[0]
        Hw[:, 1, 1] += lm_w[1]
    Hws = 0.5 * (Hw + np.swapaxes(Hw, 1, 2))
    chosen = choose_route(route, n, d.hess_gn.shape[0], k, sweep_min_n)
    if chosen == "sweep":
        lam, V = np.linalg.eigh(Q)
        Qc = np.einsum("iak,ik,ibk->iab", V, np.maximum(lam, 0.0), V)  # blocks PSD-clipped
        Q8 = np.zeros((n + 1, 8, 8))
        Q8[:, np.array(cols)[:, None], np.array(cols)[None, :]] = Qc
        M = _condense_sweep(A - B @ K, B, K, S, Q8, Hws, d.hess_gn)
    else:
        CT = (np.swapaxes(np.linalg.cholesky(Hws), 1, 2) @ T).reshape(m, m)
        if chosen == "hessian":
            coupled = d.hz_cross is not None and bool(np.any(d.hz_cross))
            M = _condense_hessian(S, Sxy, Q, cols, hz, CT, d.hess_gn, coupled)
        elif chosen == "rows":
            lam, V = np.linalg.eigh(Q)
            Fq = V * np.sqrt(np.maximum(lam, 0.0))[:, None, :]  # Q = Fq Fq^T (blocks PSD-clipped)
            FS = (np.swapaxes(Fq, 1, 2) @ S[:, cols, :]).reshape(k * (n + 1), m)
            X = np.concatenate([d.hess_gn @ Sxy, FS, CT], axis=0)
            M = X.T @ X
        else:
            raise ValueError(f"unknown condensing route {chosen!r}")
    g = Sm.T @ d.gz.reshape(-1) + Tm.T @ d.gw.reshape(-1)
    M = 0.5 * (M + M.T)
    return M, g, Sm, Tm


def _condense_hessian(
    S: np.ndarray, Sxy: np.ndarray, Q: np.ndarray, cols: list[int], hz: np.ndarray,
    CT: np.ndarray, gn: np.ndarray, coupled: bool = False,
) -> np.ndarray:
    """``M`` with the position Hessian ``gn^T gn`` + clipped 2x2 blocks formed first and
    condensed as ``Sxy^T H Sxy`` (cheaper on short horizons). ``coupled``: the other columns'
    block is not diagonal (the u barrier's ``p1, p2`` coupling) and is clipped PSD as a block."""
    n1, m = S.shape[0], S.shape[2]
    H = gn.T @ gn
    # Q is block diagonal: the (X, Y) block, then decoupled non-negative diagonal entries;
    # clipping it is clipping the (X, Y) block.
    sel = [cols.index(3), cols.index(4)]
    lxy, Vxy = np.linalg.eigh(Q[:, sel, :][:, :, sel])
    Qxy = np.einsum("iak,ik,ibk->iab", Vxy, np.maximum(lxy, 0.0), Vxy)
    idx = np.arange(n1)
    H.reshape(n1, 2, n1, 2)[idx, :, idx, :] += Qxy
    M = Sxy.T @ (H @ Sxy)
    other = [c for c in cols if c not in (3, 4)]
    if other and coupled:  # Q's other block = Fo Fo^T, clipped PSD
        io = [cols.index(c) for c in other]
        lo, Vo = np.linalg.eigh(Q[:, io, :][:, :, io])
        Fo = Vo * np.sqrt(np.maximum(lo, 0.0))[:, None, :]
        FSo = np.swapaxes(Fo, 1, 2) @ S[:, other, :]
        X = np.concatenate([FSo.reshape(-1, m), CT], axis=0)
    elif other:
        FSo = np.sqrt(np.maximum(hz[:, other], 0.0))[:, :, None] * S[:, other, :]
        X = np.concatenate([FSo.reshape(-1, m), CT], axis=0)
    else:
        X = CT
    return M + X.T @ X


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
