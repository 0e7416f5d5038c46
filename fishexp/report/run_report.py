"""``report.html`` of a run directory (SPEC §7): what happened, on one page.

The headline metrics first (a failed run says why before anything else), then every figure with
a caption saying what to look for, every metric, the files, the resolved config and the
provenance of ``run.json``. Drawn from the directory's files only, so ``fishexp plot`` re-draws
exactly what the run wrote.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from fishexp.report import html as h
from fishexp.report.formatting import format_value, headline_rows, metric_rows, with_unit
from fishexp.rundir import atomic_write_text, read_json

#: One line per figure: what it shows and what to look for.
CAPTIONS: dict[str, str] = {
    "pdf_surface.png": "Target PDF (paper Fig. 5): the density the plan should cover.",
    "plan.png": "The plan over the PDF's contours (paper Fig. 6): time spent should follow the density.",
    "plan_inputs.png": "Planned inputs in both parametrisations, dashed lines their box: no excursion.",
    "plan_rates.png": "Planned input rates against their limits (the planner's controls).",
    "plan_convergence.png": "Planner convergence: the objective J and the ergodic metric E per iteration "
                            "should fall and level off.",
    "tracking.png": "Planned versus closed-loop path (paper Fig. 7): the fish should converge onto the "
                    "plan.",
    "tracking_errors.png": "Tracking errors over time, the position error also on a log scale: after the "
                           "initial offset they should shrink and stay small (dashed: the plan's end T, "
                           "where scoring stops).",
    "track_estimates.png": "The estimator's states over time: they should settle where the plant differs "
                           "from the controller's model.",
    "track_inputs.png": "Applied inputs, held over each control period, with the boxes the tracker enforces.",
    "track_rates.png": "Applied input changes per control period against the rate limits.",
    "track_solve_time.png": "NMPC solve time per control step against the control period (dashed): a "
                            "real-time controller stays under it.",
    "simulation.png": "Open-loop plant from rest under constant inputs: path, speed and yaw rate.",
    "explore_path.png": "The fish's path over the true field (never seen by the fish): it should visit "
                        "the hottest spot (cyan star) and end with its estimate (green cross) on it.",
    "explore_snapshots.png": "The estimate beside the truth at a few replan times, with the readings so "
                             "far, and the target density the planner covered next: the estimate should "
                             "converge to the truth near the hotspot and the target concentrate there.",
    "explore_errors.png": "Hotspot error (log scale) and map RMSE at each replan: the error should drop "
                          "below localize_radius (dashed) and stay there from time_to_localize_s (dotted).",
    "explore_inputs.png": "Applied inputs of the tracked exploration, held over each control period, with "
                          "their box.",
}
ANIMATIONS: dict[str, str] = {
    "tracking.gif": "Animation of the closed loop: the fish (its heading, tail bias and amplitude), the "
                    "plan ahead and the path behind, over the PDF.",
    "explore.gif": "Animation of the exploration: the fish, its path and the estimate of the field as "
                   "it learns.",
}
CSV_FILES = ("plan.csv", "plan_iterations.csv", "track.csv", "track_solver.csv", "simulation.csv",
             "explore.csv", "readings.csv", "replans.csv", "maps.npz")


def _figures(run_dir: Path) -> list[str]:
    figdir = run_dir / "figures"
    if not figdir.is_dir():
        return []
    pngs = sorted(figdir.glob("*.png"))
    order = {name: i for i, name in enumerate(CAPTIONS)}
    pngs.sort(key=lambda p: (order.get(p.name, len(order)), p.name))
    out = [h.figure(h.embedded_png(p), CAPTIONS.get(p.name, p.stem.replace("_", " "))) for p in pngs]
    for name, caption in ANIMATIONS.items():
        if (figdir / name).is_file():  # linked, not embedded: a GIF of a few MB stays a file
            out.append(h.figure(f'<img alt="{name}" src="figures/{name}">', caption))
    return out


def run_report_html(run_dir: Path, info: Mapping[str, Any] | None = None) -> str:
    """The page of ``run_dir``; ``info`` is its ``run.json`` (read from disk when not given, e.g.
    when the run writes its report just before ``run.json`` says how it ended)."""
    run_dir = Path(run_dir)
    if info is None:
        info = read_json(run_dir / "run.json")
    metrics = read_json(run_dir / "metrics.json", required=False)
    status = info.get("status", "unknown")
    name = run_dir.name
    body = [f"<h1>{h.esc(name)} {h.status_badge(status)}</h1>",
            f'<p class="sub">fishexp {h.esc(info.get("command", "?"))} &middot; '
            f'{h.esc(info.get("start_time", ""))} &middot; wall {h.esc(info.get("wall_time_s"))} s</p>']
    if status != "ok":
        said = {"failed": "This run failed.", "interrupted": "This run was interrupted.",
                "running": "This run is still running, or its process was killed."}.get(
                    status, f"This run's status is {status}.")
        body.append(f'<div class="error"><strong>{h.esc(said)}</strong> '
                    f'{h.esc(info.get("error") or "no error was recorded")}</div>')
    plan_m = metrics.get("plan")  # (the CLI warns on the terminal; the page says it too)
    if isinstance(plan_m, Mapping) and plan_m.get("converged") is False:
        body.append(f'<div class="error"><strong>The plan did not converge</strong> within '
                    f'{h.esc(plan_m.get("iterations"))} iterations: it is the best iterate found.</div>')
    head = headline_rows(metrics)
    if head:
        body.append(h.cards([(with_unit(k), format_value(v)) for k, v in head]))
    figures = _figures(run_dir)
    if figures:
        body.append("<h2>Figures</h2>")
        body.extend(figures)
    if metrics:
        body.append("<h2>Metrics</h2>")
        rows = metric_rows(metrics)
        body.append(h.table(["metric", "value"], [(with_unit(k), format_value(v)) for k, v in rows],
                            numeric=[False, True]))
    files = [f for f in CSV_FILES if (run_dir / f).is_file()]
    if files:
        body.append("<h2>Files</h2><p>" + " &middot; ".join(h.link(f) for f in files) + "</p>")
    if (run_dir / "config.yaml").is_file():
        body.append("<h2>Resolved config</h2>" + h.link("config.yaml")
                    + h.pre((run_dir / "config.yaml").read_text(encoding="utf-8")))
    body.append("<h2>Provenance</h2>")
    prov = [(k, json.dumps(v) if isinstance(v, dict | list) else format_value(v)) for k, v in info.items()]
    body.append(h.table(["run.json", "value"], prov))
    return h.page(f"fishexp {name}", body)


def write_run_report(run_dir: Path, info: Mapping[str, Any] | None = None) -> Path:
    """Write ``report.html`` (atomically) into ``run_dir``."""
    path = Path(run_dir) / "report.html"
    atomic_write_text(path, run_report_html(run_dir, info))
    return path
