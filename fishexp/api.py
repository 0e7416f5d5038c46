"""The Python API (SPEC §11): the same code the command line runs.

    spec = fishexp.load_spec("experiments/paper.yaml", overrides=["plan.harmonics=10"])
    plan = fishexp.plan(spec)             # PlanResult; writes no file
    track = fishexp.track(spec, plan)     # TrackResult (closed loop against the plant)
    result = fishexp.explore(spec)        # ExploreResult (online exploration, SPEC §10)
    path = fishexp.run(spec, out="results/mine")   # what `fishexp run` does: a run directory
    data = fishexp.read_run(path)         # RunData: spec, info, metrics, plan, track, explore
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from fishexp import checks, config, pipeline
from fishexp.config import ExperimentSpec
from fishexp.errors import InputError
from fishexp.results import ExploreResult, PlanResult, RunData, TrackResult, read_run

__all__ = ["ExploreResult", "PlanResult", "RunData", "TrackResult", "explore", "load_spec", "plan",
           "read_run", "run", "track"]


def load_spec(path: str | Path | Mapping[str, Any],
              overrides: Sequence[str] | str | None = None) -> ExperimentSpec:
    """Read and validate a spec file, or a spec mapping made in Python (``{"name": ..., "plan":
    {...}}``, the YAML's structure); ``overrides`` are ``"key.path=VALUE"`` strings (VALUE is
    YAML), as ``--set`` takes them (a single string is one override). Raises
    :class:`fishexp.InputError` with one message per problem."""
    items = [overrides] if isinstance(overrides, str) else list(overrides or [])
    for item in items:  # (a tuple failed with an AttributeError deep inside)
        if not isinstance(item, str):
            raise TypeError(f"fishexp.load_spec: overrides are 'key.path=VALUE' strings, got "
                            f"{type(item).__name__} {item!r}")
    if not isinstance(path, Mapping | str | Path):
        raise TypeError(f"fishexp.load_spec needs a spec file's path or a spec mapping, got "
                        f"{type(path).__name__}")
    return config.load_spec(path, items)


def _checked(spec: object, function: str) -> ExperimentSpec:
    """``spec`` if it is a spec; a TypeError saying how to make one (a path or a dict given
    instead failed with an AttributeError deep inside)."""
    if not isinstance(spec, ExperimentSpec):
        raise TypeError(f"fishexp.{function} needs the ExperimentSpec of fishexp.load_spec(path), "
                        f"got {type(spec).__name__}")
    return spec


def _source(spec: ExperimentSpec) -> str:
    """What an API error names instead of a file (a spec made in Python has none)."""
    return f"<spec {spec.name}>"


def plan(spec: ExperimentSpec, callback: Callable[[dict[str, float]], None] | None = None,
         search_callback: Callable[[dict[str, Any]], None] | None = None) -> PlanResult:
    """The ergodic plan of ``spec`` (SPEC §4); ``callback`` gets each iteration's record,
    ``search_callback`` the global search's progress on long horizons (each stage's start and
    end, the finalists' polish: :func:`fishexp.planning.pto.solve_pto`). Writes no file;
    raises :class:`fishexp.ComputationError` when the planner fails."""
    spec = _checked(spec, "plan")
    return pipeline.plan_result(spec, pipeline.Hooks(iteration=callback, search=search_callback),
                                _source(spec))


def track(spec: ExperimentSpec, plan: PlanResult,
          progress: Callable[[int, int], None] | None = None) -> TrackResult:
    """The closed loop of ``spec``'s NMPC tracking ``plan`` against the plant (SPEC §5);
    ``progress(done, total)`` after each control step. Writes no file."""
    spec = _checked(spec, "track")
    if not isinstance(plan, PlanResult):  # (an AttributeError deep inside said nothing useful)
        raise TypeError(f"track needs the PlanResult of fishexp.plan() or fishexp.read_run(...).plan, "
                        f"got {type(plan).__name__}")
    if plan.spec is not None:  # as fishexp track --plan: a plan of another problem is refused
        differ = checks.plan_differences(plan.spec, spec)
        if differ is not None:
            raise InputError(f"{_source(spec)}: the plan was made with other settings than this spec: "
                             f"{differ}; track it with its own spec (plan.spec) or the same values")
    return pipeline.track_result(spec, plan, pipeline.Hooks(progress=progress), _source(spec))


def explore(spec: ExperimentSpec, progress: Callable[[int, int], None] | None = None) -> ExploreResult:
    """The online exploration of ``spec``'s unknown field (SPEC §10: needs a ``field`` section);
    ``progress(simulated s, duration s)`` after each replan period. Writes no file; raises
    :class:`fishexp.InputError` for bad input, :class:`fishexp.ComputationError` when it fails."""
    spec = _checked(spec, "explore")
    return pipeline.explore_result(spec, pipeline.Hooks(progress=progress), _source(spec))


def run(spec: ExperimentSpec, out: str | Path | None = None) -> Path:
    """What ``fishexp run`` does: plan, track, and write a run directory (``out=None``:
    ``results/<stamp>-<name>``; an existing ``out`` is refused). Returns its path."""
    spec = _checked(spec, "run")
    path, _, _ = pipeline.full_run(spec, None if out is None else Path(out), ["fishexp.run"],
                                   source=_source(spec))
    return path
