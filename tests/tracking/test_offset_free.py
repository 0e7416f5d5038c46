"""Issue 10 on the tracker: the offset-free NMPC (EKF of the plant's mismatch, SPEC §5
``track.estimator``) and physically honest inputs (the other parametrisation's limits as stage
rows). Short scenarios, no JIT."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fishexp import build
from fishexp.config import validate_data
from fishexp.constraints import UBox
from fishexp.errors import InputError
from fishexp.input_limits import alpha_of_u, u_and_jacobian
from fishexp.model import alpha_to_u, u_to_alpha
from fishexp.results import ESTIMATOR_SOLVER_COLUMNS, solver_columns, track_columns
from fishexp.tracking import ControlProblem, Reference
from fishexp.tracking.backends import jit_key
from fishexp.tracking.estimation import EKF, EkfOptions
from fishexp.tracking.parametric import (
    ParametricModel,
    parametric_rhs,
    shooting_map,
    theta_names,
    theta_nominal,
    theta_truth,
)
from fishexp.tracking.transcription import Transcription
from tests.helpers import Case, alpha_box, fish, paper_alpha, spec_of, u_box, weave_alpha

PAPER = fish("paper_literal")
PHYS = fish("corrected")
#: The paper's u box of eq. 45, kept on u(alpha).
EQ45 = UBox((0.0013, -0.0006), (0.7038, 0.0006))


def ekf_options(problem: ControlProblem, **ekf: object) -> EkfOptions:
    """The spec's default filter (``track.ekf``) for ``problem``, with some keys changed."""
    options = build.estimator_options(spec_of(track={"estimator": "ekf", "ekf": ekf}), problem)
    assert options is not None
    return options


def offset_free(case: Case, **ekf: object) -> Case:
    """The same case with the parametric model and the spec's default EKF."""
    problem = replace(case.problem, parametric=ParametricModel(2.0))
    return case.with_(parametric=problem.parametric, estimator=ekf_options(problem, **ekf))


def u_reference(ref: Reference) -> Reference:
    return Reference(ref.t, ref.X, ref.Y, ref.psi, p0=tuple(alpha_to_u(*ref.p0)),
                     vx0=ref.vx0, vy0=ref.vy0, omega0=ref.omega0)


def u_case(case: Case, **kw: object) -> Case:
    """The case tracked with ``u`` inputs (the reference's first inputs mapped to u)."""
    c = case.with_(inputs="u", **{"box": u_box(), **kw})
    return Case(c.problem, c.options, c.scenario, u_reference(case.ref), c.estimator)


# ----------------------------------------------------------------------------- the model
@pytest.mark.parametrize("inputs", ["alpha", "u"])
def test_parametric_model_is_the_simplified_model_at_nominal_and_the_plant_at_truth(inputs):
    import casadi as ca

    rng = np.random.default_rng(1)
    x, p, th = ca.SX.sym("x", 6), ca.SX.sym("p", 2), ca.SX.sym("th", 5)
    f = ca.Function("f", [x, p, th], [parametric_rhs(PHYS, x, p, th, inputs, 0.0)])
    for _ in range(20):
        xv = rng.normal(size=6) * [0.05, 0.02, 0.3, 1, 1, 3]
        a = np.array([rng.uniform(-0.8, 0.8), rng.uniform(0.05, 0.5)])
        pv = a if inputs == "alpha" else np.array(alpha_to_u(*a))
        nominal = np.asarray(f(xv, pv, theta_nominal(PHYS))).ravel()
        np.testing.assert_allclose(nominal, PHYS.rhs(xv, *a), rtol=1e-9, atol=1e-12)
        truth = np.asarray(f(xv, pv, theta_truth(PHYS.plant(), (0.01, -0.02)))).ravel()
        expect = np.asarray(PHYS.plant().rhs(xv, *a)) + np.array([0, 0, 0, 0.01, -0.02, 0])
        np.testing.assert_allclose(truth, expect, rtol=1e-7, atol=1e-10)


def test_alpha_from_u_is_the_exact_inverse_and_differentiable():
    import casadi as ca

    a0 = np.radians(np.linspace(-50, 50, 41))
    aa = np.radians(np.linspace(1.2, 30, 37))
    A0, AA = np.meshgrid(a0, aa)
    U1, U2 = alpha_to_u(A0, AA)
    b0, ba = alpha_of_u(U1, U2)
    np.testing.assert_allclose(b0, A0, atol=1e-12)
    np.testing.assert_allclose(ba, AA, atol=1e-12)
    np.testing.assert_allclose(b0, u_to_alpha(U1, U2)[0], atol=1e-12)
    u = ca.SX.sym("u", 2)
    J = ca.Function("J", [u], [ca.jacobian(ca.vertcat(*alpha_of_u(u[0], u[1])), u)])
    for i, j in [(0, 0), (10, 20), (36, 40)]:
        # d alpha / d u is the inverse of d u / d alpha (eq. 23)
        _, Ju = u_and_jacobian(np.array(A0[i, j]), np.array(AA[i, j]))
        np.testing.assert_allclose(np.asarray(J([U1[i, j], U2[i, j]])) @ Ju, np.eye(2), atol=1e-7)


# ----------------------------------------------------------------------------- the filter
def test_ekf_identifies_the_plants_k_moment_law():
    """Driven by a schedule that swings |alpha0|, the EKF's K_m law converges to eq. 17."""
    F_plant = shooting_map(PAPER, "alpha", 0.1, 20, 0.0)
    truth = theta_truth(PAPER.plant())
    case = offset_free(paper_alpha().with_(substeps=10))
    ekf = EKF(case.problem, case.estimator, np.zeros(6))
    x = np.array([0.6, 0, 0, 1, 1, 0])
    ekf.update(x, None)
    for k in range(30):
        p = weave_alpha(0.1 * k)
        x = np.asarray(F_plant(x, p, truth)).ravel()
        out = ekf.update(x, p)
    assert out.theta[0] == pytest.approx(truth[0], rel=0.02)
    assert out.theta[1] == pytest.approx(truth[1], rel=0.02)


def test_estimator_options_from_the_spec():
    problem = offset_free(paper_alpha()).problem
    o = ekf_options(problem, states=["k_moment", "current", "k_moment"])
    assert o.states == ("k_moment", "current_x", "current_y")
    assert o.initial_std == (0.1, 0.02, 0.02) and o.random_walk_std == (0.02, 0.002, 0.002)
    # the yaw bias's stds are in units of the box's largest tail yaw acceleration
    yaw = ekf_options(problem, states=["yaw_bias"], initial_std={"yaw_bias": 1.0})
    assert yaw.initial_std[0] > 5.0  # ~10.6 rad/s^2 on the paper preset
    assert theta_names(["k_moment_slope", "k_moment"]) == ("k_moment", "k_moment_slope")
    with pytest.raises(ValueError, match="unknown estimator state"):
        theta_names(["wind"])
    with pytest.raises(ValueError, match="order"):
        replace(o, states=("current_x", "k_moment", "current_y"))
    for bad in ({"states": ["wind"]}, {"states": []}, {"initial_std": {"k_moment": -1.0}},
                {"process_std": [1e-3, 1e-3, -1.0, 0, 0, 0]}):
        with pytest.raises(InputError):
            validate_data({"track": {"estimator": "ekf", "ekf": bad}})
    assert build.estimator_options(spec_of(), problem) is None  # estimator: none
    hash(o)


# ----------------------------------------------------------------------------- closed loop
def test_estimator_none_keeps_the_paper_formulation():
    case = paper_alpha()
    assert Transcription(case.problem).n_theta == 0
    est = offset_free(case)
    assert Transcription(est.problem).P.numel() == 3 * 10 + 5
    assert jit_key(est.problem, est.options) != jit_key(case.problem, case.options)
    with pytest.raises(ValueError, match="parametric"):
        case.nmpc().step(case.ref.initial_state(), np.asarray(case.ref.p0),
                         case.ref.pose(np.arange(1, 11) * 0.1), theta=theta_nominal(PAPER))


@pytest.mark.parametrize("solver", ["ipopt", "fatrop", "rti"])
def test_offset_free_nmpc_beats_the_constant_k_moment(solver):
    case = paper_alpha(solver=solver)
    base = case.metrics(case.run())
    est = offset_free(case)
    res = est.run()
    m = est.metrics(res)
    assert m["solver_failures"] == 0
    assert m["rmse_position_late"] < 0.5 * base["rmse_position_late"]
    cols = track_columns(res)
    for c in ("k_moment_est", "k_moment_slope_est", "k_moment_eff_est"):
        assert c in cols and cols[c].shape == cols["t"].shape
    truth = theta_truth(case.scenario.plant)
    assert cols["k_moment_slope_est"][-1] == pytest.approx(truth[1], rel=0.1)
    assert set(ESTIMATOR_SOLVER_COLUMNS) <= set(solver_columns(res))
    assert m["estimator_time_median_s"] > 0 and m["step_time_median_s"] >= m["solve_time_median_s"]


def test_offset_free_nmpc_with_u_inputs_noise_and_current():
    case = u_case(paper_alpha(), box=replace(u_box(), lower=(0.0013, -0.003), upper=(0.7038, 0.003)),
                  noise_std=(1e-3, 1e-3, 1e-2, 1e-4, 1e-4, 1e-3), current=(0.02, -0.01))
    base = case.metrics(case.run())
    est = offset_free(case, states=["k_moment", "k_moment_slope", "current"])
    res = est.run()
    m = est.metrics(res)
    assert m["solver_failures"] == 0
    assert m["rmse_position_late"] < base["rmse_position_late"]
    assert track_columns(res)["current_x_est"][-1] == pytest.approx(0.02, abs=0.01)


# ----------------------------------------------------------------------------- input limits
def test_alpha_tracker_keeps_u_inside_the_u_box():
    case = paper_alpha(duration=1.5, initial_offset=(0.05, -0.05, 0.2))
    free = case.run()
    assert np.abs(free.u2).max() > 0.0007  # without it the box is left
    boxed = case.with_(u_box=EQ45)
    m = boxed.metrics(boxed.run())
    assert m["max_u_box_violation"] < 1e-7
    assert m["max_alpha_rate"] <= math.pi / 2 + 1e-9
    with pytest.raises(ValueError, match="alpha parametrisation"):
        u_case(boxed)


def test_u_tracker_bounds_the_implied_alpha_rates():
    case = u_case(paper_alpha(duration=1.5, initial_offset=(0.05, -0.05, 0.3)))
    free = case.metrics(case.run())
    assert free["max_alpha_rate"] > math.pi / 2  # the u box alone lets alpha jump
    bounded = case.with_(alpha_box=alpha_box())
    m = bounded.metrics(bounded.run())
    assert m["solver_failures"] == 0
    assert m["max_alpha_rate"] <= math.pi / 2 * (1 + 1e-6)


def test_the_spec_builds_the_limits_and_the_parametric_model():
    spec = spec_of(model={"preset": "paper_literal"}, plan={"inputs": "alpha"},
                   track={"inputs": "alpha", "estimator": "ekf"}, constraints={"u_box_in_alpha": True})
    p = build.control_problem(spec)
    assert p.u_box == EQ45 and p.alpha_box is None and p.parametric == ParametricModel(2.0)
    u = build.control_problem(spec_of(track={"inputs": "u"}, constraints={"alpha_rates_in_u": True},
                                      plan={"inputs": "alpha"}))
    assert u.u_box is None and u.alpha_box == alpha_box() and u.parametric is None
    with pytest.raises(InputError, match="alpha_rates_in_u"):
        validate_data({"plan": {"inputs": "u"}, "constraints": {"alpha_rates_in_u": True}})
