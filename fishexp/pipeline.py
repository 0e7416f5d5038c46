"""The computations behind the commands and the Python API, with no user interface.

``plan_result`` / ``track_result`` / ``explore_result`` compute (no file is touched); ``plan_run``,
``track_run``, ``full_run``, ``explore_run`` and ``simulate_run`` also write a run directory
(SPEC §7). Every function builds
and checks all of its problems before it creates a run directory, so bad input
(:class:`~fishexp.errors.InputError`) leaves nothing behind; a computation that fails raises
:class:`~fishexp.errors.ComputationError` after its run directory says ``failed``. Progress and
messages go to the optional :class:`Hooks`, so the CLI, a sweep worker and a library user all
run the same code.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

import numpy as np

from fishexp import build, checks, interrupts
from fishexp.config import ExperimentSpec, dump_spec
from fishexp.config.base import divides
from fishexp.config.track import MAX_ROWS
from fishexp.errors import ComputationError, InputError
from fishexp.results import ExploreResult, PlanResult, TrackResult
from fishexp.rundir import RunDirectory, atomic_write_text, read_json, read_run_status

T = TypeVar("T")
P = ParamSpec("P")


def _interruptible(fn: Callable[P, T]) -> Callable[P, T]:
    """Ctrl-C stops ``fn`` with ``KeyboardInterrupt`` even inside a solver (:mod:`fishexp.interrupts`)."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> T:
        with interrupts.catching():
            return fn(*args, **kwargs)

    return wrapper


@dataclass(frozen=True)
class Hooks:
    """Where a computation reports as it goes (all optional).

    ``iteration``: each planner iteration's record; ``search``: the planner's global-search
    progress records (stages, finalists: ``fishexp.planning.solve``); ``progress``: ``(done, total)`` control
    steps of the closed loop (for an exploration: simulated seconds); ``warn``: a one-line warning
    (e.g. a plan that did not converge); ``note``: a one-line notice of a long silent step
    (compiling generated code).
    """

    iteration: Callable[[dict[str, float]], None] | None = None
    search: Callable[[dict[str, Any]], None] | None = None
    progress: Callable[[int, int], None] | None = None
    warn: Callable[[str], None] | None = None
    note: Callable[[str], None] | None = None


NO_HOOKS = Hooks()


def _as_input_error(source: str, make: Callable[[], T]) -> T:
    """Build a computation's problem; its ValueErrors are bad input, reported against ``source``."""
    try:
        return make()
    except ValueError as exc:
        raise InputError(f"{source}: {exc}") from None


# ----------------------------------------------------------------------------- computations
@dataclass(frozen=True, eq=False)
class _Planning:
    problem: Any
    options: Any


def _planning(spec: ExperimentSpec, source: str) -> _Planning:
    return _as_input_error(source, lambda: _Planning(build.plan_problem(spec), build.plan_options(spec)))


def _plan(spec: ExperimentSpec, planning: _Planning, hooks: Hooks) -> PlanResult:
    from fishexp.planning import PlanningError, plan_metrics, solve

    try:
        solution = solve(planning.problem, planning.options, hooks.iteration, hooks.search)
    except PlanningError as exc:
        partial = None
        if exc.result is not None:  # the last good iterate, kept for diagnosis
            partial = PlanResult.from_solution(exc.result, planning.problem.inputs, {}, spec)
        raise ComputationError(f"planning failed: {exc}", partial) from None
    result = PlanResult.from_solution(solution, planning.problem.inputs,
                                      plan_metrics(planning.problem, solution), spec)
    if hooks.warn is not None:
        if not solution.converged:
            hooks.warn(f"the plan did not converge within {spec.plan.max_iterations} iterations "
                       f"({solution.message}); written with converged: false")
        for problem in checks.plan_problems(spec, result.metrics):
            hooks.warn(problem)
    return result


@_interruptible
def plan_result(spec: ExperimentSpec, hooks: Hooks = NO_HOOKS, source: str = "<spec>") -> PlanResult:
    """The ergodic plan of a spec (SPEC §4); writes nothing."""
    return _plan(spec, _planning(spec, source), hooks)


@dataclass(frozen=True, eq=False)
class _Tracking:
    problem: Any
    options: Any
    scenario: Any
    estimator: Any


def _tracking(spec: ExperimentSpec, source: str) -> _Tracking:
    def make() -> _Tracking:
        problem = build.control_problem(spec)
        return _Tracking(problem, build.nmpc_options(spec), build.scenario(spec),
                         build.estimator_options(spec, problem))

    return _as_input_error(source, make)


def _note_compile(problem: Any, options: Any, hooks: Hooks) -> None:
    """Say before the NMPC's first compile of a configuration (a minute or more of silence)."""
    from fishexp import tracking as tr

    if hooks.note is not None:
        cache = tr.needs_compile(problem, options)
        if cache is not None:
            hooks.note(f"compiling the NMPC's C code (track.jit: the first run of this configuration; "
                       f"cached in {cache} for the next runs)")


def _track(spec: ExperimentSpec, tracking: _Tracking, plan: PlanResult, hooks: Hooks) -> TrackResult:
    from fishexp import tracking as tr

    reference = build.reference_from_plan(spec, plan.data)
    if hooks.warn is not None:
        outside = checks.plan_outside_tracker_box(spec, plan.data)
        if outside:
            hooks.warn(f"the plan's inputs leave the tracker's box ({outside}): it cannot follow the plan "
                       "there (plan with constraints.u_box_in_alpha, or track with inputs alpha)")
    _note_compile(tracking.problem, tracking.options, hooks)
    rng = np.random.default_rng(spec.seed)
    try:
        solution = tr.simulate_closed_loop(tracking.problem, tracking.options, tracking.scenario,
                                           reference, rng, progress=hooks.progress,
                                           estimator=tracking.estimator)
    except tr.TrackingError as exc:
        raise ComputationError(f"tracking failed: {exc}") from None
    basis, phi = build.ergodic_target(spec)
    # Scored over the plan's [0, T] (SPEC §5): past T the reference is the plan's continuation.
    metrics = tr.track_metrics(tracking.problem, solution, basis, phi,
                               score_until=float(plan.data["t"][-1]))
    # The RK4 sub-steps the NMPC predicted with (track.substeps: null picks the fewest stable).
    metrics.update(build_time_s=solution.build_time_s, compile_time_s=solution.compile_time_s,
                   substeps=int(tracking.problem.substeps))
    return TrackResult.from_solution(solution, metrics, plan, spec)


@_interruptible
def track_result(spec: ExperimentSpec, plan: PlanResult, hooks: Hooks = NO_HOOKS,
                 source: str = "<spec>") -> TrackResult:
    """The closed loop of the spec's NMPC on ``plan`` against the plant (SPEC §5); writes nothing."""
    return _track(spec, _tracking(spec, source), plan, hooks)


@dataclass(frozen=True, eq=False)
class _Exploring:
    options: Any
    fish: Any


def _exploring(spec: ExperimentSpec, source: str) -> _Exploring:
    def make() -> _Exploring:
        from fishexp.exploration.adapters import fish_setup

        return _Exploring(build.explore_options(spec), fish_setup(spec))

    return _as_input_error(source, make)


def _explore(spec: ExperimentSpec, exploring: _Exploring, hooks: Hooks) -> ExploreResult:
    from fishexp.exploration import explore
    from fishexp.planning import PlanningError
    from fishexp.tracking import TrackingError

    e = exploring.options.explore
    if e.strategy == "lawnmower" and e.row_spacing is None and hooks.warn is not None:
        from fishexp.exploration.lawnmower import pass_time
        from fishexp.exploration.loop import row_spacing

        spacing, speed = row_spacing(exploring.options, exploring.fish), exploring.fish.speeds.cruise
        z0 = exploring.fish.plan_problem.z0
        if pass_time(exploring.options.size, spacing, speed, (float(z0[3]), float(z0[4]))) > e.duration:
            hooks.warn(f"explore.duration {e.duration:g} s is too short for a lawnmower pass at the "
                       f"cruise speed ({speed:.3g} m/s): one row at spacing {spacing:g} m, and the pass "
                       "does not finish; set explore.row_spacing or a longer duration")
    _note_compile(exploring.fish.control, exploring.fish.nmpc, hooks)
    try:
        solution = explore(exploring.options, exploring.fish, hooks.progress)
    except (TrackingError, PlanningError) as exc:
        raise ComputationError(f"exploration failed: {exc}") from None
    return ExploreResult.from_solution(solution, spec)


@_interruptible
def explore_result(spec: ExperimentSpec, hooks: Hooks = NO_HOOKS, source: str = "<spec>") -> ExploreResult:
    """The online exploration of the spec's unknown field (SPEC §10); writes nothing."""
    return _explore(spec, _exploring(spec, source), hooks)


# ----------------------------------------------------------------------------- run directories
def open_run(spec: ExperimentSpec, out: Path | None) -> RunDirectory:
    """A new run directory holding the resolved spec."""
    run = RunDirectory.create(spec.name, out)
    run.write_text("config.yaml", dump_spec(spec))
    return run


def _finish_files(run: RunDirectory) -> None:
    """The figures (and animations) of a run, drawn from its files."""
    from fishexp import report

    report.draw(run.path)


def _report(run: RunDirectory) -> Callable[[dict[str, Any]], None]:
    """Writes ``report.html`` with the run's final ``run.json`` contents."""

    def write(info: dict[str, Any]) -> None:
        from fishexp import report

        if info["status"] != "ok":  # the figures of what the run reached (e.g. the plan)
            report.draw(run.path)
        report.write_run_report(run.path, info)

    return write


@_interruptible
def plan_run(spec: ExperimentSpec, out: Path | None, argv: list[str], hooks: Hooks = NO_HOOKS,
             source: str = "<spec>") -> tuple[Path, PlanResult]:
    """``fishexp plan``: an ergodic plan in a new run directory."""
    planning = _planning(spec, source)
    run = open_run(spec, out)
    with run.running("plan", argv, spec.seed, _report(run)):
        result = _plan_into(run, spec, planning, hooks)
        _finish_files(run)
    return run.path, result


def _plan_into(run: RunDirectory, spec: ExperimentSpec, planning: _Planning, hooks: Hooks) -> PlanResult:
    try:
        result = _plan(spec, planning, hooks)
    except ComputationError as exc:
        if isinstance(exc.partial, PlanResult):
            exc.partial.write(run)  # run.json will say failed
        raise
    result.write(run)
    return result


def read_plan_dir(plan_dir: Path, spec: ExperimentSpec | None = None) -> PlanResult:
    """The plan of a run directory (``--plan``); InputError unless its run is ok."""
    plan_dir = Path(plan_dir)
    if not (plan_dir / "plan.csv").is_file():
        raise InputError(f"{plan_dir / 'plan.csv'}: no such file (--plan takes the run directory of a plan)")
    status = read_run_status(plan_dir)
    if status != "ok":
        raise InputError(f"{plan_dir}/run.json: status is {status!r}; track only a plan whose run is ok")
    metrics = read_json(plan_dir / "metrics.json", required=False).get("plan", {})
    result = PlanResult.read(plan_dir, metrics if isinstance(metrics, dict) else {}, spec)
    if len(result.data["t"]) < 2:
        raise InputError(f"{plan_dir / 'plan.csv'}: not a plan (fewer than 2 rows)")
    return result


def check_planned_with(plan_dir: Path, spec: ExperimentSpec) -> str | None:
    """InputError unless ``plan_dir``'s plan is the one ``spec`` would make (the same planning
    problem and planner settings, :func:`fishexp.build.plans_alike`): otherwise the tracking
    run's config.yaml would not repeat it. Returns a warning when the plan's own config.yaml
    cannot be read any more (a moved grid file, a key of an older fishexp): then nothing is
    checked."""
    from fishexp.config import load_spec

    config = plan_dir / "config.yaml"
    try:
        theirs = load_spec(config)
    except InputError as exc:
        return (f"--plan {plan_dir}: cannot check that the plan matches this spec ({exc.problems[0]}); "
                "tracking it as it is")
    differ = checks.plan_differences(theirs, spec)
    if differ is None:
        return None
    raise InputError(f"--plan {plan_dir}: planned with other settings than this spec: {differ}; "
                     f"track it with its own {config} (or --set the same values)")


@_interruptible
def track_run(spec: ExperimentSpec, plan_dir: Path, out: Path | None, argv: list[str],
              hooks: Hooks = NO_HOOKS, source: str = "<spec>") -> tuple[Path, TrackResult]:
    """``fishexp track --plan RUN_DIR``: NMPC tracking of a written plan (one ``spec`` would
    make: :func:`check_planned_with`)."""
    plan = read_plan_dir(plan_dir, spec)
    unchecked = check_planned_with(Path(plan_dir), spec)
    if unchecked is not None and hooks.warn is not None:
        hooks.warn(unchecked)
    tracking = _tracking(spec, source)
    run = open_run(spec, out)
    with run.running("track", argv, spec.seed, _report(run)):
        plan.write(run)  # the reference and its metrics, so the run stands on its own
        result = _track(spec, tracking, plan, hooks)
        result.write(run)
        run.info["plan_source"] = str(Path(plan_dir).resolve())
        _finish_files(run)
    return run.path, result


@_interruptible
def full_run(spec: ExperimentSpec, out: Path | None, argv: list[str], hooks: Hooks = NO_HOOKS,
             source: str = "<spec>", command: str = "run") -> tuple[Path, PlanResult, TrackResult]:
    """``fishexp run``: plan, then track the plan, in one run directory."""
    planning = _planning(spec, source)
    tracking = _tracking(spec, source)
    run = open_run(spec, out)
    with run.running(command, argv, spec.seed, _report(run)):
        plan = _plan_into(run, spec, planning, hooks)
        track = _track(spec, tracking, plan, hooks)
        track.write(run)
        _finish_files(run)
    return run.path, plan, track


@_interruptible
def explore_run(spec: ExperimentSpec, out: Path | None, argv: list[str], hooks: Hooks = NO_HOOKS,
                source: str = "<spec>") -> tuple[Path, ExploreResult]:
    """``fishexp explore``: an online exploration in a new run directory (SPEC §10 files)."""
    exploring = _exploring(spec, source)
    run = open_run(spec, out)
    with run.running("explore", argv, spec.seed, _report(run)):
        result = _explore(spec, exploring, hooks)
        result.write(run)
        _finish_files(run)
    return run.path, result


def compare_run(dirs: list[Path], out: Path | None, argv: list[str]) -> tuple[Path, Any]:
    """``fishexp compare``: the runs side by side, in a new directory (``results/<stamp>-compare``
    by default) holding ``compare.csv``, ``figures/compare.png``, ``report.html`` and ``run.json``."""
    from fishexp import plots
    from fishexp.report import compare

    cmp = compare.compare_runs(dirs)
    run = RunDirectory.create("compare", out)
    with run.running("compare", argv, None):
        run.info["runs"] = [str(p.resolve()) for p in cmp.runs]
        run.write_csv("compare.csv", compare.comparison_csv_columns(cmp))
        png = plots.save(compare.compare_figure(cmp), run.file("figures/compare.png"))
        run.write_text("report.html", compare.compare_report_html(cmp, png, run.path))
    return run.path, cmp


def redraw_comparison(run_dir: Path) -> list[Path]:
    """``fishexp plot`` of a compare directory: its figure and page again, from the runs its
    run.json lists (InputError when one is gone)."""
    from fishexp import plots
    from fishexp.report import compare

    info = read_json(run_dir / "run.json")
    cmp = compare.compare_runs([Path(p) for p in info.get("runs", [])])
    png = plots.save(compare.compare_figure(cmp), run_dir / "figures" / "compare.png")
    atomic_write_text(run_dir / "report.html", compare.compare_report_html(cmp, png, run_dir))
    return [png]


@_interruptible
def simulate_run(spec: ExperimentSpec, out: Path | None, argv: list[str], alpha0_deg: float | None = None,
                 alpha_a_deg: float | None = None, duration: float | None = None,
                 dt: float | None = None) -> tuple[Path, dict[str, Any]]:
    """``fishexp simulate``: the plant from rest under constant inputs (SPEC §6b)."""
    from fishexp.simulate import simulate_open_loop

    s = spec.plan.initial_state
    a0 = s.alpha0_deg if alpha0_deg is None else alpha0_deg
    aa = s.alpha_a_deg if alpha_a_deg is None else alpha_a_deg
    c = spec.constraints
    if not c.alpha0_deg[0] <= a0 <= c.alpha0_deg[1]:
        raise InputError(f"--alpha0-deg {a0}: outside constraints.alpha0_deg {list(c.alpha0_deg)}")
    if not c.alpha_a_deg[0] <= aa <= c.alpha_a_deg[1]:
        raise InputError(f"--alpha-a-deg {aa}: outside constraints.alpha_a_deg {list(c.alpha_a_deg)}")
    duration = spec.track.duration if duration is None else duration
    # The paper-literal fish is ~156x faster; its velocity time constants are ~0.05 s.
    dt = dt if dt is not None else (0.05 if spec.model.preset == "corrected" else 0.001)
    if duration is None or not duration > 0 or not dt > 0 or dt > duration:
        raise InputError(f"--duration {duration} / --dt {dt}: need 0 < dt <= duration")
    if not divides(dt, duration):  # as in the spec files: no silently shorter run
        raise InputError(f"--duration {duration} / --dt {dt}: the duration is not a multiple of dt")
    if duration / dt > MAX_ROWS:  # (a MemoryError, exit 1, at 1e9 s)
        raise InputError(f"--duration {duration:g} / --dt {dt:g}: {duration / dt:.3g} steps, at most "
                         f"{MAX_ROWS:.0e}")
    model = build.plant_model(spec)
    x0 = np.array([0.0, 0.0, 0.0, s.X, s.Y, s.psi])
    run = open_run(spec, out)
    with run.running("simulate", argv, spec.seed, _report(run)):
        result = simulate_open_loop(model, x0, math.radians(a0), math.radians(aa), duration, dt)
        run.write_csv("simulation.csv", result.columns())
        metrics = {"alpha0_deg": a0, "alpha_a_deg": aa, "dt": dt, **result.steady_metrics()}
        run.update_metrics("simulate", metrics)
        _finish_files(run)
    return run.path, metrics
