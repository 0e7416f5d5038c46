"""What a run writes can be re-derived independently (SPEC §7): the ergodic metric from plan.csv,
the dynamics by re-integrating plan.csv and track.csv with an accurate ODE solver, the RMSE from
track.csv. The model here is re-written from SPEC §1, apart from the production code."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fishexp.cli import app
from fishexp.config import load_spec
from fishexp.csvio import read_csv
from tests.helpers import (
    REPO,
    eq23,
    ergodic_metric,
    gaussian_phi,
    plan_reintegration_error,
    track_reintegration_error,
)

runner = CliRunner()

SMALL_PHYSICAL = [
    "plan.horizon=60", "plan.dt=0.5", "plan.harmonics=8", "plan.max_iterations=8",
    "track.horizon=5", "track.control_horizon=5", "track.duration=30",
]


#: The printed paper's (u1, u2) inputs in plan and tracker (smoke.yaml plans in alpha).
SMOKE_U = ["plan.inputs=u", "track.inputs=u", "constraints.u_box_in_alpha=false", "plan.k_moment=simplified",
           "plan.u_box_margin=null"]


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module", params=["smoke", "smoke-u", "physical"])
def run_dir(request, tmp_path_factory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp(request.param) / "run"
    spec_path = REPO / "experiments" / f"{request.param.removesuffix('-u')}.yaml"
    overrides = {"physical": SMALL_PHYSICAL, "smoke-u": SMOKE_U}.get(request.param, [])
    args = ["run", str(spec_path), "--out", str(out), "-q"]
    for o in overrides:
        args += ["--set", o]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return out, load_spec(out / "config.yaml")


def test_run_json_ok_and_files_present(run_dir) -> None:
    out, spec = run_dir
    assert json.loads((out / "run.json").read_text())["status"] == "ok"
    for name in ("config.yaml", "metrics.json", "plan.csv", "plan_iterations.csv", "track.csv",
                 "track_solver.csv"):
        assert (out / name).is_file(), name
    for fig in ("pdf_surface", "plan", "tracking", "tracking_errors", "plan_inputs", "track_inputs",
                "plan_convergence", "track_rates"):
        assert (out / "figures" / f"{fig}.png").is_file(), fig
    if spec.track.estimator != "none":  # offset-free NMPC: its estimates, written and drawn
        assert "k_moment_est" in read_csv(out / "track.csv")
        assert "estimator_time_s" in read_csv(out / "track_solver.csv")
        assert (out / "figures" / "track_estimates.png").is_file()


def test_plan_ergodic_metric_recomputed_from_plan_csv(run_dir) -> None:
    out, spec = run_dir
    plan = read_csv(out / "plan.csv")
    phi = gaussian_phi(spec, spec.plan.harmonics)
    E = ergodic_metric(plan["X"], plan["Y"], phi, *spec.domain.size)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["plan"]["ergodic_metric"] == pytest.approx(E, rel=0.01)
    assert metrics["track"]["ergodic_metric"] == pytest.approx(
        ergodic_metric(*(read_csv(out / "track.csv")[k] for k in ("X", "Y")), phi, *spec.domain.size),
        rel=0.01)
    iterations = read_csv(out / "plan_iterations.csv")
    assert metrics["plan"]["ergodic_metric"] < iterations["ergodic_metric"][0]


def test_plan_csv_is_a_true_trajectory(run_dir) -> None:
    out, spec = run_dir
    assert plan_reintegration_error(read_csv(out / "plan.csv"), spec) < 5e-4


def test_plan_inputs_consistent_and_inside_bounds(run_dir) -> None:
    out, spec = run_dir
    plan = read_csv(out / "plan.csv")
    u1, u2 = eq23(plan["alpha0"], plan["alpha_a"])
    np.testing.assert_allclose(u1, plan["u1"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(u2, plan["u2"], rtol=1e-9, atol=1e-12)
    c = spec.constraints
    if spec.plan.inputs == "u":
        assert c.u1[0] <= plan["u1"].min() and plan["u1"].max() <= c.u1[1]
        assert c.u2[0] <= plan["u2"].min() and plan["u2"].max() <= c.u2[1]
        assert c.du1[0] <= plan["w1"].min() and plan["w1"].max() <= c.du1[1]
    else:
        assert np.all(np.abs(np.degrees(plan["alpha0"])) <= c.alpha0_deg[1] + 1e-9)
        assert np.all(np.degrees(plan["alpha_a"]) >= c.alpha_a_deg[0] - 1e-9)
        assert np.all(np.abs(plan["w1"]) <= c.rate + 1e-9)
    L1, L2 = spec.domain.size
    assert plan["X"].min() >= 0 and plan["X"].max() <= L1 and plan["Y"].min() >= 0 and plan["Y"].max() <= L2


def test_track_csv_is_a_true_plant_trajectory(run_dir) -> None:
    out, spec = run_dir
    assert track_reintegration_error(read_csv(out / "track.csv"), spec) < 5e-4


def test_track_metrics_recomputed_from_track_csv(run_dir) -> None:
    """The error metrics are scored over the plan's [0, T] (SPEC §5), whatever the duration."""
    out, spec = run_dir
    tr = read_csv(out / "track.csv")
    T = read_csv(out / "plan.csv")["t"][-1]
    m = json.loads((out / "metrics.json").read_text())["track"]
    np.testing.assert_allclose(tr["e_X"], tr["X"] - tr["X_ref"], atol=1e-12)
    scored = tr["t"] <= T + 1e-9
    t = tr["t"][scored]
    e = np.hypot(tr["X"] - tr["X_ref"], tr["Y"] - tr["Y_ref"])[scored]
    assert m["rmse_position"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-9)
    late = t >= t[-1] / 2
    assert m["rmse_position_late"] == pytest.approx(math.sqrt(np.mean(e[late] ** 2)), rel=1e-9)
    assert m["final_position_error"] == pytest.approx(e[-1], rel=1e-9)
    assert m["solver_failures"] == 0
    if spec.track.substeps is not None:  # else the fewest stable: recorded, at least 1
        assert m["substeps"] == spec.track.substeps
    assert m["substeps"] >= 1


def test_applied_inputs_inside_box_and_rate_limits(run_dir) -> None:
    out, spec = run_dir
    tr = read_csv(out / "track.csv")
    c = spec.constraints
    delta = spec.track.sample_time
    step = round(delta / spec.track.sim_dt)
    cols = ("alpha0", "alpha_a") if spec.track.inputs == "alpha" else ("u1", "u2")
    held = np.stack([tr[k][:-1:step] for k in cols], 1)
    rates = np.diff(held, axis=0) / delta
    if spec.track.inputs == "u":
        lo, hi = np.array([c.u1[0], c.u2[0]]), np.array([c.u1[1], c.u2[1]])
        rlo, rhi = np.array([c.du1[0], c.du2[0]]), np.array([c.du1[1], c.du2[1]])
    else:
        lo = np.radians([c.alpha0_deg[0], c.alpha_a_deg[0]])
        hi = np.radians([c.alpha0_deg[1], c.alpha_a_deg[1]])
        rlo, rhi = -c.rate * np.ones(2), c.rate * np.ones(2)
    tol = 1e-9
    assert np.all(held >= lo - tol) and np.all(held <= hi + tol)
    assert np.all(rates >= rlo - 1e-6) and np.all(rates <= rhi + 1e-6)
    # Inputs are held between control updates (zero-order hold).
    for k in cols:
        blocks = tr[k][: (len(tr[k]) - 1) // step * step].reshape(-1, step)
        assert np.all(blocks == blocks[:, :1])
