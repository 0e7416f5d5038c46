"""NMPC benchmarks (issue goal 3): every fishexp solver, with and without JIT, and do-mpc, on one
fixed tracking problem.

Problem: ``experiments/physical.yaml``'s track section through ``fishexp.build`` (control problem,
NMPC options, scenario)
(corrected preset, alpha inputs, box alpha0 [-50, 50] deg, alpha_a [1.2, 30] deg, rate pi/2,
Tp = 15 steps of delta = 1 s, Q = 0.9 I3, R = 0.001 I2 on u = (u1, u2), plant = non-simplified
model at sim_dt = delta / 20). Reference: a closed-form figure-eight (:func:`figure_eight`),
identical for every solver and independent of the planner (which is still being tuned).

Per configuration: the first build (JIT: code generation + gcc into a fresh cache directory) is
timed on its own; JIT configurations are then rebuilt from the on-disk cache (the in-process solver
cache is cleared for that) to time a cached build; a short warm-up closed loop follows, then
``reps`` closed loops whose step times are pooled (median / p95 / max). Step times are
``solver_log[*].solve_time_s`` (the solver call); ``step_wall`` adds the controller's Python
around it (warm-start shift, fallback logic).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from common import EXPERIMENTS, stats

#: Levenberg-Marquardt damping of the ``rti`` variants below (``NmpcOptions.rti_regularization``).
RTI_LM = 0.2

#: ``(name, solver, jit)`` or ``(name, solver, jit, NmpcOptions overrides)``. The first six are
#: the SPEC's solvers with the spec's defaults; ``rti_lm*``: RTI with the Gauss-Newton Hessian
#: damped by ``RTI_LM * I`` (still one QP per step); ``sqp3_lm_jit``: three such QPs per step.
CONFIGS: tuple[tuple[Any, ...], ...] = (
    ("ipopt", "ipopt", False), ("ipopt_jit", "ipopt", True),
    ("fatrop", "fatrop", False), ("fatrop_jit", "fatrop", True),
    ("rti", "rti", False), ("rti_jit", "rti", True),
    ("rti_lm", "rti", False, {"rti_regularization": RTI_LM}),
    ("rti_lm_jit", "rti", True, {"rti_regularization": RTI_LM}),
    ("sqp3_lm_jit", "rti", True, {"rti_regularization": RTI_LM, "rti_iterations": 3}),
)

#: Start offsets ``(dX, dY, dpsi)`` of the extra closed loops behind ``rmse_offsets``: the closed
#: loop under the K_moment mismatch is very sensitive (do-mpc's RMSE ranges 4.5-7.7 cm over these
#: four starts), so one run's RMSE does not rank the controllers. The first is the spec's offset.
OFFSETS: tuple[tuple[float, float, float], ...] = (
    (-0.05, 0.05, 0.2), (0.05, -0.05, -0.2), (0.0, 0.1, 0.0), (-0.1, 0.0, 0.3),
)
#: Run the extra offsets (``rmse_offsets``, ``rmse_offsets_mean``); off in the smoke test.
RUN_OFFSETS = True

#: Figure-eight: centre of the paper's PDF, 1.0 m x 0.5 m, one lap in PERIOD s. Peak speed
#: 3.7 cm/s (the corrected fish tops out at 6.3 cm/s), tightest radius 0.5 m (> 0.125 m).
CENTRE, AX, AY, PERIOD = (3.0, 1.0), 0.5, 0.25, 120.0
P0_DEG = (0.0, 18.0)  # alpha0, alpha_a of the reference at t = 0 (~3.7 cm/s cruise)


def figure_eight(t_end: float, dt: float = 0.25) -> Any:
    """The fixed reference as a :class:`fishexp.tracking.Reference` (heading along the path)."""
    from fishexp.tracking import Reference

    t = np.arange(0.0, t_end + dt / 2, dt)
    w = 2 * math.pi / PERIOD
    X = CENTRE[0] + AX * np.sin(w * t)
    Y = CENTRE[1] + AY * np.sin(2 * w * t)
    dX, dY = AX * w * np.cos(w * t), 2 * AY * w * np.cos(2 * w * t)
    ddX, ddY = -AX * w * w * np.sin(w * t), -4 * AY * w * w * np.sin(2 * w * t)
    psi = np.unwrap(np.arctan2(dY, dX))
    speed = np.hypot(dX, dY)
    omega0 = float((dX[0] * ddY[0] - dY[0] * ddX[0]) / speed[0] ** 2)
    return Reference(t=t, X=X, Y=Y, psi=psi, p0=(math.radians(P0_DEG[0]), math.radians(P0_DEG[1])),
                     vx0=float(speed[0]), vy0=0.0, omega0=omega0)


@dataclass(frozen=True)
class Setup:
    """One benchmarked tracking configuration: control problem, solver options, scenario."""

    problem: Any
    options: Any
    scenario: Any

    def with_(self, **kw: Any) -> Setup:
        """A copy with fields of the problem, options or scenario changed, by name."""
        parts: dict[str, dict[str, Any]] = {"problem": {}, "options": {}, "scenario": {}}
        for key, value in kw.items():
            owner = next(n for n in parts if key in {f.name for f in dataclasses.fields(getattr(self, n))})
            parts[owner][key] = value
        return Setup(*(dataclasses.replace(getattr(self, n), **parts[n]) for n in parts))

    def run(self, ref: Any, controller: Any = None) -> Any:
        from fishexp.tracking import simulate_closed_loop

        return simulate_closed_loop(self.problem, self.options, self.scenario, ref,
                                    np.random.default_rng(0), controller=controller)

    def controller(self, cls: Any) -> Any:
        return cls(self.problem, self.options)


def base_problem(duration: float, cache_dir: Path) -> Setup:
    from fishexp import build
    from fishexp.config import load_spec

    # The paper's weights, pinned, and 2 RK4 sub-steps per delta, as accurate as physical.yaml's
    # 4 on this reference at half the cost. The paper's controller (no estimator) on this fixed
    # problem: physical.yaml ships the offset-free NMPC, which bench_estimator_cost.py measures.
    spec = load_spec(EXPERIMENTS / "physical.yaml",
                     [f"track.duration={duration!r}", "track.Q=0.9", "track.R=0.001", "track.substeps=2",
                      "track.estimator=none"])
    return Setup(build.control_problem(spec), build.nmpc_options(spec, cache_dir=cache_dir),
                 build.scenario(spec))


def _timed_controller_class() -> Any:
    from fishexp.tracking import NMPC

    class TimedNMPC(NMPC):
        """NMPC whose ``step`` wall time (solver + Python around it) is recorded."""

        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            self.step_walls: list[float] = []

        def step(self, *a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            r = super().step(*a, **k)
            self.step_walls.append(time.perf_counter() - t0)
            return r

    return TimedNMPC


def _clear_solver_cache() -> None:
    # Private, but the only way to rebuild in-process (for the cached-build timing).
    from fishexp.tracking import backends

    backends._SOLVER_CACHE.clear()


def _offset_rmses(run_one: Any, setup: Setup, first: Any) -> dict[str, Any]:
    """Position RMSE from every start of :data:`OFFSETS` (the first run is reused when its
    offset is the setup's)."""
    from fishexp.tracking import track_metrics

    if not RUN_OFFSETS:
        return {}
    out = []
    for off in OFFSETS:
        if np.allclose(off, setup.scenario.initial_offset):
            out.append(track_metrics(setup.problem, first)["rmse_position"])
        else:
            run = run_one(setup.with_(initial_offset=off))
            out.append(track_metrics(setup.problem, run)["rmse_position"])
    return {"rmse_offsets": out, "rmse_offsets_mean": float(np.mean(out)),
            "rmse_offsets_max": float(np.max(out))}


def _summarise(runs: list[Any], problem: Any, walls: list[float]) -> dict[str, Any]:
    from fishexp.tracking import track_metrics

    times = [row["solve_time_s"] for r in runs for row in r.solver_log]
    iters = [row["iterations"] for r in runs for row in r.solver_log]
    fails = [sum(1 for row in r.solver_log if not row["success"]) for r in runs]
    m = track_metrics(problem, runs[-1])
    st, sw = stats(times), stats(walls)
    return {
        "median_s": st["median"], "p95_s": st["p95"], "max_s": st["max"], "mean_s": st["mean"],
        "n_steps": st["n"], "step_wall_median_s": sw["median"], "step_wall_p95_s": sw["p95"],
        "run_medians_s": [float(np.median([row["solve_time_s"] for row in r.solver_log])) for r in runs],
        "iterations_median": float(np.median(iters)) if iters else None,
        "iterations_max": int(max(iters)) if iters else None,
        "rmse": m["rmse_position"], "rmse_late": m["rmse_position_late"],
        "rmse_heading": m["rmse_heading"], "max_position_error": m["max_position_error"],
        "failures": int(max(fails)) if fails else 0, "failures_total": int(sum(fails)),
        "max_input_violation": m["max_input_violation"], "max_rate_violation": m["max_rate_violation"],
    }


def bench_fishexp(duration: float, warmup: float, reps: int, cache_dir: Path | None,
                  configs: tuple[tuple[Any, ...], ...] = CONFIGS, log: Any = print) -> dict[str, Any]:
    from fishexp.tracking import TrackingError

    own_cache = cache_dir is None
    cache = Path(tempfile.mkdtemp(prefix="fishexp-bench-jit-")) if cache_dir is None else cache_dir
    base = base_problem(duration, cache)
    ref = figure_eight(duration + base.problem.horizon_steps * base.problem.sample_time + 10.0)
    timed = _timed_controller_class()
    out: dict[str, Any] = {"cache_dir": str(cache), "fresh_cache": own_cache}
    for name, solver, jit, *extra in configs:
        pr = base.with_(solver=solver, jit=jit, **(extra[0] if extra else {}))
        _clear_solver_cache()
        t0 = time.perf_counter()
        ctrl = pr.controller(timed)
        first_wall = time.perf_counter() - t0
        entry: dict[str, Any] = {
            "solver": solver, "jit": jit, "first_build_wall_s": first_wall,
            "first_build_s": ctrl.backend.build_time_s, "compile_s": ctrl.backend.compile_time_s,
        }
        if jit:
            _clear_solver_cache()
            t0 = time.perf_counter()
            ctrl = pr.controller(timed)
            entry["cached_build_wall_s"] = time.perf_counter() - t0
            entry["cached_build_s"] = ctrl.backend.build_time_s
            entry["cached_compile_s"] = ctrl.backend.compile_time_s  # 0 when loaded from disk
        try:
            pr.with_(duration=warmup).run(ref, ctrl)
            runs = []
            ctrl.step_walls.clear()
            for _ in range(reps):
                runs.append(pr.run(ref, ctrl))
            entry.update(_summarise(runs, pr.problem, ctrl.step_walls))
            entry["overrides"] = dict(extra[0]) if extra else {}
            entry.update(_offset_rmses(lambda p, c=ctrl: p.run(ref, c), pr, runs[-1]))
        except TrackingError as exc:
            entry["error"] = str(exc)
        log(f"  nmpc {name:11s} median {1e3 * (entry.get('median_s') or math.nan):7.3f} ms  "
            f"p95 {1e3 * (entry.get('p95_s') or math.nan):7.3f} ms  rmse "
            f"{100 * (entry.get('rmse') or math.nan):.2f} cm (mean over starts "
            f"{100 * (entry.get('rmse_offsets_mean') or math.nan):.2f})  "
            f"build {entry['first_build_wall_s']:.2f} s "
            f"(compile {entry['compile_s']:.2f} s)")
        out[name] = entry
    return out


def bench_dompc(duration: float, warmup: float, reps: int, log: Any = print) -> dict[str, Any]:
    import dompc_tracker as dt

    ver = dt.version()
    if ver is None:
        return {"error": "do-mpc is not installed (pip install -e '.[bench]')"}
    cache = Path(tempfile.gettempdir())
    base = base_problem(duration, cache)
    ref = figure_eight(duration + base.problem.horizon_steps * base.problem.sample_time + 10.0)
    t0 = time.perf_counter()
    tracker = dt.DoMpcTracker(base)
    build = time.perf_counter() - t0
    dt.simulate(tracker, ref, duration=warmup)
    runs = [dt.simulate(tracker, ref) for _ in range(reps)]
    walls = [row["solve_time_s"] for r in runs for row in r.solver_log]
    entry = {"version": ver, "first_build_s": build, "first_build_wall_s": build, "compile_s": 0.0,
             "rate_limit": "augmented previous-input states + hard set_nl_cons",
             "transcription": "discrete model (RK4, same substeps), multiple shooting",
             **_summarise(runs, base.problem, walls)}

    def run_one(setup: Setup) -> Any:
        tracker.setup = setup  # only the initial offset differs; the MPC itself is unchanged
        try:
            return dt.simulate(tracker, ref)
        finally:
            tracker.setup = base

    entry.update(_offset_rmses(run_one, base, runs[-1]))
    solver_walls = [row["solver_wall_s"] for r in runs for row in r.solver_log]
    entry["solver_wall_median_s"] = stats(solver_walls)["median"]
    log(f"  nmpc {'dompc':11s} median {1e3 * entry['median_s']:7.3f} ms  p95 {1e3 * entry['p95_s']:7.3f} ms"
        f"  rmse {100 * entry['rmse']:.2f} cm (mean over starts "
        f"{100 * (entry.get('rmse_offsets_mean') or math.nan):.2f})  build {build:.2f} s")
    return entry
