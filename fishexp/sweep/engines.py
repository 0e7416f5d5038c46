"""Where a sweep's cases run: in this process, on a local process pool, or on a Dask cluster.

Workers receive plain spec dicts and build their own solvers (CasADi objects do not travel).
A case's ``run.json`` says ``interrupted`` when Ctrl-C stops it: pool workers ignore SIGINT
while idle and turn it into ``KeyboardInterrupt`` while a case runs, so a Ctrl-C at the terminal
(which signals the whole process group) stops the running cases cleanly and prints no worker
traceback.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Any

from fishexp import interrupts
from fishexp.errors import InputError

#: Environment for worker processes: one BLAS/OpenMP thread each (2-core machines).
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def run_case(config: dict[str, Any], command: str, case_dir: str, in_worker: bool = False) -> dict[str, Any]:
    """Run one case into ``case_dir``: plain data in, plain data out.

    A failed case is returned (and recorded in its ``run.json``) as failed. Ctrl-C marks the case
    ``interrupted``; in this process it then propagates, in a worker it is returned."""
    from fishexp import pipeline
    from fishexp.config import ExperimentSpec

    for k, v in SINGLE_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    t0 = time.perf_counter()
    argv = ["fishexp-sweep", command, case_dir]
    try:
        spec = ExperimentSpec.model_validate(config)
        if command == "plan":
            _, plan = pipeline.plan_run(spec, Path(case_dir), argv, source=case_dir)
            metrics = {"plan": plan.metrics}
        elif command == "explore":
            _, result = pipeline.explore_run(spec, Path(case_dir), argv, source=case_dir)
            metrics = {"explore": result.metrics}
        else:
            _, plan, track = pipeline.full_run(spec, Path(case_dir), argv, source=case_dir, command=command)
            metrics = {"plan": plan.metrics, "track": track.metrics}
        return {"status": "ok", "metrics": metrics, "error": None, "wall_time_s": time.perf_counter() - t0}
    except KeyboardInterrupt:
        if not in_worker:
            raise
        return {"status": "interrupted", "metrics": {}, "error": interrupts.message(),
                "wall_time_s": time.perf_counter() - t0}
    except Exception as exc:
        error = "; ".join(exc.problems) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
        return {"status": "failed", "metrics": {}, "error": error, "wall_time_s": time.perf_counter() - t0}


#: Written into the sweep directory on Ctrl-C: a worker that picks up a queued case afterwards
#: leaves it alone (a pool queues a few cases ahead; cancelling the futures cannot recall them).
STOP_MARKER = ".interrupted"


def run_case_in_worker(config: dict[str, Any], command: str, case_dir: str) -> dict[str, Any]:
    """:func:`run_case` in a pool or Dask worker; a case queued before Ctrl-C is not started."""
    marker = Path(case_dir).parent.parent / STOP_MARKER
    if marker.exists():
        return {"status": "pending", "metrics": {}, "error": None, "wall_time_s": 0.0}
    with interrupts.reason_from(marker):
        return run_case(config, command, case_dir, in_worker=True)


def warm_worker() -> None:
    """Worker start-up: ignore SIGINT while idle (the pipeline handles it while a case runs) and
    import what every case needs once (casadi, matplotlib: ~1 s), so the first case of each
    worker does not pay it."""
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    for k, v in SINGLE_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    import casadi  # noqa: F401
    import matplotlib.figure  # noqa: F401

    import fishexp.pipeline
    import fishexp.planning.pto
    import fishexp.report
    import fishexp.tracking.closed_loop  # noqa: F401


def local_pool(workers: int) -> Any:
    """A forkserver process pool of ``workers`` warmed-up workers (one BLAS thread each)."""
    import concurrent.futures as cf
    import multiprocessing as mp

    os.environ.update({k: os.environ.get(k, v) for k, v in SINGLE_THREAD_ENV.items()})
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver"),
                                  initializer=warm_worker)


def interrupt_pool(pool: Any) -> list[Any]:
    """Stop a pool after Ctrl-C: drop the queued cases and interrupt the running ones (their
    workers may not have seen the signal when it was sent to this process only); returns the
    worker processes."""
    # ProcessPoolExecutor exposes no public list of its workers (and drops it on shutdown).
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        try:
            os.kill(proc.pid, signal.SIGINT)
        except (OSError, AttributeError):
            pass
    return procs


def dask_client(address: str) -> Any:
    try:
        from dask.distributed import Client
    except ImportError:
        raise InputError("--scheduler needs Dask: pip install 'fishexp[dask]'") from None
    try:
        return Client(address, timeout="10s")
    except OSError as exc:
        raise InputError(f"--scheduler {address}: cannot connect: {exc}") from None


def future_result(future: Any, timeout: float | None = None) -> dict[str, Any]:
    """A case's result from its future; a worker that died is a failed case."""
    try:
        return future.result(timeout=timeout)
    except Exception as exc:
        return {"status": "failed", "metrics": {}, "error": f"worker failed: {type(exc).__name__}: {exc}"}
