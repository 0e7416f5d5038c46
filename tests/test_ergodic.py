"""Specification tests for the ergodic metric (SPEC §3).

Reference values are recomputed here independently of ``fishexp.ergodic``: composite Simpson on
fine grids for integrals over the domain, explicit double loops over ``k`` for coefficients, and
central finite differences for derivatives.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fishexp.ergodic import ErgodicBasis, ergodic_metric, trapezoid_weights
from fishexp.pdfs import GaussianPDF, GridPDF, MixturePDF, UniformPDF

SIZE = (6.0, 2.0)
PAPER_MEAN = (3.0, 1.0)
PAPER_COV = ((0.15, 0.0), (0.0, 0.09))


# ---- independent reference helpers ---------------------------------------------------------


def simpson_weights(n: int, length: float) -> np.ndarray:
    """Composite Simpson weights on ``n`` (odd) equispaced points over ``[0, length]``."""
    assert n % 2 == 1
    w = np.ones(n)
    w[1:-1:2] = 4.0
    w[2:-1:2] = 2.0
    return w * (length / (n - 1)) / 3.0


def fine_grid(nx: int = 3001, ny: int = 1001) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid axes and 2-D Simpson weights ``W[i_y, i_x]`` over the domain."""
    x = np.linspace(0.0, SIZE[0], nx)
    y = np.linspace(0.0, SIZE[1], ny)
    W = np.outer(simpson_weights(ny, SIZE[1]), simpson_weights(nx, SIZE[0]))
    return x, y, W


def ref_h(k1: int, k2: int) -> float:
    return math.sqrt((SIZE[0] if k1 == 0 else SIZE[0] / 2) * (SIZE[1] if k2 == 0 else SIZE[1] / 2))


def brute_phi(density: np.ndarray, x: np.ndarray, y: np.ndarray, W: np.ndarray, K: int):
    """``phi_k`` by Simpson from an (unnormalised) density sampled on the grid ``[i_y, i_x]``."""
    p = density / np.sum(W * density)
    k = np.arange(K + 1)
    cx = np.cos(np.outer(x, k) * np.pi / SIZE[0])  # (nx, K+1)
    cy = np.cos(np.outer(y, k) * np.pi / SIZE[1])  # (ny, K+1)
    raw = cx.T @ (W * p).T @ cy  # [k1, k2]
    h = np.array([[ref_h(a, b) for b in k] for a in k])
    return raw / h


def gaussian(X: np.ndarray, Y: np.ndarray, mean, cov) -> np.ndarray:
    S = np.asarray(cov, dtype=float)
    Si = np.linalg.inv(S)
    d = np.stack([X - mean[0], Y - mean[1]], axis=-1)
    q = np.einsum("...i,ij,...j->...", d, Si, d)
    return np.exp(-0.5 * q) / (2 * np.pi * np.sqrt(np.linalg.det(S)))


def ref_coefficients(X: np.ndarray, Y: np.ndarray, dt: float, K: int) -> np.ndarray:
    """Straightforward ``c_k``: double loop over k, trapezoid rule in time."""
    T = dt * (len(X) - 1)
    c = np.zeros((K + 1, K + 1))
    for k1 in range(K + 1):
        for k2 in range(K + 1):
            f = np.cos(k1 * np.pi * X / SIZE[0]) * np.cos(k2 * np.pi * Y / SIZE[1])
            integral = dt * (np.sum(f) - 0.5 * (f[0] + f[-1]))
            c[k1, k2] = integral / T / ref_h(k1, k2)
    return c


def ref_metric(X, Y, phi, dt, K) -> float:
    c = ref_coefficients(X, Y, dt, K)
    E = 0.0
    for k1 in range(K + 1):
        for k2 in range(K + 1):
            E += (1 + k1**2 + k2**2) ** -1.5 * (c[k1, k2] - phi[k1, k2]) ** 2
    return E


def random_traj(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(0, SIZE[0], n), rng.uniform(0, SIZE[1], n)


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


# ---- phi_k --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def grid():
    return fine_grid()


def test_paper_gaussian_phi_matches_closed_form_to_1e_10():
    """Diagonal Gaussian: product of 1-D truncated moments via the complex error function."""
    special = pytest.importorskip("scipy.special")
    K = 20
    b = ErgodicBasis(SIZE, K)

    def moments(m: float, s: float, L: float) -> np.ndarray:
        out = []
        for k in range(K + 1):
            om = k * np.pi / L
            z0 = (0.0 - m - 1j * om * s * s) / (s * np.sqrt(2))
            z1 = (L - m - 1j * om * s * s) / (s * np.sqrt(2))
            pre = 0.5 * np.exp(1j * om * m - 0.5 * om * om * s * s)
            out.append((pre * (special.erf(z1) - special.erf(z0))).real)
        return np.array(out)

    raw = np.outer(moments(3.0, math.sqrt(0.15), 6.0), moments(1.0, 0.3, 2.0))
    expect = raw / raw[0, 0] / b.h
    phi = GaussianPDF(PAPER_MEAN, PAPER_COV).coefficients(b)
    np.testing.assert_allclose(phi, expect, rtol=0, atol=1e-10)


def test_gaussian_phi_against_brute_force(grid):
    x, y, W = grid
    Xg, Yg = np.meshgrid(x, y)
    K = 20
    b = ErgodicBasis(SIZE, K)
    # The paper PDF, and one close to a wall (truncation matters) with a strong correlation.
    cases = [(PAPER_MEAN, PAPER_COV), ((1.0, 0.4), ((0.2, 0.12), (0.12, 0.1)))]
    for mean, cov in cases:
        expect = brute_phi(gaussian(Xg, Yg, mean, cov), x, y, W, K)
        phi = GaussianPDF(mean, cov).coefficients(b)
        np.testing.assert_allclose(phi, expect, rtol=0, atol=1e-6)


def test_nondiagonal_path_agrees_with_diagonal_path():
    """A vanishing correlation goes through the general (nested) quadrature: same answer."""
    b = ErgodicBasis(SIZE, 20)
    diag = GaussianPDF(PAPER_MEAN, PAPER_COV).coefficients(b)
    tilted = GaussianPDF(PAPER_MEAN, ((0.15, 1e-13), (1e-13, 0.09))).coefficients(b)
    np.testing.assert_allclose(tilted, diag, rtol=0, atol=1e-11)


def test_thin_tilted_gaussian_matches_rotated_diagonal_mass():
    """A thin ridge inside the domain: total mass ~1, and phi_00 = 1 / h_00."""
    b = ErgodicBasis(SIZE, 20)
    g = GaussianPDF((3.0, 1.0), ((0.05, 0.0098), (0.0098, 0.002)))
    assert g.mass(SIZE) == pytest.approx(1.0, abs=1e-9)
    phi = g.coefficients(b)
    assert phi[0, 0] == pytest.approx(1 / b.h[0, 0], rel=1e-12)


def test_mixture_phi_against_brute_force(grid):
    x, y, W = grid
    Xg, Yg = np.meshgrid(x, y)
    K = 12
    b = ErgodicBasis(SIZE, K)
    comps = (
        (2.0, (1.5, 0.5), ((0.1, 0.02), (0.02, 0.05))),
        (1.0, (4.5, 1.6), ((0.3, 0.0), (0.0, 0.08))),
        (1.0, (5.8, 0.1), ((0.05, 0.0), (0.0, 0.05))),  # mostly outside: truncated
    )
    dens = sum(w * gaussian(Xg, Yg, m, c) for w, m, c in comps)
    expect = brute_phi(dens, x, y, W, K)
    mix = MixturePDF(comps)
    np.testing.assert_allclose(mix.weights, [0.5, 0.25, 0.25])
    np.testing.assert_allclose(mix.coefficients(b), expect, rtol=0, atol=1e-6)


def test_uniform_phi(grid):
    x, y, W = grid
    b = ErgodicBasis(SIZE, 5)
    expect = brute_phi(np.ones((len(y), len(x))), x, y, W, 5)
    np.testing.assert_allclose(UniformPDF().coefficients(b), expect, atol=1e-12)


def _bilinear_ref(values: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear interpolation done as two passes of 1-D linear interpolation."""
    ny, nx = values.shape
    xs, ys = np.linspace(0, SIZE[0], nx), np.linspace(0, SIZE[1], ny)
    rows = np.array([np.interp(x, xs, r) for r in values])  # (ny, len(x))
    return np.array([np.interp(y, ys, col) for col in rows.T]).T  # (len(y), len(x))


def test_grid_phi_against_brute_force(grid):
    x, y, W = grid  # 3000 x 1000 Simpson intervals: an even number per grid cell below
    rng = np.random.default_rng(3)
    values = rng.uniform(0.0, 5.0, size=(5, 7))  # ny = 5 rows (Y), nx = 7 columns (X)
    K = 20
    b = ErgodicBasis(SIZE, K)
    expect = brute_phi(_bilinear_ref(values, x, y), x, y, W, K)
    np.testing.assert_allclose(GridPDF(values).coefficients(b), expect, rtol=0, atol=1e-9)


def test_grid_2x2_is_exact_for_a_ramp():
    """Smallest grid: values linear in X only; phi_k vanishes for k2 != 0."""
    b = ErgodicBasis(SIZE, 8)
    phi = GridPDF(np.array([[0.0, 1.0], [0.0, 1.0]])).coefficients(b)
    np.testing.assert_allclose(phi[:, 1:], 0.0, atol=1e-14)
    # p(x, y) = x / 36 on [0, 6] x [0, 2]; phi_(k,0) = int p cos(k pi x/6) / h.
    for k in range(1, 9):
        integral = 2 * (6 / (k * np.pi)) ** 2 * ((-1) ** k - 1) / 36
        assert phi[k, 0] == pytest.approx(integral / ref_h(k, 0), abs=1e-13)


def test_grid_rows_are_y():
    """values[i_y, i_x]: mass in the last row means mass near Y = L2."""
    values = np.zeros((3, 4))
    values[-1, :] = 1.0
    pdf = GridPDF(values)
    assert pdf.density(3.0, 2.0, SIZE) > 0
    assert pdf.density(3.0, 0.0, SIZE) == 0


@pytest.mark.parametrize(
    "pdf",
    [
        GaussianPDF((1.0, 0.4), ((0.2, 0.12), (0.12, 0.1))),
        MixturePDF(((1.0, (1.0, 1.0), ((0.1, 0.0), (0.0, 0.1))), (3.0, (5.5, 1.9), PAPER_COV))),
        UniformPDF(),
        GridPDF(np.arange(35.0).reshape(5, 7)),
    ],
    ids=["gaussian", "mixture", "uniform", "grid"],
)
def test_density_is_normalised_and_zero_outside(pdf, grid):
    x, y, W = grid
    Xg, Yg = np.meshgrid(x, y)
    assert np.sum(W * pdf.density(Xg, Yg, SIZE)) == pytest.approx(1.0, abs=1e-6)
    outside = pdf.density(np.array([-0.1, 3.0, 6.1, 3.0]), np.array([1.0, -0.1, 1.0, 2.1]), SIZE)
    np.testing.assert_array_equal(outside, 0.0)
    # The density and the coefficients describe the same function.
    b = ErgodicBasis(SIZE, 6)
    np.testing.assert_allclose(
        pdf.coefficients(b), brute_phi(pdf.density(Xg, Yg, SIZE), x, y, W, 6), atol=1e-6
    )


def test_grid_density_matches_bilinear_reference():
    values = np.random.default_rng(1).uniform(0, 1, (4, 6))
    xs = np.linspace(0, 6, 37)
    ys = np.linspace(0, 2, 23)
    Xg, Yg = np.meshgrid(xs, ys)
    ref = _bilinear_ref(values, xs, ys)
    pdf = GridPDF(values)
    dens = pdf.density(Xg, Yg, SIZE)
    # Normalisation constant = integral of the bilinear interpolant = 2-D trapezoid rule.
    wx = np.full(6, 6 / 5)
    wx[[0, -1]] /= 2
    wy = np.full(4, 2 / 3)
    wy[[0, -1]] /= 2
    np.testing.assert_allclose(dens, ref / (wy @ values @ wx), rtol=1e-12)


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


@pytest.mark.parametrize(
    "cov",
    [
        ((1.0, 0.0), (0.0, -1.0)),  # indefinite
        ((1.0, 2.0), (2.0, 1.0)),  # symmetric but not PD
        ((0.0, 0.0), (0.0, 1.0)),  # singular
        ((1.0, 0.1), (0.2, 1.0)),  # not symmetric
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # wrong shape
        ((1.0, float("nan")), (float("nan"), 1.0)),
    ],
)
def test_bad_covariance_is_rejected(cov):
    with pytest.raises(ValueError, match="cov"):
        GaussianPDF((1.0, 1.0), cov)
    with pytest.raises(ValueError, match="cov"):
        MixturePDF(((1.0, (1.0, 1.0), cov),))


def test_bad_mean_is_rejected():
    with pytest.raises(ValueError, match="mean"):
        GaussianPDF((1.0, 2.0, 3.0), PAPER_COV)


@pytest.mark.parametrize("weight", [0.0, -1.0, float("nan"), float("inf")])
def test_non_positive_weight_is_rejected(weight):
    with pytest.raises(ValueError, match="weight"):
        MixturePDF(((1.0, (1.0, 1.0), PAPER_COV), (weight, (2.0, 1.0), PAPER_COV)))


def test_empty_or_malformed_mixture_is_rejected():
    with pytest.raises(ValueError, match="component"):
        MixturePDF(())
    with pytest.raises(ValueError, match="component"):
        MixturePDF(((1.0, (1.0, 1.0)),))


@pytest.mark.parametrize(
    ("values", "match"),
    [
        (np.array([[1.0, -0.1], [1.0, 1.0]]), "non-negative"),
        (np.zeros((3, 3)), "sum to zero"),
        (np.ones((1, 5)), "2x2"),
        (np.ones((5, 1)), "2x2"),
        (np.ones(4), "2x2"),
        (np.ones((2, 2, 2)), "2x2"),
        (np.array([[1.0, np.nan], [1.0, 1.0]]), "finite"),
    ],
)
def test_bad_grid_is_rejected(values, match):
    with pytest.raises(ValueError, match=match):
        GridPDF(values)


def test_grid_is_copied_and_read_only():
    values = np.ones((3, 3))
    pdf = GridPDF(values)
    values[0, 0] = 100.0
    assert pdf.values[0, 0] == 1.0
    with pytest.raises(ValueError):
        pdf.values[0, 0] = 2.0


def test_gaussian_without_mass_in_domain_is_an_error():
    b = ErgodicBasis(SIZE, 3)
    g = GaussianPDF((50.0, 50.0), ((0.1, 0.0), (0.0, 0.1)))
    with pytest.raises(ValueError, match="mass"):
        g.coefficients(b)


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
