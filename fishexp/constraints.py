"""Input boxes and rate limits (SPEC §2), shared by planner and tracker."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fishexp.model import Inputs


@dataclass(frozen=True)
class InputBox:
    """Box and rate limits on the two inputs of one parametrisation.

    For ``inputs="alpha"`` the inputs are ``(alpha0, alpha_a)`` in radians and the rates in rad/s;
    for ``inputs="u"`` they are ``(u1, u2)`` of eq. 23 and their time derivatives.
    """

    inputs: Inputs
    lower: tuple[float, float]
    upper: tuple[float, float]
    rate_lower: tuple[float, float]
    rate_upper: tuple[float, float]

    @classmethod
    def alpha(
        cls, alpha0_deg: tuple[float, float], alpha_a_deg: tuple[float, float], rate: float
    ) -> InputBox:
        """The box of ``(alpha0, alpha_a)`` from degrees, and the rate limit (rad/s)."""
        return cls(
            "alpha",
            (math.radians(alpha0_deg[0]), math.radians(alpha_a_deg[0])),
            (math.radians(alpha0_deg[1]), math.radians(alpha_a_deg[1])),
            (-rate, -rate),
            (rate, rate),
        )

    @classmethod
    def u(
        cls,
        u1: tuple[float, float],
        u2: tuple[float, float],
        du1: tuple[float, float],
        du2: tuple[float, float],
    ) -> InputBox:
        """The box of ``(u1, u2)`` and of their rates (eqs. 45-46 by default in the spec)."""
        return cls("u", (u1[0], u2[0]), (u1[1], u2[1]), (du1[0], du2[0]), (du1[1], du2[1]))

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.lower, dtype=float)

    @property
    def hi(self) -> np.ndarray:
        return np.asarray(self.upper, dtype=float)

    @property
    def rate_lo(self) -> np.ndarray:
        return np.asarray(self.rate_lower, dtype=float)

    @property
    def rate_hi(self) -> np.ndarray:
        return np.asarray(self.rate_upper, dtype=float)

    def box_violation(self, p: np.ndarray) -> float:
        """Largest excess of inputs ``p`` (shape ``(N, 2)``) outside the box; 0 when inside."""
        p = np.atleast_2d(np.asarray(p, dtype=float))
        excess = np.maximum(np.maximum(self.lo - p, p - self.hi), 0.0)
        return float(excess.max(initial=0.0))

    def rate_violation(self, rates: np.ndarray) -> float:
        """Largest excess of rates (shape ``(N, 2)``) outside the rate box; 0 when inside."""
        r = np.atleast_2d(np.asarray(rates, dtype=float))
        excess = np.maximum(np.maximum(self.rate_lo - r, r - self.rate_hi), 0.0)
        return float(excess.max(initial=0.0))
