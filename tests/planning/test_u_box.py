"""Issue 10 on the planner: an alpha-mode plan that keeps u(alpha) inside the paper's u box
(eq. 45) as an extra constraint (``PlanProblem.u_box``), and the planner's model with the plant's
``K_moment`` law (``plan.k_moment: plant``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fishexp import build
from fishexp.config import validate_data
from fishexp.constraints import UBox
from fishexp.ergodic import ErgodicBasis
from fishexp.errors import InputError
from fishexp.input_limits import into_u_box, u_and_jacobian
from fishexp.model import alpha_to_u
from fishexp.pdfs import GaussianPDF
from fishexp.planning import DirectOptions, PlanProblem, PtoOptions, plan_metrics, solve
from fishexp.planning.guesses import candidate_rates
from fishexp.results import plan_columns
from tests.helpers import alpha_box, fish, plan_reintegration_error, spec_of, u_box

EQ45 = UBox((0.0013, -0.0006), (0.7038, 0.0006))


def alpha_problem(u_limits: UBox | None, model=None) -> PlanProblem:
    """Paper-literal preset, alpha inputs, T = 2 s, K = 6."""
    basis = ErgodicBasis((6.0, 2.0), 6)
    phi = GaussianPDF((3.0, 1.0), ((0.15, 0.0), (0.0, 0.09))).coefficients(basis)
    z0 = np.array([0.5, 0, 0, 2.4, 0.7, 0.3, 0.0, math.radians(2.0)])
    return PlanProblem(model=model or fish("paper_literal"), inputs="alpha", box=alpha_box(), basis=basis,
                       phi=phi, z0=z0, horizon=2.0, dt=0.1, substeps=8, ergodic_weight=20.0,
                       control_weight=0.01 * np.eye(2), barrier_weight=1000.0, domain_barrier=True,
                       u_box=u_limits)


def pto() -> PtoOptions:
    return PtoOptions(descent="newton", max_iterations=15, tolerance=1e-6, starts=None, jit=True)


@pytest.mark.parametrize("method", ["pto", "direct"])
def test_plan_in_alpha_respects_the_u_box(method):
    free = solve(alpha_problem(None), pto())
    u_free, _ = u_and_jacobian(free.z[:, 6], free.z[:, 7])
    assert np.abs(u_free[:, 1]).max() > 0.0007  # without it the box is left
    p = alpha_problem(EQ45)
    options = pto() if method == "pto" else DirectOptions(max_iterations=300, tolerance=1e-6, jit=True)
    m = plan_metrics(p, solve(p, options))
    assert m["max_u_box_violation"] < 1e-6
    assert m["max_rate_violation"] == 0.0 and m["max_input_violation"] == 0.0
    assert "max_u_box_violation" not in plan_metrics(alpha_problem(None), free)


def test_u_box_only_in_the_alpha_parametrisation_and_guesses_inside_it():
    p = alpha_problem(EQ45)
    with pytest.raises(ValueError, match="alpha parametrisation"):
        PlanProblem(**{**p.__dict__, "inputs": "u", "box": u_box(),
                       "z0": np.concatenate([p.z0[:6], alpha_to_u(0.0, 0.035)])})
    b = p.bounds
    for w in candidate_rates(p):
        a = p.z0[6:8] + p.dt * np.cumsum(w, axis=0)  # the ramped inputs
        u, _ = u_and_jacobian(a[-1, 0], a[-1, 1])
        assert np.all(u >= b.u_lo - 1e-12) and np.all(u <= b.u_hi + 1e-12)
    moved = into_u_box(np.array([math.radians(40), math.radians(20)]), EQ45.lo, EQ45.hi)
    u, _ = u_and_jacobian(moved[0], moved[1])
    assert np.all(u >= EQ45.lo) and np.all(u <= EQ45.hi)


def test_the_spec_builds_the_u_box_margins_and_the_plant_law():
    spec = spec_of(model={"preset": "paper_literal"}, plan={"inputs": "alpha", "k_moment": "plant",
                                                            "u_box_margin": [0.0, 0.1], "rate_margin": 0.1},
                   constraints={"u_box_in_alpha": True})
    p = build.plan_problem(spec)
    assert p.u_box is not None and p.u_box.upper[1] == pytest.approx(0.00048)
    assert p.u_box.lower[0] == pytest.approx(0.0013)
    assert not p.model.simplified and p.box.rate_hi[0] == pytest.approx(0.8 * math.pi / 2)
    u_mode = spec_of(plan={"inputs": "u"}, constraints={"u_box_in_alpha": True})
    assert build.plan_problem(u_mode).u_box is None
    for bad in ({"plan": {"inputs": "u", "k_moment": "plant"}},
                {"plan": {"u_box_margin": 0.6}},
                {"plan": {"inputs": "alpha", "initial_state": {"alpha0_deg": 30.0, "alpha_a_deg": 20.0}},
                 "constraints": {"u_box_in_alpha": True}}):
        with pytest.raises(InputError):
            validate_data(bad)


def test_a_plan_with_the_plant_law_is_a_true_plant_law_trajectory():
    p = alpha_problem(EQ45, model=fish("paper_literal", simplified=False))
    res = solve(p, pto())
    spec = spec_of(model={"preset": "paper_literal"}, plan={"inputs": "alpha", "k_moment": "plant"})
    assert plan_reintegration_error(plan_columns(res.t, res.z, res.w, "alpha"), spec) < 5e-4


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 2.0))
@settings(max_examples=40, deadline=None)
def test_the_line_search_barrier_is_the_derivatives_barrier_to_the_bit(seed: int, spread: float) -> None:
    # objective_parts evaluates the barriers without their derivatives: the very same numbers.
    from fishexp.planning.problem import _relu_sq, _relu_sq_value, _u_barrier, _u_barrier_value

    p = alpha_problem(u_box())
    rng = np.random.default_rng(seed)
    z = np.zeros((p.n_intervals + 1, 8))
    z[:, 6] = rng.uniform(-1.0, 1.0, z.shape[0]) * spread
    z[:, 7] = rng.uniform(0.0, 0.6, z.shape[0]) * spread
    b = p.bounds
    assert _u_barrier_value(z, b) == _u_barrier(z, b)[0]
    x = rng.normal(size=(p.n_intervals + 1, 2)) * spread
    assert _relu_sq_value(x, b.w_lo, b.w_hi, b.w_width) == _relu_sq(x, b.w_lo, b.w_hi, b.w_width)[0]
