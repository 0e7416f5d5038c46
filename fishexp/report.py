"""Figures of a run, drawn from its files (``config.yaml`` and the CSVs).

The same function serves the commands (right after they write their CSVs) and
``fishexp plot RUN_DIR``, so a redraw is exactly what the run drew.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fishexp import build, plots
from fishexp.config import ExperimentSpec, load_spec
from fishexp.results import read_csv


def density_grid(spec: ExperimentSpec, n: int = 121) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The target PDF on an ``n``-point grid per side: ``xg, yg, density[i_y, i_x]``."""
    L1, L2 = spec.domain.size
    xg, yg = np.linspace(0, L1, n), np.linspace(0, L2, max(21, round(n * L2 / L1)))
    gx, gy = np.meshgrid(xg, yg)
    return xg, yg, build.pdf(spec).density(gx, gy, (L1, L2))


def _bounds(spec: ExperimentSpec) -> dict[str, tuple[float, float]]:
    c = spec.constraints
    return {"alpha0": tuple(np.radians(c.alpha0_deg)), "alpha_a": tuple(np.radians(c.alpha_a_deg)),
            "u1": tuple(c.u1), "u2": tuple(c.u2)}


def _rate_bounds(spec: ExperimentSpec, inputs: str) -> dict[str, tuple[float, float]]:
    c = spec.constraints
    if inputs == "alpha":
        return {"w1": (-c.rate, c.rate), "w2": (-c.rate, c.rate)}
    return {"w1": tuple(c.du1), "w2": tuple(c.du2)}


def draw(run_dir: Path) -> list[Path]:
    """Draw every figure whose data the run directory holds; returns the files written."""
    run_dir = Path(run_dir)
    spec = load_spec(run_dir / "config.yaml")
    out = run_dir / "figures"
    written: list[Path] = []
    plan = read_csv(run_dir / "plan.csv") if (run_dir / "plan.csv").exists() else None
    track = read_csv(run_dir / "track.csv") if (run_dir / "track.csv").exists() else None
    if (run_dir / "simulation.csv").exists():
        sim = read_csv(run_dir / "simulation.csv")
        written.append(plots.save(plots.simulation_figure(sim, spec.model.preset), out / "simulation.png"))
    if plan is None and track is None:
        return written
    xg, yg, dens = density_grid(spec)
    written.append(plots.save(plots.pdf_surface_figure(xg, yg, dens), out / "pdf_surface.png"))
    if plan is not None:
        written.append(plots.save(plots.plan_over_pdf_figure(plan, xg, yg, dens), out / "plan.png"))
        written.append(plots.save(plots.inputs_figure(plan, _bounds(spec), "planned inputs"),
                                  out / "plan_inputs.png"))
        rates = _rate_bounds(spec, spec.plan.inputs)
        names = ("w1", "w2")
        label = "d(alpha0, alpha_a)/dt [rad/s]" if spec.plan.inputs == "alpha" else "d(u1, u2)/dt [1/s]"
        written.append(plots.save(plots.rates_figure(plan, names, rates, f"planned rates {label}"),
                                  out / "plan_rates.png"))
        if (run_dir / "plan_iterations.csv").exists():
            it = read_csv(run_dir / "plan_iterations.csv")
            written.append(plots.save(plots.convergence_figure(it), out / "plan_convergence.png"))
    if track is not None:
        if plan is not None:
            written.append(plots.save(plots.tracking_figure(plan, track, xg, yg, dens), out / "tracking.png"))
        written.append(plots.save(plots.errors_figure(track), out / "tracking_errors.png"))
        written.append(plots.save(plots.inputs_figure(track, _bounds(spec), "applied inputs", step=True),
                                  out / "track_inputs.png"))
        if (run_dir / "track_solver.csv").exists():
            solver = read_csv(run_dir / "track_solver.csv")
            written.append(plots.save(plots.solve_time_figure(solver), out / "track_solve_time.png"))
    return written
