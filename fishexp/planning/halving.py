"""Successive halving over independent descents: the multi-start's rounds
(``PtoOptions.multi_start``) and the coarse polish's (``SearchOptions.polish_halving``).

Each round advances the runs still in (on several cores when there are: :mod:`fishexp.parallel`,
the same numbers on any worker count) and keeps the lowest few. A failed descent keeps its last
good iterate and ranks after every run that can go on.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from fishexp import parallel

#: ``advance(i, iterations)``: run ``i`` on by up to ``iterations`` (``None``: to its end), its state.
Advance = Callable[[int, int | None], dict[str, Any]]


class Ranked(Protocol):
    """What the ranking reads of a descent."""

    @property
    def objective(self) -> float: ...
    @property
    def error(self) -> Exception | None: ...


def rank_key(run: Ranked, index: int) -> tuple[bool, float, int]:
    """Sort key: runs that can go on first, then by objective (non-finite last), then by index."""
    J = float(run.objective)
    return (run.error is not None or not np.isfinite(J), J if np.isfinite(J) else np.inf, index)


def halved(
    runs: Sequence[Any],
    rounds: Sequence[tuple[int | None, int]],
    advance: Advance,
    workers: int,
) -> list[int]:
    """The indices of ``runs`` left after ``rounds`` of ``(iterations, survivors)``, best first.

    ``advance(i, iterations)`` runs ``runs[i]`` on by up to ``iterations`` (``None``: to its end)
    and returns its state, which updates ``runs[i]`` here (a forked worker's run is a copy)."""
    alive = list(range(len(runs)))
    for iterations, keep in rounds:
        states = parallel.map_ordered(functools.partial(_step, advance, iterations), alive, workers)
        for i, st in zip(alive, states, strict=True):
            vars(runs[i]).update(st)
        alive = sorted(alive, key=lambda i: rank_key(runs[i], i))[:max(int(keep), 1)]
    return alive


def _step(advance: Advance, iterations: int | None, i: int) -> dict[str, Any]:
    return advance(i, iterations)
