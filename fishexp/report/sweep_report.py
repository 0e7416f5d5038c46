"""``report.html`` of a sweep directory: the summary table (swept values, status, main metrics;
the best row of each metric marked), the sweep's figures and a link to every case's report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from fishexp.csvio import read_csv
from fishexp.report import html as h
from fishexp.report.figures import HIGHER_IS_BETTER, SWEEP_METRICS, redefining
from fishexp.report.formatting import format_value
from fishexp.rundir import atomic_write_text


def sweep_report_html(sweep_dir: Path) -> str:
    sweep_dir = Path(sweep_dir)
    spec = yaml.safe_load((sweep_dir / "sweep.yaml").read_text(encoding="utf-8")) or {}
    summary = read_csv(sweep_dir / "summary.csv")
    swept = [*spec.get("grid", {}), *spec.get("zip", {})]
    if int(spec.get("repeats", 1)) > 1:
        swept.append("seed")
    metrics = [m for m in SWEEP_METRICS if m in summary]
    cases = list(summary.get("case", []))
    status = [str(s) for s in summary.get("status", [])]
    counts = {s: status.count(s) for s in dict.fromkeys(status)}
    title = str(spec.get("name") or sweep_dir.name)
    body = [f"<h1>sweep {h.esc(title)}</h1>",
            f'<p class="sub">{len(cases)} cases of {h.esc(spec.get("command", "run"))} on '
            f'{h.esc(spec.get("base", "?"))}: '
            + ", ".join(f"{h.status_badge(s)} {n}" for s, n in counts.items()) + "</p>"]
    # The best ok value of each metric is marked (every case that ties with it), lowest or
    # highest as the metric reads.
    best: dict[str, set[int]] = {}
    unranked = [m for m in metrics if redefining(m, swept)]
    for m in metrics:
        if m in unranked:
            continue
        vals = np.array([v if status[i] == "ok" else np.nan for i, v in enumerate(summary[m])], float)
        if np.isfinite(vals).any():
            top = np.nanmax(vals) if m in HIGHER_IS_BETTER else np.nanmin(vals)
            best[m] = {int(i) for i in np.flatnonzero(vals == top)}
    header = ["case", *swept, "status", *metrics, "report"]
    rows = []
    for i, case in enumerate(cases):
        cells = [h.esc(case), *(h.esc(format_value(summary[k][i])) for k in swept if k in summary),
                 h.status_badge(status[i])]
        for m in metrics:
            text = h.esc(format_value(summary[m][i]))
            cells.append(f"<strong>{text} &#9733;</strong>" if i in best.get(m, ()) else text)
        report = Path("cases") / str(case) / "report.html"
        cells.append(h.link(report.as_posix(), "report") if (sweep_dir / report).is_file() else "")
        rows.append(cells)
    body.append("<h2>Cases</h2>")
    higher = ", ".join(sorted(m for m in HIGHER_IS_BETTER if m in metrics))
    body.append("<p>&#9733; marks the best value of a metric among the cases that ran ok: "
                + (f"the highest for {higher}, the lowest for the others" if higher else "the lowest")
                + "." + "".join(f" No {m} is marked: the sweep changes what it measures "
                                f"({', '.join(redefining(m, swept))})." for m in unranked)
                + "</p>")
    body.append(h.table([c for c in header if c in ("case", "status", "report", *metrics) or c in summary],
                        rows, raw=True))
    errors = [(cases[i], str(summary["error"][i])) for i in range(len(cases))
              if "error" in summary and str(summary["error"][i]).strip() not in ("", "nan")]
    if errors:
        body.append("<h2>Errors</h2>" + h.table(["case", "error"], errors))
    figs = sorted((sweep_dir / "figures").glob("*.png")) if (sweep_dir / "figures").is_dir() else []
    if figs:
        body.append("<h2>Figures</h2>")
        body.extend(h.figure(h.embedded_png(p), f"{p.stem} against {swept[0] if swept else 'case'} "
                             "(mean over repeats; one line per value of the other swept keys)") for p in figs)
    links = " &middot; ".join(h.link(f) for f in ("summary.csv", "sweep.yaml"))
    body.append(f"<h2>Files</h2><p>{links}</p>")
    body.append("<h2>Sweep</h2>" + h.pre((sweep_dir / "sweep.yaml").read_text(encoding="utf-8")))
    return h.page(f"fishexp sweep {title}", body)


def write_sweep_report(sweep_dir: Path) -> Path:
    path = Path(sweep_dir) / "report.html"
    atomic_write_text(path, sweep_report_html(sweep_dir))
    return path
