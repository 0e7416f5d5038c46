"""Specification tests of the planners (SPEC §4, §7): small problems (K = 8, N = 20-30)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from fishexp.ergodic import ErgodicBasis
from fishexp.pdfs import GaussianPDF
from fishexp.planning import (
    DirectOptions,
    PlanningError,
    PlanProblem,
    PlanSolution,
    PtoOptions,
    plan_metrics,
    solve,
)
from fishexp.planning.dynamics import horizon
from fishexp.planning.problem import objective_parts
from fishexp.results import plan_columns
from tests.helpers import fish, plan_reintegration_error, spec_of, u_box

SIZE = (6.0, 2.0)


def paper_like(
    mean: tuple[float, float] = (3.0, 1.0),
    start: tuple[float, float, float] = (2.4, 0.7, 0.3),
    **kw: object,
) -> PlanProblem:
    """The paper's setting shrunk: paper_literal, u inputs, T = 2.5 s, dt = 0.1, K = 8."""
    basis = ErgodicBasis(SIZE, 8)
    phi = GaussianPDF(mean, ((0.15, 0.0), (0.0, 0.09))).coefficients(basis)
    z0 = np.array([0.3, 0.0, 0.0, *start, 0.005, 0.0])
    args: dict[str, object] = dict(
        model=fish("paper_literal"), inputs="u", box=u_box(), basis=basis,
        phi=phi, z0=z0, horizon=2.5, dt=0.1, substeps=8, ergodic_weight=20.0,
        control_weight=0.01 * np.eye(2), barrier_weight=1000.0, domain_barrier=True, u_box=None,
    )
    args.update(kw)
    return PlanProblem(**args)  # type: ignore[arg-type]


def pto(descent: str = "newton", max_iterations: int = 15, **kw: object) -> PtoOptions:
    return PtoOptions(descent=descent, max_iterations=max_iterations, tolerance=1e-6,  # type: ignore[arg-type]
                      starts=None, jit=True, **kw)  # type: ignore[arg-type]


def direct(max_iterations: int = 300) -> DirectOptions:
    return DirectOptions(max_iterations=max_iterations, tolerance=1e-6, jit=True)


def reintegration_error(problem: PlanProblem, result: PlanSolution) -> float:
    """Largest position gap between the plan's samples and an accurate re-integration (SPEC §1
    re-written apart from the production model)."""
    cols = plan_columns(result.t, result.z, result.w, problem.inputs)
    return plan_reintegration_error(cols, spec_of(model={"preset": "paper_literal"},
                                                  plan={"inputs": problem.inputs}))


@pytest.mark.parametrize("descent", ["newton", "riccati"])
def test_pto_objective_decreases_monotonically(descent: str) -> None:
    p = paper_like()
    r = solve(p, pto(descent, 10))
    J = [h["objective"] for h in r.history]
    assert len(J) >= 2 and J[-1] < J[0]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(J))
    assert [h["iteration"] for h in r.history] == list(range(len(J)))
    assert {"objective", "ergodic_metric", "control_effort", "step", "dir_derivative"} <= set(
        r.history[-1]
    )
    # The reported terms add up (objective = q E + control_effort + barrier).
    assert r.objective == pytest.approx(
        p.ergodic_weight * r.ergodic_metric + r.control_effort + r.barrier, rel=1e-12
    )


def test_pto_plan_is_a_true_trajectory() -> None:
    p = paper_like()
    r = solve(p, pto(max_iterations=8))
    assert r.z.shape == (p.n_intervals + 1, 8) and r.w.shape == (p.n_intervals, 2)
    np.testing.assert_allclose(r.z[0], p.z0)
    assert reintegration_error(p, r) < 5e-4


def test_projection_returns_dynamically_feasible_trajectory() -> None:
    """Projection of an arbitrary (infeasible) curve lands on the dynamics."""
    p = paper_like()
    hz, _ = horizon(p.model, p.inputs, p.dt, p.substeps, p.n_intervals, True)
    w = np.zeros((p.n_intervals, 2))
    z = hz.rollout(p.z0, w)
    rng = np.random.default_rng(0)
    alpha = z + 0.01 * rng.standard_normal(z.shape) * np.array([1, 1, 1, 1, 1, 1, 0.01, 1e-5])
    A, B = hz.linearize(z, w)
    from fishexp.planning.dynamics import lqr_gains
    from fishexp.planning.lq import projection_weights

    q, rr = projection_weights(p, pto())
    K = lqr_gains(A, B, p.dt * np.diag(q), p.dt * np.diag(rr))
    zp, wp = hz.project(p.z0, alpha, w + 0.01, K)
    res = PlanSolution(p.t, zp, wp, [], False, "", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, "test")
    assert reintegration_error(p, res) < 5e-4


def test_bounds_and_domain_kept_with_pdf_near_a_wall() -> None:
    # Target hugging the bottom wall: without the barrier the plan walks out of the domain.
    p = paper_like(mean=(3.0, 0.15), start=(2.5, 0.4, -0.3))
    r = solve(p, pto())
    m = plan_metrics(p, r)
    assert m["max_input_violation"] == 0.0
    assert m["max_rate_violation"] == 0.0
    assert m["max_domain_violation"] == 0.0


def test_newton_beats_riccati_at_the_same_budget() -> None:
    newton = solve(paper_like(), pto("newton", 12))
    riccati = solve(paper_like(), pto("riccati", 12))
    assert newton.objective < riccati.objective


def test_direct_satisfies_hard_bounds() -> None:
    p = paper_like(horizon=2.0)
    r = solve(p, direct())
    m = plan_metrics(p, r)
    assert m["max_input_violation"] <= 1e-7
    assert m["max_rate_violation"] <= 1e-7
    assert m["max_domain_violation"] <= 1e-7
    assert r.objective < r.history[0]["objective"]
    assert reintegration_error(p, r) < 5e-4
    assert r.build_time_s >= 0.0 and r.method == "direct"
    # Every IPOPT iteration carries its E and control effort (iteration callback).
    assert len(r.history) == r.iterations + 1 > 2
    for h in r.history:
        assert np.isfinite(h["ergodic_metric"]) and np.isfinite(h["control_effort"])


def test_plan_metrics_violations() -> None:
    p = paper_like()
    n = p.n_intervals
    z = np.tile(p.z0, (n + 1, 1))
    w = np.zeros((n, 2))
    parts = objective_parts(p, z, w)
    res = PlanSolution(p.t, z, w, [{}], True, "", 0.1, 0.2, 0.0, parts.objective,
                       parts.ergodic_metric, parts.control_effort, parts.barrier, "test")
    m = plan_metrics(p, res)
    keys = {"ergodic_metric", "objective", "control_effort", "barrier", "iterations", "converged",
            "solve_time_s", "build_time_s", "max_input_violation", "max_rate_violation",
            "max_domain_violation"}
    assert keys <= set(m)
    assert m["max_input_violation"] == m["max_rate_violation"] == m["max_domain_violation"] == 0
    z2, w2 = z.copy(), w.copy()
    z2[3, 7] = p.box.hi[1] + 1e-4
    z2[5, 4] = -0.2
    w2[2, 0] = p.box.rate_hi[0] + 0.5
    m2 = plan_metrics(p, replace(res, z=z2, w=w2))
    assert m2["max_input_violation"] == pytest.approx(1e-4)
    assert m2["max_domain_violation"] == pytest.approx(0.2)
    assert m2["max_rate_violation"] == pytest.approx(0.5)
    # And the barrier sees them.
    assert objective_parts(p, z2, w2).barrier > parts.barrier


def test_planning_error_on_nan() -> None:
    z0 = np.array([np.nan, 0.0, 0.0, 2.4, 0.7, 0.3, 0.005, 0.0])
    with pytest.raises(PlanningError, match="non-finite"):
        solve(paper_like(z0=z0), pto())


def test_invalid_problems_are_rejected() -> None:
    with pytest.raises(ValueError, match="outside the box"):
        paper_like(z0=np.array([0.3, 0, 0, 2.4, 0.7, 0.3, 0.8, 0.0]))
    with pytest.raises(ValueError, match="multiple"):
        paper_like(horizon=2.55)
    with pytest.raises(TypeError, match="PtoOptions or DirectOptions"):
        solve(paper_like(), "bogus")  # type: ignore[arg-type]


def test_newton_no_worse_than_direct() -> None:
    """The multi-start condensed Newton reaches at least IPOPT's objective (same discrete J,
    hard bounds there, barrier here) with a feasible plan."""
    newton = solve(paper_like(), pto(max_iterations=60))
    ipopt = solve(paper_like(), direct())
    assert newton.objective <= ipopt.objective * (1 + 1e-3)
    p = paper_like()
    m = plan_metrics(p, newton)
    assert m["max_input_violation"] == m["max_rate_violation"] == m["max_domain_violation"] == 0
    assert reintegration_error(p, newton) < 5e-4


def test_multi_start_history_is_that_of_the_winner() -> None:
    p = paper_like()
    seen: list[dict[str, float]] = []
    r = solve(p, pto(max_iterations=20), callback=seen.append)
    assert seen == r.history
    assert [h["iteration"] for h in r.history] == list(range(len(r.history)))
    assert r.history[-1]["objective"] == r.objective


def lqr_gains_numpy(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Reference: time-varying discrete LQR gains by the textbook backward Riccati recursion."""
    n = A.shape[0]
    K = np.empty((n, 2, 8))
    P = Q.copy()
    for i in range(n - 1, -1, -1):
        PB = P @ B[i]
        K[i] = np.linalg.solve(R + B[i].T @ PB, PB.T @ A[i])
        P = Q + A[i].T @ P @ (A[i] - B[i] @ K[i])
        P = 0.5 * (P + P.T)
    return K


def test_lqr_gains_match_the_numpy_recursion() -> None:
    from fishexp.planning.dynamics import lqr_gains

    rng = np.random.default_rng(3)
    n = 7
    A = np.eye(8) + 0.05 * rng.standard_normal((n, 8, 8))
    B = 0.1 * rng.standard_normal((n, 8, 2))
    Q, R = np.diag(rng.random(8)), np.diag(rng.random(2) + 0.1)
    for jit in (False, True):
        np.testing.assert_allclose(lqr_gains(A, B, Q, R, jit), lqr_gains_numpy(A, B, Q, R),
                                   rtol=1e-10, atol=1e-12)


def test_buffered_call_matches_casadi() -> None:
    """The FunctionBuffer wrapper returns what a plain CasADi call returns (sparse outputs
    filled in, a one-step argument repeated over the map)."""
    import casadi as ca

    from fishexp.planning.buffered import BufferedFunction

    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2, 2)
    f = ca.Function("f", [x, y], [ca.jacobian(ca.vertcat(x[0] * y[0, 1], ca.sin(x[2])), x),
                                  y @ x[:2]])
    fm = f.map(4)
    rng = np.random.default_rng(1)
    X, Y = rng.standard_normal((3, 4)), rng.standard_normal((2, 2))
    ref = [np.asarray(r) for r in fm(X, Y)]
    got = BufferedFunction(fm)(X, Y)
    for a, b in zip(ref, got, strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-14)


def test_lower_inverse() -> None:
    from fishexp.planning.qp import lower_inverse

    rng = np.random.default_rng(2)
    for n in (5, 130, 257):
        A = rng.standard_normal((n, n))
        L = np.linalg.cholesky(A @ A.T + n * np.eye(n))
        Li = lower_inverse(L)
        np.testing.assert_allclose(Li @ L, np.eye(n), atol=1e-12)
        assert np.all(np.triu(Li, 1) == 0.0)


def test_a_descent_from_a_non_finite_trajectory_ends_with_a_planning_error() -> None:
    """The global search hands regridded candidates to PTO runs; one whose coarse roll-out
    diverged must end its run with a PlanningError (ranked last), not raise a ValueError."""
    from fishexp.planning import pto as pto_module

    p = paper_like()
    ctx = pto_module._Context(p, pto())
    z = np.tile(p.z0, (p.n_intervals + 1, 1))
    z[5:, 3] = np.nan
    run = pto_module._Run(ctx, z, np.zeros((p.n_intervals, 2)))
    run.iterate()
    assert run.done is not None and isinstance(run.error, PlanningError)
    assert "non-finite" in str(run.error) and not np.isfinite(run.objective)


def test_a_short_plan_that_starts_toward_a_wall_keeps_swimming() -> None:
    """Every multi-start began at the lowest thrust, where thrust (~ alpha_a^2) has almost no
    gradient: the fish stopped swimming and coasted into the corner (J 7.78, 0.5 m of path)."""
    from fishexp import build
    from fishexp.config import load_spec
    from tests.helpers import REPO

    spec = load_spec(REPO / "experiments" / "physical.yaml", [
        "plan.horizon=60", "plan.max_iterations=20", "plan.initial_state.X=0.35",
        "plan.initial_state.Y=0.35", "plan.initial_state.psi=-2.3"])
    problem = build.plan_problem(spec)
    result = solve(problem, build.plan_options(spec))
    m = plan_metrics(problem, result)
    assert m["objective"] < 2.0 and m["path_length_m"] > 2.0 and m["max_domain_violation"] == 0


def test_a_riccati_plan_ends_inside_its_boxes() -> None:
    """The scaled riccati metric's projection does not saturate; its barrier let alpha_a reach
    1.069 deg against the 1.2 deg bound. The plan ends with a saturated projection."""
    from fishexp import build
    from fishexp.config import load_spec
    from tests.helpers import REPO

    spec = load_spec(REPO / "experiments" / "physical.yaml", [
        "plan.descent=riccati", "plan.horizon=60", "plan.max_iterations=20"])
    problem = build.plan_problem(spec)
    result = solve(problem, build.plan_options(spec))
    m = plan_metrics(problem, result)
    assert m["max_input_violation"] == m["max_rate_violation"] == 0.0
    assert m["iterations"] <= 20 and m["max_domain_violation"] == 0.0
    assert result.history[-1]["objective"] == result.objective == objective_parts(
        problem, result.z, result.w).objective
