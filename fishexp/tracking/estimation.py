"""Offset-free NMPC (SPEC §5 ``track.estimator: ekf``): an extended Kalman filter of the plant's
mismatch, updated from the measured state every control step.

The filter's state is ``xi = [x (6), theta_e]``: the fish's state and the estimated entries of
the parametric model's ``theta`` (:mod:`fishexp.tracking.parametric`), random walks. It predicts
through the NMPC's own shooting map (RK4, ``substeps`` per ``delta``, the input applied over the
last period held) with exact CasADi Jacobians (no finite differences), measures the full state
(``H = [I, 0]``) and updates the covariance in Joseph form. The NMPC then predicts with the
filtered state and ``theta``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fishexp.tracking.parametric import THETA_NAMES, shooting_map, theta_nominal
from fishexp.tracking.problem import ControlProblem


@dataclass(frozen=True)
class EkfOptions:
    """What the filter estimates and how much it trusts model and measurement (built from the
    spec's ``track.ekf`` by :func:`fishexp.build.estimator_options`).

    Standard deviations are per square root of a second (``Q = std^2 delta`` per control period)
    for the random walks and the state's process noise, absolute for the prior and the
    measurement.

    Parameters
    ----------
    states
        Estimated entries of ``theta`` (names of :data:`THETA_NAMES`, in that order).
    initial_std, random_walk_std
        One per estimated entry (absolute units: rad/s^2 for ``yaw_bias``).
    process_std
        Model error on ``[vx, vy, omega, X, Y, psi]``.
    measurement_std
        Floor of the measurement noise std on the six states; the scenario's sensor noise is
        added in quadrature by the closed loop.
    filtered_state
        Give the NMPC the filter's state estimate (``True``) or the raw measurement.
    """

    states: tuple[str, ...]
    initial_std: tuple[float, ...]
    random_walk_std: tuple[float, ...]
    process_std: tuple[float, float, float, float, float, float]
    measurement_std: tuple[float, float, float, float, float, float]
    filtered_state: bool

    def __post_init__(self) -> None:
        if not self.states or any(s not in THETA_NAMES for s in self.states):
            raise ValueError(f"states must be a non-empty subset of {THETA_NAMES}, got {self.states}")
        if list(self.states) != [n for n in THETA_NAMES if n in self.states]:
            raise ValueError(f"states must be distinct and in the order of {THETA_NAMES}")
        for name in ("initial_std", "random_walk_std"):
            if len(getattr(self, name)) != len(self.states):
                raise ValueError(f"{name} needs one entry per state ({len(self.states)})")
        for name in ("process_std", "measurement_std"):
            if len(getattr(self, name)) != 6:
                raise ValueError(f"{name} needs 6 entries (vx, vy, omega, X, Y, psi)")

    @property
    def theta_index(self) -> np.ndarray:
        return np.array([THETA_NAMES.index(n) for n in self.states], dtype=int)


@dataclass
class EstimatorStep:
    """One filter update: the state and ``theta`` the NMPC predicts with, and its cost."""

    x: np.ndarray
    theta: np.ndarray
    time_s: float
    innovation: np.ndarray = field(repr=False)


_STEP_CACHE: dict[tuple[Any, ...], Any] = {}


def _ekf_step(problem: ControlProblem, options: EkfOptions, Q: np.ndarray, R: np.ndarray) -> Any:
    """The whole update as one expanded SX function ``(xi, P, p, y) -> (xi+, P+, innovation)``,
    built once per process and configuration."""
    key = (problem, options, tuple(np.diag(Q)), tuple(np.diag(R)))
    if key in _STEP_CACHE:
        return _STEP_CACHE[key]
    import casadi as ca

    if problem.parametric is None:
        raise ValueError("the estimator needs a control problem with the parametric model")
    idx = options.theta_index
    n = 6 + idx.size
    F = shooting_map(problem.controller, problem.inputs, problem.sample_time, problem.substeps,
                     problem.parametric.smoothing_deg)
    xi, p, y = ca.SX.sym("xi", n), ca.SX.sym("p", 2), ca.SX.sym("y", 6)
    Pm = ca.SX.sym("P", n, n)
    th = ca.SX(ca.DM(theta_nominal(problem.controller)))
    for j, i in enumerate(idx):
        th[int(i)] = xi[6 + j]
    xn = F(xi[:6], p, th)
    A = ca.jacobian(ca.vertcat(xn, xi[6:]), xi)
    Pp = ca.mtimes([A, Pm, A.T]) + ca.DM(Q)
    S = Pp[:6, :6] + ca.DM(R)
    K = ca.solve(S, Pp[:6, :]).T  # Pp H^T S^-1 (S symmetric), H = [I, 0]
    innov = y - xn
    xi_new = ca.vertcat(xn, xi[6:]) + ca.mtimes(K, innov)
    IKH = ca.SX.eye(n)
    IKH[:, :6] = IKH[:, :6] - K
    P_new = ca.mtimes([IKH, Pp, IKH.T]) + ca.mtimes([K, ca.DM(R), K.T])
    P_new = 0.5 * (P_new + P_new.T)
    fun = ca.Function("ekf_step", [xi, Pm, p, y], [xi_new, ca.densify(P_new), innov]).expand()
    _STEP_CACHE[key] = fun
    return fun


class EKF:
    """Extended Kalman filter on ``[x, theta_e]`` (see the module docstring).

    One update (prediction through the shooting map, its exact Jacobians, the Kalman gain and the
    Joseph-form covariance) is a single expanded CasADi SX function, called through a
    ``FunctionBuffer`` on preallocated numpy arrays: no ``DM`` conversions on the per-step path
    (they cost more than the arithmetic of an 8-state filter; measured ~65 us vs ~150 us).

    Parameters
    ----------
    problem
        The NMPC's control problem (with its parametric model): the filter predicts with the
        same shooting map as the controller.
    options
        :class:`EkfOptions`.
    noise_std
        The scenario's measurement noise (six stds), added in quadrature to the floor.
    """

    def __init__(self, problem: ControlProblem, options: EkfOptions, noise_std: Any) -> None:
        self.options = options
        self.idx = options.theta_index
        n = self.n = 6 + self.idx.size
        self.theta0 = theta_nominal(problem.controller)
        d = problem.sample_time
        q_x = np.asarray(options.process_std) ** 2 * d
        q_theta = np.asarray(options.random_walk_std) ** 2 * d
        Q = np.diag(np.concatenate([q_x, q_theta]))
        r = np.asarray(options.measurement_std) ** 2 + np.broadcast_to(
            np.asarray(noise_std, dtype=float), (6,)) ** 2
        self.P0 = np.diag(np.concatenate([r, np.asarray(options.initial_std) ** 2]))
        step = _ekf_step(problem, options, Q, np.diag(r))
        buffer: tuple[Any, Any] = step.buffer()
        self._buf, self._eval = buffer
        self._in = [np.zeros(n), np.zeros(n * n), np.zeros(2), np.zeros(6)]
        self._out = [np.zeros(n), np.zeros(n * n), np.zeros(6)]
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, a.data)
        for i, a in enumerate(self._out):
            self._buf.set_res(i, a.data)
        self.reset()

    def reset(self) -> None:
        self.xi: np.ndarray | None = None
        self.P = self.P0.copy()

    def _theta_full(self, theta_e: np.ndarray) -> np.ndarray:
        th = self.theta0.copy()
        th[self.idx] = theta_e
        return th

    def update(self, y: np.ndarray, p_prev: np.ndarray | None) -> EstimatorStep:
        """Fuse the measurement ``y`` taken after the input ``p_prev`` was applied for one
        period (``None`` on the first step: initialise on ``y``)."""
        t0 = time.perf_counter()
        y = np.asarray(y, dtype=float)
        if self.xi is None or p_prev is None:
            self.xi = np.concatenate([y, self.theta0[self.idx]])
            self.P = self.P0.copy()
            innov = np.zeros(6)
        else:
            a = self._in
            a[0][:] = self.xi
            a[1][:] = self.P.reshape(-1, order="F")
            a[2][:] = p_prev
            a[3][:] = y
            self._eval()
            xi_new = self._out[0].copy()
            P_new = self._out[1].reshape(self.n, self.n, order="F").copy()
            innov = self._out[2].copy()
            if not (np.all(np.isfinite(xi_new)) and np.all(np.isfinite(P_new))):
                # A diverged prediction (RK4 outside its stability region): restart on y.
                self.xi = np.concatenate([y, self.xi[6:]])
                self.P = self.P0.copy()
                return EstimatorStep(y.copy(), self._theta_full(self.xi[6:]), time.perf_counter() - t0,
                                     np.zeros(6))
            self.xi, self.P = xi_new, P_new
        theta = self._theta_full(self.xi[6:])
        x_out = self.xi[:6].copy() if self.options.filtered_state else y.copy()
        return EstimatorStep(x_out, theta, time.perf_counter() - t0, innov)
