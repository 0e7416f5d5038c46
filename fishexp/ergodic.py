"""Ergodic metric on a rectangle with a cosine basis (SPEC §3).

Domain ``[0, L1] x [0, L2]``; basis ``F_k(x) = cos(k1 pi x / L1) cos(k2 pi y / L2) / h_k`` for
``k_i in 0..K``; weights ``Lambda_k = (1 + |k|^2)^(-3/2)``; trajectory coefficients ``c_k`` by the
trapezoid rule over the samples; metric ``E = sum_k Lambda_k (c_k - phi_k)^2``.

Everything is separable: with ``Cx[i, k1] = cos(pi k1 X_i / L1)`` and ``Cy`` likewise,
``c = Cx^T diag(w) Cy / h``, so coefficients, gradient and Hessian are a handful of matrix
products. Pure numpy (plus ``math``); no file I/O.

The target PDFs and their coefficients ``phi_k`` are in :mod:`fishexp.pdfs`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["ErgodicBasis", "check_size", "ergodic_metric", "trapezoid_weights"]

# --------------------------------------------------------------------------------------------
# Basis
# --------------------------------------------------------------------------------------------


def trapezoid_weights(n_samples: int, dt: float) -> np.ndarray:
    """Trapezoid weights of ``(1/T) integral_0^T f dt`` over uniformly spaced samples.

    Parameters
    ----------
    n_samples : int
        Number of samples ``N + 1`` (at least 2).
    dt : float
        Sample spacing (positive); ``T = N dt``.

    Returns
    -------
    numpy.ndarray
        ``w`` of shape ``(n_samples,)`` with ``sum(w) = 1``, so that ``c_k = sum_i w_i F_k(x_i)``.
    """
    if int(n_samples) != n_samples or n_samples < 2:
        raise ValueError(f"need at least 2 trajectory samples, got {n_samples}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive and finite, got {dt}")
    n = int(n_samples) - 1
    # (dt / T) * [1/2, 1, ..., 1, 1/2]; dt cancels, but T = N dt is what makes the sum 1.
    w = np.full(n + 1, 1.0 / n)
    w[0] = w[-1] = 0.5 / n
    return w


class ErgodicBasis:
    """Cosine basis, Sobolev weights and the ergodic metric with its exact derivatives.

    Parameters
    ----------
    size : tuple of float
        Domain size ``(L1, L2)``.
    harmonics : int
        ``K``: harmonics ``0..K`` per axis, ``(K+1)^2`` coefficients.

    Attributes
    ----------
    size : tuple of float
    K : int
    lam : numpy.ndarray
        ``(K+1, K+1)`` weights ``Lambda_k``, index ``[k1, k2]``.
    h : numpy.ndarray
        ``(K+1, K+1)`` normalisers ``h_k``.
    """

    def __init__(self, size: tuple[float, float], harmonics: int) -> None:
        size = check_size(size)
        if isinstance(harmonics, bool) or int(harmonics) != harmonics or harmonics < 0:
            raise ValueError(f"harmonics must be a non-negative integer, got {harmonics!r}")
        self.size: tuple[float, float] = size
        self.K: int = int(harmonics)
        k = np.arange(self.K + 1, dtype=float)
        self._k = k
        # Wavenumbers pi k / L_i per axis.
        self._omega_x = np.pi * k / size[0]
        self._omega_y = np.pi * k / size[1]
        hx = np.where(k == 0, size[0], size[0] / 2)
        hy = np.where(k == 0, size[1], size[1] / 2)
        self.h: np.ndarray = np.sqrt(np.outer(hx, hy))
        self.lam: np.ndarray = (1.0 + k[:, None] ** 2 + k[None, :] ** 2) ** -1.5
        self.h.setflags(write=False)
        self.lam.setflags(write=False)

    def __repr__(self) -> str:
        return f"ErgodicBasis(size={self.size}, harmonics={self.K})"

    # ---- helpers ----------------------------------------------------------------------------

    def _samples(self, X: np.ndarray, Y: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
        X = np.asarray(X, dtype=float)
        Y = np.asarray(Y, dtype=float)
        if X.ndim != 1 or X.shape != Y.shape:
            raise ValueError(f"X and Y must be 1-D of equal length, got {X.shape} and {Y.shape}")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            raise ValueError("trajectory contains non-finite positions")
        w = trapezoid_weights(X.shape[0], dt)
        return X, Y, w

    def _check_phi(self, phi: np.ndarray) -> np.ndarray:
        phi = np.asarray(phi, dtype=float)
        if phi.shape != (self.K + 1, self.K + 1):
            raise ValueError(f"phi must have shape {(self.K + 1,) * 2}, got {phi.shape}")
        return phi

    def _trig(self, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, ...]:
        """``Cx, Sx, Cy, Sy`` of shape ``(N+1, K+1)``: cos/sin of ``pi k X / L``."""
        ax = X[:, None] * self._omega_x[None, :]
        ay = Y[:, None] * self._omega_y[None, :]
        return np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay)

    # ---- public API -------------------------------------------------------------------------

    def basis_function(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Basis values ``F_k`` at points.

        Parameters
        ----------
        X, Y : array_like
            Broadcastable coordinates.

        Returns
        -------
        numpy.ndarray
            Shape ``broadcast(X, Y).shape + (K+1, K+1)``.
        """
        X, Y = np.broadcast_arrays(np.asarray(X, dtype=float), np.asarray(Y, dtype=float))
        cx = np.cos(X[..., None] * self._omega_x)
        cy = np.cos(Y[..., None] * self._omega_y)
        return cx[..., :, None] * cy[..., None, :] / self.h

    def coefficients(self, X: np.ndarray, Y: np.ndarray, dt: float) -> np.ndarray:
        """Trajectory coefficients ``c_k`` (trapezoid rule), shape ``(K+1, K+1)``."""
        X, Y, w = self._samples(X, Y, dt)
        cx = np.cos(X[:, None] * self._omega_x)
        cy = np.cos(Y[:, None] * self._omega_y)
        return (cx.T * w) @ cy / self.h

    def metric(self, X: np.ndarray, Y: np.ndarray, phi: np.ndarray, dt: float) -> float:
        """Ergodic metric ``E = sum_k Lambda_k (c_k - phi_k)^2``."""
        d = self.coefficients(X, Y, dt) - self._check_phi(phi)
        return float(np.sum(self.lam * d * d))

    def metric_grad(
        self, X: np.ndarray, Y: np.ndarray, phi: np.ndarray, dt: float
    ) -> tuple[float, np.ndarray]:
        """Metric and its gradient with respect to the sample positions.

        Returns
        -------
        E : float
        grad : numpy.ndarray
            Shape ``(N+1, 2)``: ``[dE/dX_i, dE/dY_i]``.
        """
        E, grad, *_ = self._first_order(X, Y, phi, dt)
        return E, grad

    def _first_order(self, X: np.ndarray, Y: np.ndarray, phi: np.ndarray, dt: float) -> tuple[Any, ...]:
        """E, its gradient, and the pieces the second derivatives reuse."""
        X, Y, w = self._samples(X, Y, dt)
        phi = self._check_phi(phi)
        cx, sx, cy, sy = self._trig(X, Y)
        d = (cx.T * w) @ cy / self.h - phi
        E = float(np.sum(self.lam * d * d))
        # dE/dc_k = 2 Lambda_k d_k; fold 1/h_k in so only raw cos/sin products remain.
        G = 2.0 * self.lam * d / self.h
        dcx = -sx * self._omega_x  # d cos(w x)/dx
        dcy = -sy * self._omega_y
        dcxG = dcx @ G
        cxG = cx @ G
        grad = np.empty((X.shape[0], 2))
        grad[:, 0] = w * np.einsum("ij,ij->i", dcxG, cy)
        grad[:, 1] = w * np.einsum("ij,ij->i", cxG, dcy)
        return E, grad, w, cx, cy, dcx, dcy, dcxG, cxG, G

    def hessian_factors(
        self, X: np.ndarray, Y: np.ndarray, phi: np.ndarray, dt: float
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Metric, gradient and the Hessian in factored form.

        The exact Hessian is ``A^T A + blockdiag(B_0, ..., B_N)``: ``A = sqrt(2 Lambda) J`` with
        ``J`` the Jacobian of ``c`` (Gauss-Newton part, positive semi-definite) and ``B_i`` the
        2x2 second-derivative blocks of sample ``i`` (``c_k`` is a sum over samples, so there is
        no cross-time second derivative). A planner can condense ``S^T H S`` as
        ``(A S)^T (A S) + S^T B S`` without forming ``H``.

        Returns
        -------
        E : float
        grad : numpy.ndarray
            ``(N+1, 2)``.
        A : numpy.ndarray
            ``((K+1)^2, 2(N+1))``, columns ordered ``[X0, Y0, X1, Y1, ...]``.
        blocks : numpy.ndarray
            ``(N+1, 2, 2)``.
        """
        E, grad, w, cx, cy, dcx, dcy, dcxG, cxG, G = self._first_order(X, Y, phi, dt)
        ddcx = -cx * self._omega_x**2
        ddcy = -cy * self._omega_y**2
        n = grad.shape[0]
        blocks = np.empty((n, 2, 2))
        blocks[:, 0, 0] = w * np.einsum("ij,ij->i", ddcx @ G, cy)
        blocks[:, 0, 1] = blocks[:, 1, 0] = w * np.einsum("ij,ij->i", dcxG, dcy)
        blocks[:, 1, 1] = w * np.einsum("ij,ij->i", cxG, ddcy)
        # Jacobian rows: dc_k/dX_i = w_i dCx[i,k1] Cy[i,k2] / h_k, scaled by sqrt(2 Lambda_k).
        scale = np.sqrt(2.0 * self.lam) / self.h
        m = (self.K + 1) ** 2
        # Written in place: fresh (N+1, K+1, K+1) temporaries cost more than the arithmetic.
        jac = np.empty((n, 2, self.K + 1, self.K + 1))
        np.multiply((w[:, None] * dcx)[:, :, None], cy[:, None, :], out=jac[:, 0])
        np.multiply((w[:, None] * cx)[:, :, None], dcy[:, None, :], out=jac[:, 1])
        jac *= scale
        A = jac.reshape(2 * n, m).T
        return E, grad, A, blocks

    def metric_hessian(
        self, X: np.ndarray, Y: np.ndarray, phi: np.ndarray, dt: float
    ) -> np.ndarray:
        """Exact Hessian of ``E`` wrt positions, ``(2(N+1), 2(N+1))``, order ``[X0, Y0, X1, Y1..]``.

        Dense ``A^T A`` plus the diagonal blocks (see :meth:`hessian_factors`).
        """
        return self.metric_derivatives(X, Y, phi, dt)[2]

    def metric_derivatives(
        self, X: np.ndarray, Y: np.ndarray, phi: np.ndarray, dt: float
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """``(E, grad (N+1, 2), Hessian (2(N+1), 2(N+1)))`` in one pass."""
        E, grad, A, blocks = self.hessian_factors(X, Y, phi, dt)
        H = A.T @ A
        n = grad.shape[0]
        # Add the 2x2 blocks on the diagonal via a strided view of H.
        idx = np.arange(n)
        H4 = H.reshape(n, 2, n, 2)
        H4[idx, :, idx, :] += blocks
        return E, grad, H


def ergodic_metric(
    basis: ErgodicBasis, X: np.ndarray, Y: np.ndarray, phi: np.ndarray, dt: float
) -> float:
    """Ergodic metric of a sampled trajectory; shorthand for ``basis.metric``."""
    return basis.metric(X, Y, phi, dt)


def check_size(size: tuple[float, float]) -> tuple[float, float]:
    s = [float(v) for v in np.asarray(size, dtype=float).ravel()]
    if len(s) != 2 or not all(math.isfinite(v) and v > 0 for v in s):
        raise ValueError(f"domain size must be two positive numbers, got {size!r}")
    return s[0], s[1]
