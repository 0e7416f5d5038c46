"""Short exploration specs for the tests: the shipped experiments/explore.yaml cut down to a
minute of simulated time (tracked by the same NMPC and EKF), with a coarse estimate grid."""

from __future__ import annotations

from pathlib import Path

from fishexp.config import ExperimentSpec, load_spec
from tests.helpers import EXPERIMENTS

SHORT = [
    "explore.duration=60", "explore.replan_period=30", "explore.horizon=30",
    "plan.harmonics=10", "plan.max_iterations=15", "explore.replan_iterations=5",
    "explore.static_polish_iterations=2", "estimate.grid=[30, 10]", "target.samples=32",
]


def short_overrides(*extra: str) -> list[str]:
    return [*SHORT, *extra]


def short_spec(*extra: str) -> ExperimentSpec:
    return load_spec(EXPERIMENTS / "explore.yaml", short_overrides(*extra))


def spec_path() -> Path:
    return EXPERIMENTS / "explore.yaml"
