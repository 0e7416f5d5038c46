"""The target density the planner covers, built from the posterior (SPEC §10 ``target``).

On the estimate grid (rows are Y, the grid PDF layout of SPEC §3):

- ``ucb``: ``max(mu + beta sigma - min(mu + beta sigma), 0)``;
- ``variance``: ``sigma^2``;
- ``argmax``: the share of joint posterior samples whose maximum falls in each cell, blurred by
  a Gaussian of ``smooth`` metres (a histogram of a few hundred draws over 1200 cells is spiky).
  It is the posterior probability that a cell is the hotspot: spread over every region that could
  still hold something hotter than what was seen, concentrated once one peak clearly wins.

then normalised and mixed with the normalised variance density (share ``variance_share``:
coverage where the map is unknown) and a uniform density (share ``floor``):
``(1 - floor - variance_share) g / int g + variance_share v / int v + floor / area``.
With no reading yet the target is uniform (the prior).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from fishexp.exploration.gp import Posterior

__all__ = ["TargetOptions", "argmax_share", "build_target", "grid_mass"]


@dataclass(frozen=True)
class TargetOptions:
    """``target.*`` of SPEC §10 (validated by the spec)."""

    kind: Literal["ucb", "variance", "argmax"]
    beta: float
    floor: float
    variance_share: float
    samples: int
    smooth: float


def grid_mass(values: np.ndarray, size: tuple[float, float]) -> float:
    """Integral of the bilinear interpolant of ``values`` over the domain (2-D trapezoid)."""
    ny, nx = values.shape
    wx = np.full(nx, size[0] / (nx - 1))
    wx[[0, -1]] *= 0.5
    wy = np.full(ny, size[1] / (ny - 1))
    wy[[0, -1]] *= 0.5
    return float(wy @ values @ wx)


def _blur(h: np.ndarray, x: np.ndarray, y: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of a grid (columns normalised: the mass stays inside)."""
    if sigma <= 0:
        return h
    gx = np.exp(-0.5 * ((x[:, None] - x[None, :]) / sigma) ** 2)
    gy = np.exp(-0.5 * ((y[:, None] - y[None, :]) / sigma) ** 2)
    gx /= gx.sum(axis=0, keepdims=True)
    gy /= gy.sum(axis=0, keepdims=True)
    return gy @ h @ gx.T


def argmax_share(post: Posterior, samples: int, rng: np.random.Generator) -> np.ndarray:
    """Share of posterior samples whose maximum falls in each grid cell, ``(ny, nx)``."""
    draws = post.samples(samples, rng)
    n, ny, nx = draws.shape
    k = np.argmax(draws.reshape(n, -1), axis=1)
    return np.bincount(k, minlength=ny * nx).reshape(ny, nx) / n


def build_target(post: Posterior, opts: TargetOptions, size: tuple[float, float],
                 rng: np.random.Generator) -> np.ndarray:
    """The target density on the posterior's grid, normalised to integrate to 1 over the domain."""
    ny, nx = post.mean.shape
    uniform = np.full((ny, nx), 1.0 / (size[0] * size[1]))
    if post.n_readings == 0:
        return uniform
    if opts.kind == "ucb":
        u = post.mean + opts.beta * post.std
        g = np.maximum(u - u.min(), 0.0)
    elif opts.kind == "variance":
        g = post.std**2
    else:
        g = _blur(argmax_share(post, opts.samples, rng), post.x, post.y, opts.smooth)
    floor, vs = opts.floor, min(opts.variance_share, 1.0 - opts.floor)
    mass = grid_mass(g, size)
    if not (np.isfinite(mass) and mass > 1e-300):
        return uniform
    out = (1.0 - floor - vs) * g / mass + floor * uniform
    if vs > 0:
        v = post.std**2
        vm = grid_mass(v, size)
        out = out + (vs * v / vm if vm > 1e-300 else vs * uniform)
    return out
