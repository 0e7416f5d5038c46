"""``fishexp compare``: runs side by side (SPEC §6b) — their metrics with the differences to the
first run, the keys of their resolved configs that differ, and one figure overlaying their paths
and error curves. Everything is read from the run directories."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fishexp import plots
from fishexp.config.overrides import flatten_dotted
from fishexp.errors import InputError
from fishexp.report import html as h
from fishexp.report.formatting import format_value, metric_rows
from fishexp.results import EXPLORE_COLUMNS, PLAN_COLUMNS, REPLAN_COLUMNS, TRACK_COLUMNS, read_columns
from fishexp.rundir import read_json


@dataclass(frozen=True)
class Comparison:
    """Runs side by side: ``metrics[name] = [value per run]``, ``config[key] = [value per run]``
    (only the keys whose values differ)."""

    runs: tuple[Path, ...]
    names: tuple[str, ...]
    metrics: dict[str, list[Any]]
    config: dict[str, list[Any]]
    info: tuple[dict[str, Any], ...]
    #: Per run, the columns of its :data:`RUN_CSVS` files that it has (read with the runs: a
    #: damaged file is bad input before the comparison's directory exists).
    files: tuple[dict[str, dict[str, Any]], ...] = field(default=(), compare=False, repr=False)

    def differences(self, name: str) -> list[float | None]:
        """``value - first value`` for every run after the first (``None`` where not numeric)."""
        values = self.metrics[name]
        first = values[0]
        out: list[float | None] = []
        for v in values[1:]:
            num = all(isinstance(x, int | float) and not isinstance(x, bool) for x in (first, v))
            out.append(float(v) - float(first) if num else None)
        return out


#: The files compare_figure draws from, and the columns each must have.
RUN_CSVS = {"plan.csv": PLAN_COLUMNS, "track.csv": TRACK_COLUMNS, "explore.csv": EXPLORE_COLUMNS,
            "replans.csv": REPLAN_COLUMNS}


def compare_runs(dirs: list[Path]) -> Comparison:
    """Read the runs; InputError when fewer than two or one is not a run directory."""
    if len(dirs) < 2:
        raise InputError(f"compare needs at least two run directories, got {len(dirs)}")
    paths = tuple(Path(d) for d in dirs)
    seen: dict[Path, Path] = {}
    for p in paths:  # (the same run twice: one column fewer than the header in compare.csv)
        if p.resolve() in seen:
            raise InputError(f"{p}: given twice (as {seen[p.resolve()]}): compare needs distinct runs")
        seen[p.resolve()] = p
    infos, metrics, configs = [], [], []
    for p in paths:
        if (p / "compare.csv").is_file():
            raise InputError(f"{p}: a comparison, not a run: compare the runs it lists (its run.json)")
        if not (p / "run.json").is_file() or not (p / "config.yaml").is_file():
            raise InputError(f"{p}: not a run directory (no run.json or config.yaml)")
        infos.append(read_json(p / "run.json"))
        metrics.append(read_json(p / "metrics.json", required=False))
        try:
            configs.append(flatten_dotted(yaml.safe_load((p / "config.yaml").read_text(encoding="utf-8"))))
        except (OSError, ValueError, yaml.YAMLError) as exc:
            raise InputError(f"{p}: cannot be read: {exc}") from None
    names = [p.name for p in paths]
    if len(set(names)) < len(names):  # same basename in different places: disambiguate
        names = [str(p) for p in paths]
    table: dict[str, list[Any]] = {}
    for i, m in enumerate(metrics):
        for key, value in metric_rows(m):
            table.setdefault(key, [None] * len(paths))[i] = value
    keys = sorted(set().union(*configs))
    diff = {k: [c.get(k) for c in configs] for k in keys if len({json.dumps(c.get(k)) for c in configs}) > 1}
    files = tuple({f: read_columns(p / f, names) for f, names in RUN_CSVS.items() if (p / f).is_file()}
                  for p in paths)
    return Comparison(paths, tuple(names), table, diff, tuple(infos), files)


def compare_figure(cmp: Comparison) -> Any:
    """Paths (closed loop or exploration solid, plan dashed) and errors over time (tracking:
    the position error; exploration: the estimated hotspot's distance to the true one, at each
    replan), one colour per run."""
    fig, (ax_path, ax_err) = plots._subplots(2, 1, figsize=(10, 7.5), height_ratios=(1.4, 1))
    for i, (files, name) in enumerate(zip(cmp.files, cmp.names, strict=True)):
        colour = f"C{i}"
        if "plan.csv" in files:
            plan = files["plan.csv"]
            ax_path.plot(plan["X"], plan["Y"], "--", color=colour, lw=1.0, alpha=0.8, label=f"{name}: plan")
        if "track.csv" in files:
            track = files["track.csv"]
            ax_path.plot(track["X"], track["Y"], "-", color=colour, lw=1.4, label=f"{name}: closed loop")
            ax_err.semilogy(track["t"], np.maximum(np.hypot(track["e_X"], track["e_Y"]), 1e-6),
                            color=colour, lw=1.2, label=f"{name}: position")
        if "explore.csv" in files:
            explored = files["explore.csv"]
            ax_path.plot(explored["X"], explored["Y"], "-", color=colour, lw=1.2, label=f"{name}: explored")
        if "replans.csv" in files:
            replans = files["replans.csv"]
            ax_err.semilogy(replans["t"], np.maximum(replans["hotspot_error_m"], 1e-6), "o-", ms=3,
                            color=colour, lw=1.2, label=f"{name}: hotspot estimate")
    ax_path.set(xlabel="X [m]", ylabel="Y [m]", title="paths")
    ax_path.set_aspect("equal", adjustable="datalim")
    kinds = [title for f, title in (("track.csv", "tracking error (position)"),
                                    ("replans.csv", "exploration error (hotspot estimate)"))
             if any(f in files for files in cmp.files)]
    ax_err.set(xlabel="t [s]", ylabel="error [m]", title=" / ".join(kinds) or "no errors over time")
    ax_err.grid(alpha=0.3, which="both")
    for ax in (ax_path, ax_err):
        if ax.lines:  # (an empty legend is a matplotlib warning on the terminal)
            ax.legend(fontsize=8, loc="best")
    return fig


def _table(cmp: Comparison, cell: Any) -> tuple[list[str], list[list[str]]]:
    """The metrics table, each value through ``cell``: one column per run, then the differences
    to the first; the first row is each run's status (an interrupted or failed run has few
    metrics)."""
    header = ["metric", *cmp.names, *(f"{n} - {cmp.names[0]}" for n in cmp.names[1:])]
    rows = [["status", *(str(info.get("status", "?")) for info in cmp.info), *([""] * (len(cmp.names) - 1))]]
    rows += [[key, *(cell(v) for v in values), *("" if d is None else cell(d) for d in cmp.differences(key))]
             for key, values in cmp.metrics.items()]
    return header, rows


def comparison_rows(cmp: Comparison) -> tuple[list[str], list[list[str]]]:
    """The metrics table as people read it (6 significant digits)."""
    return _table(cmp, format_value)


def comparison_csv_columns(cmp: Comparison) -> dict[str, list[str]]:
    """``compare.csv``: the same table at full precision (``repr`` of floats), a missing value
    empty, so the file re-derives what the table shows."""
    header, rows = _table(cmp, _exact)
    return {name: [r[i] for r in rows] for i, name in enumerate(header)}


def _exact(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return str(value)


def compare_report_html(cmp: Comparison, figure_png: Path | None, out: Path) -> str:
    """The page of a comparison written into ``out`` (links to the runs' reports are relative)."""
    header, rows = comparison_rows(cmp)
    runs = " &middot; ".join(
        (h.link(os.path.relpath(p / "report.html", out), n) if (p / "report.html").is_file() else h.esc(n))
        + " " + h.status_badge(info.get("status", "?")) for p, n, info in zip(cmp.runs, cmp.names, cmp.info,
                                                                             strict=True))
    body = [f"<h1>compare {len(cmp.runs)} runs</h1>", f'<p class="sub">{runs}</p>']
    if figure_png is not None and figure_png.is_file():
        body.append(h.figure(h.embedded_png(figure_png), "Paths (plans dashed, closed loops and explorations "
                             "solid) and errors over time (tracking: position; exploration: the "
                             "hotspot estimate at each replan), one colour per run."))
    body.append("<h2>Metrics</h2>")
    body.append(h.table(header, rows, numeric=[False] + [True] * (len(header) - 1)))
    body.append("<h2>Config keys that differ</h2>")
    if cmp.config:
        body.append(h.table(["key", *cmp.names], [[k, *(json.dumps(v) for v in vals)]
                                                   for k, vals in cmp.config.items()]))
    else:
        body.append("<p>The resolved configs are identical.</p>")
    return h.page("fishexp compare", body)
