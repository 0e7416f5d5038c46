"""Candidates on several cores (fishexp.parallel): the same results in the same order as
one process, errors raised here, no worker left behind, and the plan independent of the count."""

from __future__ import annotations

import dataclasses
import os
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fishexp import parallel
from fishexp.planning import solve
from fishexp.planning.problem import PlanningError
from tests.helpers import plan_setup


def no_children_left() -> bool:
    """No child process of ours but multiprocessing's own servers (a forkserver, its tracker)."""
    from multiprocessing import forkserver, resource_tracker

    servers = {getattr(forkserver._forkserver, "_forkserver_pid", None),
               getattr(resource_tracker._resource_tracker, "_pid", None)}
    if not os.path.exists("/proc/self/task"):  # not Linux: no child at all, or a server there
        try:
            os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return True
        return bool(servers - {None})
    pids = set()
    for task in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{task}/children") as f:
            pids |= {int(p) for p in f.read().split()}
    return not (pids - servers)


@settings(max_examples=15, deadline=None)
@given(n=st.integers(0, 9), workers=st.integers(1, 4))
def test_results_come_back_in_order_and_equal_to_the_serial_loop(n: int, workers: int) -> None:
    items = [np.arange(i, i + 3, dtype=float) for i in range(n)]
    out = parallel.map_ordered(lambda x: x * 2.0, items, workers)
    assert [list(v) for v in out] == [list(x * 2.0) for x in items]
    assert no_children_left()


def test_every_process_takes_the_next_item_as_it_becomes_free() -> None:
    import time

    def fn(x: float) -> int:
        time.sleep(x)
        return os.getpid()

    # One long item first: this process is busy with it while the worker takes all the others.
    pids = parallel.map_ordered(fn, [0.6] + [0.02] * 6, 2)
    assert len(set(pids)) == 2
    assert sum(p != pids[0] for p in pids) >= 5
    assert no_children_left()


def test_a_workers_exception_is_raised_here_with_its_type_and_message() -> None:
    def fn(x: int) -> int:
        if os.getpid() != parent:
            raise PlanningError(f"item {x} failed in a worker")
        import time

        time.sleep(0.05)  # leaves items for the worker
        return x

    parent = os.getpid()
    with pytest.raises(PlanningError, match=r"item \d failed in a worker"):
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


def test_a_worker_ignores_ctrl_c_and_this_process_keeps_its_handler() -> None:
    import signal
    import time

    handler = signal.getsignal(signal.SIGINT)

    def fn(x: int) -> int:
        if os.getpid() != parent:
            os.kill(os.getpid(), signal.SIGINT)  # a Ctrl-C that reaches the worker
            time.sleep(0.01)
        else:
            time.sleep(0.05)  # leaves items for the worker
        return x * 3

    parent = os.getpid()
    assert parallel.map_ordered(fn, list(range(6)), 2) == [0, 3, 6, 9, 12, 15]
    assert signal.getsignal(signal.SIGINT) is handler
    assert no_children_left()


def test_a_result_that_does_not_pickle_is_a_clear_error() -> None:
    import time

    def fn(x: int):  # a closure: it cannot cross a process boundary
        time.sleep(0.05)  # leaves items for the worker
        return lambda: x

    with pytest.raises(RuntimeError, match="does not pickle"):
        parallel.map_ordered(fn, [1, 2, 3, 4], 2)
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


def test_no_workers_of_our_own_inside_a_sweeps_worker_process() -> None:
    import concurrent.futures as cf
    import multiprocessing as mp

    # The sweep's process pool (forkserver) already puts a case on every core.
    with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("forkserver")) as ex:
        assert ex.submit(parallel.available_workers).result() == 1


def problem(name: str, *overrides: str):
    return plan_setup(name, *overrides)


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


def test_the_pdf_guesses_are_the_same_rolled_out_in_one_group_or_two() -> None:
    from fishexp.planning.options import GuessOptions
    from fishexp.planning.rollout import pdf_guesses

    p, _ = problem("mixture.yaml", "plan.horizon=100")
    one, two = pdf_guesses(p, GuessOptions(), True, 1), pdf_guesses(p, GuessOptions(), True, 2)
    assert [g.name for g in one] == [g.name for g in two] and len(one) > 10
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a.z, b.z)
        np.testing.assert_array_equal(a.w, b.w)
    assert no_children_left()
