"""Gaussian-process estimate of the field from the readings (SPEC §10 ``estimate``).

A thin wrapper around scikit-learn's :class:`~sklearn.gaussian_process.GaussianProcessRegressor`
(the well-kept default of NOTES: no incremental update, each fit redoes the Cholesky; with
``optimizer=None`` the hyperparameters stay fixed). scikit-learn is imported here only, lazily.

- Prior mean: the median of the readings (robust to the many readings a fish takes on a hotspot
  it exploits; the mean would drift up and make unexplored cells look warm).
- Thinning: readings are averaged in square bins of ``thin`` metres (position and value); a bin of
  ``n`` readings gets the noise variance ``noise^2 / n``. Along-track readings 6 cm apart are
  nearly redundant for a 0.4 m length scale, and a fish circling a hotspot piles up hundreds.
  When more than ``max_readings`` bins remain, the bin side is doubled until they fit.
- Signal std ``None``: empirical, the RMS of the readings about the prior mean, floored at
  :data:`SIGNAL_FLOOR` (early on every reading is background and the RMS is only the noise).
- ``fit``: ML-II of the amplitude and the length scale (bounded), warm-started from the
  previous fit.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

__all__ = ["EstimateOptions", "GPEstimator", "Posterior", "thin_readings"]

#: Floor of the empirical signal std (field units): the smallest bump worth looking for.
SIGNAL_FLOOR = 0.25
#: Floor of the noise std (a noiseless sensor still needs a jitter for the Cholesky).
NOISE_FLOOR = 1e-3
#: Relative jitter added to the posterior covariance before its Cholesky.
JITTER = 1e-8
#: Half-width of the refinement patch around the coarse argmax, in grid cells, and its step (m).
REFINE_CELLS, REFINE_STEP = 1.0, 0.01


@dataclass(frozen=True)
class EstimateOptions:
    """``estimate.*`` of SPEC §10 (validated by the spec)."""

    kernel: Literal["rbf", "matern52"]
    length_scale: float
    signal_std: float | None
    noise_std: float | None
    fit: bool
    grid: tuple[int, int]
    thin: float
    max_readings: int


def thin_readings(P: np.ndarray, v: np.ndarray, cell: float,
                  max_points: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Average readings per square bin of side ``cell`` (doubled until at most ``max_points``
    bins remain): ``(P, v, counts)``; unchanged when ``cell`` is 0 and no cap applies."""
    P = np.asarray(P, float).reshape(-1, 2)
    v = np.asarray(v, float).ravel()
    if P.shape[0] == 0 or (not cell and (max_points is None or v.size <= max_points)):
        return P, v, np.ones(v.shape[0])
    cell = cell or 0.01
    while True:
        key = np.floor(P / cell).astype(np.int64)
        _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        if max_points is None or counts.size <= max_points:
            break
        cell *= 2.0
    inv = inv.ravel()
    Pm = np.zeros((counts.size, 2))
    np.add.at(Pm, inv, P)
    vm = np.bincount(inv, weights=v, minlength=counts.size)
    return Pm / counts[:, None], vm / counts, counts.astype(float)


@dataclass
class Posterior:
    """The posterior on the estimate grid (rows are Y, as the grid PDF)."""

    x: np.ndarray
    y: np.ndarray
    mean: np.ndarray  # (ny, nx)
    std: np.ndarray  # (ny, nx)
    n_readings: int
    n_points: int  # after thinning
    hyper: dict[str, float] = field(default_factory=dict)
    gpr: Any = field(default=None, repr=False)
    prior_mean: float = 0.0

    @property
    def points(self) -> np.ndarray:
        X, Y = np.meshgrid(self.x, self.y)
        return np.column_stack([X.ravel(), Y.ravel()])

    def predict(self, P: np.ndarray) -> np.ndarray:
        """Posterior mean at points ``(m, 2)``."""
        if self.gpr is None:
            return np.full(len(P), self.prior_mean)
        return np.asarray(self.gpr.predict(P)) + self.prior_mean

    def argmax(self) -> tuple[float, float]:
        """Argmax of the posterior mean: the grid's, refined on a 1 cm patch around it."""
        j, i = np.unravel_index(int(np.argmax(self.mean)), self.mean.shape)
        bx, by = float(self.x[i]), float(self.y[j])
        if self.gpr is None:
            return bx, by
        hx = REFINE_CELLS * (self.x[1] - self.x[0])
        hy = REFINE_CELLS * (self.y[1] - self.y[0])
        xs = np.arange(max(self.x[0], bx - hx), min(self.x[-1], bx + hx) + 1e-12, REFINE_STEP)
        ys = np.arange(max(self.y[0], by - hy), min(self.y[-1], by + hy) + 1e-12, REFINE_STEP)
        X, Y = np.meshgrid(xs, ys)
        m = self.predict(np.column_stack([X.ravel(), Y.ravel()]))
        k = int(np.argmax(m))
        return float(X.ravel()[k]), float(Y.ravel()[k])

    def samples(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` joint posterior samples on the grid, ``(n, ny, nx)``."""
        ny, nx = self.mean.shape
        if self.gpr is None:
            s = self.hyper.get("signal_std", 1.0)
            return self.prior_mean + s * rng.standard_normal((n, ny, nx))
        _, cov = self.gpr.predict(self.points, return_cov=True)
        cov[np.diag_indices_from(cov)] += JITTER * float(np.max(np.diag(cov))) + 1e-12
        L = _robust_cholesky(cov)
        z = rng.standard_normal((L.shape[0], n))
        return (self.mean.ravel()[:, None] + L @ z).T.reshape(n, ny, nx)


def _robust_cholesky(cov: np.ndarray) -> np.ndarray:
    for k in range(6):
        try:
            return np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            cov[np.diag_indices_from(cov)] += 10.0**k * 1e-8 * float(np.max(np.diag(cov)))
    lam, V = np.linalg.eigh(cov)
    return V * np.sqrt(np.maximum(lam, 0.0))


class GPEstimator:
    """Re-fits a GP on all readings so far and predicts on the estimate grid.

    Parameters
    ----------
    opts
        The estimate options.
    size
        Domain ``(L1, L2)``; the grid is ``linspace(0, L, n)`` per axis (the grid PDF layout).
    sensor_noise
        The sensor's noise std, used when ``opts.noise_std`` is ``None``.
    """

    def __init__(self, opts: EstimateOptions, size: tuple[float, float], sensor_noise: float) -> None:
        self.opts = opts
        self.size = (float(size[0]), float(size[1]))
        self.x = np.linspace(0.0, self.size[0], opts.grid[0])
        self.y = np.linspace(0.0, self.size[1], opts.grid[1])
        noise = sensor_noise if opts.noise_std is None else opts.noise_std
        self.noise = max(float(noise), NOISE_FLOOR)
        self._fitted: tuple[float, float] | None = None  # (signal_std, length_scale) of the last fit

    def prior(self) -> Posterior:
        """The posterior with no readings: the prior (mean 0, unit or configured std)."""
        s = self.opts.signal_std or 1.0
        ny, nx = len(self.y), len(self.x)
        return Posterior(self.x, self.y, np.zeros((ny, nx)), np.full((ny, nx), s), 0, 0,
                         {"signal_std": s, "length_scale": self.opts.length_scale})

    def _kernel(self, signal: float, length: float, fixed: bool) -> Any:
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Matern

        cb: Any = "fixed" if fixed else (1e-4, 1e4)
        lb: Any = "fixed" if fixed else (0.1 * self.opts.length_scale, 5.0 * self.opts.length_scale)
        base = RBF(length, lb) if self.opts.kernel == "rbf" else Matern(length, lb, nu=2.5)
        return ConstantKernel(signal**2, cb) * base

    def update(self, P: np.ndarray, v: np.ndarray) -> Posterior:
        """Fit on readings at positions ``P`` (``(n, 2)``) with values ``v``; the posterior."""
        from sklearn.gaussian_process import GaussianProcessRegressor

        P = np.asarray(P, float).reshape(-1, 2)
        v = np.asarray(v, float).ravel()
        if v.size == 0:
            return self.prior()
        Pt, vt, counts = thin_readings(P, v, self.opts.thin, self.opts.max_readings)
        m0 = float(np.median(v))
        if self.opts.signal_std is not None:
            signal = float(self.opts.signal_std)
        else:
            signal = max(math.sqrt(float(np.mean((v - m0) ** 2))), SIGNAL_FLOOR)
        length = self.opts.length_scale
        fit = self.opts.fit and vt.size >= 3
        if fit and self._fitted is not None:
            signal, length = self._fitted
        gpr = GaussianProcessRegressor(
            kernel=self._kernel(signal, length, fixed=not fit), alpha=self.noise**2 / counts,
            optimizer="fmin_l_bfgs_b" if fit else None, normalize_y=False, copy_X_train=False,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # bound warnings of the ML-II fit
            gpr.fit(Pt, vt - m0)
        if fit:
            k = gpr.kernel_
            signal, length = math.sqrt(float(k.k1.constant_value)), float(k.k2.length_scale)
            self._fitted = (signal, length)
        X, Y = np.meshgrid(self.x, self.y)
        mu, sd = gpr.predict(np.column_stack([X.ravel(), Y.ravel()]), return_std=True)
        shape = X.shape
        return Posterior(self.x, self.y, mu.reshape(shape) + m0, sd.reshape(shape), int(v.size),
                         int(vt.size), {"signal_std": signal, "length_scale": length}, gpr, m0)
