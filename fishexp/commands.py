"""What each command does: read the spec, compute, write the run directory.

The CLI only parses arguments and turns exceptions into exit codes; the computations themselves
(model, planner, tracker) never touch files. Every command validates its whole input before it
creates a run directory, so bad input leaves nothing behind.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fishexp import build
from fishexp.config import ExperimentSpec, dump_spec, load_spec
from fishexp.errors import InputError
from fishexp.results import RunDirectory

Echo = Callable[[str], None]


def _noop(_: str) -> None:
    pass


def open_run(spec: ExperimentSpec, out: Path | None, command: str, argv: list[str]) -> RunDirectory:
    run = RunDirectory.create(spec.name, out)
    run.write_text("config.yaml", dump_spec(spec))
    return run


def simulate(
    spec_path: Path,
    overrides: list[str],
    out: Path | None,
    argv: list[str],
    alpha0_deg: float | None = None,
    alpha_a_deg: float | None = None,
    duration: float | None = None,
    dt: float | None = None,
    echo: Echo = _noop,
) -> tuple[Path, dict[str, Any]]:
    """Open-loop plant run from rest under constant inputs (SPEC §6b ``simulate``)."""
    spec = load_spec(spec_path, overrides)
    s = spec.plan.initial_state
    a0 = s.alpha0_deg if alpha0_deg is None else alpha0_deg
    aa = s.alpha_a_deg if alpha_a_deg is None else alpha_a_deg
    c = spec.constraints
    if not c.alpha0_deg[0] <= a0 <= c.alpha0_deg[1]:
        raise InputError(f"--alpha0-deg {a0}: outside constraints.alpha0_deg {list(c.alpha0_deg)}")
    if not c.alpha_a_deg[0] <= aa <= c.alpha_a_deg[1]:
        raise InputError(f"--alpha-a-deg {aa}: outside constraints.alpha_a_deg {list(c.alpha_a_deg)}")
    duration = spec.track.duration if duration is None else duration
    # The paper-literal fish is ~156x faster; its velocity time constants are ~0.05 s.
    dt = dt if dt is not None else (0.05 if spec.model.preset == "corrected" else 0.001)
    if not duration > 0 or not dt > 0 or dt > duration:
        raise InputError(f"--duration {duration} / --dt {dt}: need 0 < dt <= duration")
    model = build.plant_model(spec)
    x0 = np.array([0.0, 0.0, 0.0, s.X, s.Y, s.psi])

    run = open_run(spec, out, "simulate", argv)
    with run.running("simulate", argv, spec.seed):
        from fishexp import plots
        from fishexp.simulate import simulate_open_loop

        result = simulate_open_loop(model, x0, math.radians(a0), math.radians(aa), duration, dt)
        cols = result.columns()
        run.write_csv("simulation.csv", cols)
        metrics = {"alpha0_deg": a0, "alpha_a_deg": aa, "dt": dt, **result.steady_metrics()}
        run.update_metrics("simulate", metrics)
        plots.save(plots.simulation_figure(cols, f"{spec.model.preset}: alpha0 = {a0} deg, "
                                                 f"alpha_a = {aa} deg"),
                   run.file("figures/simulation.png"))
    echo(f"speed {metrics['steady_speed']:.5g} m/s, turning radius {metrics['turning_radius']:.4g} m")
    return run.path, metrics
