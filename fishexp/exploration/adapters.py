"""The only module that touches the fish planner and the NMPC tracker.

- :func:`fish_setup`: the fish side of an exploration from a spec, through :mod:`fishexp.build`
  (the planner's problem template and options, the NMPC's problem, options, scenario and
  estimator) plus the fish's speeds (:func:`fish_speeds`) for the kinematic baselines;
- :class:`FishPlanner`: ergodic plan (:func:`fishexp.planning.solve`, PTO) over
  ``[t0, t0 + horizon]`` from a state, on given coefficients ``phi``, warm-started from the
  shifted previous plan;
- :class:`TrackedFish`: the plant under the NMPC (:class:`fishexp.tracking.ClosedLoop`: plant
  RHS, RK4, current, measurement noise and the EKF of ``track.estimator``), advanced control
  period by control period along whatever reference is current.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from fishexp.exploration.paths import Path

if TYPE_CHECKING:
    from fishexp.config import ExperimentSpec
    from fishexp.planning import PlanProblem, PtoOptions
    from fishexp.tracking import ControlProblem, NmpcOptions, Scenario
    from fishexp.tracking.estimation import EkfOptions

__all__ = ["FishPlanner", "FishSetup", "FishSpeeds", "TrackedFish", "fish_setup", "fish_speeds"]

#: References of the kinematic baselines swim at this share of the fish's top speed (a margin
#: for the tracker).
CRUISE_SHARE = 0.9
#: Their tightest turn: the plant's steady turning radius at this tail bias (full amplitude).
TURN_BIAS_DEG = 20.0


@dataclass(frozen=True)
class FishSpeeds:
    """Top speed (m/s, full tail amplitude, no bias), the baselines' cruise speed and their
    tightest turning radius (m)."""

    top: float
    cruise: float
    min_radius: float


def fish_speeds(spec: ExperimentSpec) -> FishSpeeds:
    """Steady speeds of the nominal plant (no mismatch: the baselines may know the fish, not the
    plant's secret) from open-loop runs of 60 s."""
    from fishexp import build
    from fishexp.simulate import simulate_open_loop

    model = build.fish_model(spec).plant()
    aa = math.radians(spec.constraints.alpha_a_deg[1])
    x0 = np.zeros(6)
    top = simulate_open_loop(model, x0, 0.0, aa, 60.0, 0.05).steady_metrics()["steady_speed"]
    turn = simulate_open_loop(model, x0, math.radians(TURN_BIAS_DEG), aa, 60.0, 0.05).steady_metrics()
    return FishSpeeds(top, CRUISE_SHARE * top, float(turn["turning_radius"]))


@dataclass(frozen=True, eq=False)
class FishSetup:
    """The fish side of an exploration (everything built from the spec by :mod:`fishexp.build`)."""

    plan_problem: PlanProblem  # template: phi, z0 and horizon replaced per plan
    plan_options: PtoOptions
    control: ControlProblem
    nmpc: NmpcOptions
    scenario: Scenario
    estimator: EkfOptions | None
    speeds: FishSpeeds
    key: str  # identifies the planner's problem (the static plan's cache key)


def fish_setup(spec: ExperimentSpec) -> FishSetup:
    """The fish side of ``spec``'s exploration; ValueError for what the exploration cannot use
    (``fishexp explore`` has refused it already at its file line: ``load_spec(...,
    command="explore")``; a spec validated for another command reaches this check)."""
    from fishexp import build
    from fishexp.planning import PtoOptions

    options = build.plan_options(spec)
    if not isinstance(options, PtoOptions):
        raise ValueError("plan.method: the exploration re-plans with pto (warm-started), not direct")
    if spec.plan.inputs != spec.track.inputs:
        raise ValueError("track.inputs: the exploration needs the tracker and the planner on the same inputs")
    tpl = replace(build.plan_problem(spec), horizon=spec.explore.horizon)
    control = build.control_problem(spec)
    blob = json.dumps({k: spec.resolved()[k] for k in ("model", "domain", "constraints", "plan")},
                      sort_keys=True)
    return FishSetup(tpl, options, control, build.nmpc_options(spec), build.scenario(spec),
                     build.estimator_options(spec, control), fish_speeds(spec),
                     hashlib.sha256(blob.encode()).hexdigest()[:16])


@dataclass(frozen=True, eq=False)
class FishPlanner:
    """Ergodic plans of the fish (PTO on the planner's model).

    A plan with no ``previous`` starts cold (PTO's own guesses, multi-start, ``plan.max_iterations``);
    otherwise from the previous plan's rates shifted to ``t0`` (then the inputs held), for
    ``iterations`` iterations. A failed descent keeps its last good iterate.
    """

    fish: FishSetup

    @property
    def key(self) -> str:
        return self.fish.key

    def plan(self, z0: np.ndarray, t0: float, horizon: float, phi: np.ndarray, previous: Path | None,
             iterations: int | None = None) -> Path:
        from fishexp.planning import PlanningError, solve

        tpl = self.fish.plan_problem
        z = np.array(z0, float)
        z[6:8] = np.clip(z[6:8], tpl.box.lo, tpl.box.hi)
        n = round(horizon / tpl.dt)
        warm = None
        if previous is not None and previous.w is not None:
            k = round((t0 - previous.t0) / previous.dt)
            w = np.asarray(previous.w)[k:]
            warm = np.vstack([w, np.zeros((max(0, n - len(w)), 2))])[:n]  # then hold the inputs
        problem = replace(tpl, phi=phi, z0=z, horizon=horizon)
        options = replace(self.fish.plan_options, initial_rates=warm,
                          max_iterations=iterations or self.fish.plan_options.max_iterations)
        try:
            sol = solve(problem, options)
        except PlanningError as exc:  # keep the last good iterate when there is one
            if exc.result is None:
                raise
            sol = exc.result
        return Path(t0 + sol.t, sol.z[:, 3], sol.z[:, 4], sol.z[:, 5], z=sol.z, w=sol.w,
                    info={"objective": float(sol.objective), "ergodic_metric": float(sol.ergodic_metric),
                          "iterations": int(sol.iterations), "converged": bool(sol.converged)})


class TrackedFish:
    """The plant (non-simplified model, with the spec's mismatch, current and noise) under the
    NMPC, stepped every ``track.sample_time`` toward the current reference's poses at its
    shooting nodes. Row ``i`` records the plant at ``t_i``, the input applied from it on, the
    reference's position at ``t_i`` and the plan that reference came from."""

    def __init__(self, fish: FishSetup, z0: np.ndarray, rng: np.random.Generator) -> None:
        from fishexp.tracking import ClosedLoop

        self.fish = fish
        x0 = np.array(z0[:6], float)
        x0[3:6] += np.asarray(fish.scenario.initial_offset)
        self.loop = ClosedLoop(fish.control, fish.nmpc, fish.scenario, x0, np.asarray(z0[6:8], float), rng,
                               fish.estimator)
        self._ref: list[np.ndarray] = []
        self._plan_id: list[int] = []
        self._last: tuple[Path, int] | None = None

    @property
    def t(self) -> float:
        return self.loop.t

    def seen(self) -> np.ndarray:
        """The augmented state ``[x (6), p (2)]`` the controller sees now (a plan starts there)."""
        return np.concatenate([self.loop.observe(), self.loop.p_prev])

    def advance(self, ref: Path, t1: float, plan_id: int) -> None:
        """Track ``ref`` from now to ``t1`` (whole control periods)."""
        loop = self.loop
        nodes = loop.delta * np.arange(1, self.fish.control.horizon_steps + 1)
        for _ in range(round((t1 - loop.t) / loop.delta)):
            n0 = len(loop.xs) - 1  # rows that this control period starts
            t_rows = loop.h * np.arange(n0, n0 + loop.ratio)
            self._ref.extend(ref.pose(t_rows)[:, :2])
            self._plan_id.extend([plan_id] * loop.ratio)
            loop.step(ref.pose(loop.t + nodes))
        self._last = (ref, plan_id)

    def positions(self, t: np.ndarray) -> np.ndarray:
        """Plant ``(X, Y)`` at row times ``t`` (multiples of ``sim_dt``), ``(n, 2)``."""
        i = np.rint(np.asarray(t) / self.loop.h).astype(int)
        return np.array(self.loop.xs)[i][:, 3:5].reshape(-1, 2)

    def travelled(self, stride_dt: float) -> Path | None:
        """The executed path sampled every ``stride_dt`` (a multiple of ``sim_dt``)."""
        xs = np.array(self.loop.xs)
        if len(xs) < 2:
            return None
        k = max(1, round(stride_dt / self.loop.h))
        idx = np.arange(0, len(xs), k)
        return Path(self.loop.h * idx, xs[idx, 3], xs[idx, 4], xs[idx, 5])

    def columns(self) -> dict[str, Any]:
        """``explore.csv`` columns (SPEC §10), and ``control_effort`` / ``solver_failures``."""
        from fishexp.model import both_parametrisations

        xs, ps = self.loop.states(), self.loop.inputs()
        m = len(xs)
        ref = np.array(self._ref)
        ids = list(self._plan_id)
        if self._last is not None:  # the last row: the last reference at the end time
            ref = np.vstack([ref, self._last[0].pose(self.loop.t)[:2]])
            ids.append(self._last[1])
        t = self.loop.h * np.arange(m)
        cols: dict[str, Any] = {"t": t, "X": xs[:, 3], "Y": xs[:, 4], "psi": xs[:, 5], "vx": xs[:, 0],
                                "vy": xs[:, 1], "omega": xs[:, 2]}
        cols.update(both_parametrisations(ps, self.fish.control.inputs))
        cols.update(X_ref=ref[:, 0], Y_ref=ref[:, 1], plan_id=np.asarray(ids, dtype=int))
        u = np.stack([cols["u1"], cols["u2"]], axis=1)
        stage = np.einsum("ij,jk,ik->i", u, np.asarray(self.fish.control.R), u)
        extra = {"control_effort": float(np.sum(stage[:-1] * np.diff(t))),
                 "solver_failures": sum(1 for row in self.loop.log if not row["success"])}
        return {"columns": cols, **extra}
