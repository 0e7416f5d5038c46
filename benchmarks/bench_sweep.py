"""Per-case overhead of the sweep engines (local process pool, Dask) against serial cases.

The same smoke cases run three ways, each into a fresh directory: serially in this process, on a
``ProcessPoolExecutor`` with ONE worker, and on a Dask ``LocalCluster`` with ONE worker process.
One worker isolates the engine's overhead from parallel speed-up (2 shared cores give ~1.25x at
best, NOTES). Each engine runs a 1-case sweep and an n-case sweep, so that its cost splits into

- a fixed cost per sweep: worker start, imports, building the solvers that the warm serial
  process had cached (``<engine>_fixed_s``), and
- the marginal overhead per case, the goal's figure:
  ``[(W_engine(n) - W_serial(n)) - (W_engine(1) - W_serial(1))] / (n - 1)``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from common import EXPERIMENTS

if TYPE_CHECKING:
    from fishexp.sweep.runner import Engine


def _sweep_file(tmp: Path, n_cases: int, tag: str) -> Path:
    weights = [5.0 * (i + 1) for i in range(n_cases)]
    path = tmp / f"bench-sweep-{tag}-{n_cases}.yaml"
    path.write_text(f"name: bench-sweep\nbase: {EXPERIMENTS / 'smoke.yaml'}\ncommand: run\n"
                    f"grid:\n  plan.ergodic_weight: {weights}\n")
    return path


def _run(engine: Engine, sweep: Any, target: Path, scheduler: str | None) -> float:
    from fishexp.sweep import run_sweep

    t0 = time.perf_counter()
    rows = run_sweep(sweep, target, workers=1, scheduler=scheduler, engine=engine)
    wall = time.perf_counter() - t0
    failed = [(k, r.get("error")) for k, r in rows.items() if r["status"] != "ok"]
    if failed:
        raise RuntimeError(f"sweep benchmark: {engine} cases failed: {failed}")
    return wall


def bench_sweep(n_cases: int = 4, log: Any = print) -> dict[str, Any]:
    from fishexp.sweep import load_sweep

    out: dict[str, Any] = {"cases": n_cases}
    with tempfile.TemporaryDirectory(prefix="fishexp-bench-sweep-") as tmpdir:
        tmp = Path(tmpdir)
        sizes = {1: load_sweep(_sweep_file(tmp, 1, "one")),
                 n_cases: load_sweep(_sweep_file(tmp, n_cases, "n"))}
        _run("serial", load_sweep(_sweep_file(tmp, 1, "warm")), tmp / "warm", None)  # warm caches
        walls: dict[tuple[str, int], float] = {}
        for engine in ("serial", "pool", "dask"):
            for n, sweep in sizes.items():
                log(f"  sweep: {n} case(s), engine {engine}")
                target = tmp / f"{engine}-{n}"
                if engine == "dask":
                    from dask.distributed import LocalCluster

                    t0 = time.perf_counter()
                    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster:
                        out["dask_cluster_start_s"] = time.perf_counter() - t0
                        walls[engine, n] = _run(engine, sweep, target, cluster.scheduler_address)
                else:
                    walls[engine, n] = _run(engine, sweep, target, None)
    serial_n = walls["serial", n_cases]
    out["serial_wall_s"] = serial_n
    out["case_s"] = serial_n / n_cases
    for engine in ("pool", "dask"):
        extra_n = walls[engine, n_cases] - serial_n
        extra_1 = walls[engine, 1] - walls["serial", 1]
        per_case = (extra_n - extra_1) / max(n_cases - 1, 1)
        out[f"{engine}_wall_s"] = walls[engine, n_cases]
        out[f"{engine}_fixed_s"] = extra_1
        out[f"{engine}_overhead_per_case_s"] = per_case
        out[f"{engine}_overhead_pct"] = 100.0 * per_case / out["case_s"]
    return out
