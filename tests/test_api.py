"""The Python API (SPEC §11): the README's example runs, results read back from a run directory
equal what the files hold, solver text survives the CSV files, and the library never picks a
matplotlib backend."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import fishexp
from fishexp.cli import app
from fishexp.csvio import read_csv
from tests.helpers import REPO


def _readme_example() -> str:
    text = (REPO / "README.md").read_text()
    section = text.split("## Python API", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "the README's Python API section has a python code block"
    return match.group(1)


def test_the_readme_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    shutil.copytree(REPO / "experiments", tmp_path / "experiments")
    scope: dict = {}
    exec(compile(_readme_example(), "README.md", "exec"), scope)
    data = scope["data"]
    assert data.info["status"] == "ok" and data.plan is not None and data.track is not None
    assert data.track.metrics["rmse_position"] == scope["track"].metrics["rmse_position"]


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("api") / "run"
    spec = str(REPO / "experiments" / "smoke.yaml")
    result = CliRunner().invoke(app, ["run", spec, "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    return out


def test_read_run_gives_the_files_metrics_and_columns(cli_run: Path) -> None:
    data = fishexp.read_run(cli_run)
    assert data.metrics == json.loads((cli_run / "metrics.json").read_text())
    assert data.info == json.loads((cli_run / "run.json").read_text())
    assert data.spec.name == "smoke"
    for result, name in ((data.plan, "plan.csv"), (data.track, "track.csv")):
        assert result is not None
        files = read_csv(cli_run / name)
        cols = result.columns()
        assert list(cols) == list(files)
        for k in files:
            np.testing.assert_array_equal(cols[k], files[k])
    assert data.plan.metrics == data.metrics["plan"] and data.track.metrics == data.metrics["track"]


def test_api_results_equal_a_cli_run(cli_run: Path) -> None:
    spec = fishexp.load_spec(REPO / "experiments" / "smoke.yaml")
    plan = fishexp.plan(spec)
    track = fishexp.track(spec, plan)
    data = fishexp.read_run(cli_run)
    assert plan.metrics["objective"] == data.metrics["plan"]["objective"]
    assert track.metrics["rmse_position"] == data.metrics["track"]["rmse_position"]
    np.testing.assert_array_equal(track.columns()["X"], data.track.columns()["X"])


def test_to_pandas_gives_the_csv_columns(cli_run: Path) -> None:
    data = fishexp.read_run(cli_run)
    for result, name in ((data.plan, "plan.csv"), (data.track, "track.csv")):
        assert result is not None
        frame, files = result.to_pandas(), read_csv(cli_run / name)
        assert list(frame.columns) == list(files) and len(frame) == len(files["t"])
        np.testing.assert_array_equal(frame["X"].to_numpy(), files["X"])


def test_a_spec_made_in_python_is_validated_like_a_file() -> None:
    spec = fishexp.load_spec({"name": "mine", "plan": {"harmonics": 6}}, ["plan.dt=0.05"])
    assert (spec.name, spec.plan.harmonics, spec.plan.dt) == ("mine", 6, 0.05)
    with pytest.raises(fishexp.InputError) as err:
        fishexp.load_spec({"name": "mine", "plan": {"harmonics": -1, "bogus": 2}})
    assert err.value.problems == [
        "<spec mapping>: plan.harmonics: Input should be greater than or equal to 1",
        "<spec mapping>: plan.bogus: unknown key"]
    with pytest.raises(TypeError, match=r"overrides are 'key.path=VALUE' strings, got tuple"):
        fishexp.load_spec(REPO / "experiments" / "smoke.yaml", [("plan.harmonics", 5)])  # type: ignore[list-item]
    with pytest.raises(fishexp.InputError, match=r"<spec mapping>: a sweep file, not an experiment spec"):
        fishexp.load_spec({"base": "experiments/paper.yaml", "grid": {"plan.dt": [0.1]}})
    with pytest.raises(TypeError, match="a spec file's path or a spec mapping, got int"):
        fishexp.load_spec(3)  # type: ignore[arg-type]


def test_track_says_what_it_needs() -> None:
    spec = fishexp.load_spec(REPO / "experiments" / "smoke.yaml")
    with pytest.raises(TypeError, match="PlanResult"):
        fishexp.track(spec, None)  # type: ignore[arg-type]


def test_track_refuses_a_plan_of_another_problem(cli_run: Path) -> None:
    """As ``fishexp track --plan``: the plan's own spec (read_run's ``plan.spec``) must make it."""
    plan = fishexp.read_run(cli_run).plan
    assert plan is not None and plan.spec is not None
    other = fishexp.load_spec(REPO / "experiments" / "smoke.yaml", ["plan.harmonics=6"])
    with pytest.raises(fishexp.InputError, match=r"<spec smoke>: the plan was made with other settings "
                       r"than this spec: plan.harmonics \(8 there, 6 here\)"):
        fishexp.track(other, plan)


def test_results_print_as_one_short_line(cli_run: Path) -> None:
    data = fishexp.read_run(cli_run)
    text = repr(data)
    assert "\n" not in text and len(text) < 600 and "array(" not in text
    assert repr(data.plan).startswith(f"PlanResult({len(data.plan.data['t'])} rows x 13 columns, objective=")
    assert "rmse_position=" in repr(data.track) and "status='ok'" in text


def test_plot_returns_the_axes_it_drew_on(cli_run: Path) -> None:
    from matplotlib.figure import Figure

    data = fishexp.read_run(cli_run)
    ax = Figure().subplots()
    assert data.plan.plot(ax) is ax and data.track.plot(ax) is ax
    assert len(ax.lines) >= 6


def test_a_solver_status_with_commas_survives_plot_and_read_run(cli_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "copy"
    shutil.copytree(cli_run, run)
    solver = read_csv(run / "track_solver.csv")
    solver["status"] = np.array(["exception: bad, worse\nand more"] * len(solver["step"]))
    from fishexp.csvio import csv_text

    (run / "track_solver.csv").write_text(csv_text(solver))
    result = CliRunner().invoke(app, ["plot", str(run)])
    assert result.exit_code == 0, result.output
    assert set(fishexp.read_run(run).track.solver["status"]) == {"exception: bad, worse\nand more"}


def test_the_library_never_chooses_a_matplotlib_backend(cli_run: Path) -> None:
    import matplotlib

    from fishexp import report

    before = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        report.draw(cli_run)
        fishexp.read_run(cli_run).track.plot(None)
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(before)


def test_invalid_input_raises_input_error_with_one_message_per_problem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("plan:\n  dt: -1\n  bogus: 2\n")
    with pytest.raises(fishexp.InputError) as info:
        fishexp.load_spec(bad)
    assert len(info.value.problems) == 2
    assert all(p.startswith(f"{bad}:") for p in info.value.problems)
    with pytest.raises(fishexp.InputError, match="not a run directory"):
        fishexp.read_run(tmp_path)


@pytest.mark.parametrize("function", ["plan", "explore", "run"])
def test_a_path_instead_of_a_spec_is_a_type_error_saying_what_to_pass(function: str) -> None:
    import fishexp

    needs = rf"fishexp\.{function} needs the ExperimentSpec of fishexp\.load_spec"
    with pytest.raises(TypeError, match=needs):
        getattr(fishexp, function)("experiments/explore.yaml")


def test_an_api_error_names_the_spec(experiments: Path) -> None:
    import fishexp

    with pytest.raises(fishexp.InputError, match=r"^<spec smoke>: field: "):
        fishexp.explore(fishexp.load_spec(experiments / "smoke.yaml"))


def test_plan_hands_the_search_progress_to_its_search_callback() -> None:
    spec = fishexp.load_spec(REPO / "experiments" / "physical.yaml",
                             ["plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=10"])
    iterations: list[dict] = []
    events: list[dict] = []
    result = fishexp.plan(spec, iterations.append, search_callback=events.append)
    assert [e["event"] for e in events[:2]] == ["stage", "stage_done"]
    assert events[-1]["event"] == "polish_done"
    assert events[-1]["winner"] == result.metrics["initial_guess"]
    assert len(iterations) == len(result.iterations["iteration"])
