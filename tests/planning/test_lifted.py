"""The lifted direct method (issue 11 item 3): its hand-assembled derivatives are CasADi's, and it
solves the same problem as the dense transcription."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import fishexp
from fishexp import build
from fishexp.planning import DirectOptions, plan_metrics, solve
from fishexp.planning.lifted import multi_start, nlp_expressions
from tests.helpers import EXPERIMENTS


def physical(*overrides: str):
    spec = fishexp.load_spec(EXPERIMENTS / "physical.yaml", ["plan.method=direct", *overrides])
    options = build.plan_options(spec)
    assert isinstance(options, DirectOptions) and options.formulation == "lifted"  # the default
    return build.plan_problem(spec), options


@pytest.mark.parametrize("spec", ["physical", "paper"])  # paper: alpha inputs with the u box rows
def test_lifted_derivatives_are_the_exact_ones(spec: str) -> None:
    import casadi as ca

    if spec == "physical":
        p, opts = physical("plan.horizon=3", "plan.harmonics=3")
    else:
        s = fishexp.load_spec(EXPERIMENTS / "paper.yaml",
                              ["plan.method=direct", "plan.horizon=0.4", "plan.harmonics=3"])
        p, opts = build.plan_problem(s), build.plan_options(s)
        assert p.u_box is not None
    e = nlp_expressions(p, opts)
    x, pp, lf, lg = e["x"], e["p"], e["lam_f"], e["lam_g"]
    lag = lf * e["f"] + ca.dot(lg, e["g"])
    ref = ca.Function("ref", [x, pp, lf, lg], [ca.jacobian(e["g"], x), ca.triu(ca.hessian(lag, x)[0])])
    mine = ca.Function("mine", [x, pp, lf, lg], [e["jac_g"], ca.triu(e["hess_lag"])])
    rng = np.random.default_rng(1)
    n = p.n_intervals
    z = np.tile(p.z0, (n + 1, 1)) + 0.05 * rng.standard_normal((n + 1, 8))
    c = rng.standard_normal((p.basis.K + 1) ** 2)
    xv = np.concatenate([z.ravel(), 0.1 * rng.standard_normal(2 * n), c])
    pv = np.concatenate([p.phi.ravel(order="F"), [p.ergodic_weight], p.control_weight.ravel(order="F")])
    lgv = rng.standard_normal(e["g"].numel())
    for got, want in zip(mine(xv, pv, 0.7, lgv), ref(xv, pv, 0.7, lgv), strict=True):
        got, want = np.asarray(ca.densify(got)), np.asarray(ca.densify(want))
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)))


def test_lifted_direct_matches_the_dense_transcription() -> None:
    p, opts = physical("plan.horizon=20", "plan.harmonics=6", "plan.max_iterations=200")
    dense = solve(p, replace(opts, formulation="dense"))
    lifted = solve(p, opts)
    assert lifted.converged and lifted.method == "direct"
    assert lifted.objective <= dense.objective * (1 + 1e-3)
    m = plan_metrics(p, lifted)
    assert m["direct_formulation"] == "lifted" and m["max_gap"] < 1e-6
    assert m["max_input_violation"] <= 1e-7 and m["max_rate_violation"] <= 1e-7
    assert m["max_domain_violation"] <= 1e-7
    h = lifted.history
    assert h[0]["iteration"] == 0 and h[-1]["objective"] == lifted.objective


def test_multi_start_keeps_the_best_feasible_plan() -> None:
    from fishexp.planning.dynamics import horizon
    from fishexp.planning.guesses import starts

    p, opts = physical("plan.horizon=10", "plan.harmonics=4", "plan.max_iterations=50")
    hz, _ = horizon(p.model, p.inputs, p.dt, p.substeps, p.n_intervals, True)
    found = starts(p, None, hz)[:3]
    best, records = multi_start(p, opts, [(f"g{i}", z, w) for i, (z, w) in enumerate(found)])
    assert len(records) == 3 and all(r["max_gap"] < 1e-6 for r in records)
    assert best.objective == min(r["objective"] for r in records)


def test_direct_on_a_short_horizon_keeps_the_best_of_ptos_starts() -> None:
    """From PTO's lowest-J guess alone IPOPT can stop at a poor stationary point (paper.yaml:
    J 0.245 against 0.0128 from other starts): on short horizons direct tries PTO's multi-start
    candidates and keeps the best feasible plan."""
    from fishexp.planning.dynamics import horizon
    from fishexp.planning.guesses import starts

    spec = fishexp.load_spec(EXPERIMENTS / "smoke.yaml", ["plan.method=direct", "plan.starts=4"])
    p, opts = build.plan_problem(spec), build.plan_options(spec)
    result = solve(p, opts)
    hz, _ = horizon(p.model, p.inputs, p.dt, p.substeps, p.n_intervals, True)
    found = starts(p, None, hz, by_priority=True, limit=4)[:4]
    _, records = multi_start(p, opts, [(str(i), z, w) for i, (z, w) in enumerate(found)])
    assert result.info["direct_starts"] == 4
    assert result.objective == pytest.approx(min(r["objective"] for r in records), rel=1e-9)
    single = solve(p, replace(opts, starts=1))
    assert "direct_starts" not in single.info and result.objective <= single.objective


def test_direct_on_a_long_horizon_starts_from_the_default_planners_plan() -> None:
    """On long horizons direct starts IPOPT from PTO's own plan (search and polish) and says
    where it began; here it improves on it, and its plan holds the independent checks."""
    from fishexp.results import plan_columns
    from tests.helpers import ergodic_metric, gaussian_phi, plan_reintegration_error

    overrides = ["plan.horizon=100", "plan.harmonics=10"]  # N = 200: the search is on
    p, opts = physical(*overrides)
    spec = fishexp.load_spec(EXPERIMENTS / "physical.yaml", overrides)
    pto = solve(p, build.plan_options(spec))
    direct = solve(p, opts)
    m = plan_metrics(p, direct)
    assert m["start_method"] == "pto-newton" and m["initial_guess"] == pto.info["initial_guess"]
    assert m["start_objective"] == pytest.approx(pto.objective, rel=1e-9)
    assert direct.converged and m["max_gap"] < 1e-6
    assert direct.objective < pto.objective
    # The plan as written, checked from its rows: E from the Gaussian by quadrature, every row
    # re-integrated by an ODE solver, the domain held.
    plan = plan_columns(direct.t, direct.z, direct.w, p.inputs)
    L1, L2 = spec.domain.size
    E = ergodic_metric(plan["X"], plan["Y"], gaussian_phi(spec, spec.plan.harmonics), L1, L2)
    assert direct.ergodic_metric == pytest.approx(E, rel=0.01)
    assert plan_reintegration_error(plan, spec) < 5e-4
    assert m["max_input_violation"] <= 1e-7 and m["max_rate_violation"] <= 1e-7
    assert np.all((plan["X"] >= 0) & (plan["X"] <= L1) & (plan["Y"] >= 0) & (plan["Y"] <= L2))


def test_direct_reports_the_search_of_its_pto_start() -> None:
    # direct on a long horizon starts from PTO's plan: its search is as audible as PTO's own.
    spec = fishexp.load_spec(EXPERIMENTS / "physical.yaml", [
        "plan.method=direct", "plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=10"])
    events: list[dict] = []
    r = solve(build.plan_problem(spec), build.plan_options(spec), search_callback=events.append)
    assert [e["event"] for e in events[:2]] == ["stage", "stage_done"]
    assert events[-1]["event"] == "polish_done" and events[-1]["winner"] == r.info["initial_guess"]
