"""The trajectory the NMPC tracks (SPEC §5), and its continuation past the plan's end."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fishexp.model import FishModel, rk4_step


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


PLAN_STATE = ("vx", "vy", "omega", "X", "Y", "psi")


def continue_plan(
    plan: Mapping[str, np.ndarray], model: FishModel, dt: float, substeps: int, extra_time: float
) -> dict[str, np.ndarray]:
    """The plan's columns ``t, vx, vy, omega, X, Y, psi`` continued by ``extra_time`` seconds
    (SPEC §5: past the plan's end the reference keeps swimming).

    A fish cannot stop on a point: a reference that holds the final pose makes the controller turn
    back in the last ``Tp`` of the run (measured: ~1 cm error until 4.8 s, then 29 cm at 5 s on the
    paper spec with plant = controller model). From the plan's last state, the plan's last
    ``(alpha0, alpha_a)`` are held (the same inputs as its last ``(u1, u2)``) through ``model`` (the
    planner's), ``ceil(extra_time / dt)`` samples of RK4 with ``substeps`` steps each: the
    continuation is what the plan would have done next. Returns the plan's samples followed by
    the new ones; the continuation stops early rather than hand a non-finite pose on.
    """
    t = np.asarray(plan["t"], dtype=float)
    if extra_time <= 0:
        return {k: np.asarray(plan[k], dtype=float) for k in ("t", *PLAN_STATE)}
    a = np.array([float(plan["alpha0"][-1]), float(plan["alpha_a"][-1])])

    def f(x: np.ndarray, p: np.ndarray) -> np.ndarray:
        return np.asarray(model.rhs(x, p[0], p[1]), dtype=float)

    n_extra = math.ceil(extra_time / dt - 1e-9)
    x = np.array([float(plan[k][-1]) for k in PLAN_STATE])
    rows = []
    for _ in range(n_extra):
        x = rk4_step(f, x, a, dt, substeps)
        if not np.all(np.isfinite(x)):
            break
        rows.append(x)
    ext = np.array(rows).reshape(-1, 6)
    out = {"t": np.concatenate([t, t[-1] + dt * np.arange(1, len(ext) + 1)])}
    for i, k in enumerate(PLAN_STATE):
        out[k] = np.concatenate([np.asarray(plan[k], dtype=float), ext[:, i]])
    return out
