"""Timed paths: the references strategies hand to a vehicle, and what a vehicle executed."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Path", "VehicleState", "concat"]


@dataclass
class VehicleState:
    """Pose, yaw rate and (fish only) the augmented state ``z`` the next plan starts from."""

    pose: np.ndarray  # X, Y, psi
    omega: float = 0.0
    z: np.ndarray | None = None


@dataclass
class Path:
    """Poses at increasing absolute times, optionally with the fish's augmented state.

    ``z`` (``(n, 8)``: ``vx, vy, omega, X, Y, psi, p1, p2``) is set by the fish planner; ``w`` holds
    the controls of each interval (``n - 1`` rows): the fish planner's input rates ``(n - 1, 2)``
    or the surrogate's turn rates ``(n - 1,)``; they warm-start the next plan.
    """

    t: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    psi: np.ndarray
    z: np.ndarray | None = None
    w: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, float)
        self.X = np.asarray(self.X, float)
        self.Y = np.asarray(self.Y, float)
        self.psi = np.unwrap(np.asarray(self.psi, float))

    @property
    def t0(self) -> float:
        return float(self.t[0])

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    def pose(self, t: Any) -> np.ndarray:
        """``[X, Y, psi]`` at times ``t`` (linear interpolation, held outside), ``(..., 3)``."""
        t = np.asarray(t, float)
        return np.stack([np.interp(t, self.t, a) for a in (self.X, self.Y, self.psi)], axis=-1)

    def index(self, t: float) -> int:
        """Index of the sample at time ``t`` (must be a sample time up to rounding)."""
        i = round((t - self.t0) / self.dt)
        if abs(self.t[min(max(i, 0), len(self.t) - 1)] - t) > 1e-6:
            raise ValueError(f"t = {t} is not a sample time of the path")
        return i

    def window(self, t0: float, t1: float) -> Path:
        """The samples with ``t0 <= t <= t1``."""
        m = (self.t >= t0 - 1e-9) & (self.t <= t1 + 1e-9)
        idx = np.flatnonzero(m)
        z = None if self.z is None else self.z[idx]
        w = None if self.w is None else self.w[idx[:-1]] if idx.size > 1 else None
        return Path(self.t[idx], self.X[idx], self.Y[idx], self.psi[idx], z, w, dict(self.info))

    def length(self) -> float:
        return float(np.sum(np.hypot(np.diff(self.X), np.diff(self.Y))))


def concat(parts: list[Path]) -> Path:
    """Join consecutive paths, dropping each later part's first sample (the shared joint)."""
    if not parts:
        raise ValueError("nothing to concatenate")
    keep = [parts[0]] + [p.window(p.t0 + 1e-6, p.t_end) for p in parts[1:]]
    cat = {k: np.concatenate([getattr(p, k) for p in keep]) for k in ("t", "X", "Y", "psi")}
    z = None
    if all(p.z is not None for p in keep):
        z = np.concatenate([p.z for p in keep])
    w = None
    if all(p.w is not None for p in parts):
        # Interval i of the joined path is interval i of its part; each later part's first
        # interval is kept (its first sample, the joint, is the earlier part's last).
        w = np.concatenate([p.w for p in parts])
    return Path(cat["t"], cat["X"], cat["Y"], cat["psi"], z, w)
