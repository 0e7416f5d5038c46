"""Global search before polish (issue 11 item 1, SPEC §4): PDF-shaped guesses, coarse-to-fine
stages, and what the search did recorded in the metrics."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import fishexp
from fishexp.planning import plan_metrics, search, solve
from fishexp.planning.dynamics import horizon
from fishexp.planning.options import GuessOptions, SearchOptions
from fishexp.planning.problem import objective_parts
from fishexp.planning.rollout import pdf_guesses
from tests.helpers import EXPERIMENTS, plan_setup, searched_plan


def physical(*overrides: str):
    return plan_setup("physical.yaml", *overrides)


def test_guesses_are_feasible_and_swim_the_pdf() -> None:
    p, _ = physical("plan.horizon=100")
    gs = pdf_guesses(p, GuessOptions(), True)
    assert len(gs) >= 12 and len({g.name for g in gs}) == len(gs)
    for g in gs:
        assert np.all(np.isfinite(g.z)) and g.z.shape == (p.n_intervals + 1, 8)
        assert p.box.box_violation(g.z[:, 6:8]) == 0.0 and p.box.rate_violation(g.w) == 0.0
        np.testing.assert_allclose(g.z[0], p.z0)
    # Each guess is a true trajectory of the planner's dynamics under its rates.
    hz, _ = horizon(p.model, p.inputs, p.dt, p.substeps, p.n_intervals, True)
    for g in gs[:3]:
        np.testing.assert_allclose(hz.rollout(p.z0, g.w), g.z, rtol=0, atol=1e-9)
    # Swimming the PDF: the best of them covers it better than the best constant-turn guess.
    best_pdf = min(objective_parts(p, g.z, g.w).ergodic_metric for g in gs)
    turns = search.constant_turn_guesses(p, hz, 3)
    assert best_pdf < min(objective_parts(p, g.z, g.w).ergodic_metric for g in turns)


def test_a_coarse_stage_is_the_fine_plan_with_held_rates() -> None:
    p, _ = physical("plan.horizon=100")
    coarse = search.stage_problem(p, 8, 4)
    assert coarse.n_intervals == p.n_intervals // 4 and coarse.basis.K == 8
    np.testing.assert_array_equal(coarse.phi, p.phi[:9, :9])
    hz_c, _ = horizon(coarse.model, coarse.inputs, coarse.dt, coarse.substeps, coarse.n_intervals, True)
    hz_f, _ = horizon(p.model, p.inputs, p.dt, p.substeps, p.n_intervals, True)
    nc = coarse.n_intervals
    w = np.column_stack([0.3 * np.sin(np.arange(nc) / 5.0), np.full(nc, 0.01)])
    zc = hz_c.rollout(p.z0, w)
    zf = hz_f.rollout(p.z0, np.repeat(w, 4, axis=0))
    np.testing.assert_allclose(zf[::4], zc, rtol=0, atol=1e-10)


def test_a_floored_stage_keeps_the_fish_swimming_but_starts_where_it_is() -> None:
    p, _ = mixture()
    lo, hi = p.box.lower[1], p.box.upper[1]  # alpha_a, rad
    floored = search.stage_problem(p, 8, 2, thrust_floor=0.5)
    assert floored.box.lower[1] == pytest.approx(lo + 0.5 * (hi - lo))
    assert floored.box.lower[0] == p.box.lower[0] and floored.box.upper == p.box.upper
    assert search.stage_problem(p, 8, 2).box == p.box  # no floor: the problem's box
    # Never above the initial thrust: the start stays inside the stage's box.
    q, _ = mixture("plan.initial_state.alpha_a_deg=5")
    assert search.stage_problem(q, 8, 2, thrust_floor=0.5).box.lower[1] == pytest.approx(q.z0[7])
    assert np.all(q.z0[6:8] >= search.stage_problem(q, 8, 2, thrust_floor=0.9).box.lo)
    assert search.applied_floor(q, 0.5) == pytest.approx((q.z0[7] - lo) / (hi - lo))
    with pytest.raises(ValueError, match="thrust_floor"):
        SearchOptions(thrust_floor=1.0)  # a box of zero width


def test_a_fish_starting_on_its_lowest_thrust_gets_no_floored_twins() -> None:
    p, opts = mixture("plan.horizon=100", "plan.initial_state.alpha_a_deg=1.2", "plan.max_iterations=20")
    assert search.use_search(p, opts) and search.applied_floor(p, opts.search.thrust_floor) == 0.0
    r = solve(p, opts)
    names = [c["guess"] for c in r.info["search_candidates"]]
    assert any(n.startswith("tour-") for n in names) and not any("+floor" in n for n in names)
    assert all(st["thrust_floor"] == 0.0 for st in r.info["stages"])


def test_global_search_is_recorded_in_the_metrics() -> None:
    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=30")
    assert p.n_intervals == 200 and search.use_search(p, opts)
    seen: list[dict[str, float]] = []
    r = solve(p, opts, seen.append)
    m = plan_metrics(p, r)
    assert isinstance(m["initial_guess"], str) and m["initial_guess"]
    assert m["initial_guess"] in {c["guess"] for c in m["search_candidates"]}
    keys = {"harmonics", "coarsen", "iterations", "objective"}
    assert m["stages"] and all(keys <= set(s) for s in m["stages"])
    assert [s["harmonics"] for s in m["stages"]] == sorted(s["harmonics"] for s in m["stages"])
    assert m["stages"][-1]["harmonics"] <= 8
    # The search's iterations count against the budget; the history is the polish's.
    assert m["search_iterations"] == sum(s["iterations"] for s in m["stages"])
    assert r.iterations + m["search_iterations"] <= 30
    assert len(seen) == len(r.history)
    assert m["max_input_violation"] == 0.0 and m["max_rate_violation"] == 0.0
    assert m["max_domain_violation"] <= 1e-9
    path = float(np.sum(np.hypot(*np.diff(r.z[:, 3:5], axis=0).T)))
    assert m["path_length_m"] == pytest.approx(path, rel=1e-12) and path > 0
    # The objective is that of the returned plan.
    assert objective_parts(p, r.z, r.w).objective == pytest.approx(r.objective, rel=1e-12)


def test_the_search_reports_each_stage_and_the_finalists_as_it_goes() -> None:
    # A mixture plan searches for ~10 s before the polish's first iteration: a caller (the CLI)
    # hears of each stage as it starts and ends, and of the finalists' polish.
    p, opts = physical("plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=30")
    r, m, events = searched_plan(p, opts)
    n = len(opts.search.stages)
    kinds = [e["event"] for e in events]
    assert kinds == ["stage", "stage_done"] * n + ["polish", "polish_done"]
    for i, st in enumerate(m["stages"]):
        start, end = events[2 * i], events[2 * i + 1]
        assert start["stage"] == end["stage"] == i + 1 and start["stages"] == n
        assert (start["harmonics"], start["coarsen"], start["candidates"]) == (
            st["harmonics"], st["coarsen"], st["candidates"])
        # The best of the stage by the full objective, as the candidates' records rank them.
        ranked = [c for c in m["search_candidates"] if f"rank_stage{i + 1}" in c]
        assert len(ranked) == st["candidates"]
        best = min(ranked, key=lambda c: c[f"rank_stage{i + 1}"])
        assert end["best_guess"] == best["guess"]
        assert end["best_objective"] == best[f"objective_stage{i + 1}"]
    assert [e["time_s"] for e in events[1:2 * n:2]] == sorted(e["time_s"] for e in events[1:2 * n:2])
    polish, done = events[-2:]
    assert polish["finalists"] == done["finalists"] == m["search_finalists"]
    assert polish["harmonics"] == 8 and done["winner"] == m["initial_guess"]
    assert min(done["objectives"]) == pytest.approx(r.objective, rel=1e-12)


def test_every_finalist_is_polished_and_the_lowest_kept_whatever_the_workers() -> None:
    from dataclasses import replace

    p, opts = mixture("plan.horizon=100", "plan.max_iterations=30")
    stages = (*opts.search.stages[:-1], (*opts.search.stages[-1][:2], 2))
    opts = replace(opts, search=replace(opts.search, stages=stages))
    seen: list[dict[str, float]] = []
    r = solve(p, opts, seen.append)
    m = plan_metrics(p, r)
    assert len(m["search_finalists"]) == 2 and m["initial_guess"] in m["search_finalists"]
    polished = {c["guess"]: c["objective_polished"] for c in m["search_candidates"]
                if "objective_polished" in c}
    assert set(polished) == set(m["search_finalists"])
    assert r.objective == pytest.approx(min(polished.values()), rel=1e-12)
    assert polished[m["initial_guess"]] == pytest.approx(r.objective, rel=1e-12)
    # The winner's budget and history, as with one finalist.
    assert r.iterations + m["search_iterations"] <= 30 and len(seen) == len(r.history)
    record = next(c for c in m["search_candidates"] if c["guess"] == m["initial_guess"])
    assert record["polish_iterations"] == r.iterations and record["polish_error"] is None
    # The finalists' polish on one core or several: the same plan.
    r1 = solve(p, replace(opts, workers=1))
    assert r1.info["initial_guess"] == m["initial_guess"]
    np.testing.assert_array_equal(r1.w, r.w)


def test_riccati_finalists_are_compared_as_kept_after_the_projection_into_their_boxes(monkeypatch) -> None:
    # riccati's descent does not saturate: its plan ends with one projection into the boxes,
    # which changes J. The winner must be the finalist lowest *after* it (it was chosen before).
    from dataclasses import replace as dc_replace

    from fishexp.planning import pto

    p, opts = mixture("plan.horizon=100", "plan.max_iterations=40", "plan.descent=riccati")
    highest: list[float] = []

    def reversed_by_projection(ctx: pto._Context, run: pto._Run) -> None:
        # Stand-in for a projection that costs the better finalist more than the other; as the
        # real one, a no-op on a plan already projected.
        if getattr(run, "_projected", False):
            return
        run._projected = True  # type: ignore[attr-defined]
        if not highest:
            highest.append(run.objective)
        factor = 0.5 if run.objective > highest[0] else 2.0
        run.parts = dc_replace(run.parts, objective=run.objective * factor)

    monkeypatch.setattr(pto, "_into_boxes", reversed_by_projection)
    r = solve(p, replace(opts, workers=1))
    polished = {c["guess"]: c["objective_polished"] for c in r.info["search_candidates"]
                if "objective_polished" in c}
    assert len(polished) == 2
    assert r.objective == min(polished.values()) == polished[r.info["initial_guess"]]


def test_a_finalist_is_polished_as_the_winner_would_be_even_through_lm_retries(monkeypatch) -> None:
    # A Levenberg-Marquardt retry is an iterate() call that adds no history entry: the finalists'
    # polish must stop by the same rule as the winner's, or the winner is polished further after
    # it was chosen (its recorded objective stale, the rivals one iteration short).
    from fishexp.planning import pto

    p, opts = mixture("plan.horizon=100", "plan.max_iterations=15")
    real_search, real_iterate = search.global_search, pto._Run._iterate

    def retry_first(run: pto._Run) -> None:
        if not getattr(run, "_retried", False):
            run._retried = True  # type: ignore[attr-defined]
            run.retries += 1
            return
        real_iterate(run)

    def searched(*args, **kwargs):
        report = real_search(*args, **kwargs)
        monkeypatch.setattr(pto._Run, "_iterate", retry_first)  # from the polish on
        return report

    monkeypatch.setattr(search, "global_search", searched)
    r = solve(p, replace(opts, workers=1))
    polished = {c["guess"]: c for c in r.info["search_candidates"] if "objective_polished" in c}
    assert polished[r.info["initial_guess"]]["objective_polished"] == r.objective
    assert polished[r.info["initial_guess"]]["polish_iterations"] == r.iterations
    assert r.iterations + r.info["search_iterations"] <= 15


def test_a_failed_finalist_is_recorded_and_the_other_kept(monkeypatch) -> None:
    p, opts = mixture("plan.horizon=100", "plan.max_iterations=20")
    real_search = search.global_search

    def broken_first(*args, **kwargs):
        report = real_search(*args, **kwargs)
        report.finalists[0].z = report.finalists[0].z.copy()
        report.finalists[0].z[5, 3] = np.nan  # its first polish iteration fails
        return report

    monkeypatch.setattr(search, "global_search", broken_first)
    r = solve(p, replace(opts, workers=1))
    names = r.info["search_finalists"]
    assert r.info["initial_guess"] == names[1]
    failed = next(c for c in r.info["search_candidates"] if c["guess"] == names[0])
    assert "non-finite" in failed["polish_error"] and failed["polish_iterations"] == 0
    assert np.all(np.isfinite(r.z)) and r.objective == objective_parts(p, r.z, r.w).objective


def test_short_horizons_and_user_guesses_do_not_search() -> None:
    p, opts = physical("plan.horizon=50")
    assert p.n_intervals == 100 and not search.use_search(p, opts)
    from dataclasses import replace

    p2, opts2 = physical("plan.horizon=100")
    assert not search.use_search(p2, replace(opts2, initial_rates=np.zeros((200, 2))))
    r = solve(p2, replace(opts2, initial_rates=np.zeros((200, 2)), max_iterations=2))
    assert "initial_guess" not in plan_metrics(p2, r)


@pytest.mark.parametrize("budget", [1, 3, 4, 5])
def test_max_iterations_bounds_the_search_and_the_polish_together(budget: int) -> None:
    # Each stage and the polish take at least one iteration: a budget without room for them
    # all plans without the search (plan.max_iterations=1 ran 3 search + 1 polish iterations).
    p, opts = physical("plan.horizon=100", "plan.harmonics=8", f"plan.max_iterations={budget}")
    r = solve(p, opts)
    m = plan_metrics(p, r)
    assert r.iterations + m.get("search_iterations", 0) <= budget
    assert ("stages" in m) == (budget > len(opts.search.stages))


@pytest.mark.parametrize("search_options", [
    SearchOptions(budget_share=1.0),  # (10 stage iterations + 1 of polish)
    SearchOptions(stages=((4, 100, 12), (8, 1, 6), (12, 1, 2))),  # (one a stage at least: 5 + 1)
])
def test_max_iterations_holds_whatever_the_search_options(search_options: SearchOptions) -> None:
    p, opts = physical("plan.horizon=100", "plan.harmonics=8")
    budget = 10 if search_options.budget_share == 1.0 else 5
    r = solve(p, replace(opts, max_iterations=budget, search=search_options))
    m = plan_metrics(p, r)
    assert m["stages"] and r.iterations >= 1
    assert r.iterations + m["search_iterations"] <= budget


def test_smc_cut_offs_at_or_above_k_are_one_guess() -> None:
    # At K = 8 the cut-offs (4, 8, None) are two laws, not three under two names.
    for K, laws in ((8, 2), (4, 1), (20, 3)):
        p, _ = physical("plan.horizon=100", f"plan.harmonics={K}")
        names = [g.name for g in pdf_guesses(p, GuessOptions(), True)]
        assert len(set(names)) == len(names)
        smc = [n for n in names if n.startswith("smc-")]
        assert len(smc) == laws * len(GuessOptions().thrusts)


def mixture(*overrides: str):
    return plan_setup("mixture.yaml", *overrides)


def test_the_peaks_of_a_mixture_are_its_components_highest_first() -> None:
    from fishexp.planning import coverage

    p, _ = mixture()
    P = coverage.peaks(p, 4)
    means = np.array([[0.9, 0.9], [2.1, 1.3], [1.4, 2.3]])  # mixture.yaml, by peak density
    assert P.shape == (3, 2)
    np.testing.assert_allclose(P, means, atol=0.1)


def test_tours_visit_every_peak_once_and_a_single_peak_has_none() -> None:
    from fishexp.planning import coverage

    p, _ = mixture()
    start = p.z0[3:5]
    tours = coverage.tour_paths(p, start, 4, 6)
    assert len(tours) == 6 and len({name for name, _ in tours}) == 6
    P = coverage.peaks(p, 4)
    for name, path in tours:
        np.testing.assert_array_equal(path[0], start)
        order = [int(c) for c in name.removeprefix("tour-")]
        assert sorted(order) == [0, 1, 2]
        np.testing.assert_array_equal(path[1:], P[order])
    lengths = [float(np.sum(np.hypot(*np.diff(path, axis=0).T))) for _, path in tours]
    assert lengths == sorted(lengths)
    assert len(coverage.tour_paths(p, start, 4, 2)) == 2
    # Tour thrusts are their own: a tour thrust outside `thrusts` adds tours only.
    names = {g.name for g in pdf_guesses(p, GuessOptions(thrusts=(1.0,), tour_thrusts=(0.4,)), True)}
    assert {n for n in names if n.endswith("-t40")} == {f"{name}-t40" for name, _ in tours}
    assert not any(n.startswith("tour") and n.endswith("-t100") for n in names)
    q, _ = physical("plan.horizon=100")
    assert coverage.tour_paths(q, q.z0[3:5], 4, 6) == []
    assert len(coverage.peaks(q, 4)) == 1
    from dataclasses import replace

    flat = np.zeros_like(q.phi)
    flat[0, 0] = q.phi[0, 0]  # the uniform density's coefficients
    assert len(coverage.peaks(replace(q, phi=flat), 4)) == 0  # a plateau is not a peak
    assert not any(g.name.startswith("tour") for g in pdf_guesses(q, GuessOptions(), True))


def test_a_coarse_stage_still_resolves_the_fish_turning_circle() -> None:
    from fishexp.planning import rollout

    p, _ = mixture()
    so = SearchOptions()
    turn, speed = rollout.cruise(p, max(so.guesses.thrusts), True)
    m_free = search.coarsen_factor(p, 4, speed, so)
    m = search.coarsen_factor(p, 4, speed, so, turn)
    assert m < m_free  # mixture.yaml: held over 4 s (2.1 rad a sample) without the turn cap
    assert p.dt * m * turn <= so.max_turn_per_sample


def test_the_search_finds_a_peak_tour_on_a_three_peak_mixture(tmp_path) -> None:
    # mixture.yaml (N = 1200): without the tours the search's best was a coverage law at J 0.0018.
    import json

    from fishexp.csvio import read_csv
    from tests.helpers import check_written_plan, cli_run

    spec = fishexp.load_spec(EXPERIMENTS / "mixture.yaml")
    out = cli_run("plan", EXPERIMENTS / "mixture.yaml", tmp_path / "run")
    m = json.loads((out / "metrics.json").read_text())["plan"]
    assert m["initial_guess"].startswith("tour-")
    # Every tour also ran with the thrust floored in all stages but the last (unfloored, a plan
    # coasted 60 s by its first peak: J 0.001270 where its floored twin reached 0.001086).
    names = {c["guess"] for c in m["search_candidates"]}
    tours = {n for n in names if n.startswith("tour-") and "+" not in n}
    assert tours and {f"{n}+floor50" for n in tours} <= names
    # The twins are a track of their own: as many of them survive the first stage as of the rest
    # (all of them when they are fewer).
    survived = [c["guess"] for c in m["search_candidates"] if "objective_stage2" in c]
    keep = SearchOptions().stages[0][2]
    assert sum("+floor" not in n for n in survived) == keep
    assert sum("+floor" in n for n in survived) == min(keep, len(tours))
    floor = 0.5 if m["initial_guess"].endswith("+floor50") else 0.0
    # (the last entry: the finalists' coarse polish at K = 20, unfloored like the last stage)
    assert m["stages"][-1].get("coarse_polish") and m["stages"][-1]["harmonics"] == 20
    floors = [s["thrust_floor"] for s in m["stages"]]
    assert floors == [floor] * (len(SearchOptions().stages) - 1) + [0.0, 0.0]
    # Which tour wins is a lottery that rounding decides (SearchOptions.stages): over eleven
    # 1e-9 m moves of the start, J 0.00110-0.00141 (median 0.00122); the coverage laws alone
    # reached 0.0018.
    assert m["objective"] < 0.0015
    # The written plan, checked independently: E from the mixture by quadrature, every row
    # re-integrated, boxes and domain.
    check_written_plan(read_csv(out / "plan.csv"), spec, m["ergodic_metric"])
    assert m["max_input_violation"] == 0.0 and m["max_rate_violation"] == 0.0
