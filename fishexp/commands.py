"""What each command does: read the spec, compute, write the run directory.

The CLI only parses arguments and turns exceptions into exit codes; the computations themselves
(model, planner, tracker) never touch files. Every command validates its whole input before it
creates a run directory, so bad input leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fishexp import build
from fishexp.config import ExperimentSpec, dump_spec, load_spec
from fishexp.errors import ComputationError, InputError
from fishexp.results import RunDirectory

Echo = Callable[[str], None]


def _noop(_: str) -> None:
    pass


def open_run(spec: ExperimentSpec, out: Path | None, command: str, argv: list[str]) -> RunDirectory:
    run = RunDirectory.create(spec.name, out)
    run.write_text("config.yaml", dump_spec(spec))
    return run


def simulate(
    spec_path: Path,
    overrides: list[str],
    out: Path | None,
    argv: list[str],
    alpha0_deg: float | None = None,
    alpha_a_deg: float | None = None,
    duration: float | None = None,
    dt: float | None = None,
    echo: Echo = _noop,
) -> tuple[Path, dict[str, Any]]:
    """Open-loop plant run from rest under constant inputs (SPEC §6b ``simulate``)."""
    spec = load_spec(spec_path, overrides)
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
    if not duration > 0 or not dt > 0 or dt > duration:
        raise InputError(f"--duration {duration} / --dt {dt}: need 0 < dt <= duration")
    model = build.plant_model(spec)
    x0 = np.array([0.0, 0.0, 0.0, s.X, s.Y, s.psi])

    run = open_run(spec, out, "simulate", argv)
    with run.running("simulate", argv, spec.seed):
        from fishexp import plots
        from fishexp.simulate import simulate_open_loop

        result = simulate_open_loop(model, x0, math.radians(a0), math.radians(aa), duration, dt)
        cols = result.columns()
        run.write_csv("simulation.csv", cols)
        metrics = {"alpha0_deg": a0, "alpha_a_deg": aa, "dt": dt, **result.steady_metrics()}
        run.update_metrics("simulate", metrics)
        plots.save(plots.simulation_figure(cols, f"{spec.model.preset}: alpha0 = {a0} deg, "
                                                 f"alpha_a = {aa} deg"),
                   run.file("figures/simulation.png"))
    echo(f"speed {metrics['steady_speed']:.5g} m/s, turning radius {metrics['turning_radius']:.4g} m")
    return run.path, metrics


# ----------------------------------------------------------------------------- plan / track / run
def _problem_or_input_error(source: str, make: Callable[[], Any]) -> Any:
    """Build a computation's problem before any run directory exists; its ValueErrors are bad input."""
    try:
        return make()
    except ValueError as exc:
        raise InputError(f"{source}: {exc}") from None


def _progress_bar(quiet: bool, label: str) -> Any:
    """A rich progress bar on stderr (or a no-op) used as ``with bar as update: update(i, n)``."""
    if quiet:
        return contextlib.nullcontext(lambda i, n: None)

    @contextlib.contextmanager
    def bar() -> Any:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                      console=Console(stderr=True), transient=True) as progress:
            task = progress.add_task(label, total=None)

            def update(i: int, n: int) -> None:
                progress.update(task, completed=i, total=n)

            yield update

    return bar()


def run_plan(spec: ExperimentSpec, problem: Any, run: RunDirectory, echo: Echo) -> dict[str, Any]:
    """Plan, write ``plan.csv``, ``plan_iterations.csv`` and the ``plan`` metrics."""
    from fishexp.planning import PlanningError, plan_metrics, solve

    def callback(rec: dict[str, float]) -> None:
        echo(f"  plan iter {int(rec['iteration']):3d}  J {rec['objective']:.6g}"
             f"  E {rec['ergodic_metric']:.6g}  step {rec['step']:.3g}  dJ {rec['dir_derivative']:.3g}")

    try:
        result = solve(problem, build.plan_options(spec), callback)
    except PlanningError as exc:
        if exc.result is not None:  # keep the last good iterate for diagnosis; run.json says failed
            _write_plan(run, problem, exc.result)
        raise ComputationError(f"planning failed: {exc}") from None
    _write_plan(run, problem, result)
    metrics = plan_metrics(problem, result)
    run.update_metrics("plan", metrics)
    if not result.converged:
        echo(f"warning: the plan did not converge within {spec.plan.max_iterations} iterations "
             f"({result.message}); written with converged: false")
    return metrics


def _write_plan(run: RunDirectory, problem: Any, result: Any) -> None:
    run.write_csv("plan.csv", build.plan_columns(result.t, result.z, result.w, problem.inputs))
    keys = ("iteration", "objective", "ergodic_metric", "control_effort", "step", "dir_derivative")
    cols: dict[str, Any] = {k: np.array([h[k] for h in result.history], dtype=float) for k in keys}
    cols["iteration"] = [int(h["iteration"]) for h in result.history]
    run.write_csv("plan_iterations.csv", cols)


def run_track(spec: ExperimentSpec, problem: Any, plan_cols: dict[str, np.ndarray], run: RunDirectory,
              quiet: bool) -> dict[str, Any]:
    """Close the loop on the plan, write ``track.csv``, ``track_solver.csv`` and ``track`` metrics."""
    from fishexp import tracking

    reference = build.reference_from_plan(plan_cols, problem.inputs)
    rng = np.random.default_rng(spec.seed)
    with _progress_bar(quiet, "NMPC") as update:
        try:
            result = tracking.simulate_closed_loop(problem, build.nmpc_options(spec), build.scenario(spec),
                                                   reference, rng, progress=update)
        except tracking.TrackingError as exc:
            raise ComputationError(f"tracking failed: {exc}") from None
    track_metrics = tracking.track_metrics
    run.write_csv("track.csv", build.track_columns(result))
    run.write_csv("track_solver.csv", build.solver_columns(result))
    basis, phi = build.ergodic_target(spec)
    metrics = track_metrics(problem, result, basis, phi)
    metrics.update(build_time_s=result.build_time_s, compile_time_s=result.compile_time_s)
    run.update_metrics("track", metrics)
    return metrics


def _read_plan_dir(plan_dir: Path) -> dict[str, np.ndarray]:
    from fishexp.results import read_csv, read_run_status

    path = Path(plan_dir) / "plan.csv"
    if not path.is_file():
        raise InputError(f"{path}: no such file (--plan takes the run directory of a plan)")
    status = read_run_status(Path(plan_dir))
    if status != "ok":
        raise InputError(f"{plan_dir}/run.json: status is {status!r}; track only a plan whose run is ok")
    try:
        cols = read_csv(path)
    except (OSError, ValueError, IndexError) as exc:
        raise InputError(f"{path}: cannot be read: {exc}") from None
    missing = {"t", "X", "Y", "psi", "vx", "vy", "omega", "alpha0", "alpha_a", "u1", "u2"} - set(cols)
    if missing or len(cols.get("t", ())) < 2:
        raise InputError(f"{path}: not a plan (missing columns {sorted(missing)} or fewer than 2 rows)")
    return cols


def _summary(plan_m: dict[str, Any] | None, track_m: dict[str, Any] | None) -> str:
    parts = []
    if plan_m:
        parts.append(f"plan E {plan_m['ergodic_metric']:.4g} (J {plan_m['objective']:.4g}, "
                     f"{plan_m['iterations']} it, {plan_m['solve_time_s']:.3g} s)")
    if track_m:
        med = track_m["solve_time_median_s"]
        parts.append(f"tracking RMSE {track_m['rmse_position'] * 100:.3g} cm "
                     f"(late {track_m['rmse_position_late'] * 100:.3g} cm), median NMPC step "
                     f"{med * 1e3:.3g} ms, {track_m['solver_failures']} solver failures")
    return "; ".join(parts)


def plan(spec_path: Path, overrides: list[str], out: Path | None, argv: list[str], echo: Echo = _noop,
         quiet: bool = False) -> tuple[Path, dict[str, Any]]:
    """``fishexp plan``: an ergodic plan in a new run directory."""
    return plan_spec(load_spec(spec_path, overrides), str(spec_path), out, argv, echo, quiet)


def plan_spec(spec: ExperimentSpec, source: str, out: Path | None, argv: list[str], echo: Echo = _noop,
              quiet: bool = False) -> tuple[Path, dict[str, Any]]:
    problem = _problem_or_input_error(source, lambda: build.plan_problem(spec))
    run = open_run(spec, out, "plan", argv)
    with run.running("plan", argv, spec.seed):
        metrics = run_plan(spec, problem, run, echo)
        from fishexp import report

        report.draw(run.path)
    echo(_summary(metrics, None))
    return run.path, {"plan": metrics}


def track(spec_path: Path, overrides: list[str], out: Path | None, argv: list[str],
          plan_dir: Path | None = None, echo: Echo = _noop,
          quiet: bool = False) -> tuple[Path, dict[str, Any]]:
    """``fishexp track``: NMPC tracking of a written plan, or of a fresh one (then like ``run``)."""
    spec = load_spec(spec_path, overrides)
    if plan_dir is None:
        return run_spec(spec, str(spec_path), out, argv, echo, quiet, command="track")
    return track_spec(spec, str(spec_path), out, argv, plan_dir, echo, quiet)


def track_spec(spec: ExperimentSpec, source: str, out: Path | None, argv: list[str], plan_dir: Path,
               echo: Echo = _noop, quiet: bool = False) -> tuple[Path, dict[str, Any]]:
    plan_cols = _read_plan_dir(plan_dir)
    problem = _problem_or_input_error(source, lambda: build.control_problem(spec))
    run = open_run(spec, out, "track", argv)
    with run.running("track", argv, spec.seed):
        run.write_csv("plan.csv", plan_cols)  # the reference, so the run stands on its own
        metrics = run_track(spec, problem, plan_cols, run, quiet)
        run.info["plan_source"] = str(Path(plan_dir).resolve())
        from fishexp import report

        report.draw(run.path)
    echo(_summary(None, metrics))
    return run.path, {"track": metrics}


def run_pipeline(spec_path: Path, overrides: list[str], out: Path | None, argv: list[str],
                 echo: Echo = _noop, quiet: bool = False) -> tuple[Path, dict[str, Any]]:
    """``fishexp run``: plan, then track the plan, in one run directory."""
    return run_spec(load_spec(spec_path, overrides), str(spec_path), out, argv, echo, quiet)


def run_spec(spec: ExperimentSpec, source: str, out: Path | None, argv: list[str], echo: Echo = _noop,
             quiet: bool = False, command: str = "run") -> tuple[Path, dict[str, Any]]:
    plan_problem = _problem_or_input_error(source, lambda: build.plan_problem(spec))
    track_problem = _problem_or_input_error(source, lambda: build.control_problem(spec))
    run = open_run(spec, out, command, argv)
    with run.running(command, argv, spec.seed):
        plan_m = run_plan(spec, plan_problem, run, echo)
        from fishexp.results import read_csv

        plan_cols = read_csv(run.file("plan.csv"))
        track_m = run_track(spec, track_problem, plan_cols, run, quiet)
        from fishexp import report

        report.draw(run.path)
    echo(_summary(plan_m, track_m))
    return run.path, {"plan": plan_m, "track": track_m}


# ----------------------------------------------------------------------------- sweep / show / plot
def sweep(sweep_file: Path, out: Path | None, workers: int | None, scheduler: str | None,
          quiet: bool = False) -> tuple[Path, dict[str, dict[str, Any]]]:
    """``fishexp sweep``: validate every case, then run the pending ones."""
    import os

    from fishexp import sweep as sw
    from fishexp.results import default_run_path

    s = sw.load_sweep(sweep_file)
    if workers is not None and workers < 1:
        raise InputError(f"--workers {workers}: must be >= 1")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise InputError(f"--scheduler {scheduler}: expected an address like tcp://127.0.0.1:8786")
    path = Path(out) if out is not None else default_run_path(s.spec.name)
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    with _sweep_bar(quiet, len(s.cases)) as update:
        rows = sw.run_sweep(s, path, n_workers, scheduler, update)
    from fishexp import report

    report.draw_sweep(path)
    return path, rows


@contextlib.contextmanager
def _sweep_bar(quiet: bool, total: int) -> Any:
    if quiet:
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[detail]}"), TimeRemainingColumn(),
                  console=Console(stderr=True)) as progress:
        task = progress.add_task("sweep", total=total, detail="")

        def update(done: int, failed: int, skipped: int, total: int) -> None:
            progress.update(task, completed=done + failed + skipped,
                            detail=f"ok {done}, failed {failed}, skipped {skipped}, "
                                   f"remaining {total - done - failed - skipped}")

        yield update


def show(run_dir: Path, sort: str | None = None, all_columns: bool = False) -> None:
    """Print a run's status and metrics, or a sweep's summary table."""
    import json
    import sys

    from rich.console import Console
    from rich.table import Table

    from fishexp.results import read_csv

    run_dir = Path(run_dir)
    # Piped output (files, grep, tests) gets wide lines rather than folded headers.
    console = Console() if sys.stdout.isatty() else Console(width=250)
    if (run_dir / "summary.csv").is_file():
        import yaml

        from fishexp.report import SWEEP_METRICS

        cols = read_csv(run_dir / "summary.csv")
        marker = run_dir / "sweep.yaml"
        sweep_spec = yaml.safe_load(marker.read_text()) if marker.is_file() else {}
        swept = [*sweep_spec.get("grid", {}), *sweep_spec.get("zip", {})]
        if all_columns:
            names = [c for c in cols if c != "error"]
        else:
            wanted = ["case", *swept, "seed", "status", *SWEEP_METRICS, *([sort] if sort else [])]
            names = [c for c in dict.fromkeys(wanted) if c in cols]
        order = list(range(len(cols["case"])))
        if sort is not None:
            if sort not in cols:
                raise InputError(f"--sort {sort}: not a column of {run_dir / 'summary.csv'}")
            order.sort(key=lambda i: (np.isnan(v) if isinstance(v := cols[sort][i], float) else False, v))
        table = Table(title=f"sweep {run_dir}")
        for n in names:
            table.add_column(n, overflow="fold")
        for i in order:
            table.add_row(*(_fmt(cols[n][i]) for n in names))
        console.print(table)
        return
    if not (run_dir / "run.json").is_file():
        raise InputError(f"{run_dir}: not a run or sweep directory (no run.json or summary.csv)")
    info = json.loads((run_dir / "run.json").read_text())
    console.print(f"[bold]{run_dir}[/]: {info.get('status')} ({info.get('command')}, "
                  f"{info.get('wall_time_s')} s){' - ' + info['error'] if info.get('error') else ''}")
    metrics_path = run_dir / "metrics.json"
    if metrics_path.is_file():
        metrics = json.loads(metrics_path.read_text())
        table = Table("metric", "value")
        for section, values in metrics.items():
            for key, value in values.items():
                table.add_row(f"{section}.{key}", _fmt(value))
        console.print(table)


def _fmt(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return f"{value:.6g}"
    return str(value)


def plot(run_dir: Path) -> list[Path]:
    """Re-draw a run's or a sweep's figures from its files."""
    from fishexp import report

    run_dir = Path(run_dir)
    if (run_dir / "sweep.yaml").is_file():
        return report.draw_sweep(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise InputError(f"{run_dir}: not a run or sweep directory (no config.yaml or sweep.yaml)")
    return report.draw(run_dir)
