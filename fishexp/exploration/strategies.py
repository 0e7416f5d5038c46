"""Where the fish goes next (SPEC §10 ``explore.strategy``).

A strategy turns the state of the exploration at a replan time (the state the controller sees,
the posterior, the target density, the path travelled) into a reference path that starts there:

- :class:`ErgodicStrategy` (``ergodic``): receding horizon on the target density, warm-started
  from the shifted previous plan, with ``memory`` (the path already travelled enters the time
  average; see :func:`memory_phi`);
- :class:`StaticStrategy` (``static``): one offline plan on a uniform density over the whole run;
- :class:`LawnmowerStrategy` (``lawnmower``): rows along the long side, turns the fish can make;
- :class:`GreedyStrategy` (``greedy``): pursue the argmax of the ``ucb`` target, loiter there.

Ergodic plans come from a :class:`Planner` (the fish planner of :mod:`.adapters`); the baselines'
rows and pursuits from the :class:`~fishexp.exploration.kinematics.Unicycle`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from fishexp.exploration.gp import Posterior
from fishexp.exploration.kinematics import Unicycle, wrap
from fishexp.exploration.lawnmower import lawnmower_waypoints, pursuit_course
from fishexp.exploration.paths import Path, concat

__all__ = ["ErgodicStrategy", "GreedyStrategy", "LawnmowerStrategy", "Planner", "ReplanContext",
           "StaticStrategy", "build_receding", "memory_phi"]


@dataclass
class ReplanContext:
    """What a strategy sees at a replan time."""

    t: float
    z: np.ndarray  # the augmented state [vx, vy, omega, X, Y, psi, p1, p2] the controller sees
    posterior: Posterior
    target: np.ndarray  # density on the estimate grid
    travelled: Path | None  # executed path so far (None at t = 0)
    basis: Any  # fishexp.ergodic.ErgodicBasis
    duration: float
    horizon: float


class Planner(Protocol):
    """An ergodic planner: a plan over ``[t0, t0 + horizon]`` from ``z0`` on coefficients ``phi``,
    warm-started from ``previous`` (shifted to ``t0``) when given."""

    @property
    def key(self) -> str: ...

    def plan(self, z0: np.ndarray, t0: float, horizon: float, phi: np.ndarray, previous: Path | None,
             iterations: int | None = None) -> Path: ...


def memory_phi(basis: Any, phi: np.ndarray, travelled: Path | None,
               horizon: float) -> tuple[np.ndarray, float]:
    """Coefficients that make the plan's own metric score the travelled path plus the plan.

    With ``c = a c_past + (1 - a) c_plan``, ``a = T_past / (T_past + T_plan)``:
    ``E(c, phi) = (1 - a)^2 E(c_plan, phi')`` with ``phi' = (phi - a c_past) / (1 - a)``, so any
    planner of ``E(c_plan, .)`` optimises the memory metric unchanged. Returns ``(phi', a)``.
    """
    if travelled is None or travelled.t.size < 2:
        return phi, 0.0
    T_past = travelled.t_end - travelled.t0
    a = T_past / (T_past + horizon)
    c_past = basis.coefficients(travelled.X, travelled.Y, travelled.dt)
    return (phi - a * c_past) / (1.0 - a), a


def _grid_phi(basis: Any, target: np.ndarray) -> np.ndarray:
    from fishexp.pdfs import GridPDF

    return GridPDF(target).coefficients(basis)


@dataclass
class ErgodicStrategy:
    """Receding-horizon ergodic exploration of the target density."""

    planner: Planner
    memory: bool = True
    iterations: int | None = 20
    _previous: Path | None = None

    def reference(self, ctx: ReplanContext) -> Path:
        phi = _grid_phi(ctx.basis, ctx.target)
        a = 0.0
        if self.memory:
            phi, a = memory_phi(ctx.basis, phi, ctx.travelled, ctx.horizon)
        its = None if self._previous is None else self.iterations  # the first plan is cold
        plan = self.planner.plan(ctx.z, ctx.t, ctx.horizon, phi, self._previous, its)
        plan.info["memory_share"] = a
        # What SPEC §10 calls the ergodic metric: of the travelled path plus the plan.
        plan.info["ergodic_metric"] = (1.0 - a) ** 2 * plan.info.get("ergodic_metric", math.nan)
        self._previous = plan
        return plan


def build_receding(planner: Planner, z0: np.ndarray, t0: float, duration: float, horizon: float,
                   period: float, basis: Any, phi: np.ndarray, iterations: int | None) -> Path:
    """A plan over ``[t0, t0 + duration]`` built offline by receding horizon with memory on a
    fixed target: plans of ``horizon`` seconds, each kept for ``period`` seconds, every one
    scoring the path built so far plus itself. Field-independent when ``phi`` is."""
    parts: list[Path] = []
    built: Path | None = None
    prev: Path | None = None
    t, z = t0, np.asarray(z0, float)
    while t < t0 + duration - 1e-9:
        ph, _ = memory_phi(basis, phi, built, horizon)
        prev = planner.plan(z, t, horizon, ph, prev, None if prev is None else iterations)
        t1 = min(t + period, t0 + duration)
        parts.append(prev.window(t, t1))
        built = concat(parts)
        if prev.z is None:
            raise ValueError("the static plan needs plans that carry the fish's state")
        z, t = prev.z[prev.index(t1)].copy(), t1
    if built is None:
        raise ValueError("empty duration")
    return built


#: Static plans by (planner, start, duration, horizon, period, iterations): field-independent, so a
#: sweep's worker plans each once; with the seconds the plan took (what a run that reuses it
#: reports as its cold plan time, so that the metric does not depend on the run's worker).
_STATIC_CACHE: dict[tuple[Any, ...], tuple[Path, float]] = {}


@dataclass
class StaticStrategy:
    """One offline ergodic plan on a uniform density over the whole duration.

    A single long plan from constant-turn guesses lands in poor local minima (measured in the
    research, N = 1200: a chain of circles covering a third of the tank, map RMSE 3.7x worse), so
    the plan is built by receding horizon with memory on the uniform density and then descended
    over the whole duration from there (``polish_iterations``, 0: none). It never sees a reading.
    """

    planner: Planner
    period: float
    horizon: float
    iterations: int | None = 20
    polish_iterations: int = 10
    _plan: Path | None = None
    #: Seconds the plan took to compute (also when it came from the cache), None before it exists.
    plan_time_s: float | None = None

    def reference(self, ctx: ReplanContext) -> Path:
        if self._plan is not None:
            return self._plan
        key = (self.planner.key, tuple(np.round(ctx.z, 9)), ctx.t, ctx.duration, self.horizon,
               self.period, self.iterations, self.polish_iterations)
        if key not in _STATIC_CACHE:
            import time

            t0 = time.perf_counter()
            from fishexp.pdfs import UniformPDF

            phi = UniformPDF().coefficients(ctx.basis)
            plan = build_receding(self.planner, ctx.z, ctx.t, ctx.duration, self.horizon, self.period,
                                  ctx.basis, phi, self.iterations)
            E_built = float(ctx.basis.metric(plan.X, plan.Y, phi, plan.dt))
            if self.polish_iterations > 0:
                polished = self.planner.plan(ctx.z, ctx.t, ctx.duration, phi, plan, self.polish_iterations)
                if float(ctx.basis.metric(polished.X, polished.Y, phi, polished.dt)) < E_built:
                    plan = polished
            plan.info["ergodic_metric"] = float(ctx.basis.metric(plan.X, plan.Y, phi, plan.dt))
            plan.info["ergodic_metric_built"] = E_built
            _STATIC_CACHE[key] = (plan, time.perf_counter() - t0)
        self._plan, self.plan_time_s = _STATIC_CACHE[key]
        return self._plan


@dataclass
class LawnmowerStrategy:
    """Rows along the tank's long side, spacing ``spacing``, at the vehicle's cruise speed."""

    vehicle: Unicycle
    spacing: float
    dt: float
    _path: Path | None = None

    def reference(self, ctx: ReplanContext) -> Path:
        if self._path is None:
            wp = np.vstack([ctx.z[3:5], lawnmower_waypoints(ctx.basis.size, self.spacing)])
            # Enough time for the whole run plus a tracker's look-ahead past its end.
            T = ctx.duration - ctx.t + ctx.horizon
            self._path = self.vehicle.steer(ctx.z[3:6], pursuit_course(wp), ctx.t, T, self.dt)
        return self._path


@dataclass
class GreedyStrategy:
    """At each replan, steer to the argmax of ``mu + beta sigma`` and loiter around it."""

    vehicle: Unicycle
    beta: float
    dt: float
    loiter_radius: float = 0.2
    goals: list[tuple[float, float]] = field(default_factory=list)

    def reference(self, ctx: ReplanContext) -> Path:
        post = ctx.posterior
        L1, L2 = ctx.basis.size
        if post.n_readings == 0:  # the prior: no preference, head for the middle of the tank
            goal = (L1 / 2, L2 / 2)
        else:
            u = post.mean + self.beta * post.std
            j, i = np.unravel_index(int(np.argmax(u)), u.shape)
            goal = (float(post.x[i]), float(post.y[j]))
        rho, k = self.loiter_radius, 3.0 / self.loiter_radius
        pad = rho + 0.05  # the loiter circle stays inside the tank
        gx, gy = min(max(goal[0], pad), L1 - pad), min(max(goal[1], pad), L2 - pad)
        self.goals.append((gx, gy))

        def course(X: float, Y: float, psi: float) -> float:
            # Vector field of a counter-clockwise orbit (Beard & McLain): far away it points at
            # the goal, on the circle along its tangent.
            d = math.hypot(X - gx, Y - gy)
            phi = math.atan2(Y - gy, X - gx)
            return wrap(phi + math.pi / 2 + math.atan(k * (d - rho)))

        path = self.vehicle.steer(ctx.z[3:6], course, ctx.t, ctx.horizon, self.dt)
        path.info["goal"] = (gx, gy)
        return path
