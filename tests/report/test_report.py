"""report.html (SPEC §7): one self-contained page per run and sweep — it parses, fetches nothing
from the network, embeds every figure and shows every metric as ``fishexp show`` formats it;
the animation exists and stays small; ``fishexp compare`` side by side."""

from __future__ import annotations

import base64
import json
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fishexp.cli import app
from fishexp.report.formatting import format_value, metric_rows
from tests.helpers import EXPERIMENTS, cli_run
from tests.sweep.test_sweep import smoke_sweep

runner = CliRunner()


class Page(HTMLParser):
    """Everything a test needs from a page: text, images, links, and the tags seen."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.text: list[str] = []
        self.images: list[str] = []
        self.links: list[str] = []
        self.urls: list[str] = []
        self.feed(text)
        self.close()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        for key in ("src", "href"):
            if a.get(key):
                self.urls.append(str(a[key]))
        if tag == "img":
            self.images.append(str(a.get("src")))
        if tag == "a":
            self.links.append(str(a.get("href")))

    def handle_data(self, data: str) -> None:
        self.text.append(data)

    @property
    def all_text(self) -> str:
        return " ".join(self.text)


def _run(tmp: Path, name: str, *sets: str) -> Path:
    return cli_run("run", EXPERIMENTS / "smoke.yaml", tmp / name, *sets)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("report")
    return _run(tmp, "ipopt"), _run(tmp, "rti", "track.solver=rti")


def check_page(run_dir: Path, page_name: str = "report.html") -> Page:
    """The checks every report passes: parses, no network address, every PNG embedded, every
    metric shown as ``fishexp show`` formats it, relative links that exist."""
    text = (run_dir / page_name).read_text(encoding="utf-8")
    page = Page(text)
    assert text.lstrip().startswith("<!DOCTYPE html>")
    assert not [u for u in page.urls if "://" in u and not u.startswith("data:")]
    assert "http://" not in text and "https://" not in text
    pngs = sorted((run_dir / "figures").glob("*.png"))
    embedded = [base64.b64decode(s.split(",", 1)[1]) for s in page.images if s.startswith("data:image/png")]
    assert len(embedded) == len(pngs) and {p.read_bytes() for p in pngs} == set(embedded)
    if (run_dir / "metrics.json").is_file():
        shown = page.all_text
        for key, value in metric_rows(json.loads((run_dir / "metrics.json").read_text())):
            assert key in shown and format_value(value) in shown, key
    for href in page.links:
        assert (run_dir / href).exists(), href
    return page


def test_a_run_report_is_self_contained_and_complete(runs: tuple[Path, Path]) -> None:
    run = runs[0]
    page = check_page(run)
    text = page.all_text
    assert text.index("plan.ergodic_metric") < text.index("Figures")  # headline metrics first
    assert "figures/tracking.gif" in page.urls  # the animation is linked
    for csv in ("plan.csv", "track.csv", "track_solver.csv", "plan_iterations.csv"):
        assert csv in page.links
    info = json.loads((run / "run.json").read_text())
    assert (info["status"] == "ok" and info["git_commit"] is None) or str(info["git_commit"]) in text
    # smoke.yaml's plan stops at its 15-iteration cap: the page says so before the figures.
    assert json.loads((run / "metrics.json").read_text())["plan"]["converged"] is False
    assert text.index("The plan did not converge") < text.index("Figures")


def test_the_animation_is_small_and_can_be_turned_off(runs: tuple[Path, Path], tmp_path: Path) -> None:
    from PIL import Image

    gif = runs[0] / "figures" / "tracking.gif"
    assert gif.is_file() and gif.stat().st_size < 5e6
    with Image.open(gif) as im:
        assert im.n_frames > 10
    off = _run(tmp_path, "off", "report.animation=false")
    assert not (off / "figures" / "tracking.gif").exists()
    assert "tracking.gif" not in (off / "report.html").read_text()


def test_the_figures_are_the_same_files_on_one_core_or_several(runs: tuple[Path, Path], tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    # draw() runs its figures in forked workers: the same files, byte for byte, as one process.
    from fishexp import parallel, report

    drawn = {}
    for n in (1, 2):
        copy = tmp_path / f"w{n}"
        shutil.copytree(runs[0], copy)
        shutil.rmtree(copy / "figures")
        monkeypatch.setattr(parallel, "available_workers", lambda n=n: n)
        paths = report.draw(copy)
        assert [p.parent for p in paths] == [copy / "figures"] * len(paths)
        drawn[n] = {p.name: p.read_bytes() for p in paths}
        assert sorted(drawn[n]) == sorted(p.name for p in (copy / "figures").iterdir())
    assert "tracking.gif" in drawn[1] and len(drawn[1]) >= 10
    assert drawn[1].keys() == drawn[2].keys()
    assert [k for k in drawn[1] if drawn[1][k] != drawn[2][k]] == []


def test_figures_cut_short_leave_no_temporary_files(runs: tuple[Path, Path], tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    # A forked figure worker killed mid-write (Ctrl-C) cannot remove its temporary file: draw()
    # does, and the interrupt goes on.
    from fishexp import parallel, report

    copy = tmp_path / "cut"
    shutil.copytree(runs[0], copy)
    figures = copy / "figures"

    def killed_mid_write(fn, items, workers):  # what a killed worker leaves
        (figures / ".plan.png.k2j4.tmp").write_bytes(b"half a png")
        (figures / ".tracking.x8y1.gif").write_bytes(b"half a gif")
        raise KeyboardInterrupt

    monkeypatch.setattr(parallel, "map_ordered", killed_mid_write)
    with pytest.raises(KeyboardInterrupt):
        report.draw(copy)
    assert sorted(p.name for p in figures.iterdir() if p.name.startswith(".")) == []
    assert (figures / "plan.png").is_file()  # the figures of before stay


def test_a_failed_run_says_why_first(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import fishexp.tracking as tracking

    def fail(*args: object, **kwargs: object) -> None:
        raise tracking.TrackingError("NMPC solver failed 6 times in a row")

    monkeypatch.setattr(tracking, "simulate_closed_loop", fail)
    out = tmp_path / "failed"
    result = runner.invoke(app, ["run", str(EXPERIMENTS / "smoke.yaml"), "--out", str(out), "-q"])
    assert result.exit_code == 1
    page = check_page(out)
    text = page.all_text
    assert "This run failed" in text and text.index("NMPC solver failed") < text.index("Figures")


def test_plot_redraws_the_report(runs: tuple[Path, Path], tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(runs[0], copy)
    (copy / "report.html").unlink()
    assert runner.invoke(app, ["plot", str(copy)]).exit_code == 0
    check_page(copy)


@pytest.mark.parametrize("name", ["track.csv", "plan.csv"])
def test_plot_and_compare_of_a_run_with_a_damaged_csv_are_bad_input(runs: tuple[Path, Path], tmp_path: Path,
                                                                     name: str) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(runs[0], copy)
    lines = (copy / name).read_text().splitlines()
    cells = lines[3].split(",")
    cells[1] = "abc"  # X of one row
    (copy / name).write_text("\n".join([*lines[:3], ",".join(cells), *lines[4:]]) + "\n")
    for args in (["plot", str(copy)], ["compare", str(runs[0]), str(copy), "--out", str(tmp_path / "c")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        (line,) = [x for x in result.stderr.splitlines() if x.strip()]
        assert line == f"error: {copy / name}: cannot be read: column X has a cell that is not a number"
    assert not (tmp_path / "c").exists()


def test_the_sweep_page_marks_the_best_value_each_way_and_every_tie(tmp_path: Path) -> None:
    import re

    from fishexp.csvio import csv_text
    from fishexp.report.sweep_report import sweep_report_html

    (tmp_path / "sweep.yaml").write_text("base: x.yaml\ncommand: explore\ngrid: {seed: [1, 2, 3]}\n")
    (tmp_path / "summary.csv").write_text(csv_text({
        "case": ["a", "b", "c"], "index": [0, 1, 2], "seed": [1, 2, 3], "status": ["ok", "ok", "failed"],
        "explore.realtime_factor": [1416.8, 2063.9, 9999.0],      # higher is better; c failed
        "explore.hotspot_error_final_m": [0.05, 0.05, 0.01],      # a tie among the ok cases
        "error": ["", "", "boom"]}))
    rows = re.findall(r"<tr>(.*?)</tr>", sweep_report_html(tmp_path), re.S)[1:4]  # the cases
    starred = [re.findall(r"<strong>([^<]*) &#9733;</strong>", r) for r in rows]
    assert starred == [["0.05"], ["0.05", "2063.9"], []]


def test_the_sweep_page_marks_no_best_objective_when_its_weights_are_swept(tmp_path: Path) -> None:
    import re

    from fishexp.csvio import csv_text
    from fishexp.report.sweep_report import sweep_report_html

    (tmp_path / "sweep.yaml").write_text("base: x.yaml\ngrid: {plan.ergodic_weight: [5.0, 20.0]}\n")
    (tmp_path / "summary.csv").write_text(csv_text({
        "case": ["a", "b"], "index": [0, 1], "plan.ergodic_weight": [5.0, 20.0], "status": ["ok", "ok"],
        "plan.objective": [0.0212, 0.0815],        # q E + effort: smaller with q = 5, not better
        "plan.ergodic_metric": [0.0041, 0.0033]}))
    page = sweep_report_html(tmp_path)
    rows = re.findall(r"<tr>(.*?)</tr>", page, re.S)[1:3]
    assert [re.findall(r"<strong>([^<]*) &#9733;</strong>", r) for r in rows] == [[], ["0.0033"]]
    assert "No plan.objective is marked: the sweep changes what it measures (plan.ergodic_weight)." in page
    from fishexp.report.figures import redefining

    assert redefining("plan.ergodic_metric", ["plan.harmonics", "plan.dt"]) == ["plan.harmonics"]
    swept = ["plan.control_weight.0", "pdf.components.0.weight", "track.solver"]
    assert redefining("plan.objective", swept) == swept[:2]


def test_a_sweep_report_links_every_case(tmp_path: Path) -> None:
    sweep = smoke_sweep(tmp_path, "  plan.ergodic_weight: [10.0, 20.0]\n  plan.max_iterations: [4]\n"
                                  "  track.duration: [1.0]\n")
    out = tmp_path / "sw"
    result = runner.invoke(app, ["sweep", str(sweep), "--out", str(out), "--workers", "1", "-q"])
    assert result.exit_code == 0, result.output
    page = check_page(out)
    cases = [d.name for d in (out / "cases").iterdir()]
    assert sorted(f"cases/{c}/report.html" for c in cases) == sorted(
        h for h in page.links if h.startswith("cases/"))
    assert "\u2605" in page.all_text  # the best rows are marked
    for c in cases:
        check_page(out / "cases" / c)


def test_compare_prints_the_table_and_writes_the_figure(runs: tuple[Path, Path], tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    result = runner.invoke(app, ["compare", str(runs[0]), str(runs[1]), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "track.rmse_position" in result.stdout and "track.solver" in result.stdout
    assert (out / "figures" / "compare.png").is_file() and (out / "compare.csv").is_file()
    page = Page((out / "report.html").read_text())
    assert "track.solver" in page.all_text and len(page.images) == 1
    assert json.loads((out / "run.json").read_text())["status"] == "ok"
    # A compare directory can be shown and re-drawn like the others.
    shown = runner.invoke(app, ["show", str(out)])
    assert shown.exit_code == 0 and "track.rmse_position" in shown.stdout
    (out / "figures" / "compare.png").unlink()
    (out / "report.html").unlink()
    assert runner.invoke(app, ["plot", str(out)]).exit_code == 0
    assert (out / "figures" / "compare.png").is_file() and (out / "report.html").is_file()


def test_the_compare_figure_names_only_the_errors_it_draws(runs: tuple[Path, Path]) -> None:
    from fishexp.report.compare import compare_figure, compare_runs

    fig = compare_figure(compare_runs(list(runs)))
    assert fig.axes[1].get_title() == "tracking error (position)"  # two tracking runs, no exploration


@pytest.mark.parametrize("args", [["one"], ["one", "nowhere"]])
def test_compare_refuses_bad_input(runs: tuple[Path, Path], tmp_path: Path, args: list[str]) -> None:
    paths = [str(runs[0]) if a == "one" else str(tmp_path / a) for a in args]
    result = runner.invoke(app, ["compare", *paths, "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.output
    assert not (tmp_path / "o").exists()


def test_compare_refuses_a_run_given_twice_and_a_comparison(runs: tuple[Path, Path], tmp_path: Path) -> None:
    twice = runner.invoke(app, ["compare", str(runs[0]), f"{runs[0]}/", "--out", str(tmp_path / "o")])
    assert twice.exit_code == 2 and "given twice" in twice.stderr  # (compare.csv lost a column)
    assert runner.invoke(app, ["compare", *map(str, runs), "--out", str(tmp_path / "c")]).exit_code == 0
    nested = runner.invoke(app, ["compare", str(tmp_path / "c"), str(runs[0]), "--out", str(tmp_path / "o")])
    assert nested.exit_code == 2
    assert nested.stderr.strip() == (f"error: {tmp_path / 'c'}: a comparison, not a run: compare the runs "
                                     "it lists (its run.json)")
    assert not (tmp_path / "o").exists()


def test_a_seed_read_back_as_a_float_keeps_every_digit() -> None:
    # summary.csv's numeric columns come back as floats: `show` printed seed 3757552657 as 3.75755e+09.
    assert format_value(3757552657.0) == "3757552657"
    assert format_value(0.0012697) == "0.0012697" and format_value(2.5) == "2.5"
    assert format_value(1e20) == "1e+20"  # (beyond what a float holds exactly: as before)
