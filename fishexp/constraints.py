"""Input boxes and rate limits (SPEC §2), and the u box kept on u(alpha), shared by planner and
tracker."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fishexp.model import Inputs


class _Box:
    """``lo`` and ``hi`` as arrays, for the boxes below (a mixin: no dataclass fields)."""

    lower: tuple[float, float]
    upper: tuple[float, float]

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.lower, dtype=float)

    @property
    def hi(self) -> np.ndarray:
        return np.asarray(self.upper, dtype=float)


@dataclass(frozen=True)
class InputBox(_Box):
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
    def rate_lo(self) -> np.ndarray:
        return np.asarray(self.rate_lower, dtype=float)

    @property
    def rate_hi(self) -> np.ndarray:
        return np.asarray(self.rate_upper, dtype=float)

    def box_violation(self, p: np.ndarray) -> float:
        """Largest excess of inputs ``p`` (shape ``(N, 2)``) outside the box; 0 when inside."""
        return _excess(p, self.lo, self.hi)

    def rate_violation(self, rates: np.ndarray) -> float:
        """Largest excess of rates (shape ``(N, 2)``) outside the rate box; 0 when inside."""
        return _excess(rates, self.rate_lo, self.rate_hi)


@dataclass(frozen=True)
class UBox(_Box):
    """The box ``lower <= (u1, u2) <= upper`` of eq. 45 imposed on ``u(alpha)`` in the ``alpha``
    parametrisation (``constraints.u_box_in_alpha``; :mod:`fishexp.input_limits`)."""

    lower: tuple[float, float]
    upper: tuple[float, float]

    def __post_init__(self) -> None:
        lo = (float(self.lower[0]), float(self.lower[1]))
        hi = (float(self.upper[0]), float(self.upper[1]))
        if not (lo[0] < hi[0] and lo[1] < hi[1]):
            raise ValueError(f"u box lower {lo} must be below upper {hi}")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def violation(self, u: np.ndarray) -> float:
        """Largest excess of ``u`` (shape ``(n, 2)``) outside the box; 0 when inside."""
        return _excess(u, self.lo, self.hi)


def _excess(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Largest excess of ``x`` (shape ``(N, 2)``) outside ``[lo, hi]``; 0 when inside."""
    a = np.atleast_2d(np.asarray(x, dtype=float))
    return float(np.maximum(np.maximum(lo - a, a - hi), 0.0).max(initial=0.0))
