"""``fishexp explore`` refuses bad input with one line and exit 2, writing nothing; a failed or
interrupted exploration says so in its run directory and never overwrites an earlier run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fishexp.cli import app
from tests.exploration.short import short_overrides, spec_path
from tests.helpers import EXPERIMENTS

runner = CliRunner()


def invoke(spec: Path, out: Path, *sets: str) -> object:
    args = ["explore", str(spec), "--out", str(out), "-q"]
    for s in sets:
        args += ["--set", s]
    return runner.invoke(app, args)


@pytest.mark.parametrize(("spec", "sets", "words"), [
    (EXPERIMENTS / "physical.yaml", [], "field: fishexp explore needs a field section"),
    (spec_path(), ["field.peaks=[{amplitude: 2.0, centre: [6.5, 1.0], scale: 0.3}]"], "outside the domain"),
    (spec_path(), ["field.peaks=[{amplitude: 2.0, centre: [1.0, 1.0], scale: -0.3}]"], "field.peaks.0.scale"),
    (spec_path(), ["estimate.length_scale=0"], "estimate.length_scale"),
    (spec_path(), ["sensor.noise=-0.1"], "sensor.noise"),
    (spec_path(), ["explore.replan_period=120"], "longer than the horizon"),
    (spec_path(), ["explore.horizon=90.2"], "not a multiple of plan.dt"),
    (spec_path(), ["explore.duration=599.5"], "not a multiple of track.sample_time"),
    (spec_path(), ["explore.replan_period=30.5"], "not a multiple of track.sample_time"),
    (spec_path(), ["explore.strategy=spiral"], "explore.strategy"),
    (spec_path(), ["target.kind=entropy"], "target.kind"),
    (spec_path(), ["target.variance_share=0.99"], "exceeds 1"),
    (spec_path(), ["field.kind=grid", "field.file=missing.npy"], "field.file"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path: Path, spec: Path, sets: list[str],
                                                          words: str) -> None:
    out = tmp_path / "out"
    result = invoke(spec, out, *sets)
    assert result.exit_code == 2, result.output  # type: ignore[attr-defined]
    lines = result.stderr.strip().splitlines()  # type: ignore[attr-defined]
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in result.output  # type: ignore[attr-defined]
    assert not out.exists()


def test_a_failed_exploration_is_recorded_and_never_overwrites(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    import fishexp.exploration as exploration
    from fishexp.tracking import TrackingError

    def fail(*args: object, **kwargs: object) -> None:
        raise TrackingError("NMPC solver failed 6 times in a row")

    monkeypatch.setattr(exploration, "explore", fail)
    out = tmp_path / "failed"
    result = invoke(spec_path(), out, *short_overrides())
    assert result.exit_code == 1  # type: ignore[attr-defined]
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "failed" and "NMPC solver failed" in info["error"]
    assert "This run failed" in (out / "report.html").read_text()
    before = (out / "run.json").read_bytes()
    again = invoke(spec_path(), out, *short_overrides())
    assert again.exit_code == 2 and "already exists" in again.stderr  # type: ignore[attr-defined]
    assert (out / "run.json").read_bytes() == before


def test_ctrl_c_marks_the_exploration_interrupted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import fishexp.exploration as exploration

    def interrupt(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(exploration, "explore", interrupt)
    out = tmp_path / "stopped"
    result = invoke(spec_path(), out, *short_overrides())
    assert result.exit_code == 130  # type: ignore[attr-defined]
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"


def test_a_sweep_of_explorations_summarises_the_explore_metrics(tmp_path: Path) -> None:
    from fishexp.csvio import read_csv

    sweep = tmp_path / "sweep.yaml"
    sets = dict(s.split("=", 1) for s in short_overrides("explore.duration=30", "report.animation=false"))
    fixed = "".join(f"  {k}: [{v}]\n" for k, v in sets.items())
    sweep.write_text(f"name: sw\nbase: {spec_path()}\ncommand: explore\ngrid:\n"
                     f"  explore.strategy: [lawnmower, greedy]\n{fixed}")
    out = tmp_path / "out"
    result = runner.invoke(app, ["sweep", str(sweep), "--out", str(out), "--workers", "1", "-q"])
    assert result.exit_code == 0, result.output
    summary = read_csv(out / "summary.csv")
    assert list(summary["explore.strategy"]) == ["lawnmower", "greedy"]
    assert list(summary["status"]) == ["ok", "ok"]
    assert all(v > 0 for v in summary["explore.readings"]) and "explore.map_rmse_final" in summary
    assert "explore.map_rmse_final" in (out / "report.html").read_text()


def test_a_lawnmower_too_short_for_its_pattern_is_warned(monkeypatch: pytest.MonkeyPatch) -> None:
    import fishexp.exploration as exploration
    from fishexp.config import load_spec
    from fishexp.pipeline import Hooks, explore_result

    class Stop(Exception):
        pass

    def stop(*args: object, **kwargs: object) -> None:
        raise Stop  # the warning comes before the exploration runs

    monkeypatch.setattr(exploration, "explore", stop)
    warnings: list[str] = []
    for duration, expect in (("30", True), ("600", False)):
        warnings.clear()
        spec = load_spec(spec_path(),
                         short_overrides("explore.strategy=lawnmower", f"explore.duration={duration}"))
        with pytest.raises(Stop):
            explore_result(spec, Hooks(warn=warnings.append))
        assert bool(warnings) is expect, warnings
    spec = load_spec(spec_path(), short_overrides("explore.strategy=lawnmower", "explore.duration=30"))
    with pytest.raises(Stop):
        explore_result(spec, Hooks(warn=warnings.append))
    assert "too short for a lawnmower pass" in warnings[0] and "explore.row_spacing" in warnings[0]
