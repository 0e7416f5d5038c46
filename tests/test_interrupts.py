"""Ctrl-C (SIGINT) stops a command or a sweep with exit 130; the interrupted run says
``interrupted`` (never ``failed``), and a re-run of the sweep resumes it (SPEC §6b, §7)."""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from fishexp.csvio import read_csv
from tests.helpers import REPO
from tests.sweep.test_sweep import smoke_sweep

FISHEXP = [sys.executable, "-m", "fishexp"]


def _status(run_dir: Path) -> str | None:
    try:
        return json.loads((run_dir / "run.json").read_text())["status"]
    except (OSError, ValueError, KeyError):
        return None


def _wait(cond, timeout: float = 120.0) -> None:
    t0 = time.time()
    while not cond():
        if time.time() - t0 > timeout:
            raise TimeoutError("condition not reached")
        time.sleep(0.05)


def _as_from_a_terminal() -> None:
    """The child's SIGINT as a terminal's foreground job has it: a test run started in the
    background of a non-interactive shell (``make test &``) ignores SIGINT, the child would
    inherit that, and Python installs no handler for an ignored signal."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _ctrl_c(proc: subprocess.Popen, group: bool = True, sig: int = signal.SIGINT) -> tuple[int, str]:
    """What a terminal's Ctrl-C does: SIGINT to the whole process group (``group=False``: to the
    main process only, as ``kill -INT PID``; ``sig=SIGTERM``: as ``kill PID``)."""
    if group:
        os.killpg(proc.pid, sig)
    else:
        os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_in_a_run_exits_130_and_marks_it_interrupted(tmp_path: Path, sig: int) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [*FISHEXP, "run", str(REPO / "experiments" / "smoke.yaml"), "--set", "track.duration=20",
         "--out", str(out), "-q"], start_new_session=True, preexec_fn=_as_from_a_terminal,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # Wait until the closed loop runs (the plan is written): the signal lands in a solver.
    _wait(lambda: (out / "plan.csv").is_file() and _status(out) == "running")
    time.sleep(0.5)
    code, err = _ctrl_c(proc, group=sig == signal.SIGINT, sig=sig)
    assert code == 130, err
    assert "Traceback" not in err and err.strip().endswith("interrupted")
    info = json.loads((out / "run.json").read_text())
    # The record says what stopped it: a scheduler's `kill PID` is not a Ctrl-C.
    said = "interrupted (SIGTERM)" if sig == signal.SIGTERM else "interrupted (Ctrl-C)"
    assert info["status"] == "interrupted" and info["error"] == said
    assert not (out / "track.csv").exists()


def _as_a_background_job() -> None:
    """SIGINT ignored, as a job started with ``&`` from a script has it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize(("workers", "group", "start", "sig"), [
    (1, True, _as_from_a_terminal, signal.SIGINT),
    (2, True, _as_from_a_terminal, signal.SIGINT),
    (2, False, _as_from_a_terminal, signal.SIGINT),
    (2, True, _as_a_background_job, signal.SIGINT),
    (2, False, _as_a_background_job, signal.SIGTERM),  # `kill PID`: the workers stop too
], ids=["1-group", "2-group", "2-main", "2-group-background", "2-main-sigterm"])
def test_ctrl_c_in_a_sweep_marks_the_running_case_interrupted_and_a_rerun_resumes(
        tmp_path: Path, workers: int, group: bool, start: Any, sig: int) -> None:
    # Four small cases (a few planner iterations, one second of closed loop).
    sweep = smoke_sweep(tmp_path, "  plan.ergodic_weight: [10.0, 20.0]\n  track.Q: [0.9, 2.0]\n"
                                  "  plan.max_iterations: [4]\n  track.duration: [1.0]\n")
    for attempt in range(3):
        out = tmp_path / f"out{attempt}"
        cmd = [*FISHEXP, "sweep", str(sweep), "--workers", str(workers), "--out", str(out), "-q"]
        proc = subprocess.Popen(cmd, start_new_session=True, preexec_fn=start,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

        def one_ok_and_one_running(out: Path = out) -> bool:
            states = [_status(d) for d in (out / "cases").glob("*")] if (out / "cases").is_dir() else []
            return "ok" in states and "running" in states

        _wait(one_ok_and_one_running)
        code, err = _ctrl_c(proc, group, sig)
        assert code == 130, err
        _wait(functools.partial(_group_gone, proc.pid), timeout=30)  # no worker left behind (its own group)
        assert "Traceback" not in err
        assert f"--out {out} resumes it" in err  # where the finished cases are, how to go on
        states = {d.name: _status(d) for d in (out / "cases").glob("*")}
        assert "failed" not in states.values()
        if "interrupted" in states.values():
            break
        # The case seen running finished as the signal came (it is ok, the next one had no
        # run.json yet: seen under load in a full test run): nothing was interrupted; again.
        assert all(v in ("ok", None) for v in states.values()), states
    assert "interrupted" in states.values()
    summary = read_csv(out / "summary.csv")
    assert "interrupted" in set(summary["status"]) and "failed" not in set(summary["status"])
    # The summary says what each case's own run.json says (queued cases: pending, no directory;
    # a case stopped while its directory was being created may have no run.json yet).
    said = dict(zip(summary["case"], summary["status"], strict=True))
    assert all(said[k] == v for k, v in states.items() if v is not None), (said, states)
    assert all(s == "pending" for k, s in said.items() if k not in states), (said, states)
    # Why, as the sweep itself was stopped (`kill PID` reaches the workers as their parent's
    # SIGINT: they said Ctrl-C).
    why = "interrupted (SIGTERM)" if sig == signal.SIGTERM else "interrupted (Ctrl-C)"
    errors = [json.loads((out / "cases" / k / "run.json").read_text())["error"]
              for k, v in states.items() if v == "interrupted"]
    assert errors and all(e.startswith(why) for e in errors), errors
    finished = [k for k, s in states.items() if s == "ok"]
    before = {k: (out / "cases" / k / "run.json").stat().st_mtime_ns for k in finished}
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert list(read_csv(out / "summary.csv")["status"]) == ["ok"] * 4
    assert {k: (out / "cases" / k / "run.json").stat().st_mtime_ns for k in finished} == before


def test_sigterm_to_a_pooled_sweep_s_whole_group_stops_it_and_a_rerun_resumes(tmp_path: Path) -> None:
    # (systemd, a batch scheduler: `kill -- -PGID`) The workers die at once with their pool (an
    # interrupt handler of their own kept them alive, orphaned, and the summary said failed).
    sweep = smoke_sweep(tmp_path, "  plan.ergodic_weight: [10.0, 20.0]\n  track.Q: [0.9, 2.0]\n"
                                  "  plan.max_iterations: [4]\n  track.duration: [1.0]\n")
    out = tmp_path / "out"
    cmd = [*FISHEXP, "sweep", str(sweep), "--workers", "2", "--out", str(out), "-q"]
    proc = subprocess.Popen(cmd, start_new_session=True, preexec_fn=_as_from_a_terminal,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait(lambda: (out / "cases").is_dir() and "running" in [_status(d) for d in (out / "cases").glob("*")])
    t0 = time.time()
    code, err = _ctrl_c(proc, group=True, sig=signal.SIGTERM)
    assert code == 130 and "Traceback" not in err, err
    _wait(lambda: _group_gone(proc.pid), timeout=30)
    assert time.time() - t0 < 20  # (31 s with the workers handling it)
    summary = read_csv(out / "summary.csv")
    assert "failed" not in set(summary["status"]), summary["status"]
    # The killed workers' cases say so, in their run.json and the summary alike (they said
    # `running` for good, and the summary `pending`).
    states = {d.name: _status(d) for d in (out / "cases").glob("*")}
    assert "running" not in states.values() and "interrupted" in states.values(), states
    said = dict(zip(summary["case"], summary["status"], strict=True))
    assert all(said[k] == v for k, v in states.items() if v is not None), (said, states)
    stopped = [json.loads((out / "cases" / k / "run.json").read_text()) for k, v in states.items()
               if v == "interrupted"]
    assert all(info["error"].startswith("interrupted (SIGTERM)") for info in stopped), stopped
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert list(read_csv(out / "summary.csv")["status"]) == ["ok"] * 4
