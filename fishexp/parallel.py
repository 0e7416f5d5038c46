"""Independent jobs on several cores: forked workers that inherit the task.

The planner's candidates (the multi-start's, the global search's stage by stage) are
independent PTO descents on one problem; a run's figures are independent drawings
(:func:`fishexp.report.draw`). Their step functions are CasADi objects compiled in
this process; a *forked* worker inherits them as they are, where a spawned one would rebuild
(and recompile) them, so nothing but the results is pickled. This process works too, and every
process takes the next item as it becomes free: on two cores that is one fork per call (about
5 ms) and no idle parent. A pool (``multiprocessing.Pool``) cost 40-50 ms per call here, a
third of what a paper-sized multi-start round saves.

Results come back in the items' order and are the same numbers as in one process (the same
code from the same inputs, one BLAS thread each): the worker count changes the time, never the
plan.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def available_workers(cap: int = 8) -> int:
    """How many workers ``workers=None`` means here: the cores this process may run on (at most
    ``cap``), but 1 where workers of our own would compete or cannot work: in a child process
    (a sweep's worker, a Dask worker), off the main thread, or without ``fork``."""
    if sys.platform == "win32" or not hasattr(os, "fork"):
        return 1
    if multiprocessing.parent_process() is not None:
        return 1
    if threading.current_thread() is not threading.main_thread():
        return 1
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, cap))


def workers(requested: int | None) -> int:
    """The worker count of an options' ``workers`` field: ``None`` is :func:`available_workers`."""
    if requested is None:
        return available_workers()
    if requested < 1:
        raise ValueError(f"workers must be at least 1, got {requested}")
    return int(requested)


class _Counter:
    """The next item's index, shared by this process and its forked workers (each takes the
    next one as it becomes free: IPOPT starts of 0.7-4.3 s each balance where a fixed split
    left one process 30% longer)."""

    def __init__(self) -> None:
        self._value = multiprocessing.get_context("fork").Value("l", 0)

    def take(self) -> int:
        with self._value.get_lock():
            i = int(self._value.value)
            self._value.value = i + 1
        return i


def _drain(fn: Callable[[Any], Any], items: Sequence[Any], counter: _Counter) -> list[tuple[int, Any]]:
    done = []
    while (i := counter.take()) < len(items):
        done.append((i, fn(items[i])))
    return done


def _child(fn: Callable[[Any], Any], items: Sequence[Any], counter: _Counter, fd: int) -> None:
    """A worker's life: items until none is left, the pickled outcome down the pipe,
    ``os._exit`` (no atexit handlers, no flush of buffers inherited from the parent)."""
    try:
        try:
            payload: tuple[str, Any] = ("ok", _drain(fn, items, counter))
        except BaseException as e:  # handed to the parent, which raises it
            payload = ("error", e)
        try:
            data = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as e:
            data = pickle.dumps(("error", RuntimeError(f"parallel: a result does not pickle: {e!r}")))
        with os.fdopen(fd, "wb") as f:
            f.write(data)
    finally:
        os._exit(0)


def _fork() -> int:
    """``os.fork()`` with the child ignoring SIGINT from its first instruction (and SIGTERM at its
    default): Ctrl-C is the parent's to handle. Both are blocked across the fork, so a Ctrl-C
    cannot land in the child before it ignores it (a KeyboardInterrupt there would unwind the
    parent's call stack in the child, which would go on as a second copy of the command); in the
    parent it is delivered when the mask lifts."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        # Python >= 3.12 warns on fork in a process with threads. Ours are OpenBLAS's pool (its
        # own atfork handlers stop and restart it) and, under the CLI, rich's refresh thread,
        # whose locks the child never touches: it computes, writes one pipe, leaves by os._exit.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*multi-threaded.*fork", category=DeprecationWarning)
            pid = os.fork()
        if pid == 0:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            # (the parent's SIGTERM handler, fishexp.interrupts, is the parent's: a child dies)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
        return pid
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def map_ordered(fn: Callable[[T], R], items: Sequence[T], workers: int) -> list[R]:
    """``[fn(x) for x in items]``, on up to ``workers`` processes (this one and forked ones)
    when that is more than one and there are at least two items; each process takes the next
    item as it becomes free.

    ``fn`` and ``items`` reach the workers by fork (closures over CasADi functions are fine);
    the results must pickle. An exception in ``fn`` is raised here, as in the serial loop; on
    any exception here (Ctrl-C included) the workers are killed.
    """
    n_workers = min(int(workers), len(items))
    if n_workers <= 1:
        return [fn(x) for x in items]
    counter = _Counter()
    children: list[tuple[int, int]] = []
    try:
        for _ in range(1, n_workers):
            r, w = os.pipe()
            pid = _fork()
            if pid == 0:
                try:
                    os.close(r)
                    _child(fn, items, counter, w)
                finally:
                    os._exit(1)  # (_child leaves by os._exit(0); this only if it could not start)
            os.close(w)
            children.append((pid, r))
        results: list[Any] = [None] * len(items)
        for i, v in _drain(fn, items, counter):
            results[i] = v
        while children:
            pid, r = children[0]
            with os.fdopen(r, "rb") as f:  # closes r, also on the way out of an exception
                children[0] = (pid, -1)
                data = f.read()
            os.waitpid(pid, 0)
            children.pop(0)
            if not data:
                raise RuntimeError(f"parallel: worker {pid} ended without a result")
            status, value = pickle.loads(data)
            if status == "error":
                raise value
            for i, v in value:
                results[i] = v
        return results
    finally:
        for pid, r in children:  # only on the way out of an exception
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
            with contextlib.suppress(OSError):
                os.waitpid(pid, 0)
            if r >= 0:
                with contextlib.suppress(OSError):
                    os.close(r)
