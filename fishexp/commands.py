"""The commands as the CLI presents them: read the spec, run the pipeline with progress bars and
messages, print a summary. The computations and the run directories are
:mod:`fishexp.pipeline`'s; the CLI (:mod:`fishexp.cli`) only parses arguments and maps errors to
exit codes.
"""

from __future__ import annotations

import contextlib
import errno
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from fishexp import pipeline
from fishexp.config import load_spec
from fishexp.errors import InputError
from fishexp.pipeline import Hooks

Echo = Callable[[str], None]


def _noop(_: str) -> None:
    pass


@contextlib.contextmanager
def progress_bar(label: str, quiet: bool, detail: bool = False) -> Iterator[Callable[..., None]]:
    """A rich progress bar on stderr (a no-op when ``quiet``): ``update(done, total, detail="")``."""
    if quiet:
        yield lambda *a, **k: None
        return
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    # escape: a label such as "explore [simulated s]" is text, not rich markup (it vanished).
    columns: list[Any] = [TextColumn(escape(label)), BarColumn(), MofNCompleteColumn()]
    if detail:
        columns.append(TextColumn("{task.fields[detail]}"))
    columns.append(TimeRemainingColumn())
    progress = Progress(*columns, console=Console(stderr=True), transient=not detail)
    task = progress.add_task(label, total=None, detail="")
    started = False

    def update(done: int, total: int, detail: str = "") -> None:
        # Shown from the first update on: input errors raised before any work leave the
        # terminal untouched (no blank line before the one-line error).
        nonlocal started
        if not started:
            progress.start()
            started = True
        progress.update(task, completed=done, total=total, detail=detail)

    try:
        yield update
    finally:
        if started:
            progress.stop()


def stdout_to_devnull() -> None:
    """After a closed pipe (``fishexp ... | head -1``): the reader left, the command goes on
    and writes its files; stdout goes to /dev/null so that no later write or the interpreter's
    final flush fails."""
    import os
    import sys

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def _stdout_console() -> Any:
    """A rich console on stdout (wide when piped) that survives a closed pipe (rich's own
    handler exits with status 1, after the command's files are written)."""
    import sys

    from rich.console import Console

    class _Console(Console):
        def on_broken_pipe(self) -> None:
            stdout_to_devnull()

    return _Console() if sys.stdout.isatty() else _Console(width=250)


def _iteration_echo(echo: Echo) -> Callable[[dict[str, float]], None]:
    def show(rec: dict[str, float]) -> None:
        echo(f"  plan iter {int(rec['iteration']):3d}  J {rec['objective']:.6g}"
             f"  E {rec['ergodic_metric']:.6g}  step {rec['step']:.3g}  dJ {rec['dir_derivative']:.3g}")
    return show


def _search_echo(echo: Echo) -> Callable[[dict[str, Any]], None]:
    """The global search's progress as lines (a mixture plan searches for ~10 s before its
    polish prints an iteration)."""
    def show(ev: dict[str, Any]) -> None:
        kind = ev["event"]
        if kind == "stage":
            held = f", rates held {ev['coarsen']} samples" if ev["coarsen"] > 1 else ""
            echo(f"  search stage {ev['stage']}/{ev['stages']}: {ev['candidates']} candidates at "
                 f"K = {ev['harmonics']}{held}, {ev['iterations']} it. each")
        elif kind == "stage_done":
            echo(f"  search stage {ev['stage']}/{ev['stages']}: best J {ev['best_objective']:.6g} "
                 f"({ev['best_guess']}) at {ev['time_s']:.3g} s")
        elif kind == "coarse_polish":
            echo(f"  coarse polish of {len(ev['finalists'])} finalist(s) at K = {ev['harmonics']}, "
                 f"rates held {ev['coarsen']} samples")
        elif kind == "coarse_polish_done":
            line = f"  coarse polish done in {ev['time_s']:.3g} s: best J {min(ev['objectives']):.6g}"
            echo(f"{line}; {', '.join(ev['survivors'])} went on" if ev.get("survivors") else line)
        elif kind == "polish" and len(ev["finalists"]) > 1:
            echo(f"  polishing {len(ev['finalists'])} finalists at K = {ev['harmonics']}: "
                 + ", ".join(ev["finalists"]))
        elif kind == "polish_done":
            pairs = zip(ev["finalists"], ev["objectives"], strict=True)
            parts = ", ".join(f"{n} J {j:.6g}" for n, j in pairs)
            echo(f"  finalists polished in {ev['time_s']:.3g} s: {parts}; kept {ev['winner']}")
    return show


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


def simulate(spec_path: Path, overrides: list[str], out: Path | None, argv: list[str],
             alpha0_deg: float | None = None, alpha_a_deg: float | None = None,
             duration: float | None = None, dt: float | None = None, echo: Echo = _noop) -> Path:
    """``fishexp simulate``: open-loop plant run from rest under constant inputs."""
    spec = load_spec(spec_path, overrides)
    path, m = pipeline.simulate_run(spec, out, argv, alpha0_deg, alpha_a_deg, duration, dt)
    echo(f"speed {m['steady_speed']:.5g} m/s, turning radius {m['turning_radius']:.4g} m")
    return path


def plan(spec_path: Path, overrides: list[str], out: Path | None, argv: list[str], echo: Echo = _noop,
         quiet: bool = False) -> Path:
    """``fishexp plan``: an ergodic plan in a new run directory."""
    spec = load_spec(spec_path, overrides)
    hooks = Hooks(iteration=_iteration_echo(echo), search=_search_echo(echo),
                  warn=lambda m: echo(f"warning: {m}"))
    path, result = pipeline.plan_run(spec, out, argv, hooks, str(spec_path))
    echo(_summary(result.metrics, None))
    return path


def track(spec_path: Path, overrides: list[str], out: Path | None, argv: list[str],
          plan_dir: Path | None = None, echo: Echo = _noop, quiet: bool = False) -> Path:
    """``fishexp track``: NMPC tracking of a written plan, or of a fresh one (then like ``run``)."""
    if plan_dir is None:
        return run(spec_path, overrides, out, argv, echo, quiet, command="track")
    spec = load_spec(spec_path, overrides)
    with progress_bar("NMPC", quiet) as update:
        hooks = Hooks(progress=update, warn=lambda m: echo(f"warning: {m}"), note=echo)
        path, result = pipeline.track_run(spec, plan_dir, out, argv, hooks, str(spec_path))
    echo(_summary(None, result.metrics))
    return path


def run(spec_path: Path, overrides: list[str], out: Path | None, argv: list[str], echo: Echo = _noop,
        quiet: bool = False, command: str = "run") -> Path:
    """``fishexp run``: plan, then track the plan, in one run directory."""
    spec = load_spec(spec_path, overrides)
    with progress_bar("NMPC", quiet) as update:
        hooks = Hooks(iteration=_iteration_echo(echo), search=_search_echo(echo), progress=update,
                      warn=lambda m: echo(f"warning: {m}"), note=echo)
        path, plan_r, track_r = pipeline.full_run(spec, out, argv, hooks, str(spec_path), command)
    echo(_summary(plan_r.metrics, track_r.metrics))
    return path


def _explore_summary(m: dict[str, Any]) -> str:
    t = m.get("time_to_localize_s")
    rf = m.get("realtime_factor")
    return (f"hotspot {'localised at ' + format(t, '.0f') + ' s' if t is not None else 'not localised'} "
            f"(final error {m['hotspot_error_final_m'] * 100:.3g} cm), map RMSE {m['map_rmse_final']:.3g}, "
            f"{m['readings_near_hotspot'] * 100:.3g} % of {m['readings']} readings near it, realtime factor "
            f"{'n/a' if rf is None else format(rf, '.3g')}")


def explore(spec_path: Path, overrides: list[str], out: Path | None, argv: list[str], echo: Echo = _noop,
            quiet: bool = False) -> Path:
    """``fishexp explore``: online exploration of the spec's unknown field (SPEC §10)."""
    spec = load_spec(spec_path, overrides, command="explore")
    with progress_bar("explore [simulated s]", quiet) as update:
        hooks = Hooks(progress=update, warn=lambda m: echo(f"warning: {m}"), note=echo)
        path, result = pipeline.explore_run(spec, out, argv, hooks, str(spec_path))
    echo(_explore_summary(result.metrics))
    return path


# ----------------------------------------------------------------------------- sweep / show / plot
def validate(path: Path, overrides: list[str]) -> str:
    """``fishexp validate``: a spec (with its overrides) or a sweep file and every case of it;
    the line that says what was checked."""
    from fishexp.config import read_yaml
    from fishexp.config.loading import is_sweep_file
    from fishexp.config.overrides import apply_overrides
    from fishexp.sweep.spec import load_sweep

    data, _ = read_yaml(Path(path))
    if is_sweep_file(data):
        if overrides:
            raise InputError(f"--set: {path} is a sweep file; its cases vary the keys of its grid and zip")
        sw = load_sweep(path)
        return (f"{path}: ok (sweep {sw.spec.name}: {len(sw.cases)} cases of fishexp {sw.spec.command} on "
                f"{sw.base_path.name})")
    # An exploration's spec (a field section): what fishexp explore would refuse, too (all its
    # problems at once). `field: null` (every run's config.yaml says so) is no field section.
    resolved, _ = apply_overrides(data, overrides)  # (the same reading of --set as load_spec's)
    exploring = resolved.get("field") is not None
    s = load_spec(path, overrides, command="explore" if exploring else None)
    return (f"{path}: ok ({s.name}: preset {s.model.preset}, plan {s.plan.method}/{s.plan.inputs}, "
            f"track {s.track.solver}/{s.track.inputs})")


def sweep(sweep_file: Path, out: Path | None, workers: int | None, scheduler: str | None,
          quiet: bool = False) -> tuple[Path, dict[str, dict[str, Any]]]:
    """``fishexp sweep``: validate every case, then run the pending ones."""
    import os

    from fishexp import sweep as sw
    from fishexp.rundir import default_run_path

    s = sw.load_sweep(sweep_file)
    if workers is not None and workers < 1:
        raise InputError(f"--workers {workers}: must be >= 1")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise InputError(f"--scheduler {scheduler}: expected an address like tcp://127.0.0.1:8786")
    path = Path(out) if out is not None else default_run_path(s.spec.name)
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    try:
        with progress_bar("sweep", quiet, detail=True) as bar:

            def update(done: int, failed: int, skipped: int, total: int) -> None:
                bar(done + failed + skipped, total, f"ok {done}, failed {failed}, skipped {skipped}, "
                                                    f"remaining {total - done - failed - skipped}")

            rows = sw.run_sweep(s, path, n_workers, scheduler, update)
    except KeyboardInterrupt:
        if path.is_dir():  # (without --out the user does not know the directory's name)
            import shlex

            print(f"sweep interrupted; its finished cases stay in {path}: "
                  f"fishexp sweep {shlex.quote(str(sweep_file))} --out {shlex.quote(str(path))} resumes it",
                  file=sys.stderr)
        raise
    return path, rows


def _status_line(info: dict[str, Any]) -> str:
    """``show``'s line for a run: status, command, wall time (a running run: since when, and
    whether its process is still there)."""
    from fishexp.rundir import process_gone

    status, error = info.get("status"), info.get("error")
    if status != "running":
        said = f" - {error}" if error else ""
        return f"{status} ({info.get('command')}, {info.get('wall_time_s')} s){said}"
    line = f"running ({info.get('command')}, started {info.get('start_time')}"
    if process_gone(info):  # killed without a chance to say so (kill -9, a crash)
        return f"{line}; its process {info['pid']} is gone: it stopped without recording how)"
    return line + ")"


#: Beyond this many columns ``show --all`` of a sweep shows one case at a time.
WIDE_TABLE_COLUMNS = 14


def show(run_dir: Path, sort: str | None = None, all_columns: bool = False) -> None:
    """Print a run's status and metrics, or a sweep's summary table."""
    from rich.table import Table

    from fishexp.csvio import read_csv
    from fishexp.report.formatting import format_value, metric_rows
    from fishexp.rundir import read_json

    run_dir = Path(run_dir)
    # Piped output (files, grep, tests) gets wide lines rather than folded headers.
    console = _stdout_console()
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
        if all_columns and len(names) > WIDE_TABLE_COLUMNS:  # (~40 columns folded to a few letters)
            for i in order:  # one key-value table per case, as `show` of a run
                table = Table("column", "value", title=f"{run_dir} case {cols['case'][i]}")
                for n in names:
                    table.add_row(n, format_value(cols[n][i]))
                console.print(table)
            return
        table = Table(title=f"sweep {run_dir}")
        for n in names:
            table.add_column(n, overflow="fold")
        for i in order:
            table.add_row(*(format_value(cols[n][i]) for n in names))
        console.print(table)
        return
    if not (run_dir / "run.json").is_file():
        raise InputError(f"{run_dir}: not a run or sweep directory (no run.json or summary.csv)")
    if sort is not None or all_columns:  # (were ignored without a word)
        flag = f"--sort {sort}" if sort is not None else "--all"
        raise InputError(f"{flag}: {run_dir} is a run, not a sweep (its metrics are one table already)")
    info = read_json(run_dir / "run.json")
    console.print(f"[bold]{run_dir}[/]: {_status_line(info)}")
    metrics_path = run_dir / "metrics.json"
    if metrics_path.is_file():
        table = Table("metric", "value")
        for name, value in metric_rows(read_json(metrics_path)):
            table.add_row(name, format_value(value))
        console.print(table)
    elif info.get("status") == "ok" and not (run_dir / "compare.csv").is_file():
        console.print(f"no metrics: {metrics_path} is missing")  # (said nothing: looked like none)
    if (run_dir / "compare.csv").is_file():  # a comparison: its table, as `compare` printed it
        cols = read_csv(run_dir / "compare.csv")
        table = Table(*cols, title="metrics")
        for i in range(len(cols["metric"])):
            table.add_row(*(_shown(str(cols[n][i])) for n in cols))
        console.print(table)


def compare(dirs: list[Path], out: Path | None, argv: list[str]) -> Path:
    """``fishexp compare``: print the runs' metrics side by side and write the comparison."""

    from rich.table import Table

    from fishexp.report.compare import comparison_rows

    path, cmp = pipeline.compare_run(list(dirs), out, argv)
    console = _stdout_console()
    header, rows = comparison_rows(cmp)
    table = Table(*header, title="metrics")
    for row in rows:
        table.add_row(*row)
    console.print(table)
    if cmp.config:
        diff = Table("config key", *cmp.names, title="config keys that differ")
        for key, values in cmp.config.items():
            diff.add_row(key, *(str(v) for v in values))
        console.print(diff)
    else:
        console.print("the resolved configs are identical")
    return path


def _shown(cell: str) -> str:
    """A compare.csv cell as `fishexp compare` prints it (numbers to 6 digits)."""
    from fishexp.report.formatting import format_value

    try:
        return format_value(float(cell)) if cell.strip() else ""
    except ValueError:
        return cell


def plot(run_dir: Path) -> list[Path]:
    """Re-draw a run's or a sweep's figures and its ``report.html`` from its files."""
    from fishexp import report

    run_dir = Path(run_dir)
    if (run_dir / "sweep.yaml").is_file():
        files = report.draw_sweep(run_dir)
        report.write_sweep_report(run_dir)
        return files
    if (run_dir / "compare.csv").is_file() and (run_dir / "run.json").is_file():
        return pipeline.redraw_comparison(run_dir)
    if not (run_dir / "config.yaml").is_file() or not (run_dir / "run.json").is_file():
        raise InputError(f"{run_dir}: not a run, sweep or compare directory "
                         "(no config.yaml and run.json, sweep.yaml, or compare.csv)")
    from fishexp.rundir import read_json

    info = read_json(run_dir / "run.json")
    if info.get("status") == "ok":  # (a failed run may lack them: its figures are what it has)
        for name in RUN_DATA.get(str(info.get("command")), ()):
            if not (run_dir / name).is_file():  # (drew the rest: stale figures in the report)
                raise InputError(f"{run_dir / name}: missing (a finished fishexp {info.get('command')} "
                                 "holds it): its figures cannot be drawn")
    try:
        files = report.draw(run_dir)
        report.write_run_report(run_dir)
    except OSError as exc:  # a directory the user may not write to: bad input, as for run/plan
        if not (isinstance(exc, PermissionError) or exc.errno == errno.EROFS):
            raise
        raise InputError(f"{exc.filename or run_dir}: cannot write the figures: {exc.strerror}") from None
    return files


#: The files a finished run of each command holds (``plot`` refuses to draw without them).
RUN_DATA = {"run": ("plan.csv", "track.csv"), "plan": ("plan.csv",), "track": ("track.csv",),
            "simulate": ("simulation.csv",),
            "explore": ("explore.csv", "readings.csv", "replans.csv", "maps.npz")}
