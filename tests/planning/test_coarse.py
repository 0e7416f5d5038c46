"""The finalists' coarse polish (SearchOptions.polish_coarsen): all harmonics on a grid with held
rates, before the polish on the problem's grid, recorded as a stage and counted in the budget."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from fishexp.planning import extrapolation, plan_metrics, search, solve
from fishexp.planning.coarse import polish_factor
from fishexp.planning.options import SearchOptions
from fishexp.planning.problem import objective_parts
from tests.helpers import plan_setup, searched_plan


def physical(*overrides: str):
    return plan_setup("physical.yaml", *overrides)


@pytest.mark.parametrize(("horizon", "requested", "expected"), [
    (600.0, 4, 4),    # mixture.yaml: N = 1200 -> 300 intervals of 2 s
    (100.0, 4, 2),    # N = 200: four would leave 50 < min_samples = 60
    (50.0, 4, 1),     # N = 100: even two leaves 50
    (100.5, 4, 1),    # N = 201: no factor divides it
    (600.0, 1, 1),    # off
])
def test_the_coarsening_divides_the_horizon_and_leaves_enough_samples(horizon, requested, expected) -> None:
    p, _ = physical(f"plan.horizon={horizon}")
    assert polish_factor(p, requested, SearchOptions().min_samples) == expected


def test_the_options_are_checked() -> None:
    for bad in ({"polish_coarsen": 0}, {"polish_tolerance": 0.0}, {"polish_fine_iterations": 0},
                {"polish_extrapolate_every": -1}):
        with pytest.raises(ValueError, match="polish_"):
            SearchOptions(**bad)


def test_the_coarse_polish_is_a_stage_of_its_own_within_the_budget() -> None:
    # N = 200 at K = 8: the stages take 40 of the 60 iterations, the coarse polish (rates held
    # over two samples) at most 60 - 40 - 10, the fine polish the rest.
    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=60")
    r, m, events = searched_plan(p, opts)
    n = len(opts.search.stages)
    after = ["coarse_polish", "coarse_polish_done", "polish", "polish_done"]
    assert [e["event"] for e in events] == ["stage", "stage_done"] * n + after
    coarse = m["stages"][-1]
    assert len(m["stages"]) == n + 1 and coarse["coarse_polish"] is True and coarse["kept"] is True
    assert (coarse["harmonics"], coarse["coarsen"], coarse["dt"]) == (8, 2, 2 * p.dt)
    assert 1 <= coarse["iterations"] <= 60 - sum(s["iterations"] for s in m["stages"][:-1]) - 10
    assert events[2 * n]["coarsen"] == 2
    # Four finalists enter, two survive the halving (after 10 coarse iterations) and are polished.
    entered, survived = events[2 * n + 1]["finalists"], events[2 * n + 1]["survivors"]
    assert len(entered) == opts.search.stages[-1][2] == 4 and survived == m["search_finalists"]
    assert len(survived) == opts.search.polish_halving[-1][1] == 2 and set(survived) <= set(entered)
    ranked = sorted((c for c in m["search_candidates"] if "rank_coarse" in c), key=lambda c: c["rank_coarse"])
    assert [c["guess"] for c in ranked] == [*survived, *(g for g in entered if g not in survived)]
    cut = [c for c in ranked if c["guess"] not in survived]
    assert all(c["coarse_iterations"] <= opts.search.polish_halving[0][0] for c in cut)
    # (the survivors led when the others were cut, and a descent only goes down)
    assert min(c["objective_coarse"] for c in cut) >= max(c["objective_coarse"] for c in ranked[:2])
    # Every iteration counts: the stages', the coarse polish's and the fine polish's.
    assert m["search_iterations"] == sum(s["iterations"] for s in m["stages"])
    assert r.iterations + m["search_iterations"] <= 60
    # The coarse plan is a fine plan with held rates: its J on the fine grid is its coarse J but
    # for the trapezoid rule of c_k.
    assert coarse["objective_full"] == pytest.approx(coarse["objective"], rel=0.02)
    # The fine polish starts from it and ends no higher; the plan is in its boxes.
    winner = next(c for c in m["search_candidates"] if c["guess"] == m["initial_guess"])
    assert winner["objective_polished"] <= coarse["objective_full"] * (1 + 1e-12)
    assert objective_parts(p, r.z, r.w).objective == pytest.approx(r.objective, rel=1e-12)
    assert m["max_input_violation"] == 0.0 and m["max_rate_violation"] == 0.0


def test_without_the_coarse_polish_the_stages_are_the_searchs() -> None:
    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=60")
    off = replace(opts, search=replace(opts.search, polish_coarsen=1))
    _, m, events = searched_plan(p, off)
    assert not any(s.get("coarse_polish") for s in m["stages"])
    assert len(m["stages"]) == len(opts.search.stages)
    assert "coarse_polish" not in [e["event"] for e in events]


@pytest.mark.parametrize("every", [5, 0])
def test_the_coarse_polish_alone_makes_pattern_moves(every: int, monkeypatch: pytest.MonkeyPatch) -> None:
    grids: list[float] = []
    real = extrapolation.pattern_move

    def spy(ctx: Any, *rest: Any) -> Any:
        grids.append(ctx.problem.dt)
        return real(ctx, *rest)

    monkeypatch.setattr(extrapolation, "pattern_move", spy)  # (one worker: the calls are seen here)
    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=60")
    opts = replace(opts, workers=1, search=replace(opts.search, polish_extrapolate_every=every))
    _, m, _ = searched_plan(p, opts)
    coarse = m["stages"][-1]
    assert coarse["coarse_polish"] is True
    if every:
        # Only on the coarse grid, and at most one per `every` iterations of each finalist.
        assert grids and set(grids) == {coarse["dt"]}
        entered = sum("rank_coarse" in c for c in m["search_candidates"])
        assert len(grids) <= entered * (opts.max_iterations // every)
    else:
        assert grids == []


def test_a_budget_without_room_skips_it() -> None:
    # 30 iterations: the stages take 22, leaving fewer than polish_fine_iterations + 1.
    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=30")
    assert search.use_search(p, opts)
    m = plan_metrics(p, solve(p, opts))
    assert not any(s.get("coarse_polish") for s in m["stages"])
    assert np.isfinite(m["objective"])


def test_the_riccati_search_has_its_coarse_polish_and_ends_in_its_boxes() -> None:
    # (RiccatiOptions.search_polish_coarsen: its coarse polish, as newton's, since b1f9415)
    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=80",
                       "plan.descent=riccati")
    assert search.use_search(p, opts)
    r = solve(p, opts)
    m = plan_metrics(p, r)
    coarse = m["stages"][-1]
    assert coarse["coarse_polish"] is True and coarse["coarsen"] == 2
    assert r.iterations + m["search_iterations"] <= 80
    # Its two finalists are not halved: both are polished on the problem's grid.
    assert len(m["search_finalists"]) == opts.riccati.search_stages[-1][2] == 2
    # riccati's own projection does not saturate: the plan it keeps is put in its boxes.
    assert m["max_input_violation"] == 0.0 and m["max_rate_violation"] == 0.0
    assert objective_parts(p, r.z, r.w).objective == pytest.approx(r.objective, rel=1e-12)


def test_the_riccati_search_without_its_coarse_polish_keeps_the_old_route() -> None:
    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=80",
                       "plan.descent=riccati")
    off = replace(opts, riccati=replace(opts.riccati, search_polish_coarsen=1))
    m = plan_metrics(p, solve(p, off))
    assert m["stages"] and not any(s.get("coarse_polish") for s in m["stages"])
    assert len(m["search_finalists"]) == 2


class _Straight:
    """A stand-in coarse descent that ends on a poor plan: rates zero (the fish swims straight
    out of its PDF), one iteration."""

    def __init__(self, ctx, z, w) -> None:
        self.w = np.zeros_like(w)
        self.z = ctx.hz.rollout(ctx.problem.z0, self.w)
        self.objective = objective_parts(ctx.problem, self.z, self.w).objective
        self.history: list[dict] = [{}]
        self.done: str | None = None
        self.error = None

    def iterate(self) -> None:
        self.history.append({})
        self.done = "stopped"

    def state(self) -> dict:
        return dict(vars(self))


def test_a_coarse_plan_worse_than_its_finalist_is_not_kept() -> None:
    from fishexp.planning.coarse import coarse_polished
    from fishexp.planning.pto import _Context
    from fishexp.planning.rollout import pdf_guesses

    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=60")
    ctx = _Context(p, opts)
    g = min(pdf_guesses(p, opts.search.guesses, True), key=lambda g: objective_parts(p, g.z, g.w).objective)
    before = search.Finalist(g.name, g.z, g.w, [])
    (after,), records, _ = coarse_polished(ctx, [before], _Context, _Straight)
    stage = after.stages[-1]
    assert stage["coarse_polish"] and stage["kept"] is False and stage["iterations"] == 1
    assert [(r["guess"], r["coarse_iterations"], r["rank_coarse"]) for r in records] == [(g.name, 1, 0)]
    # The finalist goes on as it was, its own J recorded; the iteration spent still counts.
    np.testing.assert_array_equal(after.w, g.w)
    assert stage["objective_full"] == objective_parts(p, g.z, g.w).objective and after.iterations == 1


class _Scripted:
    """A stand-in coarse descent whose objective is the plan's mean rate; it fails on its first
    iteration when that is below zero (the failure keeps the last good iterate's J)."""

    def __init__(self, ctx, z, w) -> None:
        self.z, self.w = z, w
        self.objective = float(np.mean(w))
        self.history: list[dict] = [{}]
        self.done: str | None = None
        self.error: Exception | None = None

    def iterate(self) -> None:
        self.history.append({})
        if self.objective < 0:
            self.error, self.done = RuntimeError("diverged"), "failed"

    def state(self) -> dict:
        return dict(vars(self))


def test_the_halving_keeps_the_lowest_that_can_go_on() -> None:
    from fishexp.planning.coarse import coarse_polished
    from fishexp.planning.pto import _Context

    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=60")
    opts = replace(opts, workers=1)
    ctx = _Context(p, opts)
    # Constant rates (rad/s) -2e-4 (fails), 3e-4, 1e-4, 2e-4: the two lowest that do not fail go on,
    # and the failed one ranks last, below the one cut.
    finalists = []
    for k, c in enumerate((-2e-4, 3e-4, 1e-4, 2e-4)):
        w = np.full((p.n_intervals, 2), c)
        finalists.append(search.Finalist(f"f{k}", ctx.hz.rollout(p.z0, w), w, []))
    survived, records, _ = coarse_polished(ctx, finalists, _Context, _Scripted)
    assert [f.name for f in survived] == ["f2", "f3"]
    assert [(r["guess"], r["rank_coarse"]) for r in records] == [("f2", 0), ("f3", 1), ("f1", 2), ("f0", 3)]
    # The cut one ran the first round's ten iterations, the failed one stopped at its first, the
    # survivors went on to the budget (60 but the fine polish's 10).
    assert {r["guess"]: r["coarse_iterations"] for r in records} == {"f0": 1, "f1": 10, "f2": 50, "f3": 50}
