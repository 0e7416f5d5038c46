"""The NMPC's transcription, shared by the three solvers so that they solve the same problem.

* multiple shooting over ``N = horizon_steps`` intervals of ``delta = sample_time``, each
  integrated by ``substeps`` RK4 steps of the controller model (the simplified model);
* the shooting state is augmented with the input applied on the previous interval,
  ``z_k = [x_k, p_{k-1}]``, so that the rate limit ``|p_k - p_{k-1}| <= rate * delta`` and the
  control-horizon hold ``p_k = p_{k-1}`` for ``k >= Nc`` (paper eq. 37) are *stage-local*
  constraints. That keeps the OCP structure that fatrop and hpipm exploit, and the very first
  input is rate-limited against the input applied just before the horizon (``z_0 = [x, p_prev]``
  is fixed by equal bounds);
* variables ordered ``[z_0, p_0, z_1, p_1, ..., z_{N-1}, p_{N-1}, z_N]``; constraints ordered
  per stage ``[z_{k+1} - F(z_k, p_k)  (8 gap rows), p_k - z_k[6:8]  (2 rate rows), limits]``
  where the optional limit rows impose the other parametrisation's limits
  (:func:`input_limit_rows`: ``u(p_k)`` in the u box, or the implied alpha and its rates);
* the parameter vector is ``P = [ref_1, ..., ref_N, theta]``, ``theta`` only with the
  offset-free parametric model (:mod:`fishexp.tracking.parametric`);
* generous bounds on the predicted body velocities (paper eq. 38,
  :func:`fishexp.tracking.stability.state_bounds`) keep the iterates where the explicit RK4
  prediction is finite;
* cost ``sum_{k=0}^{N-1} e_{k+1}^T Q e_{k+1} + u_k^T R u_k`` with ``e = [X, Y, psi] - ref`` at the
  shooting nodes 1..N (node 0 is the fixed measurement) and ``u = (u1, u2)`` of eq. 43, computed
  from alpha in the ``alpha`` parametrisation; no terminal cost. The cost is a sum of squares
  ``||r(w)||^2``, which gives RTI its Gauss-Newton Hessian for free.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fishexp.input_limits import alpha_of_u
from fishexp.model import alpha_to_u, rk4_step
from fishexp.tracking.parametric import N_THETA, shooting_map
from fishexp.tracking.problem import ControlProblem, Matrix
from fishexp.tracking.stability import state_bounds

NZ = 8  # augmented shooting state [vx, vy, omega, X, Y, psi, p_prev1, p_prev2]
NP = 2  # inputs per stage
#: The u box rows sit this fraction of the box width inside it: the solvers' ~1e-8 constraint
#: tolerance then lands inside the real box.
U_BOX_TIGHTENING = 1e-4


class Layout:
    """Index arithmetic of the stage-wise variable vector."""

    def __init__(self, n: int, n_extra: int = 0) -> None:
        self.n = n
        self.nw = n * (NZ + NP) + NZ
        #: constraint rows per stage: gaps, rates and ``n_extra`` input-limit rows
        self.g_stage = NZ + NP + n_extra
        self.ng = n * self.g_stage

    def z(self, k: int) -> slice:
        s = k * (NZ + NP)
        return slice(s, s + NZ)

    def u(self, k: int) -> slice:
        s = k * (NZ + NP) + NZ
        return slice(s, s + NP)



def _weight_root(m: Matrix) -> np.ndarray:
    """``L`` with ``L^T L = M`` for a symmetric PSD ``M`` (eigen-decomposition, so a singular
    weight is fine)."""
    vals, vecs = np.linalg.eigh(np.asarray(m))
    return np.sqrt(np.clip(vals, 0.0, None))[:, None] * vecs.T


def input_limit_rows(problem: ControlProblem, z: Any, p: Any) -> tuple[Any, np.ndarray, np.ndarray] | None:
    """Stage-local rows ``lo <= h(z_k, p_k) <= hi`` for the limits of the *other*
    parametrisation (:mod:`fishexp.input_limits`): with ``alpha`` inputs and ``u_box``, ``u(p_k)``
    in the u box of eq. 45; with ``u`` inputs and ``alpha_box``, the implied ``alpha0(p_k),
    alpha_a(p_k)`` in the alpha box and their changes from the previous input (``z_k[6:8]``)
    within ``rate * delta`` (eq. 44). ``None`` when neither is set."""
    import casadi as ca

    if problem.u_box is not None:
        h = ca.vertcat(*alpha_to_u(p[0], p[1]))
        lo, hi = problem.u_box.lo, problem.u_box.hi
        pad = U_BOX_TIGHTENING * (hi - lo)
        lo, hi = lo + pad, hi - pad
    elif problem.alpha_box is not None:
        a0, aa = alpha_of_u(p[0], p[1])
        b0, ba = alpha_of_u(z[6], z[7])
        ab, d = problem.alpha_box, problem.sample_time
        h = ca.vertcat(a0, aa, a0 - b0, aa - ba)
        lo = np.concatenate([ab.lo, ab.rate_lo * d])
        hi = np.concatenate([ab.hi, ab.rate_hi * d])
    else:
        return None
    return ca.Function("input_limits", [z, p], [h]), lo, hi


class Transcription:
    """The symbolic OCP, shared by the three solvers."""

    def __init__(self, problem: ControlProblem) -> None:
        import casadi as ca

        self.problem = problem
        n = problem.horizon_steps
        z, p = ca.SX.sym("z", NZ), ca.SX.sym("p", NP)
        lim = input_limit_rows(problem, z, p)
        self.n_extra = 0 if lim is None else lim[1].size
        lay = self.layout = Layout(n, self.n_extra)
        # One SX function for a shooting interval, called once per stage from MX: the generated
        # code then holds the model (and its derivatives) once, not N times (NOTES, NMPC).
        if problem.parametric is None:
            self.n_theta = 0
            f = problem.controller.casadi_rhs(problem.inputs)
            xn = rk4_step(lambda x, u: f(x, u), z[:6], p, problem.sample_time, problem.substeps)
            self.F = ca.Function("F", [z, p], [ca.vertcat(xn, p)], ["z", "p"], ["zn"])
        else:  # offset-free: theta is a parameter of the NLP
            self.n_theta = N_THETA
            th = ca.SX.sym("theta", N_THETA)
            Fth = shooting_map(problem.controller, problem.inputs, problem.sample_time,
                               problem.substeps, problem.parametric.smoothing_deg)
            self.F = ca.Function("F", [z, p, th], [ca.vertcat(Fth(z[:6], p, th), p)],
                                 ["z", "p", "theta"], ["zn"])
        lq, lr = _weight_root(problem.Q), _weight_root(problem.R)
        ref = ca.SX.sym("ref", 3)
        self.res_e = ca.Function("res_e", [z, ref], [ca.mtimes(ca.DM(lq), z[3:6] - ref)])
        uu = ca.vertcat(*alpha_to_u(p[0], p[1])) if problem.inputs == "alpha" else p
        self.res_u = ca.Function("res_u", [p], [ca.mtimes(ca.DM(lr), uu)])

        w = self.w = ca.MX.sym("w", lay.nw)
        P = self.P = ca.MX.sym("P", 3 * n + self.n_theta)
        theta = [P[3 * n:]] if self.n_theta else []
        g, r = [], []
        for k in range(n):
            zk, uk, zk1 = w[lay.z(k)], w[lay.u(k)], w[lay.z(k + 1)]
            g.append(zk1 - self.F(zk, uk, *theta))
            g.append(uk - zk[6:8])
            if lim is not None:
                g.append(lim[0](zk, uk))
            r.append(self.res_e(zk1, P[3 * k : 3 * k + 3]))
            r.append(self.res_u(uk))
        self.g = ca.vertcat(*g)
        self.r = ca.vertcat(*r)
        self.f = ca.sumsqr(self.r)
        # Cheap check of a guess before it reaches a solver (see NMPC.step).
        self.gf = ca.Function("nmpc_check", [w, P], [self.g, self.f]).expand()
        # Constant bounds: gaps are equalities; rates bounded for k < Nc, zero afterwards.
        lbg, ubg = np.zeros(lay.ng), np.zeros(lay.ng)
        box = problem.box
        for k in range(problem.control_horizon_steps):
            s = k * lay.g_stage + NZ
            lbg[s : s + NP] = box.rate_lo * problem.sample_time
            ubg[s : s + NP] = box.rate_hi * problem.sample_time
        if lim is not None:
            for k in range(n):
                s = k * lay.g_stage + NZ + NP
                lbg[s : s + self.n_extra], ubg[s : s + self.n_extra] = lim[1], lim[2]
        self.lbg, self.ubg = lbg, ubg
        self.equality = [bool(v) for v in (lbg == ubg)]
        lbw, ubw = np.full(lay.nw, -np.inf), np.full(lay.nw, np.inf)
        vel = state_bounds(problem.controller, box, problem.sample_time, problem.substeps)
        for k in range(n):
            lbw[lay.u(k)], ubw[lay.u(k)] = box.lo, box.hi
            s = lay.z(k + 1).start  # z_0 is fixed to the measurement instead
            lbw[s : s + 3], ubw[s : s + 3] = -vel, vel
        self.lbw, self.ubw = lbw, ubw
