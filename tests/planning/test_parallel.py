"""Candidates on several cores (fishexp.planning.parallel): the same results in the same order as
one process, errors raised here, no worker left behind, and the plan independent of the count."""

from __future__ import annotations

import dataclasses
import os
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fishexp
from fishexp import build
from fishexp.planning import parallel, solve
from fishexp.planning.problem import PlanningError
from tests.helpers import EXPERIMENTS


def no_children_left() -> bool:
    try:
        os.waitpid(-1, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


@settings(max_examples=15, deadline=None)
@given(n=st.integers(0, 9), workers=st.integers(1, 4))
def test_results_come_back_in_order_and_equal_to_the_serial_loop(n: int, workers: int) -> None:
    items = [np.arange(i, i + 3, dtype=float) for i in range(n)]
    out = parallel.map_ordered(lambda x: (os.getpid(), x * 2.0), items, workers)
    assert [list(v) for _, v in out] == [list(x * 2.0) for x in items]
    # Item i is computed by process i % workers (this one takes 0, w, 2w, ...).
    used = min(workers, n)
    if used > 1:
        assert {pid for pid, _ in out[0::used]} == {os.getpid()}
        assert all(pid != os.getpid() for pid, _ in out[1::used])
    assert no_children_left()


def test_a_workers_exception_is_raised_here_with_its_type_and_message() -> None:
    def fn(x: int) -> int:
        if x == 3:  # worker 1 of 2 computes items 1, 3, 5
            raise PlanningError(f"item {x} failed")
        return x

    with pytest.raises(PlanningError, match="item 3 failed"):
        parallel.map_ordered(fn, list(range(6)), 2)
    assert no_children_left()


def test_an_exception_in_this_process_share_stops_the_workers() -> None:
    def fn(x: int) -> int:
        if x == 0:
            raise KeyboardInterrupt  # as Ctrl-C in this process's share
        return x

    with pytest.raises(KeyboardInterrupt):
        parallel.map_ordered(fn, list(range(6)), 3)
    assert no_children_left()


def test_a_result_that_does_not_pickle_is_a_clear_error() -> None:
    with pytest.raises(RuntimeError, match="does not pickle"):
        parallel.map_ordered(lambda x: (lambda: x), [1, 2], 2)
    assert no_children_left()


def test_no_workers_of_our_own_off_the_main_thread() -> None:
    seen: list[int] = []
    t = threading.Thread(target=lambda: seen.append(parallel.available_workers()))
    t.start()
    t.join()
    assert seen == [1]
    assert parallel.workers(3) == 3
    with pytest.raises(ValueError, match="at least 1"):
        parallel.workers(0)


def problem(name: str, *overrides: str):
    spec = fishexp.load_spec(EXPERIMENTS / name, list(overrides))
    return build.plan_problem(spec), build.plan_options(spec)


@pytest.mark.parametrize("name, overrides", [
    ("paper.yaml", ("plan.max_iterations=20",)),  # the multi-start
    ("physical.yaml", ("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=30")),  # search
])
def test_the_plan_is_the_same_on_one_core_and_on_two(name: str, overrides: tuple[str, ...]) -> None:
    p, opts = problem(name, *overrides)
    one = solve(p, dataclasses.replace(opts, workers=1))
    two = solve(p, dataclasses.replace(opts, workers=2))
    np.testing.assert_array_equal(one.z, two.z)
    np.testing.assert_array_equal(one.w, two.w)
    assert [h["objective"] for h in one.history] == [h["objective"] for h in two.history]
    assert one.info.get("stages") == two.info.get("stages")
    assert no_children_left()
