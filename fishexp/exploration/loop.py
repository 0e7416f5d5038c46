"""The exploration loop (SPEC §10): estimate, target, plan, track, read; repeat.

At every replan time ``t_k = k * replan_period`` (from 0): the GP is re-fitted on all readings so
far (none at ``t = 0``: the prior, a uniform target), the target density rebuilt, the strategy
asked for a reference from the state the controller sees, and the fish tracked by the NMPC
against the plant over ``[t_k, t_k + replan_period]`` while the sensor reads the plant's position
every ``sensor.period``. A last estimate is made at the end. Wall times of estimate, target and
plan are recorded per replan.

One seed fixes the field, the sensor noise (a sequence indexed by reading number), the target's
posterior samples and the tracker's measurement noise, from independent streams: every strategy
of one seed sees the same field and the same sensor noise.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from fishexp.exploration.adapters import FishPlanner, FishSetup, TrackedFish
from fishexp.exploration.field import FieldOptions, ScalarField, Sensor, SensorOptions, make_field
from fishexp.exploration.gp import EstimateOptions, GPEstimator, Posterior
from fishexp.exploration.kinematics import Unicycle
from fishexp.exploration.lawnmower import default_row_spacing
from fishexp.exploration.metrics import explore_metrics
from fishexp.exploration.paths import Path
from fishexp.exploration.strategies import (
    ErgodicStrategy,
    GreedyStrategy,
    LawnmowerStrategy,
    ReplanContext,
    StaticStrategy,
)
from fishexp.exploration.target import TargetOptions, build_target

__all__ = ["ExplorationOptions", "ExploreOptions", "ExploreSolution", "explore", "make_strategy"]

Strategy = Literal["ergodic", "lawnmower", "static", "greedy"]


@dataclass(frozen=True)
class ExploreOptions:
    """``explore.*`` of SPEC §10 (validated by the spec)."""

    strategy: Strategy
    duration: float
    replan_period: float
    horizon: float
    memory: bool
    localize_radius: float
    row_spacing: float | None
    replan_iterations: int
    static_polish_iterations: int


@dataclass(frozen=True, eq=False)
class ExplorationOptions:
    """Every option of one exploration (built from a spec by :func:`fishexp.build.explore_options`)."""

    field: FieldOptions
    sensor: SensorOptions
    estimate: EstimateOptions
    target: TargetOptions
    explore: ExploreOptions
    size: tuple[float, float]
    seed: int


@dataclass
class ExploreSolution:
    """Everything one run recorded (the contents of SPEC §10's files)."""

    columns: dict[str, np.ndarray]  # explore.csv
    readings: dict[str, np.ndarray]  # readings.csv: t, X, Y, value
    replans: list[dict[str, Any]]  # replans.csv
    maps: dict[str, np.ndarray]  # maps.npz
    metrics: dict[str, Any]
    references: list[Path] = field(default_factory=list, repr=False)


def streams(seed: int) -> dict[str, np.random.Generator]:
    """Independent generators of the field, the sensor noise, the target's samples and the tracker's
    measurement noise, spawned from ``seed``."""
    names = ("field", "sensor", "target", "tracker")
    return dict(zip(names, np.random.default_rng(seed).spawn(len(names)), strict=True))


def row_spacing(opts: ExplorationOptions, fish: FishSetup) -> float:
    """The lawnmower's spacing: ``explore.row_spacing`` or SPEC §10's default."""
    e = opts.explore
    if e.row_spacing is not None:
        return e.row_spacing
    z0 = fish.plan_problem.z0
    return default_row_spacing(opts.size, e.duration, fish.speeds.cruise, e.localize_radius,
                               (float(z0[3]), float(z0[4])))


def make_strategy(opts: ExplorationOptions, fish: FishSetup) -> Any:
    """The strategy object of ``explore.strategy``."""
    e = opts.explore
    dt = fish.plan_problem.dt
    uni = Unicycle(fish.speeds.cruise, fish.speeds.min_radius)
    if e.strategy == "ergodic":
        return ErgodicStrategy(FishPlanner(fish), e.memory, e.replan_iterations)
    if e.strategy == "static":
        return StaticStrategy(FishPlanner(fish), e.replan_period, e.horizon, e.replan_iterations,
                              e.static_polish_iterations)
    if e.strategy == "lawnmower":
        return LawnmowerStrategy(uni, row_spacing(opts, fish), dt)
    return GreedyStrategy(uni, opts.target.beta, dt)


def _record(post: Posterior, truth: np.ndarray, true_argmax: tuple[float, float]) -> dict[str, float]:
    ax, ay = post.argmax()
    return {"argmax_X": ax, "argmax_Y": ay,
            "map_rmse": float(np.sqrt(np.mean((post.mean - truth) ** 2))),
            "hotspot_error_m": float(math.hypot(ax - true_argmax[0], ay - true_argmax[1]))}


def explore(opts: ExplorationOptions, fish: FishSetup,
            progress: Callable[[int, int], None] | None = None) -> ExploreSolution:
    """Run one exploration (see the module docstring); ``progress(simulated s, duration s)``."""
    from fishexp.ergodic import ErgodicBasis

    e = opts.explore
    rng = streams(opts.seed)
    fld: ScalarField = make_field(opts.field, opts.size, rng["field"])
    sensor = Sensor(fld, opts.sensor, e.duration, rng["sensor"])
    est = GPEstimator(opts.estimate, opts.size, opts.sensor.noise)
    basis: ErgodicBasis = fish.plan_problem.basis
    truth = fld.on_grid(est.x, est.y)
    true_argmax = fld.argmax()
    strategy = make_strategy(opts, fish)
    vehicle = TrackedFish(fish, fish.plan_problem.z0, rng["tracker"])
    period, T = e.replan_period, e.duration
    n_replans = math.ceil(T / period - 1e-9)
    R: dict[str, list[np.ndarray]] = {"t": [], "X": [], "Y": [], "value": []}
    replans: list[dict[str, Any]] = []
    maps: dict[str, list[Any]] = {"t": [], "mean": [], "std": [], "target": []}
    refs: list[Path] = []

    def estimate() -> tuple[Posterior, float]:
        t0 = time.perf_counter()
        if R["t"]:
            P = np.column_stack([np.concatenate(R["X"]), np.concatenate(R["Y"])])
            return est.update(P, np.concatenate(R["value"])), time.perf_counter() - t0
        return est.update(np.zeros((0, 2)), np.zeros(0)), time.perf_counter() - t0

    def keep(t: float, post: Posterior, dens: np.ndarray) -> None:
        for key, val in (("t", t), ("mean", post.mean), ("std", post.std), ("target", dens)):
            maps[key].append(np.asarray(val))

    for k in range(n_replans):
        t = k * period
        post, t_est = estimate()
        t0 = time.perf_counter()
        dens = build_target(post, opts.target, opts.size, rng["target"])
        t_tgt = time.perf_counter() - t0
        ctx = ReplanContext(t, vehicle.seen(), post, dens, vehicle.travelled(fish.plan_problem.dt), basis,
                            T, e.horizon)
        t0 = time.perf_counter()
        ref = strategy.reference(ctx)
        t_plan = time.perf_counter() - t0
        if k == 0 and getattr(strategy, "plan_time_s", None) is not None:
            t_plan = strategy.plan_time_s  # a static plan reused from an earlier run: its own time
        refs.append(ref)
        rec: dict[str, Any] = {"plan_id": k, "t": t, "estimate_time_s": t_est, "target_time_s": t_tgt,
                               "plan_time_s": t_plan, "objective": ref.info.get("objective"),
                               "ergodic_metric": ref.info.get("ergodic_metric"), "readings": post.n_readings}
        rec.update(_record(post, truth, true_argmax))
        replans.append(rec)
        keep(t, post, dens)
        t1 = min(t + period, T)
        vehicle.advance(ref, t1, k)
        # Readings on [t, t1) (the one at t1 belongs to the next window; the end's is added last).
        tr = sensor.times(t, t1 if t1 < T else T + 0.5 * opts.sensor.period)
        pos = vehicle.positions(tr)
        R["t"].append(tr)
        R["X"].append(pos[:, 0])
        R["Y"].append(pos[:, 1])
        R["value"].append(sensor.read(tr, pos[:, 0], pos[:, 1]))
        if progress is not None:
            progress(round(t1), round(T))
    post, t_est = estimate()
    rec = {"plan_id": n_replans, "t": T, "estimate_time_s": t_est, "target_time_s": 0.0,
           "plan_time_s": 0.0, "objective": None, "ergodic_metric": None, "readings": post.n_readings}
    rec.update(_record(post, truth, true_argmax))
    replans.append(rec)
    keep(T, post, build_target(post, opts.target, opts.size, rng["target"]))
    readings = {k: np.concatenate(v) for k, v in R.items()}
    out = vehicle.columns()
    cols = out["columns"]
    metrics = explore_metrics(
        true_argmax=true_argmax, replans=replans, readings=readings, path_X=cols["X"], path_Y=cols["Y"],
        localize_radius=e.localize_radius, replan_period=period,
        ergodic_metric_truth=_ergodic_truth(basis, truth, cols), control_effort=out["control_effort"],
    )
    metrics.update(solver_failures=out["solver_failures"],
                   row_spacing_m=row_spacing(opts, fish) if e.strategy == "lawnmower" else None)
    out_maps = {"x": est.x, "y": est.y, "truth": truth, **{k: np.stack(v) for k, v in maps.items()}}
    return ExploreSolution(cols, readings, replans, out_maps, metrics, refs)


def _ergodic_truth(basis: Any, truth: np.ndarray, cols: dict[str, np.ndarray]) -> float | None:
    """E of the whole path against the true field normalised as a density (SPEC §10)."""
    from fishexp.pdfs import GridPDF

    if np.any(truth < 0) or not np.any(truth > 0):
        return None
    t = cols["t"]
    phi = GridPDF(truth).coefficients(basis)
    return float(basis.metric(cols["X"], cols["Y"], phi, float(t[1] - t[0])))
