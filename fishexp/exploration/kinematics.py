"""Kinematic references for the baselines: a unicycle at the fish's cruise speed that turns no
tighter than the fish's turning radius.

``X' = v cos psi, Y' = v sin psi, psi' = omega, |omega| <= v / R_min``, omega piecewise constant
on ``dt`` (positions advance along the chord of each arc: the midpoint heading).
:meth:`Unicycle.steer` follows a course law (pure pursuit of waypoints, loiter circles): the
lawnmower rows and the greedy paths, which the NMPC then tracks against the plant.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fishexp.exploration.paths import Path

__all__ = ["Unicycle", "wrap"]


def wrap(a: float) -> float:
    """An angle in ``[-pi, pi)``."""
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class Unicycle:
    """Constant speed ``speed`` (m/s), turning radius at least ``min_radius`` (m)."""

    speed: float
    min_radius: float

    @property
    def omega_max(self) -> float:
        return self.speed / self.min_radius

    def steer(self, pose0: np.ndarray, course: Callable[[float, float, float], float], t0: float,
              duration: float, dt: float, gain: float = 2.0) -> Path:
        """Follow the desired course ``course(X, Y, psi)`` with a saturated heading loop."""
        n = round(duration / dt)
        X, Y, P = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1)
        X[0], Y[0], P[0] = (float(v) for v in pose0)
        for i in range(n):
            chi = course(X[i], Y[i], P[i])
            om = float(np.clip(gain * wrap(chi - P[i]), -self.omega_max, self.omega_max))
            th = P[i] + 0.5 * dt * om
            X[i + 1] = X[i] + self.speed * dt * math.cos(th)
            Y[i + 1] = Y[i] + self.speed * dt * math.sin(th)
            P[i + 1] = P[i] + dt * om
        return Path(t0 + dt * np.arange(n + 1), X, Y, P)
