"""Specifications of the NMPC tracker and its closed loop (SPEC §5, §7). No JIT compilation here."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fishexp.constraints import InputBox
from fishexp.jitcache import compiled_library, hash_key
from fishexp.model import FishModel, alpha_to_u, rk4_step
from fishexp.tracker import (
    NMPC,
    SOLVER_COLUMNS,
    TRACK_COLUMNS,
    Reference,
    TrackingError,
    TrackProblem,
    simulate_closed_loop,
    track_metrics,
)


# ---------------------------------------------------------------------------- scenarios
def open_loop_reference(model, inputs, pfun, duration, dt, x0) -> Reference:
    """A dynamically feasible reference: the controller model driven open loop."""

    def f(x, p):
        return np.asarray(model.rhs_inputs(x, p, inputs), dtype=float)

    t = np.arange(0.0, duration + dt / 2, dt)
    xs = [np.asarray(x0, dtype=float)]
    for tk in t[:-1]:
        xs.append(rk4_step(f, xs[-1], pfun(tk), dt, 4))
    xs = np.array(xs)
    return Reference(t, xs[:, 3], xs[:, 4], xs[:, 5], p0=tuple(pfun(0.0)),
                     vx0=xs[0, 0], vy0=xs[0, 1], omega0=xs[0, 2])


def physical(solver: str = "ipopt", duration: float = 40.0, **kw) -> tuple[TrackProblem, Reference]:
    """Corrected preset, alpha inputs, delta = 1 s, a slowly weaving path (short horizon)."""
    ctrl = FishModel(preset="corrected", simplified=True)

    def pf(t):
        return np.array([math.radians(15) * math.sin(2 * math.pi * t / 40), math.radians(25)])

    ref = open_loop_reference(ctrl, "alpha", pf, duration + 10, 0.5, [0.05, 0, 0, 0.5, 0.5, 0])
    args = dict(
        controller=ctrl, plant=ctrl.plant(), inputs="alpha", box=InputBox.alpha(),
        sample_time=1.0, horizon_steps=8, substeps=2, Q=0.9, R=0.001, solver=solver,
        duration=duration, initial_offset=(0.05, -0.05, 0.2),
    )
    args.update(kw)
    return TrackProblem(**args), ref


def paper(solver: str = "ipopt", duration: float = 2.0, **kw) -> tuple[TrackProblem, Reference]:
    """Paper-literal preset, u inputs with the paper's boxes, delta = 0.1 s, ~0.7 m/s."""
    ctrl = FishModel(preset="paper_literal", simplified=True)

    def pf(t):
        return np.array([0.004 + 0.002 * math.sin(2 * math.pi * t / 5),
                         0.0004 * math.sin(2 * math.pi * t / 2.5)])

    ref = open_loop_reference(ctrl, "u", pf, duration + 1.0, 0.01, [0.7, 0, 0, 1.0, 1.0, 0])
    args = dict(
        controller=ctrl, plant=ctrl.plant(), inputs="u", box=InputBox.u(), sample_time=0.1,
        horizon_steps=10, substeps=4, Q=0.9, R=0.001, solver=solver, duration=duration,
        initial_offset=(0.02, -0.02, 0.1),
    )
    args.update(kw)
    return TrackProblem(**args), ref


def run(problem, ref, seed=0, **kw):
    return simulate_closed_loop(problem, ref, np.random.default_rng(seed), **kw)


# ---------------------------------------------------------------------------- problem / reference
def test_problem_defaults_and_validation():
    pr, _ = physical()
    assert pr.control_horizon_steps == pr.horizon_steps
    assert pr.sim_dt == pytest.approx(pr.sample_time / 20)
    assert pr.steps_per_sample == 20
    assert np.allclose(pr.Q, 0.9 * np.eye(3)) and np.allclose(pr.R, 0.001 * np.eye(2))
    assert len(pr.noise_std) == 6
    hash(pr)  # frozen and hashable: the solver cache keys on it
    with pytest.raises(ValueError, match="integer multiple"):
        replace(pr, sim_dt=0.3)
    with pytest.raises(ValueError, match="control_horizon"):
        replace(pr, control_horizon_steps=pr.horizon_steps + 1)
    with pytest.raises(ValueError, match="box"):
        replace(pr, box=InputBox.u())
    with pytest.raises(ValueError, match="solver"):
        replace(pr, solver="snopt")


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
        box = InputBox.alpha(alpha0_deg=(-20, 20), alpha_a_deg=(1.2, 30), rate=0.1)
        pr, ref = physical(box=box, initial_offset=(0.15, -0.15, 0.8), duration=25.0)
    else:
        pr, ref = paper(initial_offset=(0.1, -0.1, 0.5), duration=1.5)
        box = pr.box
    res = run(pr, ref)
    m = track_metrics(pr, res)
    assert m["max_input_violation"] <= 1e-12
    assert m["max_rate_violation"] <= 1e-12
    held = res.p[:: pr.steps_per_sample]
    steps = np.diff(np.vstack([ref.p0, held]), axis=0)  # the first vs the input before the run
    assert np.all(steps >= box.rate_lo * pr.sample_time - 1e-12)
    assert np.all(steps <= box.rate_hi * pr.sample_time + 1e-12)
    # the limits are really active somewhere (otherwise this test proves nothing)
    rate_active = np.isclose(steps, box.rate_lo * pr.sample_time, rtol=1e-6) | np.isclose(
        steps, box.rate_hi * pr.sample_time, rtol=1e-6)
    box_active = np.isclose(held, box.lo, rtol=1e-6) | np.isclose(held, box.hi, rtol=1e-6)
    assert rate_active.any() or box_active.any()
    # inputs are held between control updates (zero-order hold) and both forms are written
    blocks = res.p[:-1].reshape(-1, pr.steps_per_sample, 2)
    assert np.all(blocks == blocks[:, :1])
    u1, u2 = alpha_to_u(res.alpha0, res.alpha_a)
    assert np.allclose(u1, res.u1, atol=1e-12) and np.allclose(u2, res.u2, atol=1e-12)


def test_control_horizon_holds_inputs_beyond_nc():
    pr, ref = physical(horizon_steps=8, control_horizon_steps=3)
    nmpc = NMPC(pr)
    x0 = ref.initial_state()
    x0[3:6] += (0.1, -0.1, 0.3)
    out = nmpc.step(x0, np.asarray(ref.p0), ref.pose(np.arange(1, 9) * pr.sample_time))
    assert out.success
    assert np.allclose(out.plan[3:], out.plan[2], atol=1e-9)
    assert not np.allclose(out.plan[0], out.plan[2], atol=1e-6)  # free before Nc


def test_warm_start_reduces_iterations():
    pr, ref = physical(duration=20.0)
    warm = run(pr, ref, controller=NMPC(pr, warm_start=True))
    cold = run(pr, ref, controller=NMPC(pr, warm_start=False))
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
    pr, ref = physical(duration=15.0)
    nominal = run(pr, ref)
    nmpc = NMPC(pr)
    _failing(nmpc, monkeypatch, {4, 5, 9}, mode)
    res = run(pr, ref, controller=nmpc)
    m = track_metrics(pr, res)
    assert m["solver_failures"] == 3
    assert [r["success"] for r in res.solver_log].count(False) == 3
    assert res.t[-1] == pytest.approx(pr.duration)
    # up to the first failure the runs coincide; at a failure the previous plan is applied shifted
    k = pr.steps_per_sample
    assert np.array_equal(res.p[: 4 * k], nominal.p[: 4 * k])
    assert m["max_rate_violation"] <= 1e-12 and m["max_input_violation"] <= 1e-12
    assert m["rmse_position"] < 2 * track_metrics(pr, nominal)["rmse_position"]


def test_too_many_consecutive_failures_raise(monkeypatch):
    pr, ref = physical(duration=15.0, max_consecutive_failures=2)
    nmpc = NMPC(pr)
    _failing(nmpc, monkeypatch, set(range(3, 100)))
    with pytest.raises(TrackingError, match="3 times in a row"):
        run(pr, ref, controller=nmpc)


def test_nan_solution_counts_as_failure(monkeypatch):
    pr, ref = physical(duration=6.0)
    nmpc = NMPC(pr)
    real = nmpc.backend.solve

    def solve(*args, **kwargs):
        w, lam, ok, st, it, cost = real(*args, **kwargs)
        return w * np.nan, lam, ok, st, it, cost

    monkeypatch.setattr(nmpc.backend, "solve", solve)
    with pytest.raises(TrackingError):
        run(pr, ref, controller=nmpc)


# ---------------------------------------------------------------------------- closed-loop quality
def test_mismatch_is_worse_but_bounded():
    pr, ref = physical(duration=40.0)
    mism = pr.controller.plant()
    mism = replace(mism, params=mism.params.scaled({"C_D": 1.3, "K_D": 0.8}), k_force=0.85)
    nominal = track_metrics(pr, run(pr, ref))
    worse = track_metrics(replace(pr, plant=mism), run(replace(pr, plant=mism), ref))
    assert nominal["rmse_position_late"] < 0.03  # the physical issue target
    assert worse["rmse_position"] > nominal["rmse_position"]
    assert worse["rmse_position_late"] < 0.06
    assert worse["solver_failures"] == 0


def test_current_pushes_the_plant_but_tracking_stays_bounded():
    # The controller has no disturbance model (no integral action): a current leaves a
    # steady offset, but the loop stays stable.
    pr, ref = physical(duration=30.0, current=(0.005, 0.0))
    nominal = track_metrics(pr, run(replace(pr, current=(0.0, 0.0)), ref))
    m = track_metrics(pr, run(pr, ref))
    assert m["rmse_position_late"] > nominal["rmse_position_late"]
    assert m["rmse_position_late"] < 0.1 and m["solver_failures"] == 0


def test_noise_is_seeded_and_only_on_measurements():
    pr, ref = physical(duration=10.0, noise_std=(1e-3, 1e-3, 1e-2, 5e-3, 5e-3, 2e-2))
    a, b, c = run(pr, ref, seed=1), run(pr, ref, seed=1), run(pr, ref, seed=2)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.p, b.p)
    assert not np.array_equal(a.x, c.x)
    # the written states are the plant's, not the noisy measurements: they stay smooth
    assert np.abs(np.diff(a.x[:, 3])).max() < 0.01


@pytest.mark.parametrize("which", ["physical", "paper"])
def test_track_is_a_true_plant_trajectory(which):
    pr, ref = physical(duration=12.0) if which == "physical" else paper(duration=1.0)
    res = run(pr, ref)
    c = res.to_columns()
    x = np.stack([c[k] for k in ("vx", "vy", "omega", "X", "Y", "psi")], axis=1)
    plant = FishModel(preset=pr.plant.preset, simplified=False)
    worst = 0.0
    for i in range(0, len(c["t"]) - 1, 3):
        a0, aa = c["alpha0"][i], c["alpha_a"][i]
        sol = solve_ivp(lambda _t, y, a0=a0, aa=aa: plant.rhs(y, a0, aa),
                        (c["t"][i], c["t"][i + 1]), x[i], rtol=1e-10, atol=1e-12)
        worst = max(worst, float(np.hypot(*(sol.y[3:5, -1] - x[i + 1, 3:5]))))
    assert worst < 5e-4


def test_three_solvers_agree():
    rmse = {}
    for solver in ("ipopt", "fatrop", "rti"):
        pr, ref = physical(solver=solver, duration=30.0)
        res = run(pr, ref)
        m = track_metrics(pr, res)
        assert m["solver_failures"] == 0, solver
        rmse[solver] = m["rmse_position"]
    assert rmse["fatrop"] == pytest.approx(rmse["ipopt"], rel=0.02)
    assert rmse["rti"] == pytest.approx(rmse["ipopt"], rel=0.10)


def test_paper_scenario_tracks_with_u_inputs():
    pr, ref = paper(solver="rti", duration=2.0)
    m = track_metrics(pr, run(pr, ref))
    assert m["solver_failures"] == 0
    assert m["rmse_position_late"] < 0.03


# ---------------------------------------------------------------------------- outputs
def test_columns_and_metrics_are_consistent():
    pr, ref = physical(duration=8.0)
    calls = []
    res = run(pr, ref, progress=lambda k, n: calls.append((k, n)))
    assert calls[-1] == (8, 8)
    cols = res.to_columns()
    assert tuple(cols) == TRACK_COLUMNS
    n = len(cols["t"])
    assert n == round(pr.duration / pr.sim_dt) + 1
    assert all(len(v) == n for v in cols.values())
    assert np.allclose(cols["e_X"], cols["X"] - cols["X_ref"])
    sc = res.solver_columns()
    assert tuple(sc) == SOLVER_COLUMNS and len(sc["step"]) == 8
    m = track_metrics(pr, res)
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
            assert len(X) == n and dt == pytest.approx(pr.sim_dt)
            return 0.125

    assert track_metrics(pr, res, Basis(), phi=object())["ergodic_metric"] == 0.125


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
def test_substeps_default_keeps_rk4_stable_at_top_speed():
    pr, _ = paper(substeps=None)
    assert pr.substeps >= 19  # the paper's u box allows ~9 m/s, the fast mode is ~ -49 V 1/s
    pr, _ = physical(substeps=None)
    assert 2 <= pr.substeps <= 4


@pytest.mark.parametrize("solver", ["ipopt", "fatrop", "rti"])
def test_fast_reference_with_too_few_substeps_degrades_but_never_breaks(solver):
    # ~3 m/s under paper_literal with 4 substeps at 0.1 s: RK4 is unstable above ~2 m/s. The
    # state bounds keep the iterates where the prediction is finite (this used to hang fatrop
    # and make ipopt fail with Invalid_Number_Detected).
    ctrl = FishModel(preset="paper_literal", simplified=True)

    def pf(t):
        return np.array([min(0.002 + 0.05 * t, 0.08), 0.0004 * math.sin(2 * math.pi * t)])

    ref = open_loop_reference(ctrl, "u", pf, 2.5, 0.005, [0.5, 0, 0, 2.5, 0.8, 0.3])
    pr, _ = paper(solver=solver, duration=2.0, horizon_steps=5, substeps=4)
    res = run(pr, ref)
    m = track_metrics(pr, res)
    assert np.all(np.isfinite(res.x))
    assert m["solver_failures"] <= 2
    assert m["max_input_violation"] <= 1e-12 and m["max_rate_violation"] <= 1e-12


def test_diverged_guess_never_reaches_the_solver(monkeypatch):
    pr, ref = physical(duration=3.0)
    nmpc = NMPC(pr)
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


# ---------------------------------------------------------------------------- Gauss-Newton SQP
def _first_step(problem, ref):
    nmpc = NMPC(problem)
    x0 = ref.initial_state()
    x0[3:6] += np.asarray(problem.initial_offset)
    return nmpc.step(x0, np.asarray(ref.p0), ref.pose(np.arange(1, problem.horizon_steps + 1.0)))


def test_sqp_options_validation_and_keys():
    pr, _ = physical(solver="rti")
    assert pr.rti_iterations == 1 and pr.rti_regularization == 0.0  # default: pure RTI
    for name, bad in (("rti_iterations", 0), ("rti_regularization", -1.0),
                      ("rti_regularization", math.inf), ("rti_step_tol", 0.0), ("tol", 0.0)):
        with pytest.raises(ValueError, match=name):
            replace(pr, **{name: bad})
    # The regularisation is compiled into the QP data (JIT cache key); it is irrelevant to ipopt.
    assert replace(pr, rti_regularization=0.2).formulation_key() != pr.formulation_key()
    ip, _ = physical(solver="ipopt")
    assert replace(ip, rti_regularization=0.2).formulation_key() == ip.formulation_key()
    assert replace(pr, rti_iterations=3).formulation_key() == pr.formulation_key()


@pytest.mark.parametrize("rho", [0.0, 0.01])
def test_gauss_newton_iterations_converge_to_the_ipopt_solution(rho):
    """Iterated (and Levenberg-Marquardt damped) Gauss-Newton QPs have the NLP's KKT point as
    their fixed point: the same first input and cost as ipopt on the same OCP."""
    pr, ref = physical(solver="ipopt", tol=1e-10)
    ip = _first_step(pr, ref)
    sqp = _first_step(replace(pr, solver="rti", rti_initial_iterations=1, rti_iterations=200,
                              rti_step_tol=1e-9, rti_regularization=rho), ref)
    one = _first_step(replace(pr, solver="rti", rti_initial_iterations=1), ref)
    assert ip.success and sqp.success and one.success
    if rho == 0.0:
        assert 1 < sqp.iterations < 200  # stopped by the step test (damped steps converge slower)
    assert sqp.cost == pytest.approx(ip.cost, rel=1e-3)
    assert np.allclose(sqp.p, ip.p, atol=5e-3)
    assert one.iterations == 1 and abs(one.cost - ip.cost) > 1e-3 * ip.cost


def test_rti_iterations_per_step_in_closed_loop():
    pr, ref = physical(solver="rti", duration=10.0, rti_iterations=3, rti_regularization=0.2)
    res = run(pr, ref)
    iters = [row["iterations"] for row in res.solver_log]
    assert res.n_failures == 0
    assert max(iters[1:]) <= 3 and min(iters[1:]) >= 1
    m = track_metrics(pr, res)
    assert m["max_rate_violation"] <= 1e-9 and m["max_input_violation"] <= 1e-9
    assert m["rmse_position"] < 0.06
