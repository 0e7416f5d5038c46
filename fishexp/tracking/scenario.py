"""The closed-loop test scenario (SPEC §5): the plant the controller meets and how it is run."""

from __future__ import annotations

from dataclasses import dataclass

from fishexp.model import FishModel


@dataclass(frozen=True)
class Scenario:
    """Plant, simulation and disturbances of one closed-loop run.

    Parameters
    ----------
    plant
        Simulated fish (the non-simplified model, with any mismatch already applied).
    sim_dt
        Plant RK4 step (s); the control period must be an integer multiple.
    duration
        Closed-loop simulated time (s).
    initial_offset
        ``(dX, dY, dpsi)`` added to the reference's first pose to get the plant's initial pose.
    current
        Uniform water current ``(cx, cy)`` (m/s) added to ``dX/dt, dY/dt`` of the plant.
    noise_std
        Standard deviations of the Gaussian noise on the six measured states
        ``(vx, vy, omega, X, Y, psi)`` the controller sees.
    max_consecutive_failures
        More failed solves than this in a row abort the run.
    """

    plant: FishModel
    sim_dt: float
    duration: float
    initial_offset: tuple[float, float, float]
    current: tuple[float, float]
    noise_std: tuple[float, float, float, float, float, float]
    max_consecutive_failures: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "initial_offset", tuple(float(v) for v in self.initial_offset))
        object.__setattr__(self, "current", tuple(float(v) for v in self.current))
        noise = tuple(float(v) for v in self.noise_std)
        if len(noise) != 6:
            raise ValueError(f"noise_std needs 6 entries (vx, vy, omega, X, Y, psi), got {len(noise)}")
        object.__setattr__(self, "noise_std", noise)

    def steps_per_sample(self, sample_time: float) -> int:
        """Plant steps per control period (the spec makes ``sample_time`` a multiple of
        ``sim_dt``: ``track.sim_dt``'s rule)."""
        return max(1, round(sample_time / self.sim_dt))
