"""The ``fishexp`` command line (SPEC §6b). Thin: parse, call ``fishexp.commands``, map errors.

Exit codes: 0 ok; 1 the computation failed (the run directory says why); 2 invalid input;
130 interrupted (Ctrl-C). Errors print one line per problem and no traceback unless ``--debug``.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from fishexp.errors import FishexpError, InputError

app = typer.Typer(
    name="fishexp",
    help="Ergodic exploration planning and NMPC tracking for tail-actuated robotic fish.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)

SpecArg = Annotated[Path, typer.Argument(help="Experiment spec (YAML), e.g. experiments/paper.yaml.",
                                          show_default=False)]
ExploreSpecArg = Annotated[Path, typer.Argument(
    help="Experiment spec (YAML) with a field section, e.g. experiments/explore.yaml.", show_default=False)]
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", metavar="KEY=VALUE", help="Override a spec key, e.g. --set plan.dt=0.05 (repeatable).")]
OutOpt = Annotated[Path | None, typer.Option(
    "--out", help="Run directory to create (default results/<stamp>-<name>); never overwritten.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress output.")]

T = TypeVar("T")


def _print_version(value: bool) -> None:
    if value:
        import fishexp

        _say(f"fishexp {fishexp.__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks of errors.")] = False,
    version: Annotated[bool, typer.Option("--version", callback=_print_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    # Figures are files here: the command line (and only it) picks the non-interactive backend.
    os.environ.setdefault("MPLBACKEND", "Agg")


def _click(module: str) -> Any:
    """A module (``globals``, ``exceptions``) of the click that typer runs on: typer 0.2x ships
    its own copy (``typer._click``; the ``click`` package, if installed, is another one whose
    current context is always empty), older typer uses the ``click`` package."""
    package = typer.Context.__mro__[1].__module__.rsplit(".", 1)[0]
    return importlib.import_module(f"{package}.{module}")


def _debug() -> bool:
    ctx = _click("globals").get_current_context(silent=True)
    return bool(ctx is not None and ctx.find_root().params.get("debug"))


def _err(line: str) -> None:
    typer.echo(line, err=True)


def _guard(fn: Callable[[], T]) -> T:
    """Run ``fn``; turn fishexp errors into one-line messages and exit codes."""
    try:
        return fn()
    except InputError as exc:
        if _debug():
            raise
        for line in exc.problems:
            _err(f"error: {line}")
        raise typer.Exit(2) from None
    except FishexpError as exc:
        if _debug():
            raise
        _err(f"error: {exc}")
        raise typer.Exit(exc.exit_code) from None
    except KeyboardInterrupt:
        _err("interrupted")
        raise typer.Exit(130) from None
    except typer.Exit:
        raise
    except Exception as exc:  # the computation failed: the run directory records it
        if _debug():
            raise
        _err(f"error: {type(exc).__name__}: {exc} (run with --debug for a traceback)")
        raise typer.Exit(1) from None


def _say(line: str) -> None:
    """``typer.echo`` that survives a closed pipe (``fishexp run ... | head -1``)."""
    try:
        typer.echo(line)
    except BrokenPipeError:
        from fishexp.commands import stdout_to_devnull

        stdout_to_devnull()


def _echo(quiet: bool) -> Callable[[str], None]:
    return (lambda _: None) if quiet else _say


@app.command()
def validate(spec: SpecArg, set_: SetOpt = None, out: Annotated[Path | None, typer.Option(
        "--out", help="Accepted and ignored (validate writes nothing).")] = None) -> None:
    """Check a spec or a sweep file (every case): exit 0, or one line per problem and exit 2.

    A problem reads FILE:LINE: key.path: message; a spec with a field section is checked for explore too.

    Writes nothing (``--out`` is accepted for symmetry with the other commands and ignored)."""
    from fishexp import commands

    _say(_guard(lambda: commands.validate(spec, set_ or [])))


@app.command()
def schema() -> None:
    """Print the JSON schema of a spec (for editors)."""
    from fishexp.config import ExperimentSpec

    _say(json.dumps(ExperimentSpec.model_json_schema(), indent=2))


@app.command()
def simulate(
    spec: SpecArg,
    alpha0_deg: Annotated[float | None, typer.Option(
        "--alpha0-deg", help="Tail bias, deg (default plan.initial_state.alpha0_deg).")] = None,
    alpha_a_deg: Annotated[float | None, typer.Option(
        "--alpha-a-deg", help="Tail amplitude, deg (default plan.initial_state.alpha_a_deg).")] = None,
    duration: Annotated[float | None, typer.Option(help="Duration, s (default track.duration).")] = None,
    dt: Annotated[float | None, typer.Option(
        help="RK4 step, s; must divide the duration (default 0.05 s, paper_literal 0.001 s).")] = None,
    set_: SetOpt = None,
    out: OutOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Open-loop run of the plant (non-simplified model) from rest under constant inputs."""
    from fishexp import commands

    path = _guard(lambda: commands.simulate(spec, set_ or [], out, sys.argv, alpha0_deg, alpha_a_deg,
                                            duration, dt, echo=_echo(quiet)))
    _say(f"results in {path}")


@app.command()
def plan(spec: SpecArg, set_: SetOpt = None, out: OutOpt = None, quiet: QuietOpt = False) -> None:
    """Ergodic trajectory plan (writes plan.csv, plan_iterations.csv, metrics.json, figures)."""
    from fishexp import commands

    path = _guard(lambda: commands.plan(spec, set_ or [], out, sys.argv, _echo(quiet), quiet))
    _say(f"results in {path}")


@app.command()
def track(
    spec: SpecArg,
    plan_dir: Annotated[Path | None, typer.Option("--plan", help="Run directory of a plan to track.")] = None,
    set_: SetOpt = None,
    out: OutOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """NMPC tracking of a plan (plans first when --plan is not given)."""
    from fishexp import commands

    path = _guard(lambda: commands.track(spec, set_ or [], out, sys.argv, plan_dir, _echo(quiet), quiet))
    _say(f"results in {path}")


@app.command()
def run(spec: SpecArg, set_: SetOpt = None, out: OutOpt = None, quiet: QuietOpt = False) -> None:
    """Plan then track: the paper's whole pipeline, in one run directory."""
    from fishexp import commands

    path = _guard(lambda: commands.run(spec, set_ or [], out, sys.argv, _echo(quiet), quiet))
    _say(f"results in {path}")


@app.command()
def explore(spec: ExploreSpecArg, set_: SetOpt = None, out: OutOpt = None, quiet: QuietOpt = False) -> None:
    """Online exploration of an unknown field (SPEC §10): estimate it, re-plan, find the hotspot."""
    from fishexp import commands

    path = _guard(lambda: commands.explore(spec, set_ or [], out, sys.argv, _echo(quiet), quiet))
    _say(f"results in {path}")


@app.command()
def sweep(
    sweep_file: Annotated[Path, typer.Argument(help="Sweep spec (YAML).", show_default=False)],
    workers: Annotated[int | None, typer.Option(help="Local worker processes (default: cores).")] = None,
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address tcp://HOST:PORT.")] = None,
    out: OutOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Many runs from one file, locally or on a Dask cluster; re-running into the same --out resumes."""
    from fishexp import commands

    path, rows = _guard(lambda: commands.sweep(sweep_file, out, workers, scheduler, quiet))
    counts = {s: sum(1 for r in rows.values() if r["status"] == s) for s in ("ok", "failed", "interrupted")}
    failed = len(rows) - counts["ok"]
    _say(f"results in {path} ({counts['ok']} ok, {counts['failed']} failed"
         + (f", {counts['interrupted']} interrupted)" if counts["interrupted"] else ")"))
    if failed:
        raise typer.Exit(1)


@app.command()
def show(
    run_dir: Annotated[Path, typer.Argument(help="A run or sweep directory.", show_default=False)],
    sort: Annotated[str | None, typer.Option(
        help="Sort a sweep's cases by this column of summary.csv, lowest first (missing last).")] = None,
    all_columns: Annotated[bool, typer.Option("--all", help="Every metric column of a sweep.")] = False,
) -> None:
    """Summary of a run (status and metrics) or of a sweep (one row per case, main metrics)."""
    from fishexp import commands

    _guard(lambda: commands.show(run_dir, sort, all_columns))


RunDirArg = Annotated[Path, typer.Argument(help="A run or sweep directory.", show_default=False)]


@app.command()
def compare(
    run_dirs: Annotated[list[Path], typer.Argument(help="Two or more run directories.", show_default=False)],
    out: Annotated[Path | None, typer.Option(
        "--out", help="Directory to create (default results/<stamp>-compare); never overwritten.")] = None,
) -> None:
    """Runs side by side: metrics with differences, differing config keys, overlaid paths."""
    from fishexp import commands

    path = _guard(lambda: commands.compare(run_dirs, out, sys.argv))
    _say(f"results in {path}")


@app.command()
def plot(run_dir: RunDirArg) -> None:
    """Re-draw the figures of a run or sweep from its CSV files."""
    from fishexp import commands

    files = _guard(lambda: commands.plot(run_dir))
    _say(f"{len(files)} figures in {Path(run_dir) / 'figures'}")



def _command_path(args: Sequence[str] | None) -> str:
    """``fishexp COMMAND`` of a command line (for a usage error click raised without context)."""
    names = set(getattr(typer.main.get_command(app), "commands", {}))
    sub = next((a for a in (sys.argv[1:] if args is None else args) if a in names), None)
    return f"fishexp {sub}" if sub else "fishexp"


def main(args: Sequence[str] | None = None) -> None:
    """The ``fishexp`` command: :data:`app`, with a usage error (an unknown option, a missing
    argument) as one line and exit code 2, as every other invalid input (SPEC §6b), instead of
    click's multi-line box; with ``--debug`` a fishexp error's traceback, and its exit code."""
    exceptions = _click("exceptions")
    try:
        code = app(args=list(args) if args is not None else None, prog_name="fishexp", standalone_mode=False)
    except exceptions.ClickException as exc:
        message = exc.format_message()
        if type(exc).__name__ == "NoArgsIsHelpError":  # `fishexp` alone: its help (rich printed it)
            if message:
                typer.echo(message)
        elif message:
            where = exc.ctx.command_path if getattr(exc, "ctx", None) is not None else _command_path(args)
            _err(f"error: {where}: {message} (see {where} --help)")
        sys.exit(exc.exit_code)
    except typer.Abort:
        _err("interrupted")
        sys.exit(130)
    except FishexpError as exc:  # only with --debug (_guard turns them into lines otherwise)
        import traceback

        traceback.print_exc()
        sys.exit(exc.exit_code)
    sys.exit(code if isinstance(code, int) else 0)
