"""Run directories: atomic files, never overwritten, failed runs say so."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fishexp.csvio import csv_text, read_csv
from fishexp.errors import InputError
from fishexp.rundir import RunDirectory, mark_stopped, read_run_status


def test_run_json_goes_running_then_ok(tmp_path: Path) -> None:
    run = RunDirectory.create("x", tmp_path / "r")
    with run.running("plan", ["fishexp", "plan"], seed=3):
        assert read_run_status(run.path) == "running"
    info = json.loads((run.path / "run.json").read_text())
    assert info["status"] == "ok" and info["seed"] == 3 and info["error"] is None
    assert info["versions"]["numpy"] == np.__version__
    assert info["wall_time_s"] >= 0


def test_an_escaping_exception_marks_the_run_failed(tmp_path: Path) -> None:
    run = RunDirectory.create("x", tmp_path / "r")
    with pytest.raises(RuntimeError), run.running("plan", [], seed=0):
        raise RuntimeError("line search failed")
    info = json.loads((run.path / "run.json").read_text())
    assert info["status"] == "failed" and "line search failed" in info["error"]


def test_existing_directory_is_never_overwritten(tmp_path: Path) -> None:
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "keep.txt").write_text("old")
    with pytest.raises(InputError, match="already exists"):
        RunDirectory.create("x", tmp_path / "r")
    assert (tmp_path / "r" / "keep.txt").read_text() == "old"


def test_default_names_are_stamped_and_unique(tmp_path: Path) -> None:
    a = RunDirectory.create("demo", root=tmp_path)
    b = RunDirectory.create("demo", root=tmp_path)
    assert a.path != b.path and a.path.name.endswith("demo") and a.path.name[:8].isdigit()


def test_writes_leave_no_temporary_files(tmp_path: Path) -> None:
    run = RunDirectory.create("x", tmp_path / "r")
    run.write_json("metrics.json", {"a": float("nan"), "b": np.float64(2.0)})
    run.update_metrics("track", {"rmse": 0.1})
    assert sorted(p.name for p in run.path.iterdir()) == ["metrics.json"]
    assert json.loads(run.file("metrics.json").read_text()) == {"a": None, "b": 2.0, "track": {"rmse": 0.1}}


def test_csv_round_trips_floats_exactly(tmp_path: Path) -> None:
    x = np.random.default_rng(0).normal(size=7)
    path = tmp_path / "a.csv"
    path.write_text(csv_text({"t": np.arange(7.0), "x": x, "status": ["ok"] * 7}))
    cols = read_csv(path)
    np.testing.assert_array_equal(cols["x"], x)
    assert list(cols["status"]) == ["ok"] * 7


def test_text_with_commas_quotes_and_newlines_round_trips(tmp_path: Path) -> None:
    status = ['exception: a, b', 'say "hi"', "two\nlines", "Solve_Succeeded"]
    path = tmp_path / "s.csv"
    path.write_text(csv_text({"step": [0, 1, 2, 3], "status": status, "cost": [1.5, np.nan, np.inf, -0.0]}))
    cols = read_csv(path)
    assert list(cols["status"]) == status
    np.testing.assert_array_equal(cols["step"], [0, 1, 2, 3])
    assert np.isnan(cols["cost"][1]) and cols["cost"][2] == np.inf


def test_an_interrupted_block_says_interrupted_not_failed(tmp_path: Path) -> None:
    run = RunDirectory.create("x", tmp_path / "r")
    with pytest.raises(KeyboardInterrupt), run.running("run", [], seed=0):
        raise KeyboardInterrupt
    assert read_run_status(run.path) == "interrupted"


def test_ctrl_c_while_the_report_of_a_finished_run_is_written_says_interrupted(tmp_path: Path) -> None:
    # The report is written just before "ok"; a Ctrl-C there left a sweep case "running".
    run = RunDirectory.create("x", tmp_path / "r")

    def report(info: dict) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt), run.running("run", [], seed=0, before_finish=report):
        pass
    assert read_run_status(run.path) == "interrupted"


def _started(tmp_path: Path, name: str, pid: int | None = None) -> Path:
    run = RunDirectory.create(name, out=tmp_path / name)
    run.start("plan", ["fishexp", "plan"], seed=0)
    if pid is not None:  # the run.json of a process that has gone since
        info = json.loads(run.file("run.json").read_text())
        run.write_json("run.json", {**info, "pid": pid})
    return run.path


def test_a_run_whose_process_is_gone_is_marked_stopped_and_a_live_one_is_not(tmp_path: Path) -> None:
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead = _started(tmp_path, "dead", int(gone.stdout))
    alive = _started(tmp_path, "alive")  # this process
    assert mark_stopped(dead, "interrupted (SIGTERM): its worker was stopped with the sweep")
    info = json.loads((dead / "run.json").read_text())
    assert info["status"] == "interrupted" and info["error"].startswith("interrupted (SIGTERM)")
    assert info["end_time"] is not None
    assert not mark_stopped(alive, "x", wait_s=0.05) and read_run_status(alive) == "running"


def test_mark_stopped_never_touches_a_finished_run(tmp_path: Path) -> None:
    run = RunDirectory.create("done", out=tmp_path / "done")
    with run.running("plan", ["fishexp"], seed=0):
        pass
    before = (run.path / "run.json").read_bytes()
    assert not mark_stopped(run.path, "x") and (run.path / "run.json").read_bytes() == before
    assert not mark_stopped(tmp_path / "nowhere", "x")
