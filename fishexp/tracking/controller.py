"""The receding-horizon controller (SPEC §5): one solve per control period, warm-started from the
shifted previous solution, falling back to it when a solve fails."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from fishexp.tracking.backends import build_backend
from fishexp.tracking.options import NmpcOptions
from fishexp.tracking.parametric import theta_nominal
from fishexp.tracking.problem import ControlProblem
from fishexp.tracking.transcription import NP, NZ


def one_line(status: object) -> str:
    """A solver status in one line: CasADi's exceptions carry several lines of call sites; the
    last says what went wrong."""
    lines = [line.strip() for line in str(status).splitlines() if line.strip()]
    return lines[-1] if lines else ""


@dataclass
class StepResult:
    """Outcome of one NMPC solve."""

    p: np.ndarray  # input to apply on the next interval (already the fallback when failed)
    success: bool
    status: str
    iterations: int
    cost: float
    solve_time_s: float
    plan: np.ndarray = field(repr=False)  # (N, 2) planned inputs


class NMPC:
    """The receding-horizon controller: one :meth:`step` per control period.

    It keeps the previous solution, shifts it by one stage for the next warm start and falls back
    to it when a solve fails. The warm start is primal for all solvers; the shifted multipliers
    are passed too, which ipopt uses (primal-dual warm start, see :data:`IPOPT_WARM_OPTIONS`) and
    fatrop ignores in casadi 3.8 (measured: identical iteration counts with and without).

    Parameters
    ----------
    problem, options
        The control problem and how it is solved.
    warm_start
        Start each solve from the shifted previous solution (``False``: from the measured state
        and previous input repeated over the horizon, for comparisons).
    """

    def __init__(self, problem: ControlProblem, options: NmpcOptions, warm_start: bool = True) -> None:
        self.problem, self.options = problem, options
        self.backend = build_backend(problem, options)
        self.layout = self.backend.tr.layout
        self.warm_start = warm_start
        self._w: np.ndarray | None = None  # current guess (shifted last solution)
        self._lam: dict[str, np.ndarray] | None = None
        self._plan: np.ndarray | None = None  # (N, 2) inputs of the last plan, shifted
        self._theta: np.ndarray | None = None  # parametric model's theta of the last step
        self.n_solves = 0

    # ------------------------------------------------------------------ warm start
    def _cold_guess(self, z0: np.ndarray) -> np.ndarray:
        lay = self.layout
        w = np.empty(lay.nw)
        for k in range(lay.n + 1):
            w[lay.z(k)] = z0
        for k in range(lay.n):
            w[lay.u(k)] = z0[6:8]
        return w

    def _shift(self) -> None:
        """Move the stored solution one stage forward (the first stage is consumed)."""
        lay = self.layout
        n, b = lay.n, NZ + NP
        if self._w is None:
            return
        w = self._w
        new = w.copy()
        new[: (n - 1) * b] = w[b : n * b]  # stages 1..N-1 -> 0..N-2
        new[(n - 1) * b : (n - 1) * b + NZ] = w[n * b : n * b + NZ]  # z_N -> z_{N-1}
        new[lay.u(n - 1)] = w[lay.u(n - 1)]  # last input held
        theta = [self._theta] if self.backend.tr.n_theta and self._theta is not None else []
        zn = np.asarray(self.backend.tr.F(w[lay.z(n)], w[lay.u(n - 1)], *theta)).ravel()
        # Extend the prediction by one interval under the held input, unless RK4 diverges there.
        new[lay.z(n)] = zn if np.all(np.isfinite(zn)) else w[lay.z(n)]
        self._w = new
        if self._lam is not None:
            lx, lg = self._lam["lam_x"].copy(), self._lam["lam_g"].copy()
            bg = lay.g_stage
            lx[: (n - 1) * b] = self._lam["lam_x"][b : n * b]
            lg[: (n - 1) * bg] = self._lam["lam_g"][bg : n * bg]
            self._lam = {"lam_x": lx, "lam_g": lg}
        if self._plan is not None:
            self._plan = np.vstack([self._plan[1:], self._plan[-1:]])

    def reset(self) -> None:
        """Forget the previous solution (the next step starts cold)."""
        self._w = self._lam = self._plan = self._theta = None
        self.n_solves = 0

    # ------------------------------------------------------------------ one control step
    def step(self, x_meas: np.ndarray, p_prev: np.ndarray, ref_nodes: np.ndarray,
             theta: np.ndarray | None = None) -> StepResult:
        """Solve the OCP from the measured state and return the input for the next interval.

        Parameters
        ----------
        x_meas
            Measured state ``[vx, vy, omega, X, Y, psi]`` (psi continuous, not wrapped).
        p_prev
            Input applied on the previous interval (rate limits are relative to it).
        ref_nodes
            Reference poses at the shooting nodes ``1..N``, shape ``(N, 3)``.
        theta
            Parameters of the offset-free prediction model (:mod:`fishexp.tracking.parametric`),
            only with ``problem.parametric``; ``None`` there: the nominal ones (the simplified
            model).

        Returns
        -------
        StepResult
            On failure (solver status, exception or non-finite numbers) ``p`` is the next input of
            the previous plan, shifted, so the caller can always apply it.
        """
        opts = self.options
        lay = self.layout
        z0 = np.concatenate([np.asarray(x_meas, float), np.asarray(p_prev, float)])
        if self._w is None or not self.warm_start:
            w0, lam = self._cold_guess(z0), None
        else:
            w0, lam = self._w.copy(), self._lam
        if not self.warm_start:
            lam = None
        w0[lay.z(0)] = z0
        bad = ~np.isfinite(w0)
        if bad.any():
            # A diverged prediction must never reach a solver (fatrop hangs on a NaN guess):
            # replace the bad entries by the cold guess and drop the multipliers.
            w0[bad] = self._cold_guess(z0)[bad]
            lam = None
        if lam is not None and not all(np.isfinite(v).all() for v in lam.values()):
            lam = None
        lbw, ubw = self.backend.tr.lbw.copy(), self.backend.tr.ubw.copy()
        lbw[lay.z(0)] = ubw[lay.z(0)] = z0
        w0 = np.clip(w0, lbw, ubw)
        P = np.asarray(ref_nodes, dtype=float).reshape(-1)
        if self.backend.tr.n_theta:
            if theta is None:
                theta = theta_nominal(self.problem.controller)
            self._theta = np.asarray(theta, dtype=float).reshape(-1)
            P = np.concatenate([P, self._theta])
        elif theta is not None:
            raise ValueError("theta needs a control problem with the parametric model")
        if not self._finite_at(w0, P):
            # The shifted prediction diverges somewhere (RK4 outside its stability region):
            # restart from the measurement held over the horizon.
            w0, lam = np.clip(self._cold_guess(z0), lbw, ubw), None
        first = self.n_solves == 0
        t0 = time.perf_counter()
        try:
            if opts.solver == "rti" and (first or not self.warm_start):
                w, lam_out, ok, status, iters, cost = self._rti_iterate(
                    w0, P, lbw, ubw, max(opts.rti_initial_iterations, opts.rti_iterations))
            elif opts.solver == "rti" and opts.rti_iterations > 1:
                w, lam_out, ok, status, iters, cost = self._rti_iterate(
                    w0, P, lbw, ubw, opts.rti_iterations)
            else:
                w, lam_out, ok, status, iters, cost = self.backend.solve(w0, lam, P, lbw, ubw)
            ok = ok and bool(np.all(np.isfinite(w))) and math.isfinite(cost)
        except Exception as exc:  # a crashing solver must never crash the closed loop
            ok, status, iters, cost = False, f"exception: {one_line(exc)}", -1, math.nan
            w, lam_out = None, None
        elapsed = time.perf_counter() - t0
        self.n_solves += 1
        if ok and w is not None and lam_out is not None:
            self._w, self._lam = w, lam_out
            self._plan = np.stack([w[lay.u(k)] for k in range(lay.n)])
        elif self._plan is None:
            # Nothing to fall back on yet: hold the previous input (always feasible).
            self._plan = np.tile(np.asarray(p_prev, float), (lay.n, 1))
            self._w, self._lam = self._cold_guess(z0), None
        p = self._project(self._plan[0], np.asarray(p_prev, float))
        plan = self._plan.copy()
        self._shift()
        return StepResult(p, ok, status, iters, cost, elapsed, plan)

    def _finite_at(self, w: np.ndarray, P: np.ndarray) -> bool:
        g, f = self.backend.tr.gf(w, P)
        return bool(np.all(np.isfinite(np.asarray(g)))) and math.isfinite(float(f))

    def _rti_iterate(
        self, w0: np.ndarray, P: np.ndarray, lbw: np.ndarray, ubw: np.ndarray, iterations: int
    ) -> tuple[np.ndarray, dict[str, np.ndarray], bool, str, int, float]:
        """Up to ``iterations`` full Gauss-Newton SQP steps (one hpipm QP each), stopping once
        the largest entry of a step is below ``rti_step_tol``: the first step of a run (a cold
        guess) and every step with ``rti_iterations > 1``."""
        w, out = w0, None
        tol = self.options.rti_step_tol
        for i in range(max(1, iterations)):
            w_new, lam, ok, status, _, cost = self.backend.solve(w, None, P, lbw, ubw)
            if not ok:
                return w_new, lam, ok, status, i + 1, cost
            step = float(np.max(np.abs(w_new - w)))
            w, out = w_new, (w_new, lam, ok, status, i + 1, cost)
            if step < tol or not self._finite_at(w_new, P):
                # Stop where the prediction diverges: linearised there, hpipm's bounds would be
                # NaN (CasADi then printed its ~300-line input dump and raised).
                break
        if out is None:  # iterations < 1 cannot happen (max(1, ...)); keep the type checker honest
            raise RuntimeError("no Gauss-Newton iteration ran")
        return out

    def _project(self, p: np.ndarray, p_prev: np.ndarray) -> np.ndarray:
        """Clip an input onto the box and the rate set around ``p_prev``. This only removes the
        solvers' tolerance-level violations (interior-point iterates can sit 1e-9 outside)."""
        box, d = self.problem.box, self.problem.sample_time
        lo = np.maximum(box.lo, p_prev + box.rate_lo * d)
        hi = np.minimum(box.hi, p_prev + box.rate_hi * d)
        return np.clip(p, lo, np.maximum(lo, hi))
