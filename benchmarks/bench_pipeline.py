"""Whole-pipeline benchmark (issue goal 4): ``fishexp run experiments/paper.yaml``.

Two measurements side by side:

* **subprocess**: the real command, ``fishexp run SPEC --out DIR --quiet``, timed from outside
  (process start to exit), with its ``run.json`` wall time and ``metrics.json`` plan/track solve
  times; start-up is measured separately as ``python -c "import fishexp.cli"`` and
  ``fishexp --help``.
* **in-process phases**: the same steps as ``fishexp.commands.run_spec`` called one by one
  (``run_plan``, ``run_track``, ``report.draw``) with a stopwatch around each, so that plan,
  track and writing (CSV + figures) are split exactly.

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

from common import EXPERIMENTS, ROOT, median, stats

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
                from fishexp.results import read_csv

                rec["track_solve_total_s"] = float(sum(read_csv(solver_csv)["solve_time_s"]))
        except (OSError, ValueError) as exc:
            rec["error"] = str(exc)
        log(f"  pipeline subprocess {i + 1}/{reps}: {wall:.2f} s (run.json {rec.get('run_json_wall_s')} s)")
        runs.append(rec)
    return {"runs": runs, "wall_median_s": median(r["wall_s"] for r in runs),
            "run_json_wall_median_s": median(r.get("run_json_wall_s") for r in runs)}


def in_process(reps: int, work: Path, log: Any = print) -> dict[str, Any]:
    from fishexp import build, commands, report
    from fishexp.config import load_spec
    from fishexp.results import read_csv

    runs = []
    for i in range(reps + 1):  # the first is a warm-up (imports, CasADi builds)
        t = {}
        t0 = time.perf_counter()
        spec = load_spec(SPEC)
        pp, tp = build.plan_problem(spec), build.track_problem(spec)
        run = commands.open_run(spec, work / f"inproc-{i}", "run", ["bench"])
        t["setup_s"] = time.perf_counter() - t0
        with run.running("run", ["bench"], spec.seed):
            t1 = time.perf_counter()
            plan_m = commands.run_plan(spec, pp, run, lambda _: None)
            t["plan_s"] = time.perf_counter() - t1
            cols = read_csv(run.file("plan.csv"))
            t2 = time.perf_counter()
            track_m = commands.run_track(spec, tp, cols, run, True)
            t["track_s"] = time.perf_counter() - t2
            t3 = time.perf_counter()
            report.draw(run.path)
            t["figures_s"] = time.perf_counter() - t3
        t["total_s"] = time.perf_counter() - t0
        t["plan_solve_s"] = plan_m.get("solve_time_s")
        t["track_build_s"] = track_m.get("build_time_s")
        t["track_step_median_s"] = track_m.get("solve_time_median_s")
        t["simulated_s"] = float(tp.duration)
        t["real_time_factor"] = tp.duration / t["track_s"] if t["track_s"] > 0 else None
        t["warmup"] = i == 0
        log(f"  pipeline in-process {'warm-up' if i == 0 else f'{i}/{reps}'}: plan {t['plan_s']:.2f} s, "
            f"track {t['track_s']:.2f} s, figures {t['figures_s']:.2f} s")
        runs.append(t)
    timed = [r for r in runs if not r["warmup"]] or runs
    keys = ("setup_s", "plan_s", "plan_solve_s", "track_s", "track_build_s", "figures_s", "total_s",
            "real_time_factor", "track_step_median_s")
    return {"runs": runs, **{k: median(r.get(k) for r in timed) for k in keys},
            "first_run": {k: runs[0].get(k) for k in keys}}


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
        st = out["startup"]
        # The split of one `fishexp run` (subprocess wall): start-up = `fishexp --help`, plan /
        # track / writing from the in-process phases; the rest (spec, run directory) is "other".
        wall = sub.get("wall_median_s")
        split = {"startup_s": st["fishexp_help"]["median_s"], "plan_s": ip["plan_s"],
                 "track_s": ip["track_s"], "writing_figures_s": ip["figures_s"]}
        if wall is not None:
            split["other_s"] = max(0.0, wall - sum(v for v in split.values() if v is not None))
            split["wall_s"] = wall
        out["split"] = split
        out["real_time_factor"] = ip["real_time_factor"]
        return out
    finally:
        if not os.environ.get("FISHEXP_BENCH_KEEP"):
            shutil.rmtree(work, ignore_errors=True)


__all__ = ["bench_pipeline", "stats"]
