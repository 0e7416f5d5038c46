"""Open-loop simulation of the plant under constant inputs (``fishexp simulate``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fishexp.model import FishModel, alpha_to_u, rk4_step


@dataclass(frozen=True)
class OpenLoopResult:
    """Samples of an open-loop run; ``columns()`` gives SPEC §7 ``simulation.csv``."""

    t: np.ndarray
    x: np.ndarray  # (n, 6): vx, vy, omega, X, Y, psi
    alpha0: float
    alpha_a: float

    def columns(self) -> dict[str, np.ndarray]:
        n = len(self.t)
        u1, u2 = alpha_to_u(self.alpha0, self.alpha_a)
        cols = {"t": self.t}
        for i, name in ((3, "X"), (4, "Y"), (5, "psi"), (0, "vx"), (1, "vy"), (2, "omega")):
            cols[name] = self.x[:, i]
        cols.update(alpha0=np.full(n, self.alpha0), alpha_a=np.full(n, self.alpha_a),
                    u1=np.full(n, u1), u2=np.full(n, u2))
        return cols

    def steady_metrics(self, tail_fraction: float = 0.1) -> dict[str, float]:
        """Speed, yaw rate and turning radius averaged over the last ``tail_fraction`` of the run."""
        k = max(1, int(len(self.t) * tail_fraction))
        tail = self.x[-k:]
        speed = float(np.mean(np.hypot(tail[:, 0], tail[:, 1])))
        omega = float(np.mean(tail[:, 2]))
        radius = speed / abs(omega) if abs(omega) > 1e-12 else float("inf")
        return {"steady_speed": speed, "steady_yaw_rate": omega, "turning_radius": radius,
                "duration": float(self.t[-1])}


def simulate_open_loop(
    model: FishModel, x0: np.ndarray, alpha0: float, alpha_a: float, duration: float, dt: float
) -> OpenLoopResult:
    """Integrate ``model`` from ``x0`` with RK4 at ``dt`` under constant ``(alpha0, alpha_a)``."""
    n = round(duration / dt)
    p = np.array([alpha0, alpha_a])

    def f(x: np.ndarray, p: np.ndarray) -> np.ndarray:
        return model.rhs(x, p[0], p[1])

    x = np.empty((n + 1, 6))
    x[0] = x0
    for i in range(n):
        x[i + 1] = rk4_step(f, x[i], p, dt)
    return OpenLoopResult(np.arange(n + 1) * dt, x, float(alpha0), float(alpha_a))
