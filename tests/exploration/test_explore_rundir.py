"""``fishexp explore`` end to end: the run directory of SPEC §10 passes independent checks (the
readings carry the sensor's noise about the true field at the written positions, explore.csv
re-integrates as a plant trajectory, the metrics recompute from the files), repeats exactly under
a seed, reads back through the API and has a complete report."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fishexp.cli import app
from fishexp.config import load_spec
from fishexp.csvio import read_csv
from fishexp.exploration.metrics import time_to_localize
from tests.exploration.short import short_overrides, spec_path
from tests.helpers import cli_run, track_reintegration_error
from tests.report.test_report import check_page

runner = CliRunner()
#: Wall-clock metrics: the only ones allowed to differ between two runs of one seed.
WALL = {"replan_time_first_s", "replan_time_median_s", "replan_time_max_s", "realtime_factor"}


def explore_cli(out: Path, *extra: str) -> Path:
    return cli_run("explore", spec_path(), out, *short_overrides(*extra))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("explore")
    return explore_cli(tmp / "a"), explore_cli(tmp / "b", "report.animation=false")


def true_field(spec_file: Path) -> tuple[object, tuple[float, float]]:
    """The field of SPEC §10 re-written from the spec (kind peaks), and its argmax on a 1 cm grid."""
    spec = load_spec(spec_file)
    assert spec.field is not None and spec.field.kind == "peaks"
    bg, peaks = spec.field.background, spec.field.peaks

    def f(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        return bg + sum(p.amplitude * np.exp(-((X - p.centre[0]) ** 2 + (Y - p.centre[1]) ** 2)
                                             / (2 * p.scale**2)) for p in peaks)

    x, y = np.linspace(0, 6, 601), np.linspace(0, 2, 201)
    X, Y = np.meshgrid(x, y)
    j, i = np.unravel_index(int(np.argmax(f(X, Y))), X.shape)
    return f, (float(x[i]), float(y[j]))


def test_the_run_directory_holds_the_files_of_spec_section_10(runs: tuple[Path, Path]) -> None:
    run = runs[0]
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "ok" and info["command"] == "explore"
    for name in ("config.yaml", "explore.csv", "readings.csv", "replans.csv", "maps.npz", "metrics.json",
                 "report.html", "figures/explore_path.png", "figures/explore_snapshots.png",
                 "figures/explore_errors.png"):
        assert (run / name).is_file(), name
    cols = read_csv(run / "explore.csv")
    assert list(cols) == ["t", "X", "Y", "psi", "vx", "vy", "omega", "alpha0", "alpha_a", "u1", "u2",
                          "X_ref", "Y_ref", "plan_id"]
    assert len(cols["t"]) == 60 / 0.05 + 1 and set(cols["plan_id"]) == {0.0, 1.0}
    reps = read_csv(run / "replans.csv")
    assert list(reps["t"]) == [0.0, 30.0, 60.0]  # two replans and the end
    with np.load(run / "maps.npz", allow_pickle=False) as maps:
        assert maps["mean"].shape == maps["target"].shape == (3, 10, 30)
        assert maps["truth"].shape == (10, 30) and list(maps["t"]) == [0.0, 30.0, 60.0]


def test_readings_carry_the_sensor_noise_about_the_true_field(runs: tuple[Path, Path]) -> None:
    run = runs[0]
    f, _ = true_field(run / "config.yaml")
    rd, ex = read_csv(run / "readings.csv"), read_csv(run / "explore.csv")
    assert list(rd["t"]) == list(np.arange(61.0))  # every second from 0 to the end
    i = np.rint(rd["t"] / 0.05).astype(int)  # at the plant's written positions
    assert np.array_equal(rd["X"], ex["X"][i]) and np.array_equal(rd["Y"], ex["Y"][i])
    residual = rd["value"] - f(rd["X"], rd["Y"])  # type: ignore[operator]
    assert abs(np.mean(residual)) < 0.03 and 0.035 < np.std(residual) < 0.065  # sensor.noise = 0.05


def test_explore_csv_reintegrates_as_a_plant_trajectory(runs: tuple[Path, Path]) -> None:
    run = runs[0]
    spec = load_spec(run / "config.yaml")
    assert track_reintegration_error(read_csv(run / "explore.csv"), spec, rows=200) <= 5e-4


def test_the_metrics_recompute_from_the_files(runs: tuple[Path, Path]) -> None:
    run = runs[0]
    m = json.loads((run / "metrics.json").read_text())["explore"]
    _, (ax, ay) = true_field(run / "config.yaml")
    assert (m["true_argmax_X"], m["true_argmax_Y"]) == pytest.approx((ax, ay), abs=1e-9)
    rd, rp, ex = (read_csv(run / n) for n in ("readings.csv", "replans.csv", "explore.csv"))
    d = np.hypot(rd["X"] - ax, rd["Y"] - ay)
    assert m["readings_near_hotspot"] == pytest.approx(np.mean(d <= 2 * 0.2)) and m["readings"] == len(d)
    err = np.hypot(rp["argmax_X"] - ax, rp["argmax_Y"] - ay)
    assert np.allclose(err, rp["hotspot_error_m"])
    assert time_to_localize(rp["t"], err, 0.2) == m["time_to_localize_s"]
    assert m["hotspot_error_final_m"] == pytest.approx(err[-1])
    with np.load(run / "maps.npz", allow_pickle=False) as maps:
        rmse = np.sqrt(np.mean((maps["mean"] - maps["truth"]) ** 2, axis=(1, 2)))
    assert np.allclose(rmse, rp["map_rmse"]) and m["map_rmse_final"] == pytest.approx(rmse[-1])
    assert m["map_rmse_mean"] == pytest.approx(rmse.mean())
    assert m["path_length_m"] == pytest.approx(np.sum(np.hypot(np.diff(ex["X"]), np.diff(ex["Y"]))))
    cost = (rp["estimate_time_s"] + rp["target_time_s"] + rp["plan_time_s"])[:-1]
    assert m["replan_time_first_s"] == pytest.approx(cost[0])
    assert m["replan_time_max_s"] == pytest.approx(cost[1:].max())
    assert m["realtime_factor"] == pytest.approx(30.0 / cost[1:].max())


def test_runs_repeat_exactly_under_a_seed(runs: tuple[Path, Path]) -> None:
    a, b = runs
    for name in ("explore.csv", "readings.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ra, rb = read_csv(a / "replans.csv"), read_csv(b / "replans.csv")
    for k in ra:
        if not k.endswith("_time_s"):
            assert np.array_equal(ra[k], rb[k], equal_nan=True), k
    with np.load(a / "maps.npz") as ma, np.load(b / "maps.npz") as mb:
        for k in ma.files:
            assert np.array_equal(ma[k], mb[k]), k
    mam, mbm = (json.loads((r / "metrics.json").read_text())["explore"] for r in runs)
    assert {k: v for k, v in mam.items() if k not in WALL} == {k: v for k, v in mbm.items() if k not in WALL}


def test_another_seed_explores_another_random_field(tmp_path: Path) -> None:
    import fishexp

    spec = load_spec(spec_path(), short_overrides("field.kind=random", "explore.duration=30", "seed=1"))
    other = load_spec(spec_path(), short_overrides("field.kind=random", "explore.duration=30", "seed=2"))
    a, b = fishexp.explore(spec), fishexp.explore(other)
    assert not np.array_equal(a.maps["truth"], b.maps["truth"])
    assert a.metrics["true_argmax_X"] != b.metrics["true_argmax_X"]


def test_the_report_of_an_explore_run(runs: tuple[Path, Path]) -> None:
    a, b = runs
    page = check_page(a)
    text = page.all_text
    assert text.index("explore.time_to_localize_s") < text.index("Figures")  # headline metrics first
    assert "figures/explore.gif" in page.urls and "maps.npz" in page.links
    assert "true field" in text  # a caption says what to look for
    gif = a / "figures" / "explore.gif"
    assert gif.stat().st_size < 5e6
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames > 10
        for k in (0, im.n_frames // 2, im.n_frames - 1):
            # The truth's cyan contours show over the estimate in every frame (the inferno
            # colour map has no cyan), not only in the background the estimate covers.
            im.seek(k)
            rgb = np.asarray(im.convert("RGB")).astype(int)
            cyan = (rgb[..., 1] > rgb[..., 0] + 60) & (rgb[..., 2] > rgb[..., 0] + 60)
            assert cyan.sum() > 200, (k, int(cyan.sum()))
    check_page(b)
    assert not (b / "figures" / "explore.gif").exists()
    assert "explore.gif" not in (b / "report.html").read_text()


def test_read_run_show_and_plot_work_on_an_explore_run(runs: tuple[Path, Path], tmp_path: Path) -> None:
    import shutil

    import matplotlib

    matplotlib.use("Agg")
    import fishexp

    data = fishexp.read_run(runs[0])
    assert data.explore is not None and data.plan is None and data.track is None
    assert data.explore.metrics == data.metrics["explore"]
    cols = data.explore.columns()
    assert np.array_equal(cols["X"], read_csv(runs[0] / "explore.csv")["X"])
    ax = data.explore.plot()
    assert len(ax.lines) >= 3
    shown = runner.invoke(app, ["show", str(runs[0])])
    assert shown.exit_code == 0 and "explore.time_to_localize_s" in shown.stdout
    copy = tmp_path / "copy"
    shutil.copytree(runs[0], copy)
    shutil.rmtree(copy / "figures")
    (copy / "report.html").unlink()
    redrawn = runner.invoke(app, ["plot", str(copy)])
    assert redrawn.exit_code == 0, redrawn.output
    assert (copy / "figures" / "explore_path.png").is_file()
    check_page(copy)
    assert math.isfinite(float(data.explore.metrics["map_rmse_final"]))
    # Each file the figures need is checked before any is drawn (a missing readings.csv failed
    # half-way, after the path figure was redrawn).
    drawn = (copy / "figures" / "explore_path.png").stat().st_mtime_ns
    for name in ("readings.csv", "replans.csv", "maps.npz"):
        (copy / name).rename(copy / "kept")
        result = runner.invoke(app, ["plot", str(copy)])
        assert result.exit_code == 2
        assert result.stderr.strip() == (f"error: {copy / name}: missing (a finished fishexp explore "
                                         "holds it): its figures cannot be drawn")
        assert (copy / "figures" / "explore_path.png").stat().st_mtime_ns == drawn
        (copy / "kept").rename(copy / name)


def test_the_snapshots_count_the_readings_each_estimate_was_fitted_on(runs: tuple[Path, Path]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import fishexp
    from fishexp.explore_plots import snapshots_figure

    res = fishexp.read_run(runs[0]).explore
    assert res is not None
    fig = snapshots_figure(res.maps, res.readings, res.replans, res.metrics)
    said = [ax.get_title() for ax in fig.axes if ax.get_title().startswith("estimate at")]
    assert said and len(said) <= len(res.replans["t"])
    for title in said:  # "estimate at t = 30 s (30 readings)": those taken before t (readings.csv)
        t, n = float(title.split("t = ")[1].split(" s")[0]), int(title.split("(")[1].split(" ")[0])
        taken = read_csv(runs[0] / "readings.csv")["t"]
        end = t >= res.replans["t"][-1] - 1e-9  # the final estimate has every reading
        assert n == int(np.sum(taken <= t + 1e-9 if end else taken < t - 1e-9)), title


CORRUPTIONS = {
    "maps.npz": lambda p: p.write_bytes(p.read_bytes()[:100]),  # truncated: not a zip file
    "metrics.json": lambda p: p.write_text('{"explore": '),
    "replans.csv": lambda p: p.write_text(p.read_text().replace("\n0,", "\nx,", 1)),  # a plan_id cell
}


@pytest.mark.parametrize("name", sorted(CORRUPTIONS))
def test_a_damaged_file_in_a_run_is_bad_input_naming_it(runs: tuple[Path, Path], tmp_path: Path,
                                                         name: str) -> None:
    import shutil

    import fishexp

    copy = tmp_path / "copy"
    shutil.copytree(runs[0], copy)
    CORRUPTIONS[name](copy / name)
    with pytest.raises(fishexp.InputError, match=name):
        fishexp.read_run(copy)
    for command in (["plot"], ["show"]) if name == "metrics.json" else (["plot"],):
        result = runner.invoke(app, [*command, str(copy)])
        assert result.exit_code == 2, (command, result.output)
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith(f"error: {copy / name}: cannot be read"), lines
        assert "Traceback" not in result.output


def test_compare_draws_explorations_and_keeps_full_precision(runs: tuple[Path, Path], tmp_path: Path) -> None:
    from fishexp.report.compare import compare_figure, compare_runs

    out = tmp_path / "cmp"
    result = runner.invoke(app, ["compare", str(runs[0]), str(runs[1]), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "Warning" not in result.output  # (an empty legend warned on the terminal)
    fig = compare_figure(compare_runs(list(runs)))
    paths, errors = fig.axes
    assert len(paths.lines) == 2 and len(errors.lines) == 2  # explored paths, hotspot errors
    rows = {r["metric"]: r for r in read_csv_rows(out / "compare.csv")}
    assert rows["status"][runs[0].name] == "ok"
    metrics = json.loads((runs[0] / "metrics.json").read_text())
    assert float(rows["explore.map_rmse_final"][runs[0].name]) == metrics["explore"]["map_rmse_final"]


def read_csv_rows(path: Path) -> list[dict[str, str]]:
    import csv

    with path.open(newline="") as f:
        return list(csv.DictReader(f))
