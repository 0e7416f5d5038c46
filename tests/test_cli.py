"""The command line, through Typer's CliRunner: exit codes, one-line errors, run directories."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fishexp.cli import app, main

runner = CliRunner()

BAD_SPECS = {
    "cov": "pdf:\n  kind: gaussian\n  cov: [[0.1, 0.2], [0.2, 0.1]]\n",
    "bounds": "constraints:\n  alpha0_deg: [10, -10]\n",
    "dt": "plan:\n  dt: 0.3\n",
    "dt_big": "plan:\n  horizon: 1\n  dt: 2\n",
    "tc": "track:\n  control_horizon: 20\n",
    "grid": "pdf: {kind: grid, file: nope.npy}\n",
    "weight": "pdf: {kind: mixture, components: [{weight: 0, mean: [1, 1], cov: [[1, 0], [0, 1]]}]}\n",
    "side": "domain: {size: [-1, 2]}\n",
    "unknown": "plan: {bogus: 1}\n",
    "workers": "plan:\n  workers: 0\n",
    "duration": "track:\n  duration: 0.002\n",  # below one plant step (was an IndexError, exit 1)
    "syntax": "plan: [1\n",
    "empty": "",
    "tag": "a: !!python/object/apply:os.system [ls]\n",
}

SPEC_COMMANDS = [["validate"], ["simulate"], ["plan"], ["track"], ["run"]]


def test_help_reads_well() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for command in ("validate", "schema", "simulate", "plan", "track", "run", "sweep", "show", "plot"):
        assert command in result.output


@pytest.mark.parametrize("kind", sorted(BAD_SPECS))
@pytest.mark.parametrize("command", SPEC_COMMANDS, ids=lambda c: c[0])
def test_bad_spec_exits_2_with_one_line_and_no_run_dir(tmp_path: Path, kind: str, command: list[str]) -> None:
    spec = tmp_path / "bad.yaml"
    spec.write_text(BAD_SPECS[kind])
    out = tmp_path / "out"
    result = runner.invoke(app, [*command, str(spec), "--out", str(out)])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {spec}")
    assert "Traceback" not in result.output
    assert not out.exists()


@pytest.mark.parametrize("command", SPEC_COMMANDS, ids=lambda c: c[0])
def test_missing_spec_file(tmp_path: Path, command: list[str]) -> None:
    result = runner.invoke(app, [*command, str(tmp_path / "nope.yaml")])
    assert result.exit_code == 2
    assert "no such file" in result.stderr


USAGE_ERRORS = [["explore", "x.yaml", "--bogus"], ["explore"], ["validate", "x.yaml", "--set"],
                ["nosuchcommand"]]


@pytest.mark.parametrize("args", USAGE_ERRORS, ids=["option", "argument", "value", "command"])
def test_a_usage_error_is_one_line_and_exit_2(args: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(args)
    assert stop.value.code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("error: fishexp") and lines[0].endswith("--help)")
    command = args[0] if args[0] in ("explore", "validate") else None
    assert (f"(see fishexp {command} --help)" if command else "(see fishexp --help)") in lines[0]


def test_debug_shows_the_traceback(experiments: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = str(experiments / "paper.yaml")
    with pytest.raises(SystemExit) as stop:  # the traceback, then the error's own exit code
        main(["--debug", "validate", spec, "--set", "plan.harmonics=true"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "InputError: --set: plan.harmonics" in err
    proc = subprocess.run([sys.executable, "-m", "fishexp", "--debug", "validate", spec, "--set",
                           "plan.harmonics=true"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" in proc.stderr and "plan.harmonics" in proc.stderr
    with pytest.raises(SystemExit) as stop:  # without --debug: one line, exit 2
        main(["validate", spec, "--set", "plan.harmonics=true"])
    assert stop.value.code == 2


def test_a_field_section_changes_nothing_for_the_other_commands(experiments: Path, tmp_path: Path) -> None:
    # physical.yaml plus a field section: run with direct (which explore refuses) still runs,
    # for the plan's horizon; validate checks it for explore too, at the key.
    sets = ["--set", "field.kind=random", "--set", "plan.method=direct", "--set", "plan.horizon=4",
            "--set", "track.duration=2", "--set", "plan.max_iterations=3"]
    spec = str(experiments / "physical.yaml")
    out = tmp_path / "r"
    assert runner.invoke(app, ["run", spec, *sets, "--out", str(out), "-q"]).exit_code == 0
    assert float(read_csv_column(out / "track.csv", "t")[-1]) == pytest.approx(2.0)
    checked = runner.invoke(app, ["validate", spec, *sets])
    assert checked.exit_code == 2
    assert "--set: plan.method: the exploration re-plans with pto" in checked.stderr
    explored = runner.invoke(app, ["explore", spec, *sets, "--out", str(tmp_path / "e")])
    assert explored.exit_code == 2 and "plan.method" in explored.stderr and not (tmp_path / "e").exists()


def read_csv_column(path: Path, name: str) -> list[str]:
    from fishexp.csvio import read_csv

    return list(read_csv(path)[name])


def test_fishexp_alone_prints_its_help_with_or_without_rich() -> None:
    import os

    for env in ({}, {"TYPER_USE_RICH": "0"}):
        proc = subprocess.run([sys.executable, "-m", "fishexp"], capture_output=True, text=True, timeout=60,
                              env={**os.environ, **env})
        assert proc.returncode == 2 and "Usage: fishexp" in proc.stdout + proc.stderr
        assert "error:" not in proc.stderr, (env, proc.stderr)


@pytest.mark.parametrize(("text", "problem"), [
    ("name: s\ncommand: run\ngrid: {plan.dt: [0.1]}\n", "1: base: Field required"),  # no base
    ("name: s\nbase: smoke.yaml\nplan: {dt: 0.1}\ngrid: {seed: [0]}\n", "3: plan: unknown key"),  # stray
], ids=["no-base", "stray-section"])
def test_validate_reads_a_broken_sweep_file_as_a_sweep(tmp_path: Path, text: str, problem: str) -> None:
    sweep = tmp_path / "s.yaml"
    sweep.write_text(text)
    result = runner.invoke(app, ["validate", str(sweep)])
    assert result.exit_code == 2 and result.stderr.strip() == f"error: {sweep}:{problem}"


def test_validate_and_explore_report_every_problem_of_an_exploration_at_once(experiments: Path) -> None:
    sets = ["--set", "plan.method=direct", "--set", "plan.initial_state.X=9"]
    for command in ("validate", "explore"):
        result = runner.invoke(app, [command, str(experiments / "explore.yaml"), *sets])
        keys = [line.split(": ")[2] for line in result.stderr.splitlines() if line.strip()]
        assert result.exit_code == 2 and keys == ["plan.initial_state.X", "plan.method"], result.stderr
    bare = runner.invoke(app, ["explore", str(experiments / "physical.yaml"), "--set", "plan.method=direct"])
    assert "field: fishexp explore needs a field section" in bare.stderr  # the first thing to say


def test_validate_takes_field_null_as_no_field_section(experiments: Path, tmp_path: Path) -> None:
    # Every run's config.yaml says `field: null`; validate refused them all as explorations.
    spec = tmp_path / "config.yaml"
    spec.write_text((experiments / "smoke.yaml").read_text() + "\nfield: null\n")
    assert runner.invoke(app, ["validate", str(spec)]).exit_code == 0
    for sets in (["--set", "field=null"], ["--set", "field=NULL"], ["--set", "field=~"], []):
        result = runner.invoke(app, ["validate", str(experiments / "explore.yaml"), *sets])
        assert result.exit_code == 0, result.stderr


def test_a_set_value_nested_too_deeply_is_one_line(experiments: Path) -> None:
    deep = "[" * 600 + "]" * 600  # (a RecursionError, exit 1)
    result = runner.invoke(app, ["validate", str(experiments / "paper.yaml"), "--set", f"plan.x={deep}"])
    assert result.exit_code == 2
    assert result.stderr.strip() == "error: --set plan.x: VALUE is nested too deeply"


def test_validate_ok(experiments: Path) -> None:
    result = runner.invoke(app, ["validate", str(experiments / "paper.yaml")])
    assert result.exit_code == 0 and "ok" in result.output


def test_schema_prints_json() -> None:
    result = runner.invoke(app, ["schema"])
    assert result.exit_code == 0
    assert "properties" in json.loads(result.output)


def test_simulate_writes_a_run_directory(experiments: Path, tmp_path: Path) -> None:
    out = tmp_path / "sim"
    result = runner.invoke(app, ["simulate", str(experiments / "physical.yaml"), "--alpha0-deg", "20",
                                 "--alpha-a-deg", "30", "--duration", "60", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert json.loads((out / "run.json").read_text())["status"] == "ok"
    header = (out / "simulation.csv").read_text().splitlines()[0]
    assert header == "t,X,Y,psi,vx,vy,omega,alpha0,alpha_a,u1,u2"
    assert (out / "figures" / "simulation.png").stat().st_size > 0
    assert (out / "config.yaml").exists()
    # Re-using the directory is refused and leaves it untouched.
    again = runner.invoke(app, ["simulate", str(experiments / "physical.yaml"), "--out", str(out)])
    assert again.exit_code == 2 and "already exists" in again.stderr


def test_simulate_refuses_a_step_that_does_not_divide_the_duration(experiments: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["simulate", str(experiments / "physical.yaml"), "--dt", "0.3",
                                 "--duration", "1", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "not a multiple of dt" in result.stderr
    assert not (tmp_path / "o").exists()


def test_a_closed_pipe_does_not_fail_the_run(experiments: Path, tmp_path: Path) -> None:
    # `fishexp plan ... | head -1`: the reader leaves after one line; the run still completes.
    out = tmp_path / "p"
    proc = subprocess.Popen([sys.executable, "-m", "fishexp", "plan", str(experiments / "smoke.yaml"),
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()
    proc.stdout.close()
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 0, stderr
    assert "Error" not in stderr
    assert json.loads((out / "run.json").read_text())["status"] == "ok"
    assert (out / "plan.csv").is_file()
    # The same for the commands that print rich tables or long text (rich exits 1 on its own).
    for args in (["show", str(out)], ["schema"]):
        proc = subprocess.Popen([sys.executable, "-m", "fishexp", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE)
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.close()
        assert proc.wait(timeout=120) == 0, (args, proc.stderr.read().decode())


def test_simulate_rejects_inputs_outside_the_box(experiments: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["simulate", str(experiments / "physical.yaml"), "--alpha-a-deg", "45",
                                 "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "alpha_a" in result.stderr
    assert not (tmp_path / "o").exists()


def test_a_planning_failure_exits_1_and_marks_the_run_failed(experiments: Path, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    import fishexp.planning as planning

    def fail(*args: object, **kwargs: object) -> None:
        raise planning.PlanningError("line search cannot decrease J")

    monkeypatch.setattr(planning, "solve", fail)
    out = tmp_path / "run"
    result = runner.invoke(app, ["plan", str(experiments / "smoke.yaml"), "--out", str(out), "-q"])
    assert result.exit_code == 1
    assert "planning failed: line search cannot decrease J" in result.stderr
    assert "Traceback" not in result.output
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "failed" and "line search" in info["error"]


def test_a_tracking_failure_exits_1_and_keeps_the_plan(experiments: Path, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    import fishexp.tracking as tracking

    def fail(*args: object, **kwargs: object) -> None:
        raise tracking.TrackingError("NMPC solver failed 6 times in a row")

    monkeypatch.setattr(tracking, "simulate_closed_loop", fail)
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(experiments / "smoke.yaml"), "--out", str(out), "-q"])
    assert result.exit_code == 1 and "tracking failed" in result.stderr
    assert json.loads((out / "run.json").read_text())["status"] == "failed"
    assert (out / "plan.csv").is_file() and not (out / "track.csv").exists()


def test_track_refuses_a_failed_or_missing_plan(experiments: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["track", str(experiments / "smoke.yaml"), "--plan", str(tmp_path / "nope")])
    assert result.exit_code == 2 and "no such file" in result.stderr


def test_track_takes_a_plan_made_with_the_same_planning_settings(experiments: Path, tmp_path: Path) -> None:
    smoke = str(experiments / "smoke.yaml")
    plan = tmp_path / "plan"
    assert runner.invoke(app, ["plan", smoke, "--out", str(plan), "-q"]).exit_code == 0
    # Another tracker (and worker count) on the same plan: fine, and the run repeats from its config.
    ok = tmp_path / "ok"
    # (du1 bounds u's rate, which this alpha-input planner never reads.)
    result = runner.invoke(app, ["track", smoke, "--plan", str(plan), "--set", "track.horizon=0.3",
                                 "--set", "plan.workers=1", "--set", "constraints.du1=[-2, 2]",
                                 "--out", str(ok), "-q"])
    assert result.exit_code == 0, result.output
    assert (ok / "plan.csv").read_text() == (plan / "plan.csv").read_text()
    # The plan's metrics and iterations come along: the tracking run stands on its own.
    assert (ok / "plan_iterations.csv").read_text() == (plan / "plan_iterations.csv").read_text()
    tracked = json.loads((ok / "metrics.json").read_text())
    assert tracked["plan"] == json.loads((plan / "metrics.json").read_text())["plan"] and "track" in tracked
    # Another plan section: its config.yaml would not repeat the run.
    bad = tmp_path / "bad"
    result = runner.invoke(app, ["track", smoke, "--plan", str(plan), "--set", "plan.harmonics=6",
                                 "--out", str(bad)])
    assert result.exit_code == 2 and "plan.harmonics (8 there, 6 here)" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not bad.exists()
    # A plan whose config.yaml cannot be read any more: tracked, with a warning that says so.
    (plan / "config.yaml").unlink()
    result = runner.invoke(app, ["track", smoke, "--plan", str(plan), "--out", str(tmp_path / "w")])
    assert result.exit_code == 0 and "warning: --plan" in result.output and "cannot check" in result.output


def test_shell_completion_completes_commands_and_leaves_paths_to_the_shell() -> None:
    import os
    import subprocess
    import sys

    exe = Path(sys.executable).with_name("fishexp")  # the console script: completion keys on its name
    if not exe.exists():
        pytest.skip("the fishexp console script is not installed next to this interpreter")

    def complete(words: str, cword: int) -> list[str]:
        env = {**os.environ, "COMP_WORDS": words, "COMP_CWORD": str(cword),
               "_FISHEXP_COMPLETE": "complete_bash"}
        return subprocess.run([str(exe)], env=env, capture_output=True, text=True).stdout.split()

    assert complete("fishexp ru", 1) == ["run"]
    assert "--set" in complete("fishexp run --s", 2)
    # A spec or run directory argument: no candidates of fishexp's own, so bash's
    # `complete -o default` completes file names.
    assert complete("fishexp run exp", 2) == []


def test_version_is_printed_and_matches_the_package() -> None:
    import fishexp

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout.strip() == f"fishexp {fishexp.__version__}"
    assert fishexp.__version__[0].isdigit()


@pytest.mark.parametrize("command", ["run", "plan", "validate"])
def test_a_sweep_file_given_as_a_spec_says_to_use_fishexp_sweep(command: str, experiments: Path) -> None:
    path = str(experiments / "sweep-weights.yaml")
    result = runner.invoke(app, [command, path, "--set", "plan.max_iterations=1"])
    assert result.exit_code == 2
    if command == "validate":  # validate checks sweep files, but not with --set
        assert "is a sweep file" in result.stderr
    else:
        assert result.stderr.strip() == (f"error: {path}: a sweep file, not an experiment spec: run it with "
                                         f"fishexp sweep {path}")


def test_show_says_when_an_ok_run_has_lost_its_metrics(experiments: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    plan = runner.invoke(app, ["plan", str(experiments / "smoke.yaml"), "--out", str(out), "-q",
                               "--set", "plan.max_iterations=2"])
    assert plan.exit_code == 0, plan.output
    assert "plan.ergodic_metric" in runner.invoke(app, ["show", str(out)]).stdout
    (out / "metrics.json").unlink()
    shown = runner.invoke(app, ["show", str(out)])
    assert shown.exit_code == 0 and f"no metrics: {out / 'metrics.json'} is missing" in shown.stdout


def test_plot_refuses_a_run_that_lost_its_data_and_a_directory_it_cannot_write(
        experiments: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run"
    plan = runner.invoke(app, ["plan", str(experiments / "smoke.yaml"), "--out", str(out), "-q",
                               "--set", "plan.max_iterations=2"])
    assert plan.exit_code == 0, plan.output
    drawn = (out / "figures" / "plan.png").stat().st_mtime_ns
    (out / "plan.csv").rename(out / "kept.csv")  # (plot drew the rest: exit 0, stale figures)
    result = runner.invoke(app, ["plot", str(out)])
    assert result.exit_code == 2
    said = (f"error: {out / 'plan.csv'}: missing (a finished fishexp plan holds it): its figures "
            "cannot be drawn")
    assert result.stderr.strip() == said
    assert (out / "figures" / "plan.png").stat().st_mtime_ns == drawn
    (out / "kept.csv").rename(out / "plan.csv")
    import fishexp.report

    def read_only(run_dir: Path, animation: bool | None = None) -> list[Path]:
        raise OSError(30, "Read-only file system", str(run_dir / "figures" / "plan.png"))

    monkeypatch.setattr(fishexp.report, "draw", read_only)
    result = runner.invoke(app, ["plot", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stderr.strip() == f"error: {out / 'figures' / 'plan.png'}: cannot write the figures: " \
        "Read-only file system"


def test_show_says_when_a_running_run_has_lost_its_process(tmp_path: Path) -> None:
    import socket

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # a process number no longer in use (a run killed with kill -9)
    run = tmp_path / "run"
    run.mkdir()
    info = {"status": "running", "command": "run", "start_time": "2026-12-20T08:00:00+00:00",
            "wall_time_s": None, "host": socket.gethostname(), "pid": gone.pid, "error": None}
    (run / "run.json").write_text(json.dumps(info))
    shown = runner.invoke(app, ["show", str(run)])
    assert shown.exit_code == 0
    assert f"running (run, started 2026-12-20T08:00:00+00:00; its process {gone.pid} is gone" in shown.stdout
    (run / "run.json").write_text(json.dumps({**info, "pid": os.getpid()}))  # still running
    assert "is gone" not in runner.invoke(app, ["show", str(run)]).stdout


def test_a_duration_too_long_to_hold_is_bad_input(experiments: Path, tmp_path: Path) -> None:
    spec = str(experiments / "physical.yaml")
    result = runner.invoke(app, ["simulate", spec, "--duration", "1e9", "--out", str(tmp_path / "s")])
    assert result.exit_code == 2
    assert "--duration 1e+09 / --dt 0.05: 2e+10 steps, at most 2e+06" in result.stderr
    result = runner.invoke(app, ["validate", spec, "--set", "track.duration=1e6"])
    assert result.exit_code == 2 and "track.duration: 1e+06 s is 2e+07 plant steps" in result.stderr
    assert not (tmp_path / "s").exists()


def test_plan_reports_the_global_search_as_it_goes(experiments: Path, tmp_path: Path) -> None:
    # A long plan searches before its polish prints an iteration (~10 s on mixture.yaml): each
    # stage, the finalists' coarse polish and their polish get a line, before the winner's
    # iterations; --quiet: none.
    args = ["plan", str(experiments / "physical.yaml"), "--set", "plan.horizon=100",
            "--set", "plan.harmonics=8", "--set", "plan.max_iterations=60"]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "a")])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    stages = [i for i, line in enumerate(lines) if line.lstrip().startswith("search stage ")]
    first = json.loads((tmp_path / "a" / "metrics.json").read_text())["plan"]["stages"][0]
    assert len(stages) == 6 and f"1/3: {first['candidates']} candidates at K = 4" in lines[stages[0]]
    assert "best J" in lines[stages[1]] and "best J" in lines[stages[-1]]
    coarse = next(i for i, line in enumerate(lines) if "coarse polish of 4 finalist(s) at K = 8, rates "
                  "held 2 samples" in line)
    finalists = json.loads((tmp_path / "a" / "metrics.json").read_text())["plan"]["search_finalists"]
    assert "coarse polish done in" in lines[coarse + 1] and "best J" in lines[coarse + 1]
    assert lines[coarse + 1].endswith(f"; {', '.join(finalists)} went on")  # the halving's two
    polish = next(i for i, line in enumerate(lines) if "polishing 2 finalists at K = 8" in line)
    kept = next(i for i, line in enumerate(lines) if "finalists polished in" in line)
    first_iteration = next(i for i, line in enumerate(lines) if "plan iter" in line)
    assert stages[-1] < coarse < polish < kept < first_iteration
    quiet = runner.invoke(app, [*args, "--quiet", "--out", str(tmp_path / "b")])
    assert quiet.exit_code == 0 and "search stage" not in quiet.output
