"""The SIGINT handler of :mod:`fishexp.interrupts`: a Ctrl-C swallowed by a solver is still seen,
and a second one while the first unwinds does not interrupt the clean-up."""

from __future__ import annotations

import os
import signal
import sys

import pytest

from fishexp import interrupts


def test_a_swallowed_interrupt_is_raised_at_the_next_check() -> None:
    with interrupts.catching():
        try:
            os.kill(os.getpid(), signal.SIGINT)
            signal.getsignal(signal.SIGINT)  # let the handler run
        except KeyboardInterrupt:
            pass  # what a C solver would swallow
        with pytest.raises(KeyboardInterrupt):
            interrupts.check()
    interrupts.check()  # outside the block the request is gone


def test_a_second_interrupt_while_unwinding_is_ignored() -> None:
    cleaned = False
    with pytest.raises(KeyboardInterrupt), interrupts.catching():
        try:
            os.kill(os.getpid(), signal.SIGINT)
            signal.getsignal(signal.SIGINT)
        finally:
            os.kill(os.getpid(), signal.SIGINT)  # the second one, during the clean-up
            signal.getsignal(signal.SIGINT)
            cleaned = True
    assert cleaned


def test_a_second_interrupt_after_a_nested_block_is_still_ignored() -> None:
    # A sweep's serial case runs in its own catching() inside the sweep's: the case's exit must
    # not forget the first Ctrl-C, or the second would interrupt the sweep's closing report.
    reported = False
    with pytest.raises(KeyboardInterrupt), interrupts.catching():
        try:
            with interrupts.catching():  # the case
                os.kill(os.getpid(), signal.SIGINT)
                signal.getsignal(signal.SIGINT)
        finally:
            os.kill(os.getpid(), signal.SIGINT)  # during the sweep's clean-up
            signal.getsignal(signal.SIGINT)
            reported = True
    assert reported
    interrupts.check()  # after the outermost block the request is gone


def test_an_interrupt_python_cannot_raise_is_quiet_and_raised_at_the_next_check(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Ctrl-C landing in a finaliser (a garbage-collector callback in a sweep's wait): Python
    # prints "Exception ignored in ..." with a traceback and drops the KeyboardInterrupt.
    class Finalised:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            signal.getsignal(signal.SIGINT)

    printed: list[object] = []  # what would be printed as "Exception ignored in ..."
    monkeypatch.setattr(sys, "unraisablehook", printed.append)
    with interrupts.catching():
        Finalised()  # (freed at once: the handler runs inside __del__)
        assert printed == []
        with pytest.raises(KeyboardInterrupt):
            interrupts.check()
