"""Specification tests for the ergodic metric (SPEC §3).

Reference values are recomputed independently of ``fishexp.ergodic`` (tests/ergodic_reference.py,
and here): composite Simpson on fine grids for integrals over the domain, explicit double loops over
``k`` for coefficients, and central finite differences for derivatives.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fishexp.ergodic import ErgodicBasis, ergodic_metric, trapezoid_weights
from fishexp.pdfs import GaussianPDF, MixturePDF, UniformPDF
from tests.ergodic_reference import (
    PAPER_COV,
    PAPER_MEAN,
    SIZE,
    fine_grid,
    random_traj,
    ref_coefficients,
    ref_h,
    ref_metric,
)

# ---- basis --------------------------------------------------------------------------------


def test_basis_attributes_match_spec_formulae():
    b = ErgodicBasis(SIZE, 4)
    assert b.K == 4 and b.size == SIZE
    assert b.lam.shape == b.h.shape == (5, 5)
    for k1 in range(5):
        for k2 in range(5):
            assert b.h[k1, k2] == pytest.approx(ref_h(k1, k2), rel=1e-15)
            assert b.lam[k1, k2] == pytest.approx((1 + k1**2 + k2**2) ** -1.5, rel=1e-15)


def test_basis_is_orthonormal_on_the_domain():
    K = 6
    b = ErgodicBasis(SIZE, K)
    x, y, W = fine_grid(601, 201)
    Xg, Yg = np.meshgrid(x, y)  # [i_y, i_x]
    F = b.basis_function(Xg, Yg).reshape(*Xg.shape, -1)  # (ny, nx, M)
    gram = np.einsum("yx,yxa,yxb->ab", W, F, F)
    np.testing.assert_allclose(gram, np.eye((K + 1) ** 2), atol=1e-9)


def test_basis_function_values_and_shape():
    b = ErgodicBasis(SIZE, 3)
    X = np.array([[0.3, 5.9], [2.0, 4.4]])
    Y = np.array([[1.7, 0.1], [0.0, 2.0]])
    F = b.basis_function(X, Y)
    assert F.shape == (2, 2, 4, 4)
    for k1 in range(4):
        for k2 in range(4):
            expect = np.cos(k1 * np.pi * X / 6) * np.cos(k2 * np.pi * Y / 2) / ref_h(k1, k2)
            np.testing.assert_allclose(F[..., k1, k2], expect, atol=1e-15)


def test_trapezoid_weights():
    w = trapezoid_weights(5, 0.1)
    np.testing.assert_allclose(w, [0.125, 0.25, 0.25, 0.25, 0.125])
    assert trapezoid_weights(2, 3.0).sum() == pytest.approx(1.0)
    with pytest.raises(ValueError):
        trapezoid_weights(1, 0.1)
    with pytest.raises(ValueError):
        trapezoid_weights(5, 0.0)


# ---- c_k, E and derivatives -----------------------------------------------------------------


def test_coefficients_and_metric_match_reference():
    rng = np.random.default_rng(0)
    K, dt = 9, 0.1
    b = ErgodicBasis(SIZE, K)
    X, Y = random_traj(rng, 31)
    phi = GaussianPDF(PAPER_MEAN, PAPER_COV).coefficients(b)
    np.testing.assert_allclose(b.coefficients(X, Y, dt), ref_coefficients(X, Y, dt, K), rtol=1e-10,
                               atol=1e-14)
    E = b.metric(X, Y, phi, dt)
    assert E == pytest.approx(ref_metric(X, Y, phi, dt, K), rel=1e-10)
    assert ergodic_metric(b, X, Y, phi, dt) == E
    assert b.metric_grad(X, Y, phi, dt)[0] == pytest.approx(E, rel=1e-13)


def _fd_gradient(b, z, phi, dt, eps=1e-6):
    g = np.zeros_like(z)
    for idx in np.ndindex(z.shape):
        zp, zm = z.copy(), z.copy()
        zp[idx] += eps
        zm[idx] -= eps
        g[idx] = (b.metric(zp[:, 0], zp[:, 1], phi, dt) - b.metric(zm[:, 0], zm[:, 1], phi, dt))
    return g / (2 * eps)


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    b = ErgodicBasis(SIZE, 8)
    phi = GaussianPDF(PAPER_MEAN, PAPER_COV).coefficients(b)
    X, Y = random_traj(rng, 12)
    _, grad = b.metric_grad(X, Y, phi, 0.2)
    assert grad.shape == (12, 2)
    fd = _fd_gradient(b, np.stack([X, Y], axis=1), phi, 0.2)
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-8 * np.abs(fd).max() + 1e-12)


def test_hessian_matches_finite_differences_of_the_metric():
    rng = np.random.default_rng(2)
    b = ErgodicBasis(SIZE, 6)
    phi = GaussianPDF(PAPER_MEAN, PAPER_COV).coefficients(b)
    X, Y = random_traj(rng, 7)
    dt = 0.1
    H = b.metric_hessian(X, Y, phi, dt)
    n = 2 * len(X)
    assert H.shape == (n, n)
    z0 = np.stack([X, Y], axis=1).ravel()  # [X0, Y0, X1, Y1, ...]

    def f(z: np.ndarray) -> float:
        return b.metric(z[0::2], z[1::2], phi, dt)

    eps = 1e-4
    fd = np.zeros((n, n))
    eye = np.eye(n) * eps
    for i in range(n):
        for j in range(n):
            fd[i, j] = (
                f(z0 + eye[i] + eye[j])
                - f(z0 + eye[i] - eye[j])
                - f(z0 - eye[i] + eye[j])
                + f(z0 - eye[i] - eye[j])
            ) / (4 * eps * eps)
    np.testing.assert_allclose(H, H.T, atol=1e-15 * np.abs(H).max())
    np.testing.assert_allclose(H, fd, rtol=0, atol=1e-5 * np.abs(H).max())


def test_hessian_matches_finite_differences_of_the_gradient_tightly():
    rng = np.random.default_rng(4)
    b = ErgodicBasis(SIZE, 20)
    phi = MixturePDF(
        ((1.0, (2.0, 0.7), ((0.2, 0.05), (0.05, 0.1))), (1.0, (4.0, 1.4), PAPER_COV))
    ).coefficients(b)
    X, Y = random_traj(rng, 9)
    dt = 0.1
    H = b.metric_hessian(X, Y, phi, dt)
    z0 = np.stack([X, Y], axis=1).ravel()
    eps = 1e-6
    fd = np.zeros_like(H)
    for i in range(len(z0)):
        zp, zm = z0.copy(), z0.copy()
        zp[i] += eps
        zm[i] -= eps
        gp = b.metric_grad(zp[0::2], zp[1::2], phi, dt)[1].ravel()
        gm = b.metric_grad(zm[0::2], zm[1::2], phi, dt)[1].ravel()
        fd[:, i] = (gp - gm) / (2 * eps)
    np.testing.assert_allclose(H, fd, rtol=0, atol=1e-7 * np.abs(H).max())


def test_hessian_factors_and_derivatives_are_consistent():
    rng = np.random.default_rng(5)
    b = ErgodicBasis(SIZE, 7)
    phi = UniformPDF().coefficients(b)
    X, Y = random_traj(rng, 10)
    E, grad, A, blocks = b.hessian_factors(X, Y, phi, 0.3)
    E2, grad2, H = b.metric_derivatives(X, Y, phi, 0.3)
    assert A.shape == (64, 20) and blocks.shape == (10, 2, 2)
    assert E == E2 == pytest.approx(b.metric(X, Y, phi, 0.3), rel=1e-13)
    np.testing.assert_array_equal(grad, grad2)
    dense_blocks = np.zeros((20, 20))
    for i in range(10):
        dense_blocks[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = blocks[i]
    np.testing.assert_allclose(H, A.T @ A + dense_blocks, atol=1e-14 * np.abs(H).max())
    np.testing.assert_allclose(b.metric_hessian(X, Y, phi, 0.3), H)


def test_lingering_at_the_peak_beats_staying_far_away():
    b = ErgodicBasis(SIZE, 20)
    phi = GaussianPDF(PAPER_MEAN, PAPER_COV).coefficients(b)
    t = np.linspace(0, 2 * np.pi, 51)
    near_X, near_Y = 3.0 + 0.3 * np.cos(3 * t), 1.0 + 0.25 * np.sin(5 * t)
    far_X, far_Y = 0.5 + 0.3 * np.cos(3 * t), 0.3 + 0.2 * np.sin(5 * t)
    e_near = b.metric(near_X, near_Y, phi, 0.1)
    e_far = b.metric(far_X, far_Y, phi, 0.1)
    assert 0 <= e_near < e_far


# ---- properties --------------------------------------------------------------------------


traj_len = st.integers(min_value=2, max_value=40)


@st.composite
def trajectories(draw):
    n = draw(traj_len)
    xs = draw(arrays(float, n, elements=st.floats(0.0, SIZE[0])))
    ys = draw(arrays(float, n, elements=st.floats(0.0, SIZE[1])))
    return xs, ys


_B = ErgodicBasis(SIZE, 10)
_PHI = GaussianPDF(PAPER_MEAN, PAPER_COV).coefficients(_B)


@settings(max_examples=60, deadline=None)
@given(trajectories(), st.floats(1e-3, 10.0))
def test_metric_properties(traj, dt):
    X, Y = traj
    E = _B.metric(X, Y, _PHI, dt)
    assert E >= 0
    # Reversing time does not change a time average.
    assert _B.metric(X[::-1], Y[::-1], _PHI, dt) == pytest.approx(E, rel=1e-9, abs=1e-15)
    # c_00 is the time average of a constant.
    c = _B.coefficients(X, Y, dt)
    assert c[0, 0] == pytest.approx(1 / _B.h[0, 0], rel=1e-12)
    # c_k does not depend on dt (only the sample order matters).
    np.testing.assert_allclose(_B.coefficients(X, Y, 1.0), c, atol=1e-14)
    # |c_k| <= max |F_k| = 1 / h_k.
    assert np.all(np.abs(c) <= 1 / _B.h + 1e-12)


@settings(max_examples=30, deadline=None)
@given(trajectories())
def test_metric_is_blind_to_reflection_through_the_walls(traj):
    """Why the planner needs a domain barrier: mirrored trajectories have the same E."""
    X, Y = traj
    E = _B.metric(X, Y, _PHI, 0.1)
    assert _B.metric(-X, Y, _PHI, 0.1) == pytest.approx(E, rel=1e-9, abs=1e-15)
    assert _B.metric(X, 2 * SIZE[1] - Y, _PHI, 0.1) == pytest.approx(E, rel=1e-9, abs=1e-15)


@settings(max_examples=30, deadline=None)
@given(trajectories())
def test_uniform_target_prefers_spread(traj):
    """Against the uniform target, E equals sum over k != 0 of Lambda_k c_k^2."""
    X, Y = traj
    phi = UniformPDF().coefficients(_B)
    c = _B.coefficients(X, Y, 0.1)
    c[0, 0] = 0.0
    assert _B.metric(X, Y, phi, 0.1) == pytest.approx(float(np.sum(_B.lam * c * c)), rel=1e-9,
                                                       abs=1e-15)


# ---- validation ---------------------------------------------------------------------------


def test_bad_basis_and_trajectory_inputs_are_rejected():
    with pytest.raises(ValueError):
        ErgodicBasis((6.0, 0.0), 5)
    with pytest.raises(ValueError):
        ErgodicBasis(SIZE, -1)
    b = ErgodicBasis(SIZE, 3)
    phi = UniformPDF().coefficients(b)
    with pytest.raises(ValueError, match="phi"):
        b.metric(np.zeros(3), np.zeros(3), np.zeros((3, 3)), 0.1)
    with pytest.raises(ValueError):
        b.metric(np.zeros(3), np.zeros(4), phi, 0.1)
    with pytest.raises(ValueError):
        b.metric(np.zeros(1), np.zeros(1), phi, 0.1)
    with pytest.raises(ValueError):
        b.metric(np.array([0.0, np.nan]), np.zeros(2), phi, 0.1)
