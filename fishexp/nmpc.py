"""NMPC tracking controller (SPEC §5, paper Section IV): problem definition and solvers.

Transcription (the same for the three solvers, so they solve the same problem):

* multiple shooting over ``N = horizon_steps`` intervals of ``delta = sample_time``, each
  integrated by ``substeps`` RK4 steps of the controller model (the simplified model);
* the shooting state is augmented with the input applied on the previous interval,
  ``z_k = [x_k, p_{k-1}]``, so that the rate limit ``|p_k - p_{k-1}| <= rate * delta`` and the
  control-horizon hold ``p_k = p_{k-1}`` for ``k >= Nc`` (paper eq. 37) are *stage-local*
  constraints. That keeps the OCP structure that fatrop and hpipm exploit, and the very first
  input is rate-limited against the input applied just before the horizon (``z_0 = [x, p_prev]``
  is fixed by equal bounds);
* variables ordered ``[z_0, p_0, z_1, p_1, ..., z_{N-1}, p_{N-1}, z_N]``; constraints ordered
  per stage ``[z_{k+1} - F(z_k, p_k)  (8 gap rows), p_k - z_k[6:8]  (2 rate rows)]``;
* generous bounds on the predicted body velocities (paper eq. 38, :func:`state_bounds`) keep
  the iterates where the explicit RK4 prediction is finite; ``substeps=None`` picks the fewest
  RK4 substeps that are stable at the top speed of the box (:func:`stable_substeps`);
* cost ``sum_{k=0}^{N-1} e_{k+1}^T Q e_{k+1} + u_k^T R u_k`` with ``e = [X, Y, psi] - ref`` at the
  shooting nodes 1..N (node 0 is the fixed measurement) and ``u = (u1, u2)`` of eq. 43, computed
  from alpha in the ``alpha`` parametrisation; no terminal cost. The cost is a sum of squares
  ``||r(w)||^2``, which gives RTI its Gauss-Newton Hessian for free.

Solvers: ``ipopt`` (converged interior point, MUMPS), ``fatrop`` (structure-exploiting interior
point) and ``rti`` (one Gauss-Newton QP per control step, solved by hpipm; optionally
``rti_iterations`` QPs per step, i.e. Gauss-Newton SQP, and a Levenberg-Marquardt damping
``rti_regularization * I`` of the Gauss-Newton Hessian, which changes the step but not the fixed
point: at convergence all three solve the same NLP). With ``jit=True`` the
NLP (or QP-data) functions are generated as C, compiled once into ``cache_dir`` and loaded from
the shared library afterwards (see :mod:`fishexp.jitcache`).
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fishexp.constraints import InputBox
from fishexp.jitcache import compiled_library, default_cache_dir, hash_key
from fishexp.model import FishModel, Inputs, alpha_to_u, rk4_step

SolverName = Literal["ipopt", "fatrop", "rti"]
SOLVERS: tuple[str, ...] = ("ipopt", "fatrop", "rti")

#: Bumped whenever the transcription changes, so stale compiled code is never loaded.
FORMULATION_VERSION = 1

NZ = 8  # augmented shooting state [vx, vy, omega, X, Y, psi, p_prev1, p_prev2]
NP = 2  # inputs per stage


def _matrix(value: Any, n: int, name: str) -> tuple[tuple[float, ...], ...]:
    """A symmetric positive semi-definite ``n x n`` weight as a hashable tuple of tuples.

    A scalar means ``value * I``, a vector a diagonal."""
    m = np.asarray(value, dtype=float)
    if m.ndim == 0:
        m = float(m) * np.eye(n)
    elif m.ndim == 1:
        m = np.diag(m)
    if m.shape != (n, n):
        raise ValueError(f"{name} must be a scalar, a length-{n} vector or {n}x{n}, got {m.shape}")
    if not np.allclose(m, m.T) or np.linalg.eigvalsh(m).min() < -1e-12:
        raise ValueError(f"{name} must be symmetric positive semi-definite")
    return tuple(tuple(float(v) for v in row) for row in m)


#: RK4's stability limit on the negative real axis, with some margin (exact: 2.785).
RK4_STABLE_STEP = 2.5


def _u_extremes(box: InputBox) -> tuple[float, float]:
    """Largest ``u1`` and ``|u2|`` reachable inside the box."""
    if box.inputs == "alpha":
        a0 = np.linspace(box.lo[0], box.hi[0], 101)
        u1, _ = alpha_to_u(a0, box.hi[1])
        u2_abs = box.hi[1] ** 2 * max(abs(box.lo[0]), abs(box.hi[0]))
        return float(np.max(u1)), float(u2_abs)
    return float(box.hi[0]), float(max(abs(box.lo[1]), abs(box.hi[1])))


def top_speed(model: FishModel, box: InputBox) -> float:
    """Steady straight-swimming speed at the largest ``u1`` of the box: ``(c1/m1) V^2 =
    K_f b1 w_a^2 u1``."""
    k = model.constants
    u1_max, _ = _u_extremes(box)
    return math.sqrt(max(model.k_force * k.b1 * model.tail_frequency**2 * u1_max * k.m1 / k.c1, 0.0))


@lru_cache(maxsize=64)
def _stiffness(model: FishModel, box: InputBox) -> float:
    """Spectral radius of the model Jacobian per unit speed (1/m), at the top speed of the box,
    straight and with a unit turn rate (CasADi derivatives). The fastest mode of the body terms
    grows linearly with the speed (sway/yaw damping through ``c2 V beta``): ~49 1/m under the
    ``paper_literal`` preset."""
    import casadi as ca

    v_top = max(top_speed(model, box), 1e-6)
    p_top = np.array([0.0, box.hi[1]]) if box.inputs == "alpha" else np.array([box.hi[0], 0.0])
    x, p = ca.SX.sym("x", 6), ca.SX.sym("p", 2)
    f = model.rhs_inputs(x, (p[0], p[1]), box.inputs)
    jac = ca.Function("fish_jacobian", [x, p], [ca.jacobian(f, x)])
    radius = 0.0
    for omega in (0.0, 1.0):
        for v in (0.5 * v_top, v_top):
            eig = np.linalg.eigvals(np.asarray(jac([v, 0.0, omega, 0.0, 0.0, 0.0], p_top)))
            radius = max(radius, float(np.abs(eig).max()))
    return radius / v_top


def stable_substeps(
    model: FishModel, box: InputBox, sample_time: float, speed: float | None = None
) -> int:
    """The fewest RK4 substeps per ``sample_time`` that keep the prediction stable up to
    ``speed`` (default: the top speed the box allows).

    Under ``paper_literal`` at ``delta = 0.1 s`` four substeps diverge above ~2 m/s, while the
    paper's u box allows ~9 m/s (19 substeps).
    """
    v = top_speed(model, box) if speed is None else speed
    return max(1, math.ceil(_stiffness(model, box) * v * sample_time / RK4_STABLE_STEP))


def state_bounds(model: FishModel, box: InputBox, sample_time: float, substeps: int) -> np.ndarray:
    """Bounds on ``|vx|, |vy|, |omega|`` of the predicted states (paper eq. 38, ``x in X``).

    Speed: twice the top speed of the box, but no more than the speed up to which the RK4
    prediction with ``substeps`` is stable. Yaw rate: twice the rate at which the Munk moment at
    that speed plus the largest tail moment balance the yaw damping. Interior-point iterates stay
    strictly inside bounds, so the solvers never evaluate the prediction where it overflows
    (fatrop 1.1.8 hangs on a NaN, ipopt stops with ``Invalid_Number_Detected``); with too few
    substeps for the reference's speed, tracking degrades instead of crashing.
    """
    k = model.constants
    v_stable = RK4_STABLE_STEP * substeps / (_stiffness(model, box) * sample_time)
    v = min(2.0 * top_speed(model, box) + 1e-3, v_stable)
    _, u2_abs = _u_extremes(box)
    km = max(abs(model.k_moment_offset), abs(model.k_moment_simplified),
             abs(model.k_moment_offset + model.k_moment_slope_per_deg * 90.0))
    moment = abs(k.G * (k.m1 - k.m2)) * v * v + km * k.b3 * model.tail_frequency**2 * u2_abs
    omega = 2.0 * math.sqrt(moment / k.c4) + 1.0
    return np.array([v, v, omega])


@dataclass(frozen=True)
class TrackProblem:
    """Everything that defines one closed-loop tracking run, independent of any config format.

    Parameters
    ----------
    controller
        Prediction model (normally the simplified model, ``simplified=True``).
    plant
        Simulated fish (normally the non-simplified model, with any mismatch already applied).
    inputs
        Input parametrisation, ``"alpha"`` (alpha0, alpha_a in rad) or ``"u"`` (u1, u2 of eq. 23).
    box
        Box and rate limits in that parametrisation.
    sample_time
        Control period ``delta`` (s); inputs are piecewise constant over it.
    horizon_steps
        Prediction horizon ``Np = Tp / delta``.
    control_horizon_steps
        ``Nc <= Np``; inputs are held constant from ``Nc`` to ``Np`` (eq. 37). ``None``: ``Np``.
    substeps
        RK4 steps per ``delta`` in the prediction. ``None``: :func:`stable_substeps` (at least 2),
        the fewest that keep RK4 stable up to the top speed of the box.
    Q, R
        Weights on ``e = [X, Y, psi] - ref`` (3x3) and on ``u = (u1, u2)`` (2x2); a scalar means a
        multiple of the identity, a vector a diagonal.
    solver
        ``"ipopt"``, ``"fatrop"`` or ``"rti"``.
    jit
        Compile the solver's functions to C (cached on disk in ``cache_dir``).
    cache_dir
        Root of the compiled-code cache; ``None``: ``$FISHEXP_CACHE`` or ``~/.cache/fishexp``.
    sim_dt
        Plant RK4 step (s); ``sample_time`` must be an integer multiple. ``None``: ``delta / 20``.
    duration
        Closed-loop simulated time (s).
    initial_offset
        ``(dX, dY, dpsi)`` added to the reference's first pose to get the plant's initial pose.
    current
        Uniform water current ``(cx, cy)`` (m/s) added to ``dX/dt, dY/dt`` of the plant.
    noise_std
        Standard deviations of the Gaussian noise on the six measured states
        ``(vx, vy, omega, X, Y, psi)`` the controller sees; a scalar applies to all six.
    max_consecutive_failures
        More failed solves than this in a row abort the run (:class:`TrackingError`).
    rti_initial_iterations
        Gauss-Newton iterations of the very first RTI step, which starts from a cold guess
        (every later step does exactly one).
    max_iterations
        Iteration limit of ipopt and fatrop.
    tol
        Convergence tolerance of ipopt and fatrop (their ``tol``).
    rti_iterations
        Gauss-Newton SQP iterations per control step of the ``rti`` solver (1: pure real-time
        iteration). More iterations stop early once the step is below ``rti_step_tol``.
    rti_step_tol
        Early stop of the Gauss-Newton iterations: largest entry of the step.
    rti_regularization
        Levenberg-Marquardt term ``rho I`` added to the Gauss-Newton Hessian of ``rti`` (0: plain
        Gauss-Newton). It damps the step of each QP without moving the fixed point of the
        iterations (a KKT point of the same NLP). Under the plant's K_moment mismatch the optimum
        chatters between the bias bounds and one full Gauss-Newton step per control period
        follows it badly (18 cm RMSE on the benchmark's figure-eight); ``0.2`` gives 4 cm at the
        same ~0.7 ms per step (``benchmarks/README.md``).
    """

    controller: FishModel
    plant: FishModel
    inputs: Inputs
    box: InputBox
    sample_time: float = 1.0
    horizon_steps: int = 15
    control_horizon_steps: int | None = None
    substeps: int | None = None
    Q: Any = 0.9
    R: Any = 0.001
    solver: SolverName = "ipopt"
    jit: bool = False
    cache_dir: Path | None = None
    sim_dt: float | None = None
    duration: float = 120.0
    initial_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    current: tuple[float, float] = (0.0, 0.0)
    noise_std: Any = 0.0
    max_consecutive_failures: int = 5
    rti_initial_iterations: int = 10
    max_iterations: int = 200
    tol: float = 1e-6
    rti_iterations: int = 1
    rti_step_tol: float = 1e-6
    rti_regularization: float = 0.0

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        if self.inputs not in ("alpha", "u"):
            raise ValueError(f"inputs must be 'alpha' or 'u', got {self.inputs!r}")
        if self.box.inputs != self.inputs:
            raise ValueError(f"box is for {self.box.inputs!r} inputs, the problem uses {self.inputs!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        if not self.sample_time > 0:
            raise ValueError("sample_time must be positive")
        if int(self.horizon_steps) < 1:
            raise ValueError("horizon_steps must be >= 1")
        put("horizon_steps", int(self.horizon_steps))
        nc = self.horizon_steps if self.control_horizon_steps is None else int(self.control_horizon_steps)
        if not 1 <= nc <= self.horizon_steps:
            raise ValueError(f"control_horizon_steps must be in [1, {self.horizon_steps}], got {nc}")
        put("control_horizon_steps", nc)
        if self.substeps is None:
            put("substeps", max(2, stable_substeps(self.controller, self.box, self.sample_time)))
        if int(self.substeps) < 1:
            raise ValueError("substeps must be >= 1")
        put("substeps", int(self.substeps))
        put("Q", _matrix(self.Q, 3, "Q"))
        put("R", _matrix(self.R, 2, "R"))
        sim_dt = self.sample_time / 20.0 if self.sim_dt is None else float(self.sim_dt)
        ratio = self.sample_time / sim_dt
        if sim_dt <= 0 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"sample_time {self.sample_time} is not an integer multiple of sim_dt {sim_dt}")
        put("sim_dt", sim_dt)
        if not self.duration > 0:
            raise ValueError("duration must be positive")
        put("initial_offset", tuple(float(v) for v in self.initial_offset))
        put("current", tuple(float(v) for v in self.current))
        noise = np.broadcast_to(np.asarray(self.noise_std, dtype=float), (6,))
        if (noise < 0).any():
            raise ValueError("noise_std must be >= 0")
        put("noise_std", tuple(float(v) for v in noise))
        if self.cache_dir is not None:
            put("cache_dir", Path(self.cache_dir))
        if int(self.max_consecutive_failures) < 0:
            raise ValueError("max_consecutive_failures must be >= 0")
        if not self.tol > 0:
            raise ValueError("tol must be positive")
        if int(self.rti_iterations) < 1:
            raise ValueError("rti_iterations must be >= 1")
        put("rti_iterations", int(self.rti_iterations))
        if not self.rti_step_tol > 0:
            raise ValueError("rti_step_tol must be positive")
        if not (math.isfinite(self.rti_regularization) and self.rti_regularization >= 0):
            raise ValueError("rti_regularization must be finite and >= 0")
        put("rti_regularization", float(self.rti_regularization))

    @property
    def steps_per_sample(self) -> int:
        """Plant steps per control period."""
        return round(self.sample_time / self.sim_dt)

    def formulation_key(self) -> tuple[Any, ...]:
        """Everything the generated code depends on: the key of the on-disk JIT cache."""
        return (
            FORMULATION_VERSION, self.controller, self.inputs, self.box, float(self.sample_time),
            self.horizon_steps, self.control_horizon_steps, self.substeps, self.Q, self.R,
            self.solver, *(("rti_regularization", self.rti_regularization)
                           if self.solver == "rti" and self.rti_regularization else ()),
        )

    def solver_key(self) -> tuple[Any, ...]:
        """Everything the built solver depends on (not the plant, noise, duration, ...): the key
        of the in-process solver cache."""
        return (*self.formulation_key(), self.max_iterations, self.rti_initial_iterations, self.tol)


@dataclass(frozen=True, eq=False)
class Reference:
    """The trajectory to track: poses over time, linearly interpolated, held past the end.

    Parameters
    ----------
    t, X, Y, psi
        Sample times (strictly increasing) and poses; ``psi`` is unwrapped on construction so
        that interpolation and the heading error never jump by ``2 pi``.
    p0
        Inputs of the plan at ``t[0]`` in the tracking problem's parametrisation: the plant
        starts with them, and the first NMPC input is rate-limited against them.
    vx0, vy0, omega0
        Initial body velocities of the plan (the plant starts with them).
    """

    t: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    psi: np.ndarray
    p0: tuple[float, float]
    vx0: float = 0.0
    vy0: float = 0.0
    omega0: float = 0.0

    def __post_init__(self) -> None:
        arrays = [np.asarray(getattr(self, n), dtype=float).ravel() for n in ("t", "X", "Y", "psi")]
        if len({a.size for a in arrays}) != 1 or arrays[0].size < 1:
            raise ValueError("reference t, X, Y, psi must be non-empty and of equal length")
        if np.any(np.diff(arrays[0]) <= 0):
            raise ValueError("reference times must be strictly increasing")
        arrays[3] = np.unwrap(arrays[3])
        for name, a in zip(("t", "X", "Y", "psi"), arrays, strict=True):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "p0", (float(self.p0[0]), float(self.p0[1])))

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def pose(self, t: Any) -> np.ndarray:
        """Reference ``[X, Y, psi]`` at times ``t`` (shape ``(..., 3)``); constant outside."""
        t = np.asarray(t, dtype=float)
        return np.stack([np.interp(t, self.t, a) for a in (self.X, self.Y, self.psi)], axis=-1)

    def initial_state(self) -> np.ndarray:
        """The plan's initial state ``[vx, vy, omega, X, Y, psi]``."""
        return np.array([self.vx0, self.vy0, self.omega0, self.X[0], self.Y[0], self.psi[0]])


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


class _Layout:
    """Index arithmetic of the stage-wise variable vector."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.nw = n * (NZ + NP) + NZ
        self.ng = n * (NZ + NP)

    def z(self, k: int) -> slice:
        s = k * (NZ + NP)
        return slice(s, s + NZ)

    def u(self, k: int) -> slice:
        s = k * (NZ + NP) + NZ
        return slice(s, s + NP)



def _weight_root(m: tuple[tuple[float, ...], ...]) -> np.ndarray:
    """``L`` with ``L^T L = M`` for a symmetric PSD ``M`` (eigen-decomposition, so a singular
    weight is fine)."""
    vals, vecs = np.linalg.eigh(np.asarray(m))
    return np.sqrt(np.clip(vals, 0.0, None))[:, None] * vecs.T


class _Transcription:
    """The symbolic OCP, shared by the three solvers."""

    def __init__(self, problem: TrackProblem) -> None:
        import casadi as ca

        self.problem = problem
        n = problem.horizon_steps
        lay = self.layout = _Layout(n)
        f = problem.controller.casadi_rhs(problem.inputs)
        # One SX function for a shooting interval, called once per stage from MX: the generated
        # code then holds the model (and its derivatives) once, not N times (NOTES, NMPC).
        z, p = ca.SX.sym("z", NZ), ca.SX.sym("p", NP)
        xn = rk4_step(lambda x, u: f(x, u), z[:6], p, problem.sample_time, problem.substeps)
        self.F = ca.Function("F", [z, p], [ca.vertcat(xn, p)], ["z", "p"], ["zn"])
        lq, lr = _weight_root(problem.Q), _weight_root(problem.R)
        ref = ca.SX.sym("ref", 3)
        self.res_e = ca.Function("res_e", [z, ref], [ca.mtimes(ca.DM(lq), z[3:6] - ref)])
        uu = ca.vertcat(*alpha_to_u(p[0], p[1])) if problem.inputs == "alpha" else p
        self.res_u = ca.Function("res_u", [p], [ca.mtimes(ca.DM(lr), uu)])

        w = self.w = ca.MX.sym("w", lay.nw)
        P = self.P = ca.MX.sym("P", 3 * n)
        g, r = [], []
        for k in range(n):
            zk, uk, zk1 = w[lay.z(k)], w[lay.u(k)], w[lay.z(k + 1)]
            g.append(zk1 - self.F(zk, uk))
            g.append(uk - zk[6:8])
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
            s = k * (NZ + NP) + NZ
            lbg[s : s + NP] = box.rate_lo * problem.sample_time
            ubg[s : s + NP] = box.rate_hi * problem.sample_time
        self.lbg, self.ubg = lbg, ubg
        self.equality = [bool(v) for v in (lbg == ubg)]
        lbw, ubw = np.full(lay.nw, -np.inf), np.full(lay.nw, np.inf)
        vel = state_bounds(problem.controller, box, problem.sample_time, problem.substeps)
        for k in range(n):
            lbw[lay.u(k)], ubw[lay.u(k)] = box.lo, box.hi
            s = lay.z(k + 1).start  # z_0 is fixed to the measurement instead
            lbw[s : s + 3], ubw[s : s + 3] = -vel, vel
        self.lbw, self.ubw = lbw, ubw


#: ipopt options of a primal-dual warm start (only used when multipliers are passed).
IPOPT_WARM_OPTIONS: dict[str, Any] = {
    "warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9, "warm_start_slack_bound_push": 1e-9,
}

#: fatrop starts from the shifted previous solution (it ignores multipliers): a smaller initial
#: barrier parameter (mu_init 1e-2) than its default saves ~15-30% of the iterations on the benchmark's
#: figure-eight (median 18.5 vs 22 per step; 1e-3 and 3e-2 need more, 30 and 26).
FATROP_OPTIONS: dict[str, Any] = {"mu_init": 1e-2}

_SOLVER_CACHE: dict[tuple[Any, ...], Any] = {}


def _cache_root(problem: TrackProblem) -> Path:
    return problem.cache_dir if problem.cache_dir is not None else default_cache_dir()


def _casadi_version() -> str:
    import casadi as ca

    return ca.__version__


class _Backend:
    """A built solver: ``solve(w0, lam, P, lbw, ubw) -> (w, lam, success, status, iters, cost)``."""

    build_time_s: float = 0.0
    compile_time_s: float = 0.0


class _NlpBackend(_Backend):
    """ipopt or fatrop through ``nlpsol``."""

    def __init__(self, problem: TrackProblem) -> None:
        import casadi as ca

        t0 = time.perf_counter()
        tr = self.tr = _Transcription(problem)
        nlp = {"x": tr.w, "p": tr.P, "f": tr.f, "g": tr.g}
        common: dict[str, Any] = {"print_time": False, "error_on_fail": False}
        if problem.solver == "ipopt":
            plugin = "ipopt"
            opts = {
                **common,
                "ipopt": {
                    "tol": problem.tol, "print_level": 0, "sb": "yes", "linear_solver": "mumps",
                    "max_iter": problem.max_iterations,
                },
            }
        else:
            plugin = "fatrop"
            opts = {
                **common,
                "structure_detection": "auto",
                "equality": tr.equality,
                "fatrop": {"tol": problem.tol, "print_level": 0, "max_iter": problem.max_iterations,
                           **FATROP_OPTIONS},
            }
        # ipopt also gets a primal-dual warm-started twin: with the shifted multipliers and a
        # small initial barrier parameter it needs ~40% fewer iterations (9 vs 15 per step
        # measured on both presets). A cold solve (first step, no multipliers) keeps the
        # default barrier start, which is the robust choice from a poor guess.
        warm_opts = None
        if plugin == "ipopt":
            warm_opts = {**opts, "ipopt": {**opts["ipopt"], **IPOPT_WARM_OPTIONS}}
        if problem.jit:
            key = hash_key(problem.formulation_key(), _casadi_version())
            lib, self.compile_time_s = compiled_library(
                _cache_root(problem), key, "nmpc_nlp",
                # The MX NLP (not expanded): the shooting function appears once in the code.
                lambda path: _gen_deps(ca.nlpsol("proto", plugin, nlp, opts), path),
            )
            source: Any = str(lib)
        else:
            # Without compilation, the expanded SX graph evaluates ~2x faster in CasADi's VM.
            source = nlp
            opts = {**opts, "expand": True}
            warm_opts = None if warm_opts is None else {**warm_opts, "expand": True}
        self.solver = ca.nlpsol("nmpc", plugin, source, opts)
        self.warm_solver = self.solver if warm_opts is None else ca.nlpsol(
            "nmpc_warm", plugin, source, warm_opts)
        self.plugin = plugin
        self.build_time_s = time.perf_counter() - t0

    def solve(
        self, w0: np.ndarray, lam: dict[str, np.ndarray] | None, P: np.ndarray,
        lbw: np.ndarray, ubw: np.ndarray,
    ) -> tuple[np.ndarray, dict[str, np.ndarray], bool, str, int, float]:
        tr = self.tr
        args: dict[str, Any] = {"x0": w0, "p": P, "lbx": lbw, "ubx": ubw, "lbg": tr.lbg, "ubg": tr.ubg}
        solver = self.solver
        if lam is not None:
            args["lam_x0"], args["lam_g0"] = lam["lam_x"], lam["lam_g"]
            solver = self.warm_solver
        sol = solver(**args)
        st = solver.stats()
        w = np.asarray(sol["x"]).ravel()
        lam_out = {"lam_x": np.asarray(sol["lam_x"]).ravel(), "lam_g": np.asarray(sol["lam_g"]).ravel()}
        status = str(st.get("return_status", st.get("unified_return_status", "")))
        ok = bool(st.get("success", False))
        return w, lam_out, ok, status, int(st.get("iter_count", -1)), float(sol["f"])


_CHDIR_LOCK = threading.Lock()


def _gen_deps(solver: Any, path: Path) -> None:
    """Write the C code of an nlpsol's oracle functions (whatever its plugin needs) to ``path``.

    ``generate_dependencies`` only accepts a bare file name and writes it to the working
    directory, hence the (locked) ``chdir``.
    """
    with _CHDIR_LOCK:
        cwd = os.getcwd()
        os.chdir(path.parent)
        try:
            solver.generate_dependencies(path.name)
        finally:
            os.chdir(cwd)


class _RtiBackend(_Backend):
    """Real-time iteration: one Gauss-Newton QP per call, solved by hpipm.

    The QP in the step ``dw`` around the guess ``w``: ``min 1/2 dw^T H dw + g^T dw`` with
    ``H = 2 J_r^T J_r``, ``g = 2 J_r^T r`` (Gauss-Newton on the least-squares cost), constraints
    linearised ``lbg <= g(w) + J_g dw <= ubg`` and bounds shifted by ``w``.
    """

    def __init__(self, problem: TrackProblem) -> None:
        import casadi as ca

        t0 = time.perf_counter()
        tr = self.tr = _Transcription(problem)
        Jr = ca.jacobian(tr.r, tr.w)
        H = 2.0 * ca.mtimes(Jr.T, Jr)
        if problem.rti_regularization > 0:
            # Levenberg-Marquardt: damps the full Gauss-Newton steps (bang-bang optima).
            H = H + problem.rti_regularization * ca.MX.eye(tr.w.numel())
        grad = 2.0 * ca.mtimes(Jr.T, tr.r)
        A = ca.jacobian(tr.g, tr.w)
        qp_data = ca.Function(
            "rti_qp", [tr.w, tr.P], [H, grad, A, tr.g, tr.f], ["w", "P"], ["H", "g", "A", "gval", "f"]
        )
        if problem.jit:
            key = hash_key(problem.formulation_key(), _casadi_version())
            lib, self.compile_time_s = compiled_library(
                _cache_root(problem), key, "rti_qp", lambda path: _gen_function(qp_data, path)
            )
            self.qp_data = ca.external("rti_qp", str(lib))
        else:
            self.qp_data = qp_data.expand()
        n = problem.horizon_steps
        # hpipm stage structure; casadi 3.8 wants nu of length N+1 (NOTES).
        self.qp = ca.conic(
            "rti", "hpipm", {"h": self.qp_data.sparsity_out(0), "a": self.qp_data.sparsity_out(2)},
            {
                "N": n, "nx": [NZ] * (n + 1), "nu": [NP] * n + [0], "ng": [NP] * n + [0],
                "hpipm": {"mode": "speed_abs", "iter_max": 100}, "error_on_fail": False,
                "print_time": False,
            },
        )
        self.build_time_s = time.perf_counter() - t0

    def solve(
        self, w0: np.ndarray, lam: dict[str, np.ndarray] | None, P: np.ndarray,
        lbw: np.ndarray, ubw: np.ndarray,
    ) -> tuple[np.ndarray, dict[str, np.ndarray], bool, str, int, float]:
        tr = self.tr
        H, grad, A, gval, f0 = self.qp_data(w0, P)
        gval = np.asarray(gval).ravel()
        # Relative bounds; an infinite bound stays infinite (hpipm replaces it by a large number).
        with np.errstate(invalid="ignore"):
            lbx, ubx = lbw - w0, ubw - w0
        sol = self.qp(h=H, g=grad, a=A, lba=tr.lbg - gval, uba=tr.ubg - gval, lbx=lbx, ubx=ubx)
        st = self.qp.stats()
        dw = np.asarray(sol["x"]).ravel()
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(dw)))
        cost = float(f0) + float(sol["cost"])  # cost of the Gauss-Newton model at the new point
        lam_out = {"lam_x": np.asarray(sol["lam_x"]).ravel(), "lam_g": np.asarray(sol["lam_a"]).ravel()}
        status = str(st.get("return_status", ""))
        return w0 + dw, lam_out, ok, status, 1, cost


def _gen_function(fun: Any, path: Path) -> None:
    """Write the C code of a casadi Function to ``path``."""
    import casadi as ca

    cg = ca.CodeGenerator(path.name, {"with_header": False})
    cg.add(fun)
    cg.generate(str(path.parent) + os.sep)


def build_backend(problem: TrackProblem) -> _Backend:
    """The solver for a problem, built once per process and configuration."""
    key = (problem.solver_key(), problem.jit, problem.jit and str(_cache_root(problem)))
    if key not in _SOLVER_CACHE:
        cls = _RtiBackend if problem.solver == "rti" else _NlpBackend
        _SOLVER_CACHE[key] = cls(problem)
    return _SOLVER_CACHE[key]


class NMPC:
    """The receding-horizon controller: one :meth:`step` per control period.

    It keeps the previous solution, shifts it by one stage for the next warm start and falls back
    to it when a solve fails. The warm start is primal for all solvers; the shifted multipliers
    are passed too, which ipopt uses (primal-dual warm start, see :data:`IPOPT_WARM_OPTIONS`) and
    fatrop ignores in casadi 3.8 (measured: identical iteration counts with and without).

    Parameters
    ----------
    problem
        The tracking problem (only the controller-side fields are used).
    warm_start
        Start each solve from the shifted previous solution (``False``: from the measured state
        and previous input repeated over the horizon, for comparisons).
    """

    def __init__(self, problem: TrackProblem, warm_start: bool = True) -> None:
        self.problem = problem
        self.backend = build_backend(problem)
        self.layout = self.backend.tr.layout
        self.warm_start = warm_start
        self._w: np.ndarray | None = None  # current guess (shifted last solution)
        self._lam: dict[str, np.ndarray] | None = None
        self._plan: np.ndarray | None = None  # (N, 2) inputs of the last plan, shifted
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
        assert self._w is not None
        w = self._w
        new = w.copy()
        new[: (n - 1) * b] = w[b : n * b]  # stages 1..N-1 -> 0..N-2
        new[(n - 1) * b : (n - 1) * b + NZ] = w[n * b : n * b + NZ]  # z_N -> z_{N-1}
        new[lay.u(n - 1)] = w[lay.u(n - 1)]  # last input held
        zn = np.asarray(self.backend.tr.F(w[lay.z(n)], w[lay.u(n - 1)])).ravel()
        # Extend the prediction by one interval under the held input, unless RK4 diverges there.
        new[lay.z(n)] = zn if np.all(np.isfinite(zn)) else w[lay.z(n)]
        self._w = new
        if self._lam is not None:
            lx, lg = self._lam["lam_x"].copy(), self._lam["lam_g"].copy()
            lx[: (n - 1) * b] = self._lam["lam_x"][b : n * b]
            lg[: (n - 1) * b] = self._lam["lam_g"][b : n * b]
            self._lam = {"lam_x": lx, "lam_g": lg}
        if self._plan is not None:
            self._plan = np.vstack([self._plan[1:], self._plan[-1:]])

    def reset(self) -> None:
        """Forget the previous solution (the next step starts cold)."""
        self._w = self._lam = self._plan = None
        self.n_solves = 0

    # ------------------------------------------------------------------ one control step
    def step(self, x_meas: np.ndarray, p_prev: np.ndarray, ref_nodes: np.ndarray) -> StepResult:
        """Solve the OCP from the measured state and return the input for the next interval.

        Parameters
        ----------
        x_meas
            Measured state ``[vx, vy, omega, X, Y, psi]`` (psi continuous, not wrapped).
        p_prev
            Input applied on the previous interval (rate limits are relative to it).
        ref_nodes
            Reference poses at the shooting nodes ``1..N``, shape ``(N, 3)``.

        Returns
        -------
        StepResult
            On failure (solver status, exception or non-finite numbers) ``p`` is the next input of
            the previous plan, shifted, so the caller can always apply it.
        """
        pr = self.problem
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
        if not self._finite_at(w0, P):
            # The shifted prediction diverges somewhere (RK4 outside its stability region):
            # restart from the measurement held over the horizon.
            w0, lam = np.clip(self._cold_guess(z0), lbw, ubw), None
        first = self.n_solves == 0
        t0 = time.perf_counter()
        try:
            if pr.solver == "rti" and (first or not self.warm_start):
                w, lam_out, ok, status, iters, cost = self._rti_iterate(
                    w0, P, lbw, ubw, max(pr.rti_initial_iterations, pr.rti_iterations))
            elif pr.solver == "rti" and pr.rti_iterations > 1:
                w, lam_out, ok, status, iters, cost = self._rti_iterate(
                    w0, P, lbw, ubw, pr.rti_iterations)
            else:
                w, lam_out, ok, status, iters, cost = self.backend.solve(w0, lam, P, lbw, ubw)
            ok = ok and bool(np.all(np.isfinite(w))) and math.isfinite(cost)
        except Exception as exc:  # a crashing solver must never crash the closed loop
            ok, status, iters, cost, w, lam_out = False, f"exception: {exc}", -1, math.nan, None, None
        elapsed = time.perf_counter() - t0
        self.n_solves += 1
        if ok:
            assert w is not None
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
        tol = self.problem.rti_step_tol
        for i in range(max(1, iterations)):
            w_new, lam, ok, status, _, cost = self.backend.solve(w, None, P, lbw, ubw)
            if not ok:
                return w_new, lam, ok, status, i + 1, cost
            step = float(np.max(np.abs(w_new - w)))
            w, out = w_new, (w_new, lam, ok, status, i + 1, cost)
            if step < tol:
                break
        assert out is not None
        return out

    def _project(self, p: np.ndarray, p_prev: np.ndarray) -> np.ndarray:
        """Clip an input onto the box and the rate set around ``p_prev``. This only removes the
        solvers' tolerance-level violations (interior-point iterates can sit 1e-9 outside)."""
        box, d = self.problem.box, self.problem.sample_time
        lo = np.maximum(box.lo, p_prev + box.rate_lo * d)
        hi = np.minimum(box.hi, p_prev + box.rate_hi * d)
        return np.clip(p, lo, np.maximum(lo, hi))


def problem_fields() -> tuple[str, ...]:
    """Names of the :class:`TrackProblem` fields (for config glue)."""
    return tuple(f.name for f in fields(TrackProblem))
