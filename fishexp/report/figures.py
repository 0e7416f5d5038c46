"""Figures of a run, drawn from its files (``config.yaml`` and the CSVs).

The same function serves the commands (right after they write their CSVs) and
``fishexp plot RUN_DIR``, so a redraw is exactly what the run drew.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fishexp import build, parallel, plots
from fishexp.config import ExperimentSpec, load_spec
from fishexp.csvio import read_csv
from fishexp.report.formatting import with_unit
from fishexp.results import (
    ITERATION_COLUMNS,
    PLAN_COLUMNS,
    SIMULATION_COLUMNS,
    SOLVER_COLUMNS,
    TRACK_COLUMNS,
    estimate_names,
    read_columns,
)


def density_grid(spec: ExperimentSpec, n: int = 241) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The target PDF on an ``n``-point grid per side: ``xg, yg, density[i_y, i_x]`` (121 drew the
    paper PDF's innermost contour as a hexagon)."""
    L1, L2 = spec.domain.size
    xg, yg = np.linspace(0, L1, n), np.linspace(0, L2, max(21, round(n * L2 / L1)))
    gx, gy = np.meshgrid(xg, yg)
    return xg, yg, build.pdf(spec).density(gx, gy, (L1, L2))


def _bounds(spec: ExperimentSpec, inputs: str) -> dict[str, tuple[float, float]]:
    """The input boxes a planner or tracker on ``inputs`` enforces (a box drawn but not enforced
    would read as a violation): the box of its own parametrisation, and the other one's where
    the spec adds it (``u_box_in_alpha``, ``alpha_rates_in_u``)."""
    c = spec.constraints
    a0, aa = np.radians(c.alpha0_deg), np.radians(c.alpha_a_deg)
    alpha = {"alpha0": (float(a0[0]), float(a0[1])), "alpha_a": (float(aa[0]), float(aa[1]))}
    u = {"u1": c.u1, "u2": c.u2}
    if inputs == "alpha":
        return {**alpha, **u} if c.u_box_in_alpha else alpha
    return {**alpha, **u} if c.alpha_rates_in_u else u


def _rate_bounds(spec: ExperimentSpec, inputs: str) -> dict[str, tuple[float, float]]:
    c = spec.constraints
    if inputs == "alpha":
        return {"w1": (-c.rate, c.rate), "w2": (-c.rate, c.rate)}
    return {"w1": c.du1, "w2": c.du2}


def _rate_label(inputs: str) -> str:
    return "d(alpha0, alpha_a)/dt [rad/s]" if inputs == "alpha" else "d(u1, u2)/dt [1/s]"


def _applied_rates(spec: ExperimentSpec, track: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Changes of the held inputs between control updates divided by delta (the rate limit's
    quantity), one value per control period."""
    step = max(1, round(spec.track.sample_time / spec.track.plant_step))
    cols = ("alpha0", "alpha_a") if spec.track.inputs == "alpha" else ("u1", "u2")
    held = {c: track[c][:-1:step] for c in cols}
    t = track["t"][:-1:step]
    rates = {f"w{i + 1}": np.diff(held[c]) / spec.track.sample_time for i, c in enumerate(cols)}
    return {"t": t[1:], **rates}


#: One figure: draws it and writes its file, returning the path.
Job = Callable[[], Path]


def draw(run_dir: Path, animation: bool | None = None) -> list[Path]:
    """Draw every figure whose data the run directory holds; returns the files written.
    ``animation``: draw the animations (default: as the spec's ``report.animation`` says).

    The figures are independent: they are drawn on the cores this process may use (forked
    workers, :mod:`fishexp.parallel`; one inside a sweep's workers), the animations first (the
    longest jobs), and the files are the same whatever the worker count."""
    run_dir = Path(run_dir)
    todo = jobs(run_dir, animation)
    try:
        return parallel.map_ordered(_run_job, todo, parallel.available_workers())
    except BaseException:
        _remove_partial(run_dir / "figures")
        raise


def _remove_partial(figdir: Path) -> None:
    """Remove the temporary files of figure writes cut short: a forked worker killed mid-write
    (on Ctrl-C, or when another figure failed) cannot remove its own (``.NAME.png.XXXX.tmp`` of
    ``rundir.atomic_write_bytes``, ``.NAME.XXXX.gif`` of ``animation.write_gif``)."""
    for tmp in [*figdir.glob(".*.png.*.tmp"), *figdir.glob(".*.gif")]:
        with contextlib.suppress(OSError):
            tmp.unlink()


def _run_job(job: Job) -> Path:
    return job()


def jobs(run_dir: Path, animation: bool | None = None) -> list[Job]:
    """The figures :func:`draw` draws, as jobs, the animations first."""
    spec = load_spec(run_dir / "config.yaml")
    animate = spec.report.animation if animation is None else animation
    out = run_dir / "figures"
    first: list[Job] = []  # the animations
    rest: list[Job] = []
    # (checked columns: a damaged file is bad input naming it, not a TypeError in a figure)
    plan = read_columns(run_dir / "plan.csv", PLAN_COLUMNS) if (run_dir / "plan.csv").exists() else None
    track = read_columns(run_dir / "track.csv", TRACK_COLUMNS) if (run_dir / "track.csv").exists() else None
    if (run_dir / "simulation.csv").exists():
        sim = read_columns(run_dir / "simulation.csv", SIMULATION_COLUMNS)
        title = (f"{spec.model.preset}: alpha0 = {np.degrees(sim['alpha0'][0]):.4g} deg, "
                 f"alpha_a = {np.degrees(sim['alpha_a'][0]):.4g} deg")
        rest.append(lambda: plots.save(plots.simulation_figure(sim, title), out / "simulation.png"))
    if (run_dir / "explore.csv").exists():
        animations, figures = _explore_jobs(run_dir, spec, out, animate)
        first.extend(animations)
        rest.extend(figures)
    if plan is None and track is None:
        return first + rest
    xg, yg, dens = density_grid(spec)
    rest.append(lambda: plots.save(plots.pdf_surface_figure(xg, yg, dens), out / "pdf_surface.png"))
    if plan is not None:
        rest.extend(_plan_jobs(run_dir, spec, out, plan, (xg, yg, dens)))
    if track is not None:
        if animate:
            from fishexp.report.animation import write_tracking_animation

            first.append(lambda: write_tracking_animation(out / "tracking.gif", plan, track, (xg, yg, dens),
                                                          spec.domain.size))
        rest.extend(_track_jobs(run_dir, spec, out, plan, track, (xg, yg, dens)))
    return first + rest


def _plan_jobs(run_dir: Path, spec: ExperimentSpec, out: Path, plan: dict[str, np.ndarray],
               density: tuple[np.ndarray, np.ndarray, np.ndarray]) -> list[Job]:
    xg, yg, dens = density
    boxes, rates = _bounds(spec, spec.plan.inputs), _rate_bounds(spec, spec.plan.inputs)
    label = _rate_label(spec.plan.inputs)
    out_jobs: list[Job] = [
        lambda: plots.save(plots.plan_over_pdf_figure(plan, xg, yg, dens), out / "plan.png"),
        lambda: plots.save(plots.inputs_figure(plan, boxes, "planned inputs"), out / "plan_inputs.png"),
        lambda: plots.save(plots.rates_figure(plan, ("w1", "w2"), rates, f"planned rates {label}"),
                           out / "plan_rates.png"),
    ]
    if (run_dir / "plan_iterations.csv").exists():
        it = read_columns(run_dir / "plan_iterations.csv", ITERATION_COLUMNS)
        out_jobs.append(lambda: plots.save(plots.convergence_figure(it), out / "plan_convergence.png"))
    return out_jobs


def _track_jobs(run_dir: Path, spec: ExperimentSpec, out: Path, plan: dict[str, np.ndarray] | None,
                track: dict[str, np.ndarray],
                density: tuple[np.ndarray, np.ndarray, np.ndarray]) -> list[Job]:
    xg, yg, dens = density
    out_jobs: list[Job] = []
    if plan is not None:
        out_jobs.append(lambda: plots.save(plots.tracking_figure(plan, track, xg, yg, dens),
                                           out / "tracking.png"))
    t_end = float(plan["t"][-1]) if plan is not None else None
    out_jobs.append(lambda: plots.save(plots.errors_figure(track, t_end), out / "tracking_errors.png"))
    estimates = estimate_names(track)
    if estimates:  # offset-free NMPC
        plant = build.plant_model(spec)
        out_jobs.append(lambda: plots.save(plots.estimates_figure(
            track, estimates, lambda a0: np.asarray(plant.k_moment(a0), dtype=float)),
            out / "track_estimates.png"))
    boxes, rate_bounds = _bounds(spec, spec.track.inputs), _rate_bounds(spec, spec.track.inputs)
    applied = _applied_rates(spec, track)
    title = "applied input changes / delta " + _rate_label(spec.track.inputs)
    out_jobs.append(lambda: plots.save(plots.inputs_figure(track, boxes, "applied inputs", step=True),
                                       out / "track_inputs.png"))
    out_jobs.append(lambda: plots.save(plots.rates_figure(applied, ("w1", "w2"), rate_bounds, title),
                                       out / "track_rates.png"))
    if (run_dir / "track_solver.csv").exists():
        solver = read_columns(run_dir / "track_solver.csv", SOLVER_COLUMNS)
        out_jobs.append(lambda: plots.save(plots.solve_time_figure(solver, spec.track.sample_time),
                                           out / "track_solve_time.png"))
    return out_jobs


def _explore_jobs(run_dir: Path, spec: ExperimentSpec, out: Path,
                  animate: bool) -> tuple[list[Job], list[Job]]:
    """The animation and the figures of an exploration run, from its files."""
    from fishexp import explore_plots as ep
    from fishexp.results import ExploreResult

    res = ExploreResult.read(run_dir, _explore_metrics(run_dir), spec)
    boxes = _bounds(spec, spec.track.inputs)
    figures: list[Job] = [
        lambda: plots.save(ep.path_figure(res.data, res.maps, res.metrics), out / "explore_path.png"),
        lambda: plots.save(ep.snapshots_figure(res.maps, res.readings, res.replans, res.metrics),
                           out / "explore_snapshots.png"),
        lambda: plots.save(ep.errors_figure(res.replans, res.metrics, spec.explore.localize_radius),
                           out / "explore_errors.png"),
        lambda: plots.save(plots.inputs_figure(res.data, boxes, "applied inputs", step=True),
                           out / "explore_inputs.png"),
    ]
    animations: list[Job] = []
    if animate:
        from fishexp.report.explore_animation import write_explore_animation

        animations.append(lambda: write_explore_animation(out / "explore.gif", res.data, res.readings,
                                                          res.maps, res.metrics))
    return animations, figures


def _explore_metrics(run_dir: Path) -> dict[str, Any]:
    from fishexp.rundir import read_json

    return dict(read_json(run_dir / "metrics.json", required=False).get("explore", {}))


#: The metrics a sweep figure shows, when present.
#: Sweep metrics where more is better (the report marks their highest value); lower for the rest.
HIGHER_IS_BETTER = frozenset({"explore.readings_near_hotspot", "explore.realtime_factor"})
#: Swept keys (and the keys under them) that change what a metric measures: no case is "best" at
#: it then (J = q E + effort + barrier: a smaller weight gives a smaller J, not a better plan; E
#: over fewer harmonics or against another target is another number).
_TARGET = ("plan.harmonics", "pdf", "domain")
REDEFINED_BY = {
    "plan.objective": ("plan.ergodic_weight", "plan.control_weight", "plan.barrier_weight", *_TARGET),
    "plan.ergodic_metric": _TARGET,
    "track.ergodic_metric": _TARGET,
}


def redefining(metric: str, swept: list[str]) -> list[str]:
    """The swept keys that change what ``metric`` measures (a key or one under it, e.g.
    ``pdf.components.0.weight`` under ``pdf``)."""
    roots = REDEFINED_BY.get(metric, ())
    return [k for k in swept if any(k == r or k.startswith(r + ".") for r in roots)]
SWEEP_METRICS = ("plan.ergodic_metric", "plan.objective", "plan.solve_time_s", "track.rmse_position",
                 "track.rmse_position_late", "track.solve_time_median_s", "track.ergodic_metric",
                 "explore.time_to_localize_s", "explore.readings_near_hotspot",
                 "explore.hotspot_error_final_m", "explore.map_rmse_final", "explore.realtime_factor")


def _mean(values: list[float]) -> float:
    """Mean of the finite values (NaN when none: e.g. a hotspot never localised)."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else float("nan")


def draw_sweep(sweep_dir: Path) -> list[Path]:
    """Figures of the main metrics against the swept values, from ``summary.csv``."""
    import yaml

    sweep_dir = Path(sweep_dir)
    spec = yaml.safe_load((sweep_dir / "sweep.yaml").read_text())
    summary = read_csv(sweep_dir / "summary.csv")
    keys = [*spec.get("grid", {}), *spec.get("zip", {})]
    if not keys or len(summary.get("case", ())) == 0:
        return []
    ok = np.asarray(summary["status"]) == "ok"
    x_key = keys[0]
    # Keys held at one value name no line: only those that vary label the series.
    rest = [k for k in keys[1:] if len({str(v) for v in summary[k]}) > 1]
    x_all = summary[x_key]
    categorical = not np.issubdtype(np.asarray(x_all).dtype, np.number)
    written = []
    for metric in SWEEP_METRICS:
        if metric not in summary:
            continue
        y_all = np.asarray(summary[metric], dtype=float)
        labels = [", ".join(f"{k}={summary[k][i]}" for k in rest) for i in range(len(x_all))]
        series: dict[str, tuple[list, list]] = {}
        for label in dict.fromkeys(labels):
            sel = [i for i in range(len(x_all)) if labels[i] == label and ok[i]]
            xs = list(dict.fromkeys(x_all[i] for i in sel))
            if not categorical:
                xs.sort()
            # Repeats (several seeds) average into one point.
            ys = [_mean([y_all[i] for i in sel if x_all[i] == x]) for x in xs]
            series[label] = (xs, ys)
        fig = plots.sweep_figure(metric, x_key, series, categorical, with_unit(metric))
        written.append(plots.save(fig, sweep_dir / "figures" / f"{metric}.png"))
    return written
