"""The exploration sections of a spec (SPEC §10): defaults, and every bad input of issue 12 item 7
named with its file, line and key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fishexp.config import load_spec
from fishexp.errors import InputError

BASE = """\
name: x
plan:
  dt: 0.5
field:
  kind: peaks
  peaks:
    - {amplitude: 5.0, centre: [4.5, 1.4], scale: 0.3}
"""


def spec_file(tmp_path: Path, extra: str = "", base: str = BASE) -> Path:
    path = tmp_path / "spec.yaml"
    path.write_text(base + extra)
    return path


def test_defaults_follow_spec_section_10(tmp_path: Path) -> None:
    s = load_spec(spec_file(tmp_path))
    assert s.field is not None and s.field.background == 15.0
    assert (s.sensor.noise, s.sensor.period) == (0.05, 1.0)
    est = s.estimate
    assert (est.kernel, est.length_scale, est.grid, est.fit) == ("rbf", 0.4, (60, 20), False)
    assert (s.target.kind, s.target.beta, s.target.floor) == ("ucb", 2.0, 0.05)
    e = s.explore
    assert (e.strategy, e.duration, e.replan_period, e.horizon, e.memory, e.localize_radius) == (
        "ergodic", 600.0, 30.0, 90.0, True, 0.2)
    assert e.row_spacing is None


@pytest.mark.parametrize(("extra", "line", "key", "words"), [
    ("    - {amplitude: 2.0, centre: [6.5, 1.0], scale: 0.3}\n", 8, "field.peaks.1.centre",
     "outside the domain"),
    ("    - {amplitude: 2.0, centre: [1.0, 1.0], scale: 0.0}\n", 8, "field.peaks.1.scale", "greater than 0"),
    ("estimate:\n  length_scale: -0.1\n", 9, "estimate.length_scale", "greater than 0"),
    ("sensor:\n  noise: -0.01\n", 9, "sensor.noise", "greater than or equal to 0"),
    ("explore:\n  replan_period: 120\n", 9, "explore.replan_period", "longer than the horizon"),
    ("explore:\n  horizon: 90.2\n", 9, "explore.horizon", "not a multiple of plan.dt"),
    ("explore:\n  duration: 600.3\n", 9, "explore.duration", "not a multiple of plan.dt"),
    ("explore:\n  replan_period: 30.25\n", 9, "explore.replan_period", "not a multiple of plan.dt"),
    ("explore:\n  strategy: spiral\n", 9, "explore.strategy", "'ergodic', 'lawnmower', 'static' or 'greedy'"),
    ("target:\n  kind: mean\n", 9, "target.kind", "'ucb', 'variance' or 'argmax'"),
    ("sensor:\n  period: 0.07\n", 9, "sensor.period", "not a multiple of track.sim_dt"),
])
def test_bad_exploration_input_names_file_line_and_key(tmp_path: Path, extra: str, line: int, key: str,
                                                       words: str) -> None:
    path = spec_file(tmp_path, extra)
    with pytest.raises(InputError) as info:
        load_spec(path)
    first, *more = info.value.problems
    assert first.startswith(f"{path}:{line}: {key}:") and words in first
    # (a duration off both grids breaks two rules: each is its own line, at the same key)
    assert all(p.startswith(f"{path}:{line}: {key}:") for p in more)


@pytest.mark.parametrize(("extra", "key", "words"), [
    ("  method: direct\n", "plan.method", "re-plans with pto"),
    ("track:\n  inputs: u\n", "track.inputs", "same inputs"),
])
def test_what_the_exploration_cannot_use_is_refused_for_explore_only(
    tmp_path: Path, extra: str, key: str, words: str
) -> None:
    # `fishexp explore` (and `validate` of a spec with a field section) say it at the key's line;
    # the other commands may use the spec as it is (SPEC §10: the sections are optional for them).
    base = BASE.replace("  dt: 0.5\n", "  dt: 0.5\n" + extra) if key.startswith("plan") else BASE + extra
    path = spec_file(tmp_path, base=base)
    assert load_spec(path).field is not None
    with pytest.raises(InputError) as info:
        load_spec(path, command="explore")
    (problem,) = info.value.problems
    line = 1 + base.splitlines().index(extra.splitlines()[-1])
    assert problem.startswith(f"{path}:{line}: {key}:") and words in problem


def test_every_cross_section_problem_is_reported_at_once(tmp_path: Path) -> None:
    extra = "explore:\n  duration: 601.5\n  replan_period: 30.5\nsensor:\n  period: 0.07\n"
    path = spec_file(tmp_path, extra)
    with pytest.raises(InputError) as info:
        load_spec(path, ["plan.initial_state.X=-1"])
    keys = [p.split(": ")[1] for p in info.value.problems]
    assert keys == ["plan.initial_state.X", "explore.duration", "explore.replan_period", "sensor.period"]
    assert info.value.problems[0].startswith("--set: ")
    assert info.value.problems[1].startswith(f"{path}:9: ")


def test_the_peaks_of_a_field_of_another_kind_are_not_checked(tmp_path: Path) -> None:
    # A random field in a narrower tank: the (unused) peaks may lie outside it.
    s = load_spec(spec_file(tmp_path), ["field.kind=random", "domain.size=[2, 1]"])
    assert s.field is not None and s.field.kind == "random"


@pytest.mark.parametrize("shape", [(5,), (1, 7), (3, 4, 2)])
def test_a_field_grid_of_the_wrong_shape_is_refused(tmp_path: Path, shape: tuple[int, ...]) -> None:
    np.save(tmp_path / "map.npy", np.ones(shape))
    path = spec_file(tmp_path, base="name: x\nfield:\n  kind: grid\n  file: map.npy\n")
    with pytest.raises(InputError) as info:
        load_spec(path)
    (problem,) = info.value.problems
    assert problem.startswith(f"{path}:4: field.file:") and "2-D array of at least 2x2" in problem


def test_a_field_grid_is_read_relative_to_the_spec(tmp_path: Path) -> None:
    np.save(tmp_path / "map.npy", np.arange(12.0).reshape(3, 4))
    s = load_spec(spec_file(tmp_path, base="name: x\nfield:\n  kind: grid\n  file: map.npy\n"))
    assert s.field is not None and Path(s.field.file or "").is_absolute()


def test_a_field_section_leaves_the_tracking_duration_to_the_plan(experiments: Path) -> None:
    # explore.duration replaces track.duration for fishexp explore only (SPEC §10).
    spec = load_spec(experiments / "explore.yaml")
    assert spec.track.duration == spec.plan.horizon != spec.explore.duration
