"""From specs to problems: the builders pass every setting through."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fishexp import build
from fishexp.config import validate_data


def test_plan_problem_takes_the_spec_settings() -> None:
    spec = validate_data({"plan": {"harmonics": 6, "horizon": 2.0, "dt": 0.5, "ergodic_weight": 3.0,
                                   "control_weight": [0.1, 0.2], "starts": 2}})
    p = build.plan_problem(spec)
    assert p.basis.K == 6 and p.n_intervals == 4 and p.ergodic_weight == 3.0
    opts = build.plan_options(spec)
    assert opts.starts == 2 and opts.descent == "newton" and opts.jit  # type: ignore[union-attr]
    assert opts.max_iterations == spec.plan.max_iterations and opts.tolerance == spec.plan.tolerance
    direct = build.plan_options(validate_data({"plan": {"method": "direct", "jit": False, "workers": 1}}))
    assert type(direct).__name__ == "DirectOptions" and not direct.jit and direct.workers == 1
    assert opts.workers is None  # the machine's cores
    assert build.plan_options(validate_data({"plan": {"workers": 3}})).workers == 3
    np.testing.assert_allclose(p.control_weight, np.diag([0.1, 0.2]))
    assert p.z0[3:6] == pytest.approx([1.5, 0.5, 0.0])
    assert p.z0[7] == pytest.approx(math.radians(15.0))


def test_input_margin_shrinks_the_planner_box_only() -> None:
    spec = validate_data({"plan": {"input_margin": 0.1}})
    box = build.plan_problem(spec).box
    full = spec.constraints.box("alpha")
    width = full.hi - full.lo
    np.testing.assert_allclose(box.lo, full.lo + 0.1 * width)
    np.testing.assert_allclose(box.hi, full.hi - 0.1 * width)
    assert box.rate_upper == full.rate_upper
    assert build.control_problem(spec).box == full


def test_track_mismatch_applies_to_the_plant_only() -> None:
    spec = validate_data({"track": {"mismatch": {"k_force": 0.8, "k_moment": 1.2, "params": {"C_D": 1.1}}}})
    t, sc = build.control_problem(spec), build.scenario(spec)
    assert t.controller.simplified and not sc.plant.simplified
    assert sc.plant.k_force == pytest.approx(0.8) and t.controller.k_force == 1.0
    assert sc.plant.k_moment_slope_per_deg == pytest.approx(0.008432 * 1.2)
    assert sc.plant.params.C_D == pytest.approx(0.386 * 1.1) and t.controller.params.C_D == 0.386
    assert t.horizon_steps == 15 and t.control_horizon_steps == 15
    assert sc.sim_dt == pytest.approx(t.sample_time / 20)  # the spec's default, stated in config


def test_track_options_and_scenario_take_the_spec_settings() -> None:
    spec = validate_data({"track": {"solver": "rti", "rti_iterations": 3, "rti_regularization": 0.2,
                                    "noise": {"X": 0.01}, "current": [0.01, 0.0], "substeps": None}})
    opts, sc, t = build.nmpc_options(spec), build.scenario(spec), build.control_problem(spec)
    assert (opts.solver, opts.rti_iterations, opts.rti_regularization) == ("rti", 3, 0.2)
    assert sc.noise_std[3] == 0.01 and sc.current == (0.01, 0.0)
    assert t.substeps >= 2  # null: the fewest stable sub-steps


def test_a_u_tracker_is_warned_of_a_plan_outside_its_box(experiments: Path) -> None:
    from fishexp.checks import plan_outside_tracker_box
    from fishexp.config import load_spec

    spec = load_spec(experiments / "physical.yaml", ["track.inputs=u"])
    inside = {"u1": np.array([0.1, 0.5]), "u2": np.array([-0.0005, 0.0005])}
    outside = {"u1": np.array([0.36, 0.79]), "u2": np.array([-0.067, 0.04])}
    assert plan_outside_tracker_box(spec, inside) == ""
    said = plan_outside_tracker_box(spec, outside)
    assert "u1 in [0.36, 0.79] against [0.0013, 0.7038]" in said and "u2 in [-0.067, 0.04]" in said
    alpha = load_spec(experiments / "physical.yaml")  # an alpha tracker: the plan's own box
    assert plan_outside_tracker_box(alpha, outside) == ""


def test_the_user_is_told_before_the_nmpc_compiles(experiments: Path, monkeypatch, tmp_path: Path) -> None:
    """``track.jit`` compiles for about a minute on a configuration's first run: a notice first."""
    from fishexp import pipeline, tracking
    from fishexp.config import load_spec

    class Stop(Exception):
        pass

    def stop(*args, **kwargs):
        raise Stop

    spec = load_spec(experiments / "smoke.yaml")
    plan = pipeline.plan_result(spec)
    monkeypatch.setattr(tracking, "needs_compile", lambda problem, options: tmp_path)
    monkeypatch.setattr(tracking, "simulate_closed_loop", stop)
    notes: list[str] = []
    with pytest.raises(Stop):
        pipeline.track_result(spec, plan, pipeline.Hooks(note=notes.append))
    assert len(notes) == 1 and "compiling the NMPC" in notes[0] and str(tmp_path) in notes[0]


def test_the_user_is_told_before_the_explorations_nmpc_compiles(experiments: Path, monkeypatch,
                                                                tmp_path: Path) -> None:
    import fishexp.exploration
    from fishexp import pipeline, tracking
    from fishexp.config import load_spec

    class Stop(Exception):
        pass

    def stop(*args, **kwargs):
        raise Stop

    spec = load_spec(experiments / "explore.yaml", ["explore.duration=30"], command="explore")
    monkeypatch.setattr(tracking, "needs_compile", lambda problem, options: tmp_path)
    monkeypatch.setattr(fishexp.exploration, "explore", stop)
    notes: list[str] = []
    with pytest.raises(Stop):
        pipeline.explore_result(spec, pipeline.Hooks(note=notes.append))
    assert len(notes) == 1 and "compiling the NMPC" in notes[0]


def test_a_plan_outside_its_domain_or_integrated_coarsely_is_warned_about(experiments: Path) -> None:
    from fishexp.checks import plan_problems
    from fishexp.config import load_spec

    spec = load_spec(experiments / "physical.yaml")
    assert plan_problems(spec, {"max_domain_violation": 0.0, "integration_error_m": 2e-6}) == []
    (out,) = plan_problems(spec, {"max_domain_violation": 0.155})
    assert out.startswith("the plan leaves the domain by 0.155 m")
    (coarse,) = plan_problems(spec, {"integration_error_m": 0.459})
    assert "plan.substeps = 2 per dt = 0.5 s" in coarse and "459 mm" in coarse
    assert len(plan_problems(spec, {"integration_error_m": float("inf"), "max_rate_violation": 0.01})) == 2


def test_the_integration_error_of_a_plan_is_what_an_accurate_solver_finds(experiments: Path) -> None:
    """``integration_error_m`` against scipy's DOP853 re-integrating each row of the plan (the model
    re-written from SPEC §1, tests/helpers.py): dt = 5 s with 2 RK4 sub-steps misses by ~0.4 m
    per interval, 8 sub-steps by ~0."""
    from fishexp import build
    from fishexp.config import load_spec
    from fishexp.planning import solve
    from fishexp.planning.solution import integration_errors
    from fishexp.results import plan_columns
    from tests.helpers import plan_reintegration_error

    for substeps in (2, 8):
        spec = load_spec(experiments / "physical.yaml", [
            "plan.dt=5", "plan.horizon=60", "plan.max_iterations=5", f"plan.substeps={substeps}"])
        problem = build.plan_problem(spec)
        plan = solve(problem, build.plan_options(spec))
        found = integration_errors(problem, plan.z, plan.w)
        scipy = plan_reintegration_error(plan_columns(plan.t, plan.z, plan.w, problem.inputs), spec)
        if substeps == 2:
            assert scipy > 0.05 and found["integration_error_m"] == pytest.approx(scipy, rel=0.15)
        else:
            assert scipy < 5e-4 and found["integration_error_m"] < 5e-4
        assert np.isfinite(found["integration_drift_m"])
