"""The true scalar field and the sensor that reads it (SPEC §10 ``field``, ``sensor``).

The field is what the fish explores; the estimator and the planner never see it. Three kinds:
``peaks`` (a background plus Gaussian bumps ``a exp(-|p - c|^2 / (2 s^2))``), ``random`` (the same
with peaks drawn from a seeded generator) and ``grid`` (values on a regular grid over the domain,
bilinearly interpolated, the layout of the grid PDF of SPEC §3: ``values[i_y, i_x]``).

The sensor reads ``f(X, Y) + N(0, noise^2)`` every ``period`` seconds from ``t = 0``. Its noise is
drawn once, up front, as a sequence indexed by the reading number, so every strategy run on one
seed sees the same noise on its k-th reading whatever path it takes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["FieldOptions", "Peak", "RandomPeaks", "ScalarField", "Sensor", "SensorOptions", "make_field"]


@dataclass(frozen=True)
class Peak:
    """One Gaussian bump: ``amplitude * exp(-|p - centre|^2 / (2 scale^2))``."""

    amplitude: float
    centre: tuple[float, float]
    scale: float


@dataclass(frozen=True)
class RandomPeaks:
    """``field.random``: uniform draws of the peaks (centres uniform over the domain)."""

    n_peaks: int
    amplitude: tuple[float, float]
    scale: tuple[float, float]


@dataclass(frozen=True, eq=False)
class FieldOptions:
    """``field.*`` of SPEC §10 (validated by the spec; built by :func:`fishexp.build.explore_options`).
    ``values``: the grid of kind ``grid`` (read from ``field.file``)."""

    kind: Literal["peaks", "grid", "random"]
    background: float
    peaks: tuple[Peak, ...]
    random: RandomPeaks
    values: np.ndarray | None = None


@dataclass(frozen=True)
class SensorOptions:
    """``sensor.*``: Gaussian reading noise (standard deviation) and the reading period (s)."""

    noise: float
    period: float


class ScalarField:
    """The true field ``f(X, Y)`` on the domain ``[0, L1] x [0, L2]``: analytic (``background``
    plus ``peaks``) or a grid (``values``, bilinear)."""

    def __init__(self, size: tuple[float, float], background: float = 0.0, peaks: tuple[Peak, ...] = (),
                 values: np.ndarray | None = None) -> None:
        self.size = (float(size[0]), float(size[1]))
        self.background = float(background)
        self.peaks = tuple(peaks)
        self.values = None if values is None else np.asarray(values, dtype=float)

    def __call__(self, X: np.ndarray | float, Y: np.ndarray | float) -> np.ndarray:
        """Field values at points (broadcast)."""
        Xa, Ya = np.broadcast_arrays(np.asarray(X, dtype=float), np.asarray(Y, dtype=float))
        if self.values is not None:
            return _bilinear(self.values, self.size, Xa, Ya)
        out = np.full(Xa.shape, self.background)
        for p in self.peaks:
            d2 = (Xa - p.centre[0]) ** 2 + (Ya - p.centre[1]) ** 2
            out += p.amplitude * np.exp(-0.5 * d2 / p.scale**2)
        return out

    def on_grid(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Values on the grid ``(len(y), len(x))`` (rows are Y)."""
        X, Y = np.meshgrid(x, y)
        return self(X, Y)

    def argmax(self, resolution: float = 0.01) -> tuple[float, float]:
        """The field's maximum on a regular grid of at most ``resolution`` spacing (SPEC §10)."""
        L1, L2 = self.size
        x = np.linspace(0.0, L1, math.ceil(L1 / resolution) + 1)
        y = np.linspace(0.0, L2, math.ceil(L2 / resolution) + 1)
        v = self.on_grid(x, y)
        j, i = np.unravel_index(int(np.argmax(v)), v.shape)
        return float(x[i]), float(y[j])


def _bilinear(g: np.ndarray, size: tuple[float, float], X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    ny, nx = g.shape
    u = np.clip(X / size[0], 0.0, 1.0) * (nx - 1)
    v = np.clip(Y / size[1], 0.0, 1.0) * (ny - 1)
    i = np.clip(np.floor(u).astype(int), 0, nx - 2)
    j = np.clip(np.floor(v).astype(int), 0, ny - 2)
    tu, tv = u - i, v - j
    return ((1 - tu) * (1 - tv) * g[j, i] + tu * (1 - tv) * g[j, i + 1]
            + (1 - tu) * tv * g[j + 1, i] + tu * tv * g[j + 1, i + 1])


def make_field(opts: FieldOptions, size: tuple[float, float], rng: np.random.Generator) -> ScalarField:
    """The field of ``opts`` on the domain; ``random`` peaks are drawn from ``rng``."""
    if opts.kind == "grid":
        if opts.values is None:
            raise ValueError("field.kind grid needs values (field.file)")
        return ScalarField(size, values=opts.values)
    if opts.kind == "peaks":
        return ScalarField(size, opts.background, opts.peaks)
    r = opts.random
    peaks = tuple(
        Peak(amplitude=float(rng.uniform(*r.amplitude)),
             centre=(float(rng.uniform(0.0, size[0])), float(rng.uniform(0.0, size[1]))),
             scale=float(rng.uniform(*r.scale)))
        for _ in range(r.n_peaks)
    )
    return ScalarField(size, opts.background, peaks)


class Sensor:
    """Readings ``f(X, Y) + noise_k`` with the noise sequence drawn up front from ``rng``.

    Parameters
    ----------
    field
        The true field.
    opts
        Noise and period.
    duration
        Longest run the sensor serves (sets how many noise draws are made).
    rng
        Generator of the noise (the only randomness of the sensor).
    """

    def __init__(self, field: ScalarField, opts: SensorOptions, duration: float,
                 rng: np.random.Generator) -> None:
        self.field = field
        self.opts = opts
        n = math.floor(duration / opts.period + 1e-9) + 1
        self.noise = opts.noise * rng.standard_normal(n)

    def times(self, t0: float, t1: float) -> np.ndarray:
        """Reading times in ``[t0, t1)`` (multiples of the period)."""
        p = self.opts.period
        k0, k1 = math.ceil(t0 / p - 1e-9), math.ceil(t1 / p - 1e-9)
        return p * np.arange(k0, k1)

    def read(self, t: np.ndarray, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Readings at times ``t`` (multiples of the period) at positions ``X, Y``."""
        k = np.rint(np.asarray(t) / self.opts.period).astype(int)
        return self.field(X, Y) + self.noise[k]
