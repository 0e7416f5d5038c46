"""Independent references for the ergodic-metric and PDF tests (SPEC §3): composite Simpson on
fine grids for integrals over the domain, explicit double loops over ``k`` for coefficients."""

from __future__ import annotations

import math

import numpy as np

SIZE = (6.0, 2.0)
PAPER_MEAN = (3.0, 1.0)
PAPER_COV = ((0.15, 0.0), (0.0, 0.09))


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
