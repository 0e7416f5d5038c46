"""Specifications of the NMPC tracker and its closed loop (SPEC §5, §7). No JIT compilation here."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fishexp.constraints import InputBox
from fishexp.jitcache import compiled_library, hash_key
from fishexp.model import alpha_to_u
from fishexp.results import SOLVER_COLUMNS, TRACK_COLUMNS, solver_columns, track_columns
from fishexp.tracking import (
    NMPC,
    Reference,
    TrackingError,
    track_metrics,
)
from fishexp.tracking.stability import stable_substeps
from tests.helpers import alpha_box, fish, max_plant_reintegration_error, open_loop_reference, u_box
from tests.tracking.scenarios import paper, physical


# ---------------------------------------------------------------------------- problem / reference
def test_problem_invariants():
    case = physical()
    assert np.allclose(case.problem.Q, 0.9 * np.eye(3)) and np.allclose(case.problem.R, 0.001 * np.eye(2))
    assert case.steps_per_sample == 20
    hash(case.problem), hash(case.options), hash(case.scenario)  # the solver cache keys on them
    # (sim_dt dividing the control period and Tc <= Tp are the spec's rules: tests/config.)
    with pytest.raises(ValueError, match="box"):
        case.with_(box=u_box())
    with pytest.raises(ValueError, match="solver"):
        case.with_(solver="snopt")
    with pytest.raises(ValueError, match="6 entries"):
        case.with_(noise_std=(0.0,) * 5)


def test_reference_interpolates_unwraps_and_holds():
    t = np.array([0.0, 1.0, 2.0])
    ref = Reference(t, np.array([0.0, 1.0, 2.0]), np.zeros(3), np.array([3.0, -3.0, -2.9]),
                    p0=(0.0, 0.3))
    assert ref.psi[1] == pytest.approx(-3.0 + 2 * math.pi)  # unwrapped, continuous
    assert ref.pose(0.5)[0] == pytest.approx(0.5)
    assert np.allclose(ref.pose(10.0), ref.pose(2.0))  # held at the final pose
    with pytest.raises(ValueError):
        Reference(np.array([0.0, 0.0]), np.zeros(2), np.zeros(2), np.zeros(2), p0=(0, 0))


# ---------------------------------------------------------------------------- constraints
@pytest.mark.parametrize("which", ["physical", "paper"])
def test_box_and_rate_limits_hold_on_applied_inputs(which):
    if which == "physical":
        # A large offset and a narrow box/rate make both limits active.
        box = InputBox.alpha((-20, 20), (1.2, 30), 0.1)
        case = physical(box=box, initial_offset=(0.15, -0.15, 0.8), duration=25.0)
    else:
        case = paper(initial_offset=(0.1, -0.1, 0.5), duration=1.5)
        box = case.problem.box
    res = case.run()
    m = case.metrics(res)
    assert m["max_input_violation"] <= 1e-12
    assert m["max_rate_violation"] <= 1e-12
    delta = case.problem.sample_time
    held = res.p[:: case.steps_per_sample]
    steps = np.diff(np.vstack([case.ref.p0, held]), axis=0)  # the first vs the input before the run
    assert np.all(steps >= box.rate_lo * delta - 1e-12)
    assert np.all(steps <= box.rate_hi * delta + 1e-12)
    # the limits are really active somewhere (otherwise this test proves nothing)
    rate_active = np.isclose(steps, box.rate_lo * delta, rtol=1e-6) | np.isclose(
        steps, box.rate_hi * delta, rtol=1e-6)
    box_active = np.isclose(held, box.lo, rtol=1e-6) | np.isclose(held, box.hi, rtol=1e-6)
    assert rate_active.any() or box_active.any()
    # inputs are held between control updates (zero-order hold) and both forms are written
    blocks = res.p[:-1].reshape(-1, case.steps_per_sample, 2)
    assert np.all(blocks == blocks[:, :1])
    u1, u2 = alpha_to_u(res.alpha0, res.alpha_a)
    assert np.allclose(u1, res.u1, atol=1e-12) and np.allclose(u2, res.u2, atol=1e-12)


def test_control_horizon_holds_inputs_beyond_nc():
    case = physical(horizon_steps=8, control_horizon_steps=3)
    nmpc, ref = case.nmpc(), case.ref
    x0 = ref.initial_state()
    x0[3:6] += (0.1, -0.1, 0.3)
    out = nmpc.step(x0, np.asarray(ref.p0), ref.pose(np.arange(1, 9) * case.problem.sample_time))
    assert out.success
    assert np.allclose(out.plan[3:], out.plan[2], atol=1e-9)
    assert not np.allclose(out.plan[0], out.plan[2], atol=1e-6)  # free before Nc


def test_warm_start_reduces_iterations():
    case = physical(duration=20.0)
    warm = case.run(controller=case.nmpc(warm_start=True))
    cold = case.run(controller=case.nmpc(warm_start=False))
    it_warm = sum(r["iterations"] for r in warm.solver_log[1:])
    it_cold = sum(r["iterations"] for r in cold.solver_log[1:])
    assert it_warm < 0.8 * it_cold


# ---------------------------------------------------------------------------- failures
def _failing(nmpc: NMPC, monkeypatch, fail_at: set[int], mode: str = "raise"):
    real = nmpc.backend.solve
    calls = {"n": 0}

    def solve(*args, **kwargs):
        n = calls["n"]
        calls["n"] += 1
        if n in fail_at:
            if mode == "raise":
                raise RuntimeError("injected failure")
            w, lam, _, _, it, cost = real(*args, **kwargs)
            return w, lam, False, "Injected_Failure", it, cost
        return real(*args, **kwargs)

    monkeypatch.setattr(nmpc.backend, "solve", solve)


@pytest.mark.parametrize("mode", ["raise", "status"])
def test_forced_failures_are_recorded_and_bridged(monkeypatch, mode):
    case = physical(duration=15.0)
    nominal = case.run()
    nmpc = case.nmpc()
    _failing(nmpc, monkeypatch, {4, 5, 9}, mode)
    res = case.run(controller=nmpc)
    m = case.metrics(res)
    assert m["solver_failures"] == 3
    assert [r["success"] for r in res.solver_log].count(False) == 3
    assert res.t[-1] == pytest.approx(case.scenario.duration)
    # up to the first failure the runs coincide; at a failure the previous plan is applied shifted
    k = case.steps_per_sample
    assert np.array_equal(res.p[: 4 * k], nominal.p[: 4 * k])
    assert m["max_rate_violation"] <= 1e-12 and m["max_input_violation"] <= 1e-12
    assert m["rmse_position"] < 2 * case.metrics(nominal)["rmse_position"]


def test_too_many_consecutive_failures_raise(monkeypatch):
    case = physical(duration=15.0, max_consecutive_failures=2)
    nmpc = case.nmpc()
    _failing(nmpc, monkeypatch, set(range(3, 100)))
    with pytest.raises(TrackingError, match="3 times in a row"):
        case.run(controller=nmpc)


def test_a_diverging_plant_fails_the_run_saying_so_without_numpy_warnings():
    import warnings

    case = physical(duration=6.0)
    plant = case.scenario.plant
    case = case.with_(plant=replace(plant, k_force=plant.k_force * 1e6))  # a plant unlike the model
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # (overflow in the plant: not printed)
        with pytest.raises(TrackingError, match="the plant's state became non-finite at t = "):
            case.run()


def test_nan_solution_counts_as_failure(monkeypatch):
    case = physical(duration=6.0)
    nmpc = case.nmpc()
    real = nmpc.backend.solve

    def solve(*args, **kwargs):
        w, lam, ok, st, it, cost = real(*args, **kwargs)
        return w * np.nan, lam, ok, st, it, cost

    monkeypatch.setattr(nmpc.backend, "solve", solve)
    with pytest.raises(TrackingError):
        case.run(controller=nmpc)


# ---------------------------------------------------------------------------- closed-loop quality
def test_mismatch_is_worse_but_bounded():
    case = physical(duration=40.0)
    mism = case.problem.controller.plant()
    mism = replace(mism, params=mism.params.scaled({"C_D": 1.3, "K_D": 0.8}), k_force=0.85)
    nominal = case.metrics(case.run())
    worse = case.metrics(case.with_(plant=mism).run())
    assert nominal["rmse_position_late"] < 0.03  # the physical issue target
    assert worse["rmse_position"] > nominal["rmse_position"]
    assert worse["rmse_position_late"] < 0.06
    assert worse["solver_failures"] == 0


def test_current_pushes_the_plant_but_tracking_stays_bounded():
    # The controller has no disturbance model (no integral action): a current leaves a
    # steady offset, but the loop stays stable.
    case = physical(duration=30.0, current=(0.005, 0.0))
    nominal = case.metrics(case.with_(current=(0.0, 0.0)).run())
    m = case.metrics(case.run())
    assert m["rmse_position_late"] > nominal["rmse_position_late"]
    assert m["rmse_position_late"] < 0.1 and m["solver_failures"] == 0


def test_noise_is_seeded_and_only_on_measurements():
    case = physical(duration=10.0, noise_std=(1e-3, 1e-3, 1e-2, 5e-3, 5e-3, 2e-2))
    a, b, c = case.run(seed=1), case.run(seed=1), case.run(seed=2)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.p, b.p)
    assert not np.array_equal(a.x, c.x)
    # the written states are the plant's, not the noisy measurements: they stay smooth
    assert np.abs(np.diff(a.x[:, 3])).max() < 0.01


@pytest.mark.parametrize("which", ["physical", "paper"])
def test_track_is_a_true_plant_trajectory(which):
    case = physical(duration=12.0) if which == "physical" else paper(duration=1.0)
    cols = track_columns(case.run())
    assert max_plant_reintegration_error(cols, case.scenario.plant.preset, stride=3) < 5e-4


def test_three_solvers_agree():
    rmse = {}
    for solver in ("ipopt", "fatrop", "rti"):
        case = physical(solver=solver, duration=30.0)
        res = case.run()
        m = case.metrics(res)
        assert m["solver_failures"] == 0, solver
        rmse[solver] = m["rmse_position"]
        status = res.solver_log[0]["status"]  # a word, not a bare code
        assert not status.lstrip("-").isdigit() and status, (solver, status)
    assert rmse["fatrop"] == pytest.approx(rmse["ipopt"], rel=0.02)
    assert rmse["rti"] == pytest.approx(rmse["ipopt"], rel=0.10)


def test_paper_scenario_tracks_with_u_inputs():
    case = paper(solver="rti", duration=2.0)
    res = case.run()
    m = case.metrics(res)
    assert m["solver_failures"] == 0
    assert m["rmse_position_late"] < 0.03
    # The QP's status is a word in track_solver.csv, as IPOPT's are (it was a bare 0).
    assert {r["status"] for r in res.solver_log} == {"hpipm_Success"}


# ---------------------------------------------------------------------------- outputs
def test_columns_and_metrics_are_consistent():
    case = physical(duration=8.0)
    calls = []
    res = case.run(progress=lambda k, n: calls.append((k, n)))
    assert calls[-1] == (8, 8)
    cols = track_columns(res)
    assert tuple(cols) == TRACK_COLUMNS
    n = len(cols["t"])
    assert n == round(case.scenario.duration / case.scenario.sim_dt) + 1
    assert all(len(v) == n for v in cols.values())
    assert np.allclose(cols["e_X"], cols["X"] - cols["X_ref"])
    sc = solver_columns(res)
    assert tuple(sc) == SOLVER_COLUMNS and len(sc["step"]) == 8
    m = case.metrics(res)
    rmse = math.sqrt(np.mean(cols["e_X"] ** 2 + cols["e_Y"] ** 2))
    assert m["rmse_position"] == pytest.approx(rmse, rel=1e-12)
    expected = {
        "rmse_position", "rmse_position_late", "rmse_heading", "final_position_error",
        "max_position_error", "settle_time", "solve_time_median_s", "solve_time_p95_s",
        "solve_time_max_s", "solver_failures", "max_input_violation", "max_rate_violation",
        "control_effort", "ergodic_metric",
    }
    assert expected <= set(m)
    assert m["ergodic_metric"] is None
    assert m["control_effort"] > 0

    class Basis:
        def metric(self, X, Y, phi, dt):
            assert len(X) == n and dt == pytest.approx(case.scenario.sim_dt)
            return 0.125

    assert track_metrics(case.problem, res, Basis(), phi=object())["ergodic_metric"] == 0.125


def test_effort_and_ergodic_metric_are_scored_over_the_plan_horizon():
    # A closed loop run past the plan's T (8 s of 12): effort and E over [0, T], as the errors.
    case = physical(duration=12.0)
    res = case.run()
    T = 8.0
    seen: list[int] = []

    class Basis:
        def metric(self, X, Y, phi, dt):
            seen.append(len(X))
            return 0.0

    m = track_metrics(case.problem, res, Basis(), phi=object(), score_until=T)
    rows = int(np.count_nonzero(res.t <= T + 1e-9))
    assert seen == [rows] and res.t[rows - 1] == pytest.approx(T)
    u = np.stack([res.u1, res.u2], axis=1)
    stage = np.einsum("ij,jk,ik->i", u, np.asarray(case.problem.R), u)
    assert m["control_effort"] == pytest.approx(float(np.sum(stage[: rows - 1] * np.diff(res.t)[: rows - 1])),
                                                rel=1e-12)
    assert m["control_effort"] < track_metrics(case.problem, res)["control_effort"]


def test_jit_cache_loads_existing_library_without_compiling(tmp_path: Path):
    key = hash_key("x", 1)
    assert key == hash_key("x", 1) and key != hash_key("x", 2)
    (tmp_path / key).mkdir()
    (tmp_path / key / "lib.so").write_bytes(b"")

    def generate(path):
        raise AssertionError("must not regenerate a cached library")

    lib, seconds = compiled_library(tmp_path, key, "lib", generate)
    assert lib == tmp_path / key / "lib.so" and seconds == 0.0


# ---------------------------------------------------------------------------- robustness
def test_stable_substeps_keep_rk4_stable_at_top_speed():
    # the paper's u box allows ~9 m/s, the fast mode is ~ -49 V 1/s
    assert stable_substeps(fish("paper_literal"), u_box(), 0.1) >= 19
    assert 1 <= stable_substeps(fish("corrected"), alpha_box(), 1.0) <= 4


@pytest.mark.parametrize("solver", ["ipopt", "fatrop", "rti"])
def test_fast_reference_with_too_few_substeps_degrades_but_never_breaks(solver):
    # ~3 m/s under paper_literal with 4 substeps at 0.1 s: RK4 is unstable above ~2 m/s. The
    # state bounds keep the iterates where the prediction is finite (this used to hang fatrop
    # and make ipopt fail with Invalid_Number_Detected).
    ctrl = fish("paper_literal")

    def pf(t):
        return np.array([min(0.002 + 0.05 * t, 0.08), 0.0004 * math.sin(2 * math.pi * t)])

    ref = open_loop_reference(ctrl, "u", pf, 2.5, 0.005, [0.5, 0, 0, 2.5, 0.8, 0.3])
    case = replace(paper(solver=solver, duration=2.0, horizon_steps=5, control_horizon_steps=5,
                         substeps=4), ref=ref)
    res = case.run()
    m = case.metrics(res)
    assert np.all(np.isfinite(res.x))
    assert m["solver_failures"] <= 2
    assert m["max_input_violation"] <= 1e-12 and m["max_rate_violation"] <= 1e-12


def test_diverged_guess_never_reaches_the_solver(monkeypatch):
    case = physical(duration=3.0)
    pr, ref = case.problem, case.ref
    nmpc = case.nmpc()
    seen = []
    real = nmpc.backend.solve

    def solve(w0, *args):
        seen.append(bool(np.all(np.isfinite(w0))) and nmpc._finite_at(w0, args[1]))
        return real(w0, *args)

    monkeypatch.setattr(nmpc.backend, "solve", solve)
    x0 = ref.initial_state()
    nodes = ref.pose(np.arange(1, pr.horizon_steps + 1) * pr.sample_time)
    assert nmpc.step(x0, np.asarray(ref.p0), nodes).success
    nmpc._w = nmpc._w * 1e200  # a wrecked warm start (overflows in the model)
    nmpc._w[5] = np.nan
    out = nmpc.step(x0, np.asarray(ref.p0), nodes)
    assert out.success and all(seen)
    assert np.all(np.abs(out.plan) <= np.abs(pr.box.hi) + 1e-12)
