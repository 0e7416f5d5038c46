"""Specification tests for the target PDFs and their coefficients ``phi_k`` (SPEC §3).

Reference values are recomputed independently of ``fishexp.pdfs`` (tests/ergodic_reference.py):
composite Simpson on fine grids, explicit double loops over ``k``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fishexp.ergodic import ErgodicBasis
from fishexp.pdfs import GaussianPDF, GridPDF, MixturePDF, UniformPDF
from tests.ergodic_reference import PAPER_COV, PAPER_MEAN, SIZE, brute_phi, fine_grid, gaussian, ref_h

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
