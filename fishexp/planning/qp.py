"""The bounded Newton direction of PTO: a small dense convex QP (CasADi ``conic``, daqp).

The inputs are integrators (``p_{i+1} = p_i + dt w_i``, exact in the linearisation too), so a
box on them holds at every point of the trial segment; posing the boxes as hard constraints of
the direction leaves the projection only second-order deviations to absorb.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fishexp.input_limits import u_and_jacobian
from fishexp.planning.options import PtoOptions
from fishexp.planning.problem import PlanningError, PlanProblem

_QP_CACHE: dict[tuple[int, int], BufferedQP] = {}


class BufferedQP:
    """A cached convex QP ``min g.x + 1/2 |x|^2`` s.t. ``lba <= C x <= uba`` (identity Hessian:
    the caller poses it in Cholesky coordinates) for ``nv`` variables and ``nc`` dense rows,
    called through a CasADi ``FunctionBuffer``: inputs and outputs are numpy arrays handed over
    by ``memoryview`` once, so a call copies no data into CasADi (converting a dense numpy array
    to a ``DM`` costs ~50 ns per entry, more than the solve)."""

    def __init__(self, nv: int, nc: int) -> None:
        import casadi as ca

        sp = {"h": ca.Sparsity.diag(nv), "a": ca.Sparsity.dense(nc, nv)}
        # (casadi's stubs misdescribe FunctionBuffer.set_arg/set_res: the buffer carries its size)
        self.f = ca.conic("pto_direction", "daqp", sp, {"error_on_fail": False})
        self.nv, self.nc = nv, nc
        buffer: tuple[Any, Any] = self.f.buffer()
        self.buf, self.eval = buffer
        self.arg = {n: np.zeros(self.f.nnz_in(i)) for i, n in enumerate(self.f.name_in())}
        self.arg["h"][:] = 1.0
        self.arg["lbx"][:] = -np.inf  # no simple bounds
        self.arg["ubx"][:] = np.inf
        for i, n in enumerate(self.f.name_in()):
            self.buf.set_arg(i, self.arg[n].data)
        self.res = {n: np.zeros(self.f.nnz_out(i)) for i, n in enumerate(self.f.name_out())}
        for i, n in enumerate(self.f.name_out()):
            self.buf.set_res(i, self.res[n].data)

    def __call__(self, g: np.ndarray, C: np.ndarray, lba: np.ndarray, uba: np.ndarray) -> np.ndarray | None:
        """The solution (``C`` has at most ``nc`` rows; the rest are padded free), or ``None``
        when the solver fails."""
        a, k = self.arg, C.shape[0]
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


def _qp_solver(nv: int, nc: int) -> BufferedQP:
    key = (nv, nc)
    if key not in _QP_CACHE:
        _QP_CACHE[key] = BufferedQP(nv, nc)
    return _QP_CACHE[key]


def constrained_direction(
    problem: PlanProblem,
    options: PtoOptions,
    z: np.ndarray,
    w: np.ndarray,
    M: np.ndarray,
    g: np.ndarray,
    Sm: np.ndarray,
    Tm: np.ndarray,
) -> np.ndarray | None:
    """Newton step ``dv`` with the (linear) input and rate boxes, the linearised domain and (with
    ``problem.u_box``) the linearised u box on ``u(alpha)`` as hard constraints:
    ``min g.dv + 1/2 dv^T M dv`` s.t. the barrier edges hold along the step.

    A bound that the iterate already violates is relaxed to the current value (the QP stays
    feasible: ``dv = 0``). ``None`` when the QP solver fails.
    """
    n = problem.n_intervals
    bnd = problem.bounds
    S3 = Sm.reshape(n + 1, 8, -1)
    rows, lo, hi = [], [], []
    for j, k in enumerate(bnd.z_index):
        rows.append(S3[1:, k, :])
        lo.append(np.minimum(bnd.z_lo[j], z[1:, k]) - z[1:, k])
        hi.append(np.maximum(bnd.z_hi[j], z[1:, k]) - z[1:, k])
    T3 = Tm.reshape(n, 2, -1)
    for j in range(2):
        rows.append(T3[:, j, :])
        lo.append(np.minimum(bnd.w_lo[j], w[:, j]) - w[:, j])
        hi.append(np.maximum(bnd.w_hi[j], w[:, j]) - w[:, j])
    if bnd.u_lo is not None and bnd.u_hi is not None:  # the u box on u(alpha), linearised
        u, Ju = u_and_jacobian(z[1:, 6], z[1:, 7])
        Sp = S3[1:, 6:8, :]
        for j in range(2):
            rows.append(np.einsum("ik,ikm->im", Ju[:, j, :], Sp))
            lo.append(np.minimum(bnd.u_lo[j], u[:, j]) - u[:, j])
            hi.append(np.maximum(bnd.u_hi[j], u[:, j]) - u[:, j])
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
    # violated by the unconstrained step or close to their bound, add any the solution
    # violates, repeat. In y = L^T x (Ms = L L^T) the Hessian is the identity and only the
    # working rows C L^-T are formed (daqp then skips its own factorisation and its per-row
    # transformation: ~2x faster at N = 200).
    nv = Ms.shape[0]
    try:
        Linv = lower_inverse(np.linalg.cholesky(Ms))
    except np.linalg.LinAlgError:
        return None
    c = Linv @ gs
    x = -(Linv.T @ c)
    scale = np.maximum(uba - lba, 1e-300)
    cx = Cs @ x
    work = (cx < lba) | (cx > uba) | (np.minimum(-lba, uba) < options.qp_near * scale)
    tol = 1e-9 * scale
    for _ in range(options.qp_rounds):
        idx = np.flatnonzero(work)
        if idx.size == 0:
            return D * x
        nc = -(-idx.size // 16) * 16  # padded: few distinct solver shapes
        sol = _qp_solver(nv, nc)(c, Cs[idx] @ Linv.T, lba[idx], uba[idx])
        if sol is None:
            return None
        x = Linv.T @ sol
        cx = Cs @ x
        if not (((cx < lba - tol) | (cx > uba + tol)) & ~work).any():
            return D * x
        work |= ((cx < lba - tol) | (cx > uba + tol))
    return None


def lower_inverse(L: np.ndarray) -> np.ndarray:
    """Inverse of a lower-triangular matrix by 2x2 block recursion,
    ``[[A, 0], [C, D]]^-1 = [[A^-1, 0], [-D^-1 C A^-1, D^-1]]``: matrix products only (~n^3/3
    flops, ~8x fewer than a general ``inv``; numpy has no triangular inverse)."""
    n = L.shape[0]
    if n <= 64:
        return np.linalg.inv(L)
    h = n // 2
    Ai, Di = lower_inverse(L[:h, :h]), lower_inverse(L[h:, h:])
    out = np.zeros_like(L)
    out[:h, :h], out[h:, h:] = Ai, Di
    out[h:, :h] = -Di @ (L[h:, :h] @ Ai)
    return out


def pd_solve(M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``M x = rhs`` for an ``M`` positive definite by construction: a plain LU solve,
    and if that is not a descent (rounding on a near-singular ``M``) a growing diagonal shift
    until a Cholesky factorisation succeeds."""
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

