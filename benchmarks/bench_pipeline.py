"""Whole-pipeline benchmark (issue goal 4): ``fishexp run experiments/paper.yaml``.

Two measurements side by side:

* **subprocess**: the real command, ``fishexp run SPEC --out DIR --quiet``, timed from outside
  (process start to exit), with its ``run.json`` wall time and ``metrics.json`` plan/track solve
  times; start-up is measured separately as ``python -c "import fishexp.cli"`` and
  ``fishexp --help``.
* **phases**: the same steps as ``fishexp.pipeline.full_run`` called one by one (imports,
  ``plan_result`` + its files, ``track_result`` + its files, ``report.draw``) with a stopwatch
  around each, in a fresh process per repetition (cold, as the CLI is), so that start-up, plan,
  track and figures are split exactly. CSV writing is inside plan and track.

The closed loop's real-time factor is simulated seconds / wall seconds of the track phase.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_T_MODULE = time.perf_counter()  # child mode: imports (numpy via common, fishexp) timed from here

from common import EXPERIMENTS, ROOT, median, stats  # noqa: E402

SPEC = EXPERIMENTS / "paper.yaml"


def _bin(name: str) -> str:
    cand = Path(sys.executable).parent / name
    return str(cand) if cand.exists() else name


def _time_cmd(argv: list[str], reps: int) -> dict[str, Any]:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True, cwd=ROOT)
        times.append(time.perf_counter() - t0)
    return {"median_s": median(times), "all_s": times}


def startup(reps: int) -> dict[str, Any]:
    py = sys.executable
    return {
        "python_bare": _time_cmd([py, "-c", "pass"], reps),
        "import_fishexp_cli": _time_cmd([py, "-c", "import fishexp.cli"], reps),
        "fishexp_help": _time_cmd([_bin("fishexp"), "--help"], reps),
    }


def subprocess_runs(reps: int, work: Path, log: Any = print) -> dict[str, Any]:
    runs = []
    for i in range(reps):
        out = work / f"sub-{i}"
        t0 = time.perf_counter()
        proc = subprocess.run([_bin("fishexp"), "run", str(SPEC), "--out", str(out), "--quiet"],
                              capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        rec: dict[str, Any] = {"wall_s": wall, "returncode": proc.returncode}
        if proc.returncode != 0:
            rec["stderr"] = proc.stderr[-2000:]
        try:
            info = json.loads((out / "run.json").read_text())
            met = json.loads((out / "metrics.json").read_text())
            rec["run_json_wall_s"] = info.get("wall_time_s")
            rec["status"] = info.get("status")
            rec["plan_solve_s"] = met.get("plan", {}).get("solve_time_s")
            tr = met.get("track", {})
            rec["track_build_s"] = tr.get("build_time_s")
            rec["track_step_median_s"] = tr.get("solve_time_median_s")
            rec["track_rmse"] = tr.get("rmse_position")
            solver_csv = out / "track_solver.csv"
            if solver_csv.exists():
                from fishexp.csvio import read_csv

                rec["track_solve_total_s"] = float(sum(read_csv(solver_csv)["solve_time_s"]))
        except (OSError, ValueError) as exc:
            rec["error"] = str(exc)
        log(f"  pipeline subprocess {i + 1}/{reps}: {wall:.2f} s (run.json {rec.get('run_json_wall_s')} s)")
        runs.append(rec)
    return {"runs": runs, "wall_median_s": median(r["wall_s"] for r in runs),
            "run_json_wall_median_s": median(r.get("run_json_wall_s") for r in runs)}


def _phases(work: Path) -> dict[str, Any]:
    """One cold ``fishexp run``, phase by phase (runs in a fresh child process)."""
    t: dict[str, float | None] = {}
    t0 = _T_MODULE if __name__ == "__main__" else time.perf_counter()
    from fishexp import build, pipeline, report
    from fishexp.config import load_spec

    t["import_s"] = time.perf_counter() - t0  # numpy (via common), fishexp, casadi, matplotlib
    t1 = time.perf_counter()
    spec = load_spec(SPEC)
    scenario = build.scenario(spec)
    run = pipeline.open_run(spec, work)
    t["setup_s"] = time.perf_counter() - t1
    with run.running("run", ["bench"], spec.seed):
        t1 = time.perf_counter()
        plan = pipeline.plan_result(spec)
        plan.write(run)
        plan_m = plan.metrics
        t["plan_s"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        track = pipeline.track_result(spec, plan)
        track.write(run)
        track_m = track.metrics
        track_s = t["track_s"] = time.perf_counter() - t1
        # The writing phase, split: the PNG figures (as before report.html and the animation
        # existed), then the animation, then report.html (measured side by side in one run).
        t1 = time.perf_counter()
        report.draw(run.path, animation=False)
        t["figures_s"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        if spec.report.animation:
            from fishexp.report.animation import write_tracking_animation

            write_tracking_animation(run.file("figures/tracking.gif"), plan.data, track.data,
                                     report.density_grid(spec), spec.domain.size)
        t["animation_s"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        report.write_run_report(run.path, {**run.info, "status": "ok"})
        t["report_html_s"] = time.perf_counter() - t1
    t["total_in_process_s"] = time.perf_counter() - t0
    t["plan_solve_s"] = plan_m.get("solve_time_s")
    t["track_build_s"] = track_m.get("build_time_s")
    t["track_step_median_s"] = track_m.get("solve_time_median_s")
    t["simulated_s"] = float(scenario.duration)
    loop_s = track_s - (t["track_build_s"] or 0.0)  # closed loop + CSVs, without the build
    t["real_time_factor"] = scenario.duration / loop_s if loop_s > 0 else None
    t["real_time_factor_incl_build"] = scenario.duration / track_s if track_s > 0 else None
    return t


def in_process(reps: int, work: Path, log: Any = print) -> dict[str, Any]:
    """The phases of ``fishexp run`` timed inside a fresh process per repetition (cold, like the
    CLI); the process wall minus the in-process total is interpreter start-up."""
    runs = []
    for i in range(reps):
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, __file__, str(work / f"inproc-{i}")],
                              capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"pipeline phases failed: {proc.stderr[-2000:]}")
        t = json.loads(proc.stdout.strip().splitlines()[-1])
        t["process_wall_s"] = wall
        t["interpreter_s"] = wall - t["total_in_process_s"]
        log(f"  pipeline phases {i + 1}/{reps}: import {t['import_s']:.2f} s, plan {t['plan_s']:.2f} s, "
            f"track {t['track_s']:.2f} s, figures {t['figures_s']:.2f} s")
        runs.append(t)
    keys = ("interpreter_s", "import_s", "setup_s", "plan_s", "plan_solve_s", "track_s", "track_build_s",
            "figures_s", "animation_s", "report_html_s", "total_in_process_s", "process_wall_s",
            "real_time_factor", "real_time_factor_incl_build", "track_step_median_s", "simulated_s")
    return {"runs": runs, **{k: median(r.get(k) for r in runs) for k in keys}}


def bench_pipeline(reps: int, log: Any = print) -> dict[str, Any]:
    work = Path(tempfile.mkdtemp(prefix="fishexp-bench-pipeline-"))
    try:
        env_ok = shutil.which(_bin("fishexp")) is not None or Path(_bin("fishexp")).exists()
        out: dict[str, Any] = {"spec": "experiments/paper.yaml", "startup": startup(max(reps, 3))}
        if env_ok:
            out["subprocess"] = subprocess_runs(reps, work, log)
        out["in_process"] = in_process(reps, work, log)
        sub = out.get("subprocess", {})
        ip = out["in_process"]
        # The split of one cold `fishexp run`: start-up (interpreter + imports), plan, track,
        # figures, from the phases measured in a fresh process.
        split = {"startup_s": ip["interpreter_s"] + ip["import_s"], "setup_s": ip["setup_s"],
                 "plan_s": ip["plan_s"], "track_s": ip["track_s"], "writing_figures_s": ip["figures_s"],
                 "writing_animation_s": ip["animation_s"], "writing_report_html_s": ip["report_html_s"],
                 "writing_added_by_report_s": ip["animation_s"] + ip["report_html_s"],
                 "phases_wall_s": ip["process_wall_s"]}
        if sub.get("wall_median_s") is not None:
            split["wall_s"] = sub["wall_median_s"]
        out["split"] = split
        out["real_time_factor"] = ip["real_time_factor"]
        out["real_time_factor_incl_build"] = ip["real_time_factor_incl_build"]
        return out
    finally:
        if not os.environ.get("FISHEXP_BENCH_KEEP"):
            shutil.rmtree(work, ignore_errors=True)


__all__ = ["bench_pipeline", "stats"]

if __name__ == "__main__":  # child of in_process(): one cold run, JSON on the last line
    print(json.dumps(_phases(Path(sys.argv[1]))))
