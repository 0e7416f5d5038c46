"""Strategies: memory shifts the plan away from covered ground, the lawnmower's default spacing,
time_to_localize; each baseline produces a feasible tracked path."""

from __future__ import annotations

import math

import numpy as np
import pytest

import fishexp
from fishexp.exploration.adapters import FishPlanner, fish_setup
from fishexp.exploration.lawnmower import default_row_spacing, lawnmower_waypoints, pass_time, pattern_length
from fishexp.exploration.metrics import time_to_localize
from fishexp.exploration.paths import Path
from fishexp.exploration.strategies import memory_phi
from fishexp.pdfs import UniformPDF
from tests.exploration.short import short_spec

SIZE = (6.0, 2.0)


def test_memory_lowers_the_priority_of_covered_ground() -> None:
    spec = short_spec("explore.horizon=60")
    fish = fish_setup(spec)
    basis = fish.plan_problem.basis
    phi = UniformPDF().coefficients(basis)
    t = np.arange(0, 240.5, 0.5)  # travelled: the left half, back and forth, for 240 s
    X = 1.5 + 1.2 * np.sin(2 * np.pi * t / 150)
    Y = 1.0 + 0.8 * np.sin(2 * np.pi * t / 37)
    past = Path(t, X, Y, np.zeros_like(t))
    phi_m, a = memory_phi(basis, phi, past, 60.0)
    assert a == pytest.approx(240 / 300)
    planner = FishPlanner(fish)
    # From the middle heading into the covered half, and across it both ways; averaged, since
    # one short plan's multi-start is a lottery that rounding decides (heading into it alone on
    # an AMD EPYC 7003: 0.157 of the time there with memory, 0.347 without, 0.19 apart where
    # this test had asked 0.2 of that one plan; across it 0.033 against 0.446 and 0.264).
    shares = []
    for psi in (math.pi, 0.5 * math.pi, 1.5 * math.pi):
        z0 = np.array(fish.plan_problem.z0, float)
        z0[3:6] = (3.0, 1.0, psi)
        with_mem = planner.plan(z0, 240.0, 60.0, phi_m, None, 15)
        without = planner.plan(z0, 240.0, 60.0, phi, None, 15)
        shares.append([float(np.mean(p.X < 3.0)) for p in (with_mem, without)])
        assert shares[-1][0] < 0.4 and shares[-1][0] < shares[-1][1]
    mean_with, mean_without = np.mean(shares, axis=0)
    assert mean_with < mean_without - 0.2  # memory: the covered half loses priority


def test_time_to_localize() -> None:
    t = np.array([0, 30, 60, 90, 120.0])
    assert time_to_localize(t, np.array([1, 0.1, 1, 0.1, 0.1]), 0.2) == 90.0
    assert time_to_localize(t, np.array([0.1] * 5), 0.2) == 0.0
    assert time_to_localize(t, np.array([0.1, 0.1, 0.1, 0.1, 0.3]), 0.2) is None


def test_default_row_spacing() -> None:
    s = default_row_spacing(SIZE, 600.0, 0.0628, 0.2)
    assert s == 0.4 and pattern_length(SIZE, s) / 0.0628 <= 600.0
    assert default_row_spacing(SIZE, 300.0, 0.0628, 0.2) > 0.4
    # From a start in the corner, the way to the first row counts too: the pass still finishes.
    for duration in (300.0, 400.0, 500.0):
        s = default_row_spacing(SIZE, duration, 0.0565, 0.2, (0.3, 0.2))
        assert pass_time(SIZE, s, 0.0565, (0.3, 0.2)) <= duration
        assert pass_time(SIZE, round(s - 0.01, 2), 0.0565, (0.3, 0.2)) > duration or s == 0.4


def test_the_rows_run_along_the_long_side_of_the_tank() -> None:
    wide = lawnmower_waypoints((6.0, 2.0), 0.5)
    tall = lawnmower_waypoints((2.0, 6.0), 0.5)
    assert np.allclose(tall, wide[:, ::-1])  # the same pattern, turned with the tank
    assert np.ptp(tall[:, 1]) > 5.0 and np.ptp(tall[:, 0]) < 2.0
    assert pattern_length((2.0, 6.0), 0.5) == pattern_length((6.0, 2.0), 0.5)
    for size in ((6.0, 2.0), (2.0, 6.0)):  # the way in: to the pattern's first point
        first = lawnmower_waypoints(size, 0.8)[0]
        assert pass_time(size, 0.8, 0.05, (0.3, 0.2)) == pytest.approx(
            (math.hypot(first[0] - 0.3, first[1] - 0.2) + pattern_length(size, 0.8)) / 0.05, rel=1e-12)
    assert default_row_spacing((2.0, 6.0), 300.0, 0.0565, 0.2) == default_row_spacing((6.0, 2.0), 300.0,
                                                                                        0.0565, 0.2)


@pytest.mark.parametrize("strategy", ["lawnmower", "static", "greedy"])
def test_each_baseline_produces_a_feasible_tracked_path(strategy: str) -> None:
    """The baseline's path tracked by the NMPC against the plant: inputs in their box, changes
    within the rate limits, the fish in the tank and following its reference, readings every
    second at the plant's own positions."""
    spec = short_spec(f"explore.strategy={strategy}")
    res = fishexp.explore(spec)
    c = res.columns()
    assert c["t"][-1] == pytest.approx(60.0)
    c_ = spec.constraints
    a0, aa = c["alpha0"], c["alpha_a"]
    assert np.all(np.abs(a0) <= math.radians(c_.alpha0_deg[1]) + 1e-6)
    lo, hi = math.radians(c_.alpha_a_deg[0]), math.radians(c_.alpha_a_deg[1])
    assert np.all((aa >= lo - 1e-6) & (aa <= hi + 1e-6))
    held = np.stack([a0, aa], axis=1)[::20]  # one row per control period (sim_dt = delta / 20)
    assert np.max(np.abs(np.diff(held, axis=0))) <= c_.rate * spec.track.sample_time + 1e-6
    assert c["X"].min() > -0.1 and c["X"].max() < 6.1 and c["Y"].min() > -0.1 and c["Y"].max() < 2.1
    err = np.hypot(c["X"] - c["X_ref"], c["Y"] - c["Y_ref"])
    assert np.median(err[len(err) // 2:]) < 0.1  # tracked, not merely simulated
    assert res.metrics["solver_failures"] == 0
    rd = res.readings
    assert rd["t"].size == 61
    i = np.rint(rd["t"] / spec.track.sim_dt).astype(int)
    assert np.allclose(rd["X"], c["X"][i]) and np.allclose(rd["Y"], c["Y"][i])
    assert res.metrics["path_length_m"] > 2.0  # it swims (about 6 cm/s)


def test_a_reused_static_plan_reports_the_time_it_took_to_compute() -> None:
    # The static plan is field-independent and reused by later runs of a process (a sweep's
    # worker); its cold plan time must not depend on whether this run came first.
    first, second = (fishexp.explore(short_spec("explore.strategy=static", "field.kind=random", f"seed={s}"))
                     for s in (1, 2))
    cold = first.replans["plan_time_s"][0]
    assert cold > 0.05 and second.replans["plan_time_s"][0] == cold
    assert second.metrics["replan_time_first_s"] >= cold


@pytest.mark.parametrize("spacing", [0.399, 0.4, 0.5, 0.66, 0.67, 0.8, 0.9, 1.5])
def test_the_rows_sweep_the_whole_width(spacing: float) -> None:
    # Every point of the tank's width lies within half a spacing of a row.
    ys_all, counts = np.unique(np.round(lawnmower_waypoints((6.0, 2.0), spacing)[:, 1], 9),
                               return_counts=True)
    rows = ys_all[counts > 20]  # the straight rows (a turn's points each have their own Y)
    ys = np.linspace(0.0, 2.0, 401)
    covered = np.min(np.abs(ys[:, None] - rows[None, :]), axis=1) <= spacing / 2 + 1e-9
    assert covered.all(), (spacing, rows)
    # ... and no two rows closer than the fish can turn between (a half circle of radius gap / 2;
    # the corrected fish turns on 0.125 m at 30 deg of bias, NOTES).
    assert len(rows) == 1 or np.min(np.diff(rows)) / 2 >= 0.125, rows
