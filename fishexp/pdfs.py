"""Target PDFs on the domain (SPEC §3) and their cosine coefficients ``phi_k``.

Every PDF is restricted to the domain and renormalised there; ``phi_k`` are computed by composite
Gauss-Legendre quadrature (separable wherever the density is), accurate to ~1e-13. Pure numpy;
no file I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Protocol, runtime_checkable

import numpy as np

from fishexp.ergodic import ErgodicBasis, check_size

__all__ = ["GaussianPDF", "GridPDF", "MixturePDF", "TargetPDF", "UniformPDF"]

# Gaussians are integrated over mean +- _TAIL sigma only: exp(-_TAIL^2 / 2) ~ 1e-31 beyond.
_TAIL = 12.0
# Gauss-Legendre order per panel. Panels are at most one sigma and ~2 rad of the highest
# harmonic wide, where a degree-15 exact rule already reaches ~1e-15 (checked against the
# closed form with the complex error function; orders 8 to 16 agree).
_GL_ORDER = 8
# Elements per temporary (nodes x harmonics) in the nested quadrature: bounds memory (~32 MB).
_CHUNK = 4_000_000
# Safety cap on panels per axis (a needle-like Gaussian would otherwise ask for millions).
_MAX_PANELS = 20_000
# Total mass below which a PDF is considered to have no support in the domain.
_MIN_MASS = 1e-12

# --------------------------------------------------------------------------------------------
# Quadrature helpers
# --------------------------------------------------------------------------------------------


@lru_cache(maxsize=8)
def _gl_rule(order: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(order)


def _composite_gl(lo: np.ndarray, hi: np.ndarray, n_panels: int) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes/weights on ``[lo, hi]`` (arrays: one interval per row).

    Returns arrays of shape ``lo.shape + (n_panels * _GL_ORDER,)``.
    """
    t, wt = _gl_rule(_GL_ORDER)
    lo = np.asarray(lo, dtype=float)[..., None]
    hi = np.asarray(hi, dtype=float)[..., None]
    edges = lo + (hi - lo) * np.linspace(0.0, 1.0, n_panels + 1)
    half = 0.5 * np.diff(edges, axis=-1)[..., None]
    mid = 0.5 * (edges[..., 1:] + edges[..., :-1])[..., None]
    nodes = (mid + half * t).reshape(*lo.shape[:-1], -1)
    weights = (half * wt).reshape(*lo.shape[:-1], -1)
    return nodes, weights


def _n_panels(length: float, width: float) -> int:
    return int(min(_MAX_PANELS, max(4, math.ceil(length / width))))


def _phase_width(L: float, K: int) -> float:
    """Panel width that keeps the highest harmonic's phase per panel below 2 rad."""
    return math.inf if K == 0 else 2.0 * L / (K * math.pi)


def _normal_pdf(x: np.ndarray, m: float, s: float) -> np.ndarray:
    return np.exp(-0.5 * ((x - m) / s) ** 2) / (s * math.sqrt(2.0 * math.pi))


def _gauss1d_moments(m: float, s: float, L: float, K: int) -> np.ndarray:
    """``integral_0^L N(x; m, s^2) cos(k pi x / L) dx`` for ``k = 0..K``."""
    lo, hi = max(0.0, m - _TAIL * s), min(L, m + _TAIL * s)
    if hi <= lo:
        return np.zeros(K + 1)
    width = min(s, _phase_width(L, K))
    x, wq = _composite_gl(np.array(lo), np.array(hi), _n_panels(hi - lo, width))
    f = wq * _normal_pdf(x, m, s)
    return np.cos(np.outer(x, np.pi * np.arange(K + 1) / L)).T @ f


@lru_cache(maxsize=64)
def _gaussian_moments(
    mean: tuple[float, float],
    cov: tuple[tuple[float, float], tuple[float, float]],
    size: tuple[float, float],
    K: int,
) -> np.ndarray:
    """Unnormalised cosine moments ``integral_D N(x; mean, cov) cos cos`` (no ``1/h``).

    Entry ``[0, 0]`` is the mass of the Gaussian inside the domain. Cached (read-only result)
    because a planner asks for the same target many times.
    """
    (L1, L2), (mx, my) = size, mean
    sxx, sxy, syy = cov[0][0], cov[0][1], cov[1][1]
    sx, sy = math.sqrt(sxx), math.sqrt(syy)
    if sxy == 0.0:
        # Diagonal covariance: the density is separable, so two 1-D integrals suffice.
        out = np.outer(_gauss1d_moments(mx, sx, L1, K), _gauss1d_moments(my, sy, L2, K))
        out.setflags(write=False)
        return out
    # General covariance: N(x, y) = N(x; mx, sx^2) N(y; mu(x), sc^2) with mu(x) = my + beta (x-mx).
    # Outer quadrature in x, inner in y over mu(x) +- _TAIL sc, so a thin tilted ridge costs no
    # more than a round blob.
    beta = sxy / sxx
    sc = math.sqrt((sxx * syy - sxy * sxy) / sxx)
    lo, hi = max(0.0, mx - _TAIL * sx), min(L1, mx + _TAIL * sx)
    if hi <= lo:
        return np.zeros((K + 1, K + 1))
    # x must resolve the marginal, the harmonics, and how fast the inner integral changes with x
    # (the ridge moves by beta per unit x: phase of y-harmonics and crossing the y walls).
    width_x = min(sx, _phase_width(L1, K), sc / abs(beta), _phase_width(L2, K) / abs(beta))
    x, wx = _composite_gl(np.array(lo), np.array(hi), _n_panels(hi - lo, width_x))
    mu = my + beta * (x - mx)
    ylo = np.clip(mu - _TAIL * sc, 0.0, L2)
    yhi = np.clip(mu + _TAIL * sc, 0.0, L2)
    n_in = _n_panels(min(L2, 2 * _TAIL * sc), min(sc, _phase_width(L2, K)))
    ky = np.pi * np.arange(K + 1) / L2
    inner = np.empty((x.shape[0], K + 1))  # inner[i, k2] = int N(y | x_i) cos(k2 pi y/L2) dy
    rows = max(1, _CHUNK // (n_in * _GL_ORDER * (K + 1)))
    for start in range(0, x.shape[0], rows):
        sl = slice(start, start + rows)
        y, wy = _composite_gl(ylo[sl], yhi[sl], n_in)  # empty rows [L2, L2] get zero weight
        fy = wy * _normal_pdf(y - mu[sl, None], 0.0, sc)
        inner[sl] = np.einsum("ij,ijk->ik", fy, np.cos(y[:, :, None] * ky))
    fx = wx * _normal_pdf(x, mx, sx)
    cx = np.cos(np.outer(x, np.pi * np.arange(K + 1) / L1))
    out = (cx * fx[:, None]).T @ inner
    out.setflags(write=False)
    return out


def _check_mass(mass: float, what: str) -> float:
    if not (math.isfinite(mass) and mass > _MIN_MASS):
        raise ValueError(f"{what} has (numerically) no mass inside the domain ({mass:.3g})")
    return mass


def _in_domain(X: np.ndarray, Y: np.ndarray, size: tuple[float, float]) -> np.ndarray:
    return (X >= 0) & (X <= size[0]) & (Y >= 0) & (Y <= size[1])


# --------------------------------------------------------------------------------------------
# Target PDFs
# --------------------------------------------------------------------------------------------


@runtime_checkable
class TargetPDF(Protocol):
    """What the planner needs from a target distribution."""

    def density(self, X: np.ndarray, Y: np.ndarray, size: tuple[float, float]) -> np.ndarray:
        """Density normalised over the domain, zero outside."""
        ...

    def coefficients(self, basis: ErgodicBasis) -> np.ndarray:
        """``phi_k``, shape ``(K+1, K+1)``."""
        ...


def _check_mean(mean: object) -> tuple[float, float]:
    m = np.asarray(mean, dtype=float)
    if m.shape != (2,) or not np.all(np.isfinite(m)):
        raise ValueError(f"mean must be two finite numbers, got {mean!r}")
    return float(m[0]), float(m[1])


def check_cov(cov: object) -> tuple[tuple[float, float], tuple[float, float]]:
    """A 2x2 covariance, symmetric positive definite (the one statement of the rule: the spec's
    validation calls it too)."""
    c = np.asarray(cov, dtype=float)
    if c.shape != (2, 2) or not np.all(np.isfinite(c)):
        raise ValueError(f"covariance {cov!r} is not a finite 2x2 matrix")
    if abs(c[0, 1] - c[1, 0]) > 1e-12 * max(1.0, float(np.max(np.abs(c)))):
        raise ValueError(f"covariance {c.tolist()} is not symmetric")
    off = 0.5 * (c[0, 1] + c[1, 0])
    # 2x2 SPD iff the leading minors are positive.
    if not (c[0, 0] > 0 and c[0, 0] * c[1, 1] - off * off > 0):
        raise ValueError(f"covariance {c.tolist()} is not positive definite")
    return (float(c[0, 0]), off), (off, float(c[1, 1]))


def check_grid_values(values: object) -> np.ndarray:
    """Grid PDF values as a float array: 2-D, at least 2x2, finite, non-negative, not all zero
    (the one statement of the rule: the spec's validation calls it too)."""
    v = np.array(values, dtype=float)
    if v.ndim != 2 or v.shape[0] < 2 or v.shape[1] < 2:
        raise ValueError(f"expected a 2-D array of at least 2x2, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values must be finite")
    if np.any(v < 0):
        raise ValueError(f"values must be non-negative (min {v.min():.3g})")
    if not np.any(v > 0):
        raise ValueError("values sum to zero")
    return v


def _gaussian_raw_density(
    X: np.ndarray, Y: np.ndarray, mean: tuple[float, float], cov: tuple[tuple[float, float], ...]
) -> np.ndarray:
    (a, b), (_, d) = cov
    det = a * d - b * b
    dx, dy = X - mean[0], Y - mean[1]
    q = (d * dx * dx - 2 * b * dx * dy + a * dy * dy) / det
    return np.exp(-0.5 * q) / (2 * math.pi * math.sqrt(det))


@dataclass(frozen=True)
class GaussianPDF:
    """Gaussian truncated to the domain and renormalised there.

    Parameters
    ----------
    mean : tuple of float
        ``(x, y)``.
    cov : array_like
        2x2 symmetric positive definite covariance (stored as nested tuples).
    """

    mean: tuple[float, float]
    cov: tuple[tuple[float, float], tuple[float, float]]

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean", _check_mean(self.mean))
        object.__setattr__(self, "cov", check_cov(self.cov))

    def _moments(self, size: tuple[float, float], K: int) -> np.ndarray:
        return _gaussian_moments(self.mean, self.cov, check_size(size), K)

    def mass(self, size: tuple[float, float]) -> float:
        """Probability mass of the untruncated Gaussian inside the domain."""
        return float(self._moments(size, 0)[0, 0])

    def density(self, X: np.ndarray, Y: np.ndarray, size: tuple[float, float]) -> np.ndarray:
        """Truncated, renormalised density (zero outside the domain)."""
        X, Y = np.broadcast_arrays(np.asarray(X, dtype=float), np.asarray(Y, dtype=float))
        z = _check_mass(self.mass(size), "the Gaussian")
        p = _gaussian_raw_density(X, Y, self.mean, self.cov) / z
        return np.where(_in_domain(X, Y, check_size(size)), p, 0.0)

    def coefficients(self, basis: ErgodicBasis) -> np.ndarray:
        """``phi_k`` of the truncated, renormalised Gaussian."""
        raw = self._moments(basis.size, basis.K)
        return raw / _check_mass(float(raw[0, 0]), "the Gaussian") / basis.h


@dataclass(frozen=True)
class MixturePDF:
    """Gaussian mixture restricted to the domain and renormalised as a whole.

    Parameters
    ----------
    components : tuple
        ``((weight, mean, cov), ...)``; weights must be positive and are rescaled to sum to 1.
        The mixture density (not each component) is normalised over the domain.
    """

    components: tuple[tuple[float, tuple[float, float], tuple[tuple[float, float], ...]], ...]
    _gaussians: tuple[GaussianPDF, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        comps = tuple(self.components)
        if not comps:
            raise ValueError("a mixture needs at least one component")
        parsed = []
        for j, comp in enumerate(comps):
            try:
                weight, mean, cov = comp
            except (TypeError, ValueError):
                raise ValueError(
                    f"mixture component {j} must be (weight, mean, cov), got {comp!r}"
                ) from None
            weight = float(weight)
            if not (math.isfinite(weight) and weight > 0):
                raise ValueError(f"mixture weight {j} must be positive, got {weight}")
            parsed.append((weight, _check_mean(mean), check_cov(cov)))
        total = sum(p[0] for p in parsed)
        parsed = [(w / total, m, c) for w, m, c in parsed]
        object.__setattr__(self, "components", tuple(parsed))
        object.__setattr__(self, "_gaussians", tuple(GaussianPDF(m, c) for _, m, c in parsed))

    @property
    def weights(self) -> np.ndarray:
        """Normalised component weights."""
        return np.array([c[0] for c in self.components])

    def _moments(self, size: tuple[float, float], K: int) -> np.ndarray:
        return sum(
            (w * g._moments(size, K) for w, g in zip(self.weights, self._gaussians, strict=True)),
            start=np.zeros((K + 1, K + 1)),
        )

    def density(self, X: np.ndarray, Y: np.ndarray, size: tuple[float, float]) -> np.ndarray:
        """Mixture density restricted to the domain and renormalised (zero outside)."""
        X, Y = np.broadcast_arrays(np.asarray(X, dtype=float), np.asarray(Y, dtype=float))
        z = _check_mass(float(self._moments(size, 0)[0, 0]), "the mixture")
        p = sum(
            w * _gaussian_raw_density(X, Y, g.mean, g.cov)
            for w, g in zip(self.weights, self._gaussians, strict=True)
        )
        return np.where(_in_domain(X, Y, check_size(size)), p / z, 0.0)

    def coefficients(self, basis: ErgodicBasis) -> np.ndarray:
        """``phi_k`` of the renormalised mixture."""
        raw = self._moments(basis.size, basis.K)
        return raw / _check_mass(float(raw[0, 0]), "the mixture") / basis.h


@dataclass(frozen=True)
class UniformPDF:
    """Uniform density over the domain."""

    def density(self, X: np.ndarray, Y: np.ndarray, size: tuple[float, float]) -> np.ndarray:
        """``1 / (L1 L2)`` inside the domain, zero outside."""
        X, Y = np.broadcast_arrays(np.asarray(X, dtype=float), np.asarray(Y, dtype=float))
        size = check_size(size)
        return np.where(_in_domain(X, Y, size), 1.0 / (size[0] * size[1]), 0.0)

    def coefficients(self, basis: ErgodicBasis) -> np.ndarray:
        """Only ``phi_00 = 1 / h_00`` is non-zero (cosines with k != 0 integrate to zero)."""
        phi = np.zeros((basis.K + 1, basis.K + 1))
        phi[0, 0] = 1.0 / basis.h[0, 0]
        return phi


def _hat_cos_moments(n_nodes: int, L: float, K: int) -> np.ndarray:
    """``integral_0^L hat_i(x) cos(k pi x / L) dx``: ``(n_nodes, K+1)``, hats on a uniform grid.

    Quadrature per grid cell (integrand = linear x cosine, smooth within a cell), with enough
    panels per cell that the highest harmonic turns at most ~1 rad per panel.
    """
    cells = n_nodes - 1
    d = L / cells
    per_cell = max(1, math.ceil(K * math.pi / cells))
    t, wt = _composite_gl(np.array(0.0), np.array(1.0), per_cell)  # on [0, 1]
    s = np.arange(cells)[:, None] + t[None, :]  # (cells, q) in node units
    cos = np.cos(s[:, :, None] * (np.pi * np.arange(K + 1) / cells))  # (cells, q, K+1)
    left = d * np.einsum("q,cqk->ck", wt * (1.0 - t), cos)
    right = d * np.einsum("q,cqk->ck", wt * t, cos)
    out = np.zeros((n_nodes, K + 1))
    out[:-1] += left
    out[1:] += right
    return out


@dataclass(frozen=True, eq=False)
class GridPDF:
    """Density given on a regular grid over the domain, bilinearly interpolated.

    Parameters
    ----------
    values : numpy.ndarray
        ``values[i_y, i_x]`` at ``x = linspace(0, L1, nx)[i_x]``, ``y = linspace(0, L2, ny)[i_y]``
        (rows are Y: image/CSV convention). At least 2x2, non-negative, positive integral.
        Stored as a read-only float copy; equality is identity.
    """

    values: np.ndarray

    def __post_init__(self) -> None:
        try:
            v = check_grid_values(self.values)  # a copy: the caller's array may change later
        except ValueError as exc:
            raise ValueError(f"grid values: {exc}") from None
        v.setflags(write=False)
        object.__setattr__(self, "values", v)

    @cached_property
    def _trapezoid_mass_unit(self) -> float:
        # Integral of the bilinear interpolant on the unit square = 2-D trapezoid rule.
        ny, nx = self.values.shape
        wx = np.full(nx, 1.0 / (nx - 1))
        wx[[0, -1]] *= 0.5
        wy = np.full(ny, 1.0 / (ny - 1))
        wy[[0, -1]] *= 0.5
        return float(wy @ self.values @ wx)

    def density(self, X: np.ndarray, Y: np.ndarray, size: tuple[float, float]) -> np.ndarray:
        """Bilinear interpolant, normalised over the domain, zero outside."""
        X, Y = np.broadcast_arrays(np.asarray(X, dtype=float), np.asarray(Y, dtype=float))
        size = check_size(size)
        ny, nx = self.values.shape
        u = np.clip(X / size[0], 0.0, 1.0) * (nx - 1)
        v = np.clip(Y / size[1], 0.0, 1.0) * (ny - 1)
        i = np.clip(np.floor(u).astype(int), 0, nx - 2)
        j = np.clip(np.floor(v).astype(int), 0, ny - 2)
        tu, tv = u - i, v - j
        g = self.values
        p = (
            (1 - tu) * (1 - tv) * g[j, i]
            + tu * (1 - tv) * g[j, i + 1]
            + (1 - tu) * tv * g[j + 1, i]
            + tu * tv * g[j + 1, i + 1]
        )
        mass = self._trapezoid_mass_unit * size[0] * size[1]
        return np.where(_in_domain(X, Y, size), p / mass, 0.0)

    def coefficients(self, basis: ErgodicBasis) -> np.ndarray:
        """``phi_k`` of the interpolant: separable, ``Hx^T V^T Hy`` with hat-cosine moments."""
        ny, nx = self.values.shape
        hx = _hat_cos_moments(nx, basis.size[0], basis.K)
        hy = _hat_cos_moments(ny, basis.size[1], basis.K)
        raw = hx.T @ self.values.T @ hy
        return raw / _check_mass(float(raw[0, 0]), "the grid PDF") / basis.h
