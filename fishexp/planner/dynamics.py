"""Discrete dynamics ``z_{i+1} = F(z_i, w_i)`` as cached CasADi functions.

``F`` is RK4 (``substeps`` per ``dt``) of the augmented model with ``w`` held. Everything the
planners evaluate along a horizon is one CasADi call over all time steps: Jacobians through
``Function.map``, roll-outs and the projection operator through ``Function.mapaccum``. The
functions are built once per ``(model, inputs, dt, substeps[, N])`` and kept at module level.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from fishexp.model import FishModel, Inputs, rk4_step

_STEP_CACHE: dict[tuple[Any, ...], _Step] = {}

#: Compile the step functions to C (cached on disk, :mod:`fishexp.jitcache`): ~5 s once per
#: ``(model, inputs, dt, substeps)``, then Jacobians ~8x faster than CasADi's VM. Off with
#: ``FISHEXP_PLANNER_JIT=0``; any failure (no C compiler) falls back to the VM.
JIT_ENV = "FISHEXP_PLANNER_JIT"
#: Compile time of the last step-function build (0 when cached or not compiled).
last_compile_s = 0.0
_HORIZON_CACHE: dict[tuple[Any, ...], Horizon] = {}


@dataclass(frozen=True)
class _Step:
    F_sym: Any  # (z, w) -> z_next, differentiable (SX): for symbolic use (direct)
    F: Any  # (z, w) -> z_next
    FJ: Any  # (z, w) -> (z_next, A, B)
    P: Any  # (z, alpha, mu, K) -> (z_next, w): one step of the projection operator
    lagrangian_hessian: Any  # () -> (z, w, lam) -> Hessian of lam . F w.r.t. (z, w), lazily

    @property
    def H(self) -> Any:
        return self.lagrangian_hessian()


def _jit(key: tuple[Any, ...], funcs: list[Any]) -> list[Any] | None:
    """The functions compiled to one shared library (disk cache), or ``None`` on failure."""
    import os

    global last_compile_s
    if os.environ.get(JIT_ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    try:
        import casadi as ca

        from fishexp.jitcache import compiled_library, default_cache_dir, hash_key

        def generate(path: Any) -> None:
            cg = ca.CodeGenerator(path.name, {"with_header": False})
            for f in funcs:
                cg.add(f)
            cg.generate(str(path.parent) + os.sep)

        lib, last_compile_s = compiled_library(
            default_cache_dir(), hash_key("planner-step", key, ca.__version__), "plan_step",
            generate,
        )
        return [ca.external(f.name(), str(lib)) for f in funcs]
    except Exception:  # any failure to compile means: run in the VM
        return None


def _step(model: FishModel, inputs: Inputs, dt: float, substeps: int) -> _Step:
    key = (model, inputs, float(dt), int(substeps))
    if key not in _STEP_CACHE:
        import casadi as ca

        f = model.casadi_rhs(inputs, augmented=True)
        z, w = ca.SX.sym("z", 8), ca.SX.sym("w", 2)
        zn = rk4_step(lambda x, u: f(x, u), z, w, dt, substeps)
        F = ca.Function("F", [z, w], [zn], ["z", "w"], ["zn"])
        FJ = ca.Function(
            "FJ", [z, w], [zn, ca.jacobian(zn, z), ca.jacobian(zn, w)], ["z", "w"], ["zn", "A", "B"]
        )
        alpha, mu, K = ca.SX.sym("alpha", 8), ca.SX.sym("mu", 2), ca.SX.sym("K", 2, 8)
        lim = ca.SX.sym("lim", 8)  # input box lo, hi; rate box lo, hi
        # Projection: the LQR feedback pulls the trajectory toward the trial curve alpha; the
        # rate is then saturated so that rates and inputs (p_{i+1} = p_i + dt w_i, exact:
        # the inputs are integrators) stay inside their boxes. Every projected trajectory is
        # thus input- and rate-feasible, and the (stiff) barrier never has to act on them.
        wr = mu + K @ (alpha - z)
        p = z[6:8]
        wlo = ca.fmax(lim[4:6], (lim[0:2] - p) / dt)
        whi = ca.fmin(lim[6:8], (lim[2:4] - p) / dt)
        wp = ca.fmin(ca.fmax(wr, wlo), whi)
        P = ca.Function(
            "P", [z, alpha, mu, K, lim], [F(z, wp), wp], ["z", "alpha", "mu", "K", "lim"],
            ["zn", "w"],
        )
        hess: list[Any] = []

        def lagrangian_hessian() -> Any:
            if not hess:
                lam = ca.SX.sym("lam", 8)
                hess.append(ca.Function(
                    "H", [z, w, lam], [ca.hessian(ca.dot(lam, zn), ca.vertcat(z, w))[0]],
                    ["z", "w", "lam"], ["H"],
                ))
            return hess[0]

        F_sym = F
        compiled = _jit(key, [F, FJ, P])
        if compiled is not None:
            F, FJ, P = compiled
        _STEP_CACHE[key] = _Step(F_sym, F, FJ, P, lagrangian_hessian)
    return _STEP_CACHE[key]


class _Buffered:
    """A CasADi ``Function`` called on numpy arrays through a ``FunctionBuffer``.

    The arguments are copied into preallocated numpy arrays that CasADi reads through
    ``memoryview`` (and writes the results likewise), so a call converts nothing to ``DM``: the
    usual ``numpy -> DM -> numpy`` round trip costs ~50 ns per entry, about as much as
    evaluating the (compiled) RK4 horizon itself. Arguments and results are dense 2-D arrays as
    ``np.asarray(DM)`` would give (structural zeros of a result are filled in; an argument of
    one map step's size is repeated over the map, as CasADi does). A lock keeps
    concurrent callers of one cached function apart.
    """

    def __init__(self, f: Any) -> None:
        self.f = f
        self.buf, self.eval = f.buffer()
        self.args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        for i in range(f.n_in()):
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"{f.name()}: input {i} is not dense")
            self.buf.set_arg(i, memoryview(self.args[i]))
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self.shape_out: list[tuple[int, int]] = []
        self.index_out: list[np.ndarray | None] = []
        for i in range(f.n_out()):
            self.buf.set_res(i, memoryview(self.res[i]))
            sp = f.sparsity_out(i)
            self.shape_out.append((sp.size1(), sp.size2()))
            if sp.is_dense():
                self.index_out.append(None)
            else:  # column-major positions of the nonzeros
                rows, cols = sp.get_triplet()
                self.index_out.append(np.asarray(cols) * sp.size1() + np.asarray(rows))
        self.lock = threading.Lock()

    def __call__(self, *args: Any) -> list[np.ndarray]:
        with self.lock:
            for dst, a in zip(self.args, args, strict=True):
                a = np.asarray(a, dtype=float)
                if a.size != dst.size:  # CasADi repeats a matrix across the map
                    a = np.tile(a.reshape(a.shape[0], -1), (1, dst.size // max(a.size, 1)))
                dst[:] = a.ravel(order="F")
            self.eval()
            out = []
            for r, (m, k), idx in zip(self.res, self.shape_out, self.index_out, strict=True):
                if idx is None:
                    full = r.copy()
                else:
                    full = np.zeros(m * k)
                    full[idx] = r
                out.append(full.reshape(k, m).T)
            return out


class Horizon:
    """The discrete dynamics over ``N`` intervals, all evaluated with one CasADi call each."""

    def __init__(self, model: FishModel, inputs: Inputs, dt: float, substeps: int, n: int):
        s = _step(model, inputs, dt, substeps)
        self.n = n
        self.F = s.F
        self._jac = _Buffered(s.FJ.map(n))
        self._roll = _Buffered(s.F.mapaccum("roll", n))
        self._proj = _Buffered(s.P.mapaccum("proj", n))
        self._step = s
        self._hess: Any = None  # built on first use (exact-Hessian option only)

    def linearize(self, z: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A_i = dF/dz``, ``B_i = dF/dw`` at ``(z_i, w_i)``: ``(N, 8, 8)``, ``(N, 8, 2)``."""
        n = self.n
        _, A, B = self._jac(z[:-1].T, w.T)
        A = np.asarray(A).reshape(8, n, 8).transpose(1, 0, 2)
        B = np.asarray(B).reshape(8, n, 2).transpose(1, 0, 2)
        return A, B

    def lagrangian_hessians(self, z: np.ndarray, w: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Hessians of ``lam_{i+1} . F(z_i, w_i)`` w.r.t. ``(z_i, w_i)``: ``(N, 10, 10)``;
        ``lam`` is ``(N, 8)`` (the multiplier of each step's output)."""
        if self._hess is None:
            self._hess = self._step.H.map(self.n)
        H = np.asarray(self._hess(z[:-1].T, w.T, lam.T))
        return H.reshape(10, self.n, 10).transpose(1, 0, 2)

    def rollout(self, z0: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Open-loop simulation from ``z0`` with rates ``w`` (``(N, 2)``): ``(N+1, 8)``."""
        zs = self._roll(z0, w.T)[0].T
        return np.vstack([z0[None, :], zs])

    def project(
        self,
        z0: np.ndarray,
        alpha: np.ndarray,
        mu: np.ndarray,
        K: np.ndarray,
        limits: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The projection operator: ``w_i = mu_i + K_i (alpha_i - z_i)``, ``z_{i+1} = F(z_i, w_i)``.

        ``alpha`` is the trial state curve (``(N+1, 8)``, the last sample unused), ``mu`` the
        trial rates (``(N, 2)``), ``K`` the gains (``(N, 2, 8)``); ``limits`` =
        ``[p_lo(2), p_hi(2), w_lo(2), w_hi(2)]`` saturates the rates (default: none). Returns a
        dynamically feasible ``(z, w)``.
        """
        n = self.n
        if limits is None:
            limits = np.array([-np.inf] * 2 + [np.inf] * 2 + [-np.inf] * 2 + [np.inf] * 2)
        Kall = K.transpose(1, 0, 2).reshape(2, 8 * n)
        lim = np.repeat(np.asarray(limits, float)[:, None], n, axis=1)
        zs, ws = self._proj(z0, alpha[:-1].T, mu.T, Kall, lim)
        return np.vstack([z0[None, :], np.asarray(zs).T]), np.asarray(ws).T


_LQR_STEP: list[Any] = []
_LQR_CACHE: dict[int, Any] = {}


def _lqr_step() -> Any:
    """One backward Riccati step ``(P, A, B, Q, R) -> (P_prev, K)`` (8 states, 2 inputs),
    compiled once (model-independent) when the JIT is available."""
    if not _LQR_STEP:
        import casadi as ca

        P, A, Q = ca.SX.sym("P", 8, 8), ca.SX.sym("A", 8, 8), ca.SX.sym("Q", 8, 8)
        B, R = ca.SX.sym("B", 8, 2), ca.SX.sym("R", 2, 2)
        PB = ca.mtimes(P, B)
        S = R + ca.mtimes(B.T, PB)
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        Sinv = ca.vertcat(ca.horzcat(S[1, 1], -S[0, 1]), ca.horzcat(-S[1, 0], S[0, 0])) / det
        K = ca.mtimes(Sinv, ca.mtimes(PB.T, A))
        Pn = Q + ca.mtimes(A.T, ca.mtimes(P, A) - ca.mtimes(PB, K))
        Pn = 0.5 * (Pn + Pn.T)
        f = ca.Function("lqr_step", [P, A, B, Q, R], [Pn, K], ["P", "A", "B", "Q", "R"],
                        ["Pn", "K"])
        compiled = _jit(("lqr_step", 1), [f])
        _LQR_STEP.append(compiled[0] if compiled is not None else f)
    return _LQR_STEP[0]


def lqr_gains(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Time-varying discrete LQR gains ``K_i`` (``w = -K_i x``, ``(N, 2, 8)``) by the backward
    Riccati recursion with stage weights ``Q`` (8x8), ``R`` (2x2) and terminal weight ``Q``:
    one CasADi call (``mapaccum`` over the reversed horizon)."""
    n = A.shape[0]
    if n not in _LQR_CACHE:
        _LQR_CACHE[n] = _Buffered(_lqr_step().mapaccum("lqr", n))
    Ar = np.concatenate(A[::-1], axis=1)  # (8, 8N): blocks A_{N-1} | ... | A_0
    Br = np.concatenate(B[::-1], axis=1)
    _, K = _LQR_CACHE[n](Q, Ar, Br, Q, R)
    K = np.asarray(K).reshape(2, n, 8)  # column blocks of 8, reversed time
    return K.transpose(1, 0, 2)[::-1].copy()


def horizon(model: FishModel, inputs: Inputs, dt: float, substeps: int, n: int) -> Horizon:
    """Cached :class:`Horizon` for one problem shape."""
    key = (model, inputs, float(dt), int(substeps), int(n))
    if key not in _HORIZON_CACHE:
        _HORIZON_CACHE[key] = Horizon(model, inputs, dt, substeps, n)
    return _HORIZON_CACHE[key]
