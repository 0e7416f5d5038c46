"""Ctrl-C (and SIGTERM, handled alike) that survives the C solvers.

CasADi checks for SIGINT inside IPOPT, fatrop and hpipm, stops the solver and *returns* (a failed
solve with ``KeyboardInterruptException``): the ``KeyboardInterrupt`` never reaches Python, so a
closed loop would count a failed solve and go on. :func:`catching` installs a SIGINT handler that
also remembers the request; the planning and tracking loops call :func:`check` after every solve
and raise ``KeyboardInterrupt`` there. A signal is process-wide, so the request is too (an
``Event``); outside :func:`catching` (or off the main thread, where no handler can be installed)
:func:`check` sees only what an installed handler recorded.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

_REQUESTED = threading.Event()
#: Nesting of :func:`catching` (a sweep's serial cases run inside the sweep's own): only the
#: outermost clears the request, so a second Ctrl-C while the sweep cleans up is still ignored.
_DEPTH = [0]
#: What the request came from, for the record (`kill PID` from a scheduler is not a Ctrl-C).
_SOURCE = ["Ctrl-C"]


def _handler(signum: int, frame: FrameType | None) -> None:
    if _REQUESTED.is_set():
        # A second Ctrl-C (a terminal signals the whole process group, and a sweep also
        # signals its workers) while the first unwinds: raising again would interrupt the
        # clean-up that records the run as interrupted.
        return
    _REQUESTED.set()
    _SOURCE[0] = "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"
    raise KeyboardInterrupt


@contextlib.contextmanager
def catching() -> Iterator[None]:
    """Within the block, Ctrl-C raises ``KeyboardInterrupt`` in Python code *and* is remembered
    for :func:`check` (a no-op off the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, _handler)
    # `kill PID` (SIGTERM: a batch scheduler's time limit, a service stopping) as Ctrl-C: the
    # run is marked interrupted and a sweep stops its workers; by default it died on the spot,
    # its run.json `running` for good and the sweep's workers left running on their own.
    # Only in the top process: a sweep's pool workers (and Dask's) must die on the SIGTERM of
    # their pool's terminate(), or a broken pool left them running (a review, killing the group).
    top = multiprocessing.parent_process() is None
    previous_term = signal.signal(signal.SIGTERM, _handler) if top else None
    hook = sys.unraisablehook
    sys.unraisablehook = _quiet_unraisable(hook)
    if _DEPTH[0] == 0:
        _REQUESTED.clear()
        _SOURCE[0] = "Ctrl-C"
    _DEPTH[0] += 1
    try:
        yield
    finally:
        _DEPTH[0] -= 1
        signal.signal(signal.SIGINT, previous)
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)
        sys.unraisablehook = hook
        if _DEPTH[0] == 0:
            _REQUESTED.clear()


def _quiet_unraisable(hook: Any) -> Any:
    """``sys.unraisablehook`` that drops our own ``KeyboardInterrupt`` when it was raised where
    Python cannot propagate it (a garbage-collector callback, a ``__del__``): it would print
    "Exception ignored in ..." with a traceback; the request is recorded and :func:`check`
    raises it at the next loop."""

    def quiet(args: Any) -> None:
        if isinstance(args.exc_value, KeyboardInterrupt) and _REQUESTED.is_set():
            return
        hook(args)

    return quiet


#: In a sweep's pooled worker, its sweep's stop marker (:func:`reason_from`).
_REASON_FILE: list[Path | None] = [None]


@contextlib.contextmanager
def reason_from(path: Path) -> Iterator[None]:
    """Within the block, :func:`message` says what the file at ``path`` says when it holds a
    reason: a sweep's pooled worker gets SIGINT from its parent whatever stopped the sweep (a
    ``kill PID`` too), and the parent writes why into the sweep's stop marker first."""
    previous = _REASON_FILE[0]
    _REASON_FILE[0] = Path(path)
    try:
        yield
    finally:
        _REASON_FILE[0] = previous


def message() -> str:
    """How an interrupted run is recorded: ``interrupted (SIGTERM)`` after ``kill PID`` reached
    this process's handler, else ``interrupted (Ctrl-C)``; in a sweep's pooled worker, the
    reason its parent recorded (:func:`reason_from`)."""
    file = _REASON_FILE[0]
    if file is not None:
        try:
            said = file.read_text(encoding="utf-8").strip()
        except OSError:
            said = ""
        if said.startswith("interrupted (") and "\n" not in said:
            return said
    return f"interrupted ({_SOURCE[0]})"


def check() -> None:
    """Raise ``KeyboardInterrupt`` if Ctrl-C came while a solver had control (the request stays
    until :func:`catching` ends, so every loop on the way out stops too)."""
    if _REQUESTED.is_set():
        raise KeyboardInterrupt
