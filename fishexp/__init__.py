"""fishexp: ergodic exploration planning and NMPC tracking for tail-actuated robotic fish.

The Python API (SPEC §11) is the same code the ``fishexp`` command line runs::

    import fishexp

    spec = fishexp.load_spec("experiments/paper.yaml", overrides=["plan.harmonics=10"])
    plan = fishexp.plan(spec)             # PlanResult; writes no file
    track = fishexp.track(spec, plan)     # TrackResult (closed loop against the plant)
    result = fishexp.explore(spec)        # ExploreResult (online exploration, SPEC §10)
    path = fishexp.run(spec, out="results/mine")   # a run directory, as `fishexp run`
    data = fishexp.read_run(path)

Names are imported on first use, so ``import fishexp`` stays cheap.
"""

from __future__ import annotations

import importlib as _importlib
from typing import Any as _Any

from fishexp.errors import ComputationError, FishexpError, InputError


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fishexp")
    except PackageNotFoundError:  # a source tree on sys.path, not installed
        return "0+unknown"


__version__ = _version()

__all__ = [
    "ComputationError",
    "ExperimentSpec",
    "ExploreResult",
    "FishexpError",
    "InputError",
    "PlanResult",
    "RunData",
    "TrackResult",
    "__version__",
    "explore",
    "load_spec",
    "plan",
    "read_run",
    "run",
    "track",
]

_LAZY = {
    "load_spec": "fishexp.api", "plan": "fishexp.api", "track": "fishexp.api", "run": "fishexp.api",
    "explore": "fishexp.api", "ExploreResult": "fishexp.results",
    "read_run": "fishexp.results", "PlanResult": "fishexp.results", "TrackResult": "fishexp.results",
    "RunData": "fishexp.results", "ExperimentSpec": "fishexp.config",
}


def __getattr__(name: str) -> _Any:
    if name in _LAZY:
        return getattr(_importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'fishexp' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
