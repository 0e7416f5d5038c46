"""Pattern moves of a crawling PTO descent (PtoOptions.extrapolate_every,
SearchOptions.polish_extrapolate_every): a move lowers J or is not taken, keeps the plan a
trajectory of the dynamics inside its boxes, and is not an iteration."""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from fishexp.planning import extrapolation, guesses, pto, solve
from fishexp.planning.options import PtoOptions
from fishexp.planning.problem import objective_parts
from tests.helpers import plan_setup


def short_physical(**options: Any) -> tuple[Any, PtoOptions]:
    """physical.yaml over 50 s (N = 100: no global search), one start."""
    p, opts = plan_setup("physical.yaml", "plan.horizon=50", "plan.harmonics=8")
    return p, replace(opts, starts=1, **options)


def in_boxes(problem: Any, z: np.ndarray, w: np.ndarray) -> bool:
    box = problem.box
    return box.box_violation(z[:, 6:8]) == 0.0 and box.rate_violation(w) == 0.0


def test_a_plan_halfway_along_a_step_moves_on_and_stays_a_trajectory_in_its_boxes() -> None:
    p, opts = short_physical(max_iterations=20)
    ctx = pto._Context(p, opts)
    run = pto._Run(ctx, *guesses.starts(p, None, ctx.hz, by_priority=False, limit=1)[0])
    run.iterate()
    z_from, w_from = run.z, run.w
    run.iterate()
    assert run.done is None and run.gains is not None
    # Halfway along the second step (J falls all along it): moving on the way it came lowers J.
    z, w = ctx.project((z_from + run.z) / 2, (w_from + run.w) / 2, run.gains)
    half = objective_parts(p, z, w)
    moved = extrapolation.pattern_move(ctx, z, w, half, z_from, w_from, run.gains, 6)
    assert moved is not None
    zm, wm, parts = moved
    assert parts.objective < half.objective
    assert parts.objective == objective_parts(p, zm, wm).objective
    assert np.max(np.abs(ctx.hz.rollout(p.z0, wm) - zm)) < 1e-9
    assert in_boxes(p, zm, wm)


def test_a_move_that_would_raise_J_is_not_taken() -> None:
    p, opts = short_physical(max_iterations=20)
    ctx = pto._Context(p, opts)
    run = pto._Run(ctx, *guesses.starts(p, None, ctx.hz, by_priority=False, limit=1)[0])
    z_start, w_start, parts_start = run.z, run.w, run.parts
    for _ in range(3):
        run.iterate()
    # Back along the descent's own way: from its plan toward the initial guess.
    assert extrapolation.pattern_move(ctx, z_start, w_start, parts_start, run.z, run.w, run.gains, 6) is None


def test_moves_add_no_iterations_and_the_history_stays_monotone(monkeypatch: pytest.MonkeyPatch) -> None:
    taken: list[tuple[float, float]] = []
    real = extrapolation.pattern_move

    def spy(ctx: Any, z: Any, w: Any, parts: Any, *rest: Any) -> Any:
        moved = real(ctx, z, w, parts, *rest)
        if moved is not None:
            taken.append((parts.objective, moved[2].objective))
        return moved

    monkeypatch.setattr(extrapolation, "pattern_move", spy)
    # On the grid where the moves work, the coarse polish's (physical.yaml with rates held 2 s,
    # N = 150, no search): 8 of 20 moves taken. On the 50 s problem above they are rare (on
    # one machine none in 30 iterations, one of 22 tried in 60).
    p, opts = plan_setup("physical.yaml", "plan.dt=2.0", "plan.substeps=8")
    opts = replace(opts, starts=1, max_iterations=40, extrapolate_every=2, tolerance=1e-12)
    r = solve(p, opts)
    J = [h["objective"] for h in r.history]
    assert taken and all(after < before for before, after in taken)
    assert len(r.history) <= opts.max_iterations + 1
    assert all(b <= a for a, b in itertools.pairwise(J))
    assert J[-1] == pytest.approx(objective_parts(p, r.z, r.w).objective, rel=1e-12)
    assert in_boxes(p, r.z, r.w)


def test_off_by_default_and_the_options_are_checked() -> None:
    base: dict[str, Any] = {"descent": "newton", "max_iterations": 1, "tolerance": 1e-6, "starts": 1,
                            "jit": False}
    assert PtoOptions(**base).extrapolate_every == 0
    for bad in ({"extrapolate_every": -1}, {"extrapolate_tries": 0}):
        with pytest.raises(ValueError, match="extrapolate_"):
            PtoOptions(**base, **bad)
