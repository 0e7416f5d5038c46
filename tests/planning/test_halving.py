"""Successive halving over descents (fishexp.planning.halving): the multi-start's rounds and the
coarse polish's."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fishexp.planning.halving import halved


class _Descent:
    """A stand-in descent: its objective falls by ``rate`` per iteration; it fails (keeping its
    last J) at iteration ``fail_at``."""

    def __init__(self, J0: float, rate: float, fail_at: int | None = None) -> None:
        self.objective, self.rate, self.fail_at = J0, rate, fail_at
        self.iterations = 0
        self.error: Exception | None = None

    def run_on(self, iterations: int | None) -> dict[str, Any]:
        for _ in range(10 if iterations is None else iterations):
            if self.error is not None:
                break
            self.iterations += 1
            if self.iterations == self.fail_at:
                self.error = RuntimeError("diverged")
                break
            self.objective -= self.rate
        return dict(vars(self))


def _halve(runs: list[_Descent], rounds: Any, workers: int) -> list[int]:
    return halved(runs, rounds, lambda i, it: runs[i].run_on(it), workers)


def test_the_lowest_after_each_round_go_on_and_the_failed_rank_last() -> None:
    # After 2 iterations: 0.8 (fails then, keeping 0.9), 0.6, 0.8, 0.4; the two lowest that can go on.
    runs = [_Descent(1.0, 0.1, fail_at=2), _Descent(1.0, 0.2), _Descent(1.0, 0.1), _Descent(1.0, 0.3)]
    assert _halve(runs, [(2, 2), (None, 2)], workers=1) == [3, 1]
    assert [r.iterations for r in runs] == [2, 12, 2, 12]  # the cut stopped; survivors ran on
    # All failed: still ranked, by their last good J.
    failed = [_Descent(1.0, 0.1, fail_at=1), _Descent(0.5, 0.1, fail_at=1)]
    assert _halve(failed, [(3, 1)], workers=1) == [1]


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(0.1, 2.0), st.floats(0.0, 0.05)), min_size=1, max_size=6),
       st.lists(st.tuples(st.integers(1, 4), st.integers(1, 6)), min_size=1, max_size=3))
def test_survivors_are_the_lowest_and_never_more_than_asked(specs: list[tuple[float, float]],
                                                             rounds: list[tuple[int, int]]) -> None:
    runs = [_Descent(J0, rate) for J0, rate in specs]
    alive = _halve(runs, rounds, workers=1)
    assert 1 <= len(alive) <= min(len(runs), min(k for _, k in rounds))
    objectives = [runs[i].objective for i in alive]
    assert objectives == sorted(objectives)


def test_the_worker_count_changes_nothing() -> None:
    # (two workers: the runs advance in forked processes and come back as their states)
    made = [[_Descent(1.0 + 0.01 * k, 0.01 * (k % 3)) for k in range(5)] for _ in range(2)]
    alive = [_halve(runs, [(3, 3), (2, 1)], workers) for runs, workers in zip(made, (1, 2), strict=True)]
    assert alive[0] == alive[1] == [2]  # 1.02 - 5 * 0.02: the lowest
    assert [vars(r) for r in made[0]] == [vars(r) for r in made[1]]
    assert made[1][2].iterations == 5 and made[1][2].objective == pytest.approx(0.92)
