"""The fish model reproduces SPEC §1's constants and reference figures."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from fishexp import build
from fishexp.model import alpha_to_u, rk4_step, u_to_alpha
from fishexp.simulate import simulate_open_loop
from tests.helpers import fish, spec_of

CORRECTED = fish("corrected")
LITERAL = fish("paper_literal")


def test_derived_constants_match_spec_table() -> None:
    # Independent numbers: SPEC §1 lists them to 4-6 digits.
    k = CORRECTED.constants
    assert k.m == pytest.approx(0.490874, rel=1e-6)
    assert k.m1 == pytest.approx(0.3731)
    assert k.m2 == pytest.approx(0.5409)
    assert k.J3 == pytest.approx(6.121e-4)
    assert k.c1 == pytest.approx(2.0844)
    assert k.c2 == pytest.approx(24.30)
    assert k.c4 == pytest.approx(1.27757, rel=1e-5)
    assert k.G == pytest.approx(1 / 6.121e-4)
    assert (k.b1, k.b2, k.b3) == pytest.approx((7.0169e-4, 1.4520e-3, 0.089818), rel=1e-4)
    lit = LITERAL.constants
    assert lit.G == 1.0
    assert (lit.b1, lit.b2, lit.b3) == pytest.approx((17.131, 35.450, 2192.8), rel=1e-4)


def test_k_moment_simplified_and_plant() -> None:
    assert CORRECTED.k_moment(0.3) == pytest.approx(0.2034)
    plant = CORRECTED.plant()
    assert plant.k_moment(math.radians(20)) == pytest.approx(-0.0074 + 0.008432 * 20, rel=1e-6)
    # |alpha0|: the plant turns both ways (SPEC §9 item 5).
    assert plant.k_moment(math.radians(-20)) == pytest.approx(plant.k_moment(math.radians(20)))


def test_steady_forward_speed_matches_reference() -> None:
    r = simulate_open_loop(CORRECTED.plant(), np.zeros(6), 0.0, math.radians(30), 120.0, 0.05)
    speed = r.steady_metrics()["steady_speed"]
    assert speed == pytest.approx(0.0628, rel=0.01)
    assert speed == pytest.approx(0.009988 * 2 * math.pi, rel=0.01)


def test_speed_scales_with_frequency_and_sqrt_k_force() -> None:
    model = build.plant_model(spec_of(model={"tail_frequency": math.pi, "k_force": 4.0}))
    r = simulate_open_loop(model, np.zeros(6), 0.0, math.radians(30), 200.0, 0.1)
    assert r.steady_metrics()["steady_speed"] == pytest.approx(0.009988 * math.pi * 2, rel=0.01)


@pytest.mark.parametrize(("alpha0_deg", "radius"), [(10, 0.229), (20, 0.165), (30, 0.125)])
def test_steady_turning_radius_matches_reference(alpha0_deg: float, radius: float) -> None:
    r = simulate_open_loop(CORRECTED.plant(), np.zeros(6), math.radians(alpha0_deg), math.radians(30),
                           150.0, 0.05)
    assert r.steady_metrics()["turning_radius"] == pytest.approx(radius, rel=0.02)


def test_opposite_bias_turns_the_opposite_way() -> None:
    a = simulate_open_loop(CORRECTED.plant(), np.zeros(6), math.radians(20), math.radians(30), 60, 0.05)
    b = simulate_open_loop(CORRECTED.plant(), np.zeros(6), math.radians(-20), math.radians(30), 60, 0.05)
    assert a.x[-1, 2] == pytest.approx(-b.x[-1, 2], rel=1e-9)


def test_straight_swimming_is_open_loop_unstable_in_corrected() -> None:
    # Linearise sway-yaw about the straight steady state and find the growth rate ~ +0.23 1/s.
    v = 0.0628
    alpha_a = math.radians(30)
    f = CORRECTED.casadi_rhs("alpha")
    x = ca.SX.sym("x", 6)
    jac = ca.Function("j", [x], [ca.jacobian(f(x, ca.DM([0.0, alpha_a])), x)])
    # Find the exact steady speed first.
    xs = np.array([v, 0, 0, 0, 0, 0.0])
    for _ in range(20):
        dx = np.array(f(xs, [0.0, alpha_a])).ravel()
        xs[0] -= dx[0] / float(jac(xs)[0, 0])
    A = np.array(jac(xs))[:3, :3]
    growth = max(np.linalg.eigvals(A).real)
    assert growth == pytest.approx(0.23, abs=0.02)


@settings(max_examples=200, deadline=None)
@given(st.floats(-50, 50), st.floats(1.2, 30))
def test_u_to_alpha_inverts_eq23(a0_deg: float, aa_deg: float) -> None:
    a0, aa = math.radians(a0_deg), math.radians(aa_deg)
    u1, u2 = alpha_to_u(a0, aa)
    b0, ba = u_to_alpha(u1, u2)
    assert float(b0) == pytest.approx(a0, abs=1e-10)
    assert float(ba) == pytest.approx(aa, abs=1e-10)


def test_u_to_alpha_is_vectorised_and_handles_u2_zero() -> None:
    u1 = np.array([0.0013, 0.1, 0.7038])
    a0, aa = u_to_alpha(u1, np.zeros(3))
    np.testing.assert_allclose(a0, 0.0)
    np.testing.assert_allclose(alpha_to_u(a0, aa)[0], u1, rtol=1e-12)


def test_numpy_and_casadi_agree_for_both_presets_and_parametrisations() -> None:
    rng = np.random.default_rng(1)
    for model in (CORRECTED, LITERAL, CORRECTED.plant(), LITERAL.plant()):
        for inputs in ("alpha", "u"):
            if inputs == "u" and not model.simplified:
                continue
            f = model.casadi_rhs(inputs, augmented=True)
            for _ in range(5):
                z = np.concatenate([rng.normal(0, 0.1, 3), rng.normal(1, 1, 3),
                                    [0.2, 0.3] if inputs == "alpha" else [0.3, 0.0004]])
                w = rng.normal(0, 0.1, 2)
                np.testing.assert_allclose(np.array(f(z, w)).ravel(), model.augmented_rhs(z, w, inputs),
                                           rtol=1e-12, atol=1e-12)


def test_u_and_alpha_parametrisations_give_the_same_dynamics() -> None:
    x = np.array([0.05, 0.01, 0.1, 1.0, 1.0, 0.4])
    for model in (LITERAL, CORRECTED.plant()):
        a0, aa = math.radians(12), math.radians(25)
        np.testing.assert_allclose(model.rhs(x, a0, aa), model.rhs_u(x, *alpha_to_u(a0, aa)), rtol=1e-12)


def test_smooth_forms_have_finite_jacobian_at_rest() -> None:
    # atan2 would give NaN derivatives at vx = vy = 0 (NOTES): the smooth beta must not.
    f = LITERAL.casadi_rhs("u", augmented=True)
    z, w = ca.SX.sym("z", 8), ca.SX.sym("w", 2)
    J = ca.Function("J", [z, w], [ca.jacobian(f(z, w), z)])
    assert np.all(np.isfinite(np.array(J(np.zeros(8), np.zeros(2)))))


def test_rk4_matches_an_accurate_ode_solver() -> None:
    model = CORRECTED.plant()
    x0 = np.array([0.03, 0.0, 0.0, 1.0, 1.0, 0.2])
    p = np.array([math.radians(15), math.radians(25)])
    x = x0
    for _ in range(10):
        x = rk4_step(lambda x, p: model.rhs(x, p[0], p[1]), x, p, 0.5, 2)
    ref = solve_ivp(lambda t, x: model.rhs(x, p[0], p[1]), (0, 5), x0, rtol=1e-11, atol=1e-13).y[:, -1]
    assert np.linalg.norm(x[3:5] - ref[3:5]) < 1e-7


def test_mismatch_scales_table_i() -> None:
    p = CORRECTED.params.scaled({"C_D": 1.2})
    assert p.C_D == pytest.approx(0.386 * 1.2)
    assert p.m_b == 0.311
