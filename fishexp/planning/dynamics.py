"""Discrete dynamics ``z_{i+1} = F(z_i, w_i)`` as cached CasADi functions.

``F`` is RK4 (``substeps`` per ``dt``) of the augmented model with ``w`` held. Everything the
planners evaluate along a horizon is one CasADi call over all time steps: Jacobians through
``Function.map``, roll-outs and the projection operator through ``Function.mapaccum``. The
functions are built once per ``(model, inputs, dt, substeps, jit)`` and cached in the process;
with ``jit`` they are compiled to C once per machine (:mod:`fishexp.jitcache`): ~5 s, then the
Jacobians run ~8x faster than in CasADi's VM. Any failure to compile falls back to the VM.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from fishexp.model import FishModel, Inputs, rk4_step
from fishexp.planning.buffered import BufferedFunction


@dataclass(frozen=True)
class StepFunctions:
    """The one-interval functions of a problem shape."""

    F_sym: Any  # (z, w) -> z_next, differentiable (SX): for symbolic use (direct)
    F: Any  # (z, w) -> z_next
    FJ: Any  # (z, w) -> (z_next, A, B)
    P: Any  # (z, alpha, mu, K, lim) -> (z_next, w): one step of the projection operator


_STEP_CACHE: dict[tuple[Any, ...], StepFunctions] = {}
_HORIZON_CACHE: dict[tuple[Any, ...], Horizon] = {}
_LQR_CACHE: dict[tuple[int, bool], BufferedFunction] = {}
_LQR_STEP: dict[bool, Any] = {}


def _compiled(key: tuple[Any, ...], funcs: list[Any]) -> tuple[list[Any] | None, float]:
    """The functions compiled into one shared library (disk cache) and the seconds the compile
    took now (0 when cached); ``None`` when compiling fails (no C compiler, ...)."""
    try:
        import casadi as ca

        from fishexp.jitcache import compiled_library, default_cache_dir, hash_key

        def generate(path: Any) -> None:
            cg = ca.CodeGenerator(path.name, {"with_header": False})
            for f in funcs:
                cg.add(f)
            cg.generate(str(path.parent) + os.sep)

        lib, seconds = compiled_library(
            default_cache_dir(), hash_key("planner-step", key, ca.CasadiMeta.version()), "plan_step", generate
        )
        return [ca.external(f.name(), str(lib)) for f in funcs], seconds
    except Exception:  # any failure to compile means: run in the VM
        return None, 0.0


def step_functions(
    model: FishModel, inputs: Inputs, dt: float, substeps: int, jit: bool
) -> tuple[StepFunctions, float]:
    """The cached step functions of a problem shape, and the seconds spent compiling them in
    this call (0 when they were cached or are not compiled)."""
    key = (model, inputs, float(dt), int(substeps))
    if (*key, jit) in _STEP_CACHE:
        return _STEP_CACHE[(*key, jit)], 0.0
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
        "P", [z, alpha, mu, K, lim], [F(z, wp), wp], ["z", "alpha", "mu", "K", "lim"], ["zn", "w"]
    )
    seconds = 0.0
    fns = StepFunctions(F, F, FJ, P)
    if jit:
        compiled, seconds = _compiled(key, [F, FJ, P])
        if compiled is not None:
            fns = StepFunctions(F, *compiled)
    _STEP_CACHE[(*key, jit)] = fns
    return fns, seconds


class Horizon:
    """The discrete dynamics over ``N`` intervals, all evaluated with one CasADi call each."""

    def __init__(self, steps: StepFunctions, n: int) -> None:
        self.n = n
        self.F = steps.F
        self._jac = BufferedFunction(steps.FJ.map(n))
        self._roll = BufferedFunction(steps.F.mapaccum("roll", n))
        self._proj = BufferedFunction(steps.P.mapaccum("proj", n))

    def linearize(self, z: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A_i = dF/dz``, ``B_i = dF/dw`` at ``(z_i, w_i)``: ``(N, 8, 8)``, ``(N, 8, 2)``."""
        n = self.n
        _, A, B = self._jac(z[:-1].T, w.T)
        A = np.asarray(A).reshape(8, n, 8).transpose(1, 0, 2)
        B = np.asarray(B).reshape(8, n, 2).transpose(1, 0, 2)
        return A, B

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


def horizon(
    model: FishModel, inputs: Inputs, dt: float, substeps: int, n: int, jit: bool
) -> tuple[Horizon, float]:
    """Cached :class:`Horizon` for one problem shape, and the seconds spent compiling now."""
    key = (model, inputs, float(dt), int(substeps), int(n), jit)
    if key in _HORIZON_CACHE:
        return _HORIZON_CACHE[key], 0.0
    steps, seconds = step_functions(model, inputs, dt, substeps, jit)
    _HORIZON_CACHE[key] = Horizon(steps, n)
    return _HORIZON_CACHE[key], seconds


def _lqr_step(jit: bool) -> tuple[Any, float]:
    """One backward Riccati step ``(P, A, B, Q, R) -> (P_prev, K)`` (8 states, 2 inputs),
    model-independent, and the seconds spent compiling it now."""
    if jit in _LQR_STEP:
        return _LQR_STEP[jit], 0.0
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
    f = ca.Function("lqr_step", [P, A, B, Q, R], [Pn, K], ["P", "A", "B", "Q", "R"], ["Pn", "K"])
    seconds = 0.0
    if jit:
        compiled, seconds = _compiled(("lqr_step", 1), [f])
        if compiled is not None:
            f = compiled[0]
    _LQR_STEP[jit] = f
    return f, seconds


def lqr_gains(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, jit: bool = False
) -> np.ndarray:
    """Time-varying discrete LQR gains ``K_i`` (``w = -K_i x``, ``(N, 2, 8)``) by the backward
    Riccati recursion with stage weights ``Q`` (8x8), ``R`` (2x2) and terminal weight ``Q``:
    one CasADi call (``mapaccum`` over the reversed horizon)."""
    n = A.shape[0]
    if (n, jit) not in _LQR_CACHE:
        step, _ = _lqr_step(jit)
        _LQR_CACHE[(n, jit)] = BufferedFunction(step.mapaccum("lqr", n))
    Ar = np.concatenate(A[::-1], axis=1)  # (8, 8N): blocks A_{N-1} | ... | A_0
    Br = np.concatenate(B[::-1], axis=1)
    _, K = _LQR_CACHE[(n, jit)](Q, Ar, Br, Q, R)
    K = np.asarray(K).reshape(2, n, 8)  # column blocks of 8, reversed time
    return K.transpose(1, 0, 2)[::-1].copy()
