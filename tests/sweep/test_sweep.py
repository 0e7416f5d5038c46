"""Sweeps: cases validated up front, resumable after kill -9, same answers on a Dask cluster."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fishexp.cli import app
from fishexp.csvio import read_csv
from fishexp.errors import InputError
from fishexp.sweep import load_sweep
from tests.helpers import REPO

FISHEXP = [sys.executable, "-m", "fishexp"]
runner = CliRunner()

#: Results that do not depend on timing: identical wherever a case runs.
DETERMINISTIC = ("plan.ergodic_metric", "plan.objective", "track.rmse_position", "track.ergodic_metric")


def smoke_sweep(tmp_path: Path, grid: str | None = None, name: str = "sw") -> Path:
    path = tmp_path / f"{name}.yaml"
    grid = grid or "  plan.ergodic_weight: [10.0, 20.0]\n  track.Q: [0.9, 2.0]\n"
    path.write_text(f"name: {name}\nbase: {REPO / 'experiments' / 'smoke.yaml'}\ncommand: run\n"
                    f"grid:\n{grid}")
    return path


def test_cases_are_the_cartesian_product_with_stable_hashes(tmp_path: Path) -> None:
    sweep = load_sweep(smoke_sweep(tmp_path))
    assert len(sweep.cases) == 4
    assert len({c.key for c in sweep.cases}) == 4
    assert {tuple(c.overrides.values()) for c in sweep.cases} == {(10.0, 0.9), (10.0, 2.0), (20.0, 0.9),
                                                                  (20.0, 2.0)}
    assert [c.key for c in load_sweep(smoke_sweep(tmp_path)).cases] == [c.key for c in sweep.cases]


def test_example_sweeps_validate() -> None:
    for name in ("sweep-weights.yaml", "sweep-mismatch.yaml"):
        assert len(load_sweep(REPO / "experiments" / name).cases) > 1


def test_zip_and_repeats_spawn_distinct_seeds(tmp_path: Path) -> None:
    path = tmp_path / "z.yaml"
    path.write_text(f"base: {REPO / 'experiments' / 'smoke.yaml'}\nzip:\n  plan.ergodic_weight: [1, 2, 3]\n"
                    "  plan.control_weight: [0.1, 0.2, 0.3]\nrepeats: 2\n")
    sweep = load_sweep(path)
    assert len(sweep.cases) == 6
    assert len({c.overrides["seed"] for c in sweep.cases}) == 2


def test_an_invalid_grid_value_is_refused_before_anything_runs(tmp_path: Path) -> None:
    path = smoke_sweep(tmp_path, "  plan.ergodic_weight: [10.0, -1.0]\n")
    with pytest.raises(InputError) as info:
        load_sweep(path)
    (problem,) = info.value.problems
    assert problem.startswith(f"{path}:5: grid.plan.ergodic_weight: case 1")
    out = tmp_path / "out"
    result = runner.invoke(app, ["sweep", str(path), "--out", str(out)])
    assert result.exit_code == 2 and "case 1" in result.stderr
    assert not out.exists()


def test_a_boolean_is_no_repeat_count(tmp_path: Path) -> None:
    path = tmp_path / "r.yaml"
    path.write_text(f"base: {REPO / 'experiments' / 'smoke.yaml'}\nrepeats: true\n")
    with pytest.raises(InputError, match=r"repeats: Input should be a valid integer, got true"):
        load_sweep(path)


def test_unknown_key_in_grid_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"plan\.bogus: case 0"):
        load_sweep(smoke_sweep(tmp_path, "  plan.bogus: [1]\n"))


def test_a_grid_key_through_a_value_that_is_no_mapping_is_refused(tmp_path: Path) -> None:
    path = smoke_sweep(tmp_path, "  name.first: [1]\n")
    with pytest.raises(InputError) as info:
        load_sweep(path)
    (problem,) = info.value.problems
    assert problem.startswith(f"{path}:5: grid.name.first: case 0") and "name is not a mapping" in problem


def test_unequal_zip_lengths(tmp_path: Path) -> None:
    path = tmp_path / "z.yaml"
    path.write_text("base: smoke.yaml\nzip:\n  plan.dt: [0.1]\n  plan.horizon: [1, 2]\n")
    with pytest.raises(InputError, match="equal lengths"):
        load_sweep(path)


def _wait_for_ok_case(out: Path, timeout: float = 120.0) -> Path:
    t0 = time.time()
    while time.time() - t0 < timeout:
        for run_json in (out / "cases").glob("*/run.json"):
            try:
                if json.loads(run_json.read_text())["status"] == "ok":
                    return run_json.parent
            except (ValueError, OSError):
                pass
        time.sleep(0.2)
    raise TimeoutError("no case finished")


def test_kill_9_then_resume_completes_without_touching_finished_cases(tmp_path: Path) -> None:
    sweep = smoke_sweep(tmp_path)
    out = tmp_path / "out"
    proc = subprocess.Popen([*FISHEXP, "sweep", str(sweep), "--workers", "2", "--out", str(out), "-q"],
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        finished = _wait_for_ok_case(out)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in finished.rglob("*") if p.is_file()}
    # Nothing is marked ok that is not complete.
    for run_json in (out / "cases").glob("*/run.json"):
        if json.loads(run_json.read_text())["status"] == "ok":
            assert (run_json.parent / "track.csv").is_file() and (run_json.parent / "metrics.json").is_file()
    result = subprocess.run([*FISHEXP, "sweep", str(sweep), "--workers", "2", "--out", str(out), "-q"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    after = {p.name: p.stat().st_mtime_ns for p in finished.rglob("*") if p.is_file()}
    assert after == before
    summary = read_csv(out / "summary.csv")
    assert list(summary["status"]) == ["ok"] * 4
    assert "plan.ergodic_metric" in summary and "track.rmse_position" in summary


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask_cli(name: str) -> list[str]:
    exe = Path(sys.executable).with_name("dask")
    return [str(exe), name] if exe.exists() else [sys.executable, "-m", "distributed.cli.dask_" + name]


def test_same_metrics_on_a_dask_cluster_as_locally(tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed")
    sweep = smoke_sweep(tmp_path)
    local = tmp_path / "local"
    local_run = runner.invoke(app, ["sweep", str(sweep), "--workers", "1", "--out", str(local), "-q"])
    assert local_run.exit_code == 0

    port = _free_port()
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    scheduler = subprocess.Popen([*_dask_cli("scheduler"), "--host", "127.0.0.1", "--port", str(port),
                                  "--no-dashboard"], env=env, start_new_session=True,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = subprocess.Popen([*_dask_cli("worker"), f"tcp://127.0.0.1:{port}", "--nworkers", "2",
                               "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                               "--local-directory", str(tmp_path / "dask")], env=env, start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        from dask.distributed import Client

        with Client(f"tcp://127.0.0.1:{port}", timeout="60s") as client:
            client.wait_for_workers(2, timeout=60)
        remote = tmp_path / "remote"
        result = subprocess.run([*FISHEXP, "sweep", str(sweep), "--scheduler", f"tcp://127.0.0.1:{port}",
                                 "--out", str(remote), "-q"], capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
    finally:
        for proc in (worker, scheduler):
            os.killpg(proc.pid, signal.SIGTERM)
        for proc in (worker, scheduler):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
    a, b = read_csv(local / "summary.csv"), read_csv(remote / "summary.csv")
    assert list(a["case"]) == list(b["case"]) and list(b["status"]) == ["ok"] * 4
    for key in DETERMINISTIC:
        assert list(a[key]) == pytest.approx(list(b[key]), rel=1e-9), key


def test_scheduler_address_must_look_like_one(tmp_path: Path) -> None:
    result = runner.invoke(app, ["sweep", str(smoke_sweep(tmp_path)), "--scheduler", "localhost",
                                 "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "tcp://" in result.stderr


def test_an_unreachable_scheduler_is_bad_input_and_writes_nothing(tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed")
    with socket.socket() as sock:  # a free port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    out = tmp_path / "o"
    result = runner.invoke(app, ["sweep", str(smoke_sweep(tmp_path)), "--scheduler", f"tcp://127.0.0.1:{port}",
                                 "--out", str(out), "-q"])
    assert result.exit_code == 2 and "cannot connect" in result.stderr
    assert not out.exists()


def test_show_and_plot_a_sweep_and_a_run(tmp_path: Path) -> None:
    sweep = smoke_sweep(tmp_path, "  plan.ergodic_weight: [10.0, 20.0]\n")
    out = tmp_path / "out"
    assert runner.invoke(app, ["sweep", str(sweep), "--workers", "1", "--out", str(out), "-q"]).exit_code == 0
    shown = runner.invoke(app, ["show", str(out), "--sort", "plan.ergodic_metric"])
    assert shown.exit_code == 0 and "plan.ergodic_weight" in shown.output
    assert shown.output.count("┏") == 1  # one row per case (grep-able), --all or not aside
    every = runner.invoke(app, ["show", str(out), "--all"], env={"COLUMNS": "100"})
    assert every.exit_code == 0
    # Every column readable in 100 characters: a key-value table per case, names not folded.
    assert "track.rmse_position" in every.output and "plan.solve_time_s" in every.output
    assert every.output.count("┏") == 2  # (two cases: two tables)
    plotted = runner.invoke(app, ["plot", str(out)])
    assert plotted.exit_code == 0 and (out / "figures" / "plan.ergodic_metric.png").is_file()
    case = next((out / "cases").iterdir())
    (case / "figures" / "tracking.png").unlink()
    assert runner.invoke(app, ["plot", str(case)]).exit_code == 0
    assert (case / "figures" / "tracking.png").is_file()
    assert "track.rmse_position" in runner.invoke(app, ["show", str(case)]).output
    assert runner.invoke(app, ["show", str(tmp_path)]).exit_code == 2
    sorted_run = runner.invoke(app, ["show", str(case), "--sort", "plan.ergodic_metric"])  # (was ignored)
    assert sorted_run.exit_code == 2 and "is a run, not a sweep" in sorted_run.stderr


def test_summary_keeps_integers_and_writes_flags_as_0_or_1() -> None:
    from fishexp.sweep import flatten

    flat = flatten({"plan": {"iterations": 9, "converged": True, "objective": 0.5}, "seed": 3,
                    "explore": {"time_to_localize_s": None}})
    assert math.isnan(flat.pop("explore.time_to_localize_s"))  # null: the column stays, NaN
    assert flat == {"plan.iterations": 9, "plan.converged": 1, "plan.objective": 0.5, "seed": 3}
    assert isinstance(flat["plan.iterations"], int) and type(flat["plan.converged"]) is int


def test_validate_checks_a_sweep_file_and_a_spec_is_not_a_sweep(experiments: Path) -> None:
    from typer.testing import CliRunner

    from fishexp.cli import app

    runner = CliRunner()
    ok = runner.invoke(app, ["validate", str(experiments / "sweep-weights.yaml")])
    assert ok.exit_code == 0 and "sweep weights: 6 cases of fishexp run on paper.yaml" in ok.stdout
    wrong = runner.invoke(app, ["sweep", str(experiments / "smoke.yaml")])
    assert wrong.exit_code == 2
    (line,) = [x for x in wrong.stderr.splitlines() if x.strip()]
    assert "an experiment spec, not a sweep file" in line


@pytest.mark.parametrize(("grid", "problem"), [
    ("  plan.harmonics: [4, 4]\n", "5: grid.plan.harmonics: case 1 (plan.harmonics=4) is the same run as "
                                   "case 0 (plan.harmonics=4)"),
    ("  plan.dt: [0.1, 0.10]\n", "5: grid.plan.dt: case 1 (plan.dt=0.1) is the same run as case 0"),
    ("  plan.harmonics: [4]\nzip:\n  plan.harmonics: [5]\n",
     "7: zip.plan.harmonics: also a key of grid (vary a key in one of them)"),
    ("  plan.ergodic_weight: [10.0]\n  plan.harmonics: [4, 4.0]\n",  # (blamed the other key)
     "6: grid.plan.harmonics: case 1 (plan.ergodic_weight=10.0, plan.harmonics=4.0) is the same run"),
], ids=["repeated-value", "same-value", "grid-and-zip", "int-and-float"])
def test_a_sweep_whose_cases_collide_is_bad_input(tmp_path: Path, grid: str, problem: str) -> None:
    # Two cases of one run raced into one directory (the summary listed it twice); a key in both
    # grid and zip validated, then the sweep failed with "columns of unequal length", exit 1.
    sweep = smoke_sweep(tmp_path, grid)
    for args in (["validate", str(sweep)], ["sweep", str(sweep), "--out", str(tmp_path / "out"), "-q"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2
        (line,) = [x for x in result.stderr.splitlines() if x.strip()]
        assert line.startswith(f"error: {sweep}:{problem}"), line
    assert not (tmp_path / "out").exists()


def test_a_resume_after_the_base_spec_changed_is_refused(tmp_path: Path) -> None:
    # The cases' keys hash their resolved specs: all of them ran again beside the old ones.
    base = tmp_path / "base.yaml"
    base.write_text((REPO / "experiments" / "smoke.yaml").read_text())
    sweep = tmp_path / "sw.yaml"
    sweep.write_text("name: sw\nbase: base.yaml\ncommand: plan\ngrid:\n  plan.ergodic_weight: [10.0, 20.0]\n"
                     "  plan.max_iterations: [2]\n")
    out = tmp_path / "out"
    args = ["sweep", str(sweep), "--workers", "1", "--out", str(out), "-q"]
    assert runner.invoke(app, args).exit_code == 0
    cases = sorted(p.name for p in (out / "cases").iterdir())
    # A sweep directory of before this check (no digest) still resumes.
    marker = out / "sweep.yaml"
    marker.write_text("".join(x for x in marker.read_text().splitlines(True) if "cases_digest" not in x))
    assert runner.invoke(app, args).exit_code == 0
    base.write_text(base.read_text().replace("name: smoke", "name: smoke-edited"))
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert result.stderr.strip() == (f"error: {out}: holds this sweep's cases on another version of its "
                                     f"base spec ({base} changed since: no case would resume); choose "
                                     "another --out")
    assert sorted(p.name for p in (out / "cases").iterdir()) == cases


def test_a_finished_case_with_a_damaged_metrics_file_runs_again_on_resume(tmp_path: Path) -> None:
    sweep = smoke_sweep(tmp_path, "  plan.ergodic_weight: [10.0, 20.0]\n")
    sweep.write_text(sweep.read_text().replace("command: run", "command: plan"))
    out = tmp_path / "out"
    args = ["sweep", str(sweep), "--workers", "1", "--out", str(out), "-q"]
    assert runner.invoke(app, args).exit_code == 0
    damaged, kept = sorted((out / "cases").iterdir())
    (damaged / "metrics.json").write_text("[1, 2")
    untouched = (kept / "run.json").stat().st_mtime_ns
    assert runner.invoke(app, args).exit_code == 0
    assert json.loads((damaged / "metrics.json").read_text())["plan"]["ergodic_metric"] > 0
    assert (kept / "run.json").stat().st_mtime_ns == untouched
    summary = read_csv(out / "summary.csv")
    assert list(summary["status"]) == ["ok", "ok"] and not np.isnan(summary["plan.ergodic_metric"]).any()


def test_a_case_that_finished_as_the_interrupt_came_is_recorded_as_it_ended(tmp_path: Path) -> None:
    # Ctrl-C landing after the case wrote `ok` (while its handler block closed): the worker
    # answered "interrupted" and summary.csv said so against the case's own run.json.
    import json

    from fishexp.sweep.runner import _Book

    sweep = load_sweep(smoke_sweep(tmp_path))
    out = tmp_path / "out"
    case = sweep.cases[0]
    case_dir = out / "cases" / case.key
    case_dir.mkdir(parents=True)
    (case_dir / "run.json").write_text(json.dumps({"status": "ok", "error": None}))
    (case_dir / "metrics.json").write_text(json.dumps({"plan": {"objective": 0.5}}))
    book = _Book(sweep, out, None)
    book.record(case, {"status": "interrupted", "metrics": {}, "error": "interrupted (Ctrl-C)"})
    row = book.rows[case.key]
    assert row["status"] == "ok" and row["error"] is None and row["flat"]["plan.objective"] == 0.5
    other = sweep.cases[1]  # one truly interrupted stays so
    (out / "cases" / other.key).mkdir()
    (out / "cases" / other.key / "run.json").write_text(json.dumps({"status": "interrupted", "error": "x"}))
    book.record(other, {"status": "interrupted", "metrics": {}, "error": "interrupted (Ctrl-C)"})
    assert book.rows[other.key]["status"] == "interrupted"
