"""Running a sweep into its directory, resumably (SPEC §7).

Each case writes a full run directory ``cases/<hash>/``; a case whose ``run.json`` says ``ok``
is complete, because ``ok`` is written last, so re-running a sweep (after ``kill -9`` or Ctrl-C)
skips exactly the finished cases and starts the others afresh.
"""

from __future__ import annotations

import hashlib
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from fishexp import interrupts
from fishexp.errors import InputError
from fishexp.rundir import atomic_write_text, mark_stopped, read_json, read_run_status
from fishexp.sweep.engines import (
    STOP_MARKER,
    dask_client,
    future_result,
    interrupt_pool,
    local_pool,
    run_case,
    run_case_in_worker,
    warm_worker,
)
from fishexp.sweep.spec import Case, Sweep
from fishexp.sweep.summary import flatten, write_summary

Engine = Literal["serial", "pool", "dask"]
#: How long the running cases get to mark themselves interrupted after Ctrl-C.
INTERRUPT_GRACE_S = 30.0


def prepare_out(sweep: Sweep, out: Path) -> None:
    """Create the sweep directory or check that it holds the same sweep (to resume it)."""
    import yaml

    resolved = sweep.resolved()
    # The cases' keys hash their resolved specs: a base spec edited since changes them all, and
    # a resume ran every case again beside the old ones (the sweep.yaml of before compared equal).
    digest = hashlib.sha256(",".join(sorted(c.key for c in sweep.cases)).encode()).hexdigest()[:12]
    marker = out / "sweep.yaml"
    before = None
    if marker.exists():
        try:
            previous = yaml.safe_load(marker.read_text())
        except yaml.YAMLError:
            previous = None
        before = previous.pop("cases_digest", None) if isinstance(previous, dict) else None
        if previous != resolved:
            raise InputError(f"{out}: holds a different sweep (its sweep.yaml differs); choose another --out")
        if before is not None and before != digest:  # (None: a sweep.yaml of before the digest)
            raise InputError(f"{out}: holds this sweep's cases on another version of its base spec "
                             f"({sweep.base_path} changed since: no case would resume); choose another --out")
    elif out.exists() and any(out.iterdir()):
        raise InputError(f"{out}: exists and is not a sweep directory; choose another --out")
    resolved["cases_digest"] = digest
    (out / "cases").mkdir(parents=True, exist_ok=True)
    (out / STOP_MARKER).unlink(missing_ok=True)
    if before is None:  # a new sweep directory, or one of before the digest: written with it
        atomic_write_text(marker, yaml.safe_dump(resolved, sort_keys=False))


def _read_json(path: Path) -> dict[str, Any]:
    """A case's JSON file, ``{}`` when it is missing or damaged (the case then runs again)."""
    try:
        return read_json(path)
    except InputError:
        return {}


class _Book:
    """The rows of ``summary.csv`` as cases finish, and the progress counts."""

    def __init__(self, sweep: Sweep, out: Path,
                 progress: Callable[[int, int, int, int], None] | None) -> None:
        self.sweep, self.out, self.progress = sweep, out, progress
        self.rows: dict[str, dict[str, Any]] = {}
        self.done = self.failed = self.skipped = 0

    def skip(self, case: Case) -> None:
        metrics = _read_json(self.out / "cases" / case.key / "metrics.json")
        self.rows[case.key] = {"status": "ok", "flat": flatten(metrics), "error": None, "skipped": True}
        self.skipped += 1

    def record(self, case: Case, result: dict[str, Any]) -> None:
        case_dir = self.out / "cases" / case.key
        if result["status"] == "pending":  # queued when Ctrl-C came: never started
            return
        if result["status"] == "interrupted" and not case_dir.exists():
            return  # stopped before it wrote anything: still pending, as the queued ones
        on_disk = read_run_status(case_dir)
        # A Ctrl-C landing after the case wrote `ok` (as its catching block closed) interrupts no
        # work: the case stands, as its run.json says (the summary said interrupted).
        status = on_disk if result["status"] == "ok" or on_disk == "ok" else result["status"]
        status = status if status in ("ok", "interrupted") else "failed"
        error = None
        if status != "ok":
            error = result.get("error") or _read_json(case_dir / "run.json").get("error")
        self.rows[case.key] = {
            "status": status, "flat": flatten(result.get("metrics") or _read_json(case_dir / "metrics.json")),
            "error": error, "skipped": False, "wall_time_s": result.get("wall_time_s")}
        if status == "ok":
            self.done += 1
        elif status == "failed":
            self.failed += 1
        self.write()

    def write(self) -> None:
        write_summary(self.out, self.sweep, self.rows)
        if self.progress is not None:
            self.progress(self.done, self.failed, self.skipped, len(self.sweep.cases))


def run_sweep(
    sweep: Sweep,
    out: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int, int, int], None] | None = None,
    engine: Engine | None = None,
) -> dict[str, dict[str, Any]]:
    """Run the sweep's pending cases into ``out``; returns one row per case.

    The engine is Dask when ``scheduler`` is given, else a process pool when ``workers > 1``,
    else serial in this process; ``engine`` forces one (``"pool"`` with one worker measures the
    pool's overhead). ``progress(done, failed, skipped, total)`` is called as cases finish.
    Ctrl-C marks the running cases ``interrupted``, writes the summary and re-raises
    ``KeyboardInterrupt``; the next run resumes them.
    """
    if engine is None:
        engine = "dask" if scheduler is not None else "pool" if (workers or 1) > 1 else "serial"
    if engine == "dask" and scheduler is None:
        raise InputError("the dask engine needs a scheduler address")
    # Connect first: an unreachable scheduler is bad input and must leave no directory behind.
    client = dask_client(scheduler or "") if engine == "dask" else None
    try:
        # Ctrl-C handled here as in a single run, also when this process was started with
        # SIGINT ignored (a background job): else the workers, whose cases handle it, would stop
        # their cases and go on with the queued ones while this process never stopped.
        with interrupts.catching():
            return _run_into(sweep, out, engine, workers, client, progress)
    finally:
        if client is not None:
            client.close()


def _run_into(sweep: Sweep, out: Path, engine: Engine, workers: int | None, client: Any,
              progress: Callable[[int, int, int, int], None] | None) -> dict[str, dict[str, Any]]:
    prepare_out(sweep, out)
    book = _Book(sweep, out, progress)
    pending: list[Case] = []
    for case in sweep.cases:
        case_dir = out / "cases" / case.key
        if read_run_status(case_dir) == "ok" and _read_json(case_dir / "metrics.json"):
            book.skip(case)
            continue  # (a finished case whose metrics.json is damaged runs again, below)
        if case_dir.exists():  # interrupted or failed earlier: start the case afresh
            shutil.rmtree(case_dir)
        pending.append(case)
    book.write()
    try:
        if pending:
            run = {"serial": _serial, "pool": _pool, "dask": _dask}[engine]
            run(book, pending, workers or 1, client)
    finally:  # also after Ctrl-C: the page shows what ran
        from fishexp import report

        report.draw_sweep(out)
        report.write_sweep_report(out)
    return book.rows


def _case_dir(book: _Book, case: Case) -> str:
    return str(book.out / "cases" / case.key)


def _serial(book: _Book, pending: list[Case], workers: int, client: Any) -> None:
    command = book.sweep.spec.command
    for case in pending:
        try:
            result = run_case(case.config, command, _case_dir(book, case))
        except KeyboardInterrupt:
            book.record(case, {"status": "interrupted", "error": interrupts.message()})
            raise
        book.record(case, result)


def _pool(book: _Book, pending: list[Case], workers: int, client: Any) -> None:
    import concurrent.futures as cf

    command = book.sweep.spec.command
    pool = local_pool(workers)
    futures = {pool.submit(run_case_in_worker, c.config, command, _case_dir(book, c)): c for c in pending}
    recorded: set[Any] = set()
    try:
        remaining = set(futures)
        while remaining:
            done, remaining = cf.wait(remaining, timeout=0.5, return_when=cf.FIRST_COMPLETED)
            for future in sorted(done, key=lambda f: futures[f].index):
                book.record(futures[future], future_result(future))
                recorded.add(future)
            # A Ctrl-C whose KeyboardInterrupt Python dropped (raised inside a garbage-collector
            # callback) is still recorded: stop within half a second, not after the next case.
            interrupts.check()
    except KeyboardInterrupt:
        _stop(book)
        procs = interrupt_pool(pool)
        running = [f for f in futures if f not in recorded and not f.cancelled()]
        waiting, deadline = set(running), time.monotonic() + INTERRUPT_GRACE_S
        while waiting and time.monotonic() < deadline:
            done, waiting = cf.wait(waiting, timeout=0.2)
            for future in done:
                if future.exception() is not None:  # its worker died with the pool: its run.json
                    _record_from_disk(book, futures[future], dead=True)  # says how far it got
                else:
                    book.record(futures[future], future_result(future))
                recorded.add(future)
            if not any(p.is_alive() for p in procs):  # (a SIGTERM to the group: no one to answer)
                break
        dead = not any(p.is_alive() for p in procs)
        for future in running:  # not back in time: the case's own run.json says how it ended
            if future not in recorded:
                _record_from_disk(book, futures[future], dead)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _stop(book: _Book) -> None:
    """Write the stop marker, with why (a pooled worker then records the sweep's reason: it is
    sent SIGINT whatever stopped the sweep; ``interrupts.reason_from``)."""
    atomic_write_text(book.out / STOP_MARKER, interrupts.message() + "\n")


def _record_from_disk(book: _Book, case: Case, dead: bool = False) -> None:
    """Record a case whose worker has not answered from its ``run.json``; one never started
    stays pending, and a re-run starts it afresh. One that says ``running`` while its worker is
    gone (``dead``: the pool says so; a SIGTERM to the whole group kills the workers on the
    spot) is recorded ``interrupted``, in its own ``run.json`` too: it said ``running`` for good."""
    case_dir = Path(_case_dir(book, case))
    mark_stopped(case_dir, f"{interrupts.message()}: its worker was stopped with the sweep",
                 wait_s=2.0 if dead else 0.0)
    status = read_run_status(case_dir)
    if status in ("ok", "failed", "interrupted"):
        error = _read_json(case_dir / "run.json").get("error")
        book.record(case, {"status": status, "metrics": None, "error": error})


def _dask(book: _Book, pending: list[Case], workers: int, client: Any) -> None:
    from dask.distributed import as_completed

    command = book.sweep.spec.command
    client.run(warm_worker)
    futures = {client.submit(run_case_in_worker, c.config, command, _case_dir(book, c), pure=False): c
               for c in pending}
    try:
        for future in as_completed(futures):
            book.record(futures[future], future_result(future))
            interrupts.check()
    except KeyboardInterrupt:
        _stop(book)
        client.cancel(list(futures))
        raise
