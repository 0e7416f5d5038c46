"""The trajectory the NMPC tracks (SPEC §5)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class Reference:
    """The trajectory to track: poses over time, linearly interpolated, held past the end.

    Parameters
    ----------
    t, X, Y, psi
        Sample times (strictly increasing) and poses; ``psi`` is unwrapped on construction so
        that interpolation and the heading error never jump by ``2 pi``.
    p0
        Inputs of the plan at ``t[0]`` in the tracking problem's parametrisation: the plant
        starts with them, and the first NMPC input is rate-limited against them.
    vx0, vy0, omega0
        Initial body velocities of the plan (the plant starts with them).
    """

    t: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    psi: np.ndarray
    p0: tuple[float, float]
    vx0: float = 0.0
    vy0: float = 0.0
    omega0: float = 0.0

    def __post_init__(self) -> None:
        arrays = [np.asarray(getattr(self, n), dtype=float).ravel() for n in ("t", "X", "Y", "psi")]
        if len({a.size for a in arrays}) != 1 or arrays[0].size < 1:
            raise ValueError("reference t, X, Y, psi must be non-empty and of equal length")
        if np.any(np.diff(arrays[0]) <= 0):
            raise ValueError("reference times must be strictly increasing")
        arrays[3] = np.unwrap(arrays[3])
        for name, a in zip(("t", "X", "Y", "psi"), arrays, strict=True):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "p0", (float(self.p0[0]), float(self.p0[1])))

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def pose(self, t: Any) -> np.ndarray:
        """Reference ``[X, Y, psi]`` at times ``t`` (shape ``(..., 3)``); constant outside."""
        t = np.asarray(t, dtype=float)
        return np.stack([np.interp(t, self.t, a) for a in (self.X, self.Y, self.psi)], axis=-1)

    def initial_state(self) -> np.ndarray:
        """The plan's initial state ``[vx, vy, omega, X, Y, psi]``."""
        return np.array([self.vx0, self.vy0, self.omega0, self.X[0], self.Y[0], self.psi[0]])
