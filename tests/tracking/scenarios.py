"""Small closed-loop tracking cases for the tracking tests: a physical-preset weave and a
paper-literal path, each an open-loop plant run used as the reference."""

from __future__ import annotations

import math

import numpy as np

from fishexp.tracking import ControlProblem, NmpcOptions, Scenario
from tests.helpers import Case, alpha_box, fish, open_loop_reference, u_box


def _case(ctrl, inputs, box, ref, sample_time, horizon_steps, substeps, solver, duration, offset, kw):
    problem = ControlProblem(controller=ctrl, inputs=inputs, box=box, sample_time=sample_time,
                             horizon_steps=horizon_steps, control_horizon_steps=horizon_steps,
                             substeps=substeps, Q=0.9, R=0.001, parametric=None, u_box=None,
                             alpha_box=None)
    options = NmpcOptions(solver=solver, jit=False, tol=1e-6, rti_iterations=1, rti_regularization=0.0)
    scenario = Scenario(plant=ctrl.plant(), sim_dt=sample_time / 20, duration=duration,
                        initial_offset=offset, current=(0.0, 0.0), noise_std=(0.0,) * 6,
                        max_consecutive_failures=5)
    return Case(problem, options, scenario, ref).with_(**kw)


def physical(solver: str = "ipopt", duration: float = 40.0, **kw) -> Case:
    """Corrected preset, alpha inputs, delta = 1 s, a slowly weaving path (short horizon)."""
    ctrl = fish("corrected")

    def pf(t):
        return np.array([math.radians(15) * math.sin(2 * math.pi * t / 40), math.radians(25)])

    ref = open_loop_reference(ctrl, "alpha", pf, duration + 10, 0.5, [0.05, 0, 0, 0.5, 0.5, 0])
    return _case(ctrl, "alpha", alpha_box(), ref, 1.0, 8, 2, solver, duration, (0.05, -0.05, 0.2), kw)


def paper(solver: str = "ipopt", duration: float = 2.0, **kw) -> Case:
    """Paper-literal preset, u inputs with the paper's boxes, delta = 0.1 s, ~0.7 m/s."""
    ctrl = fish("paper_literal")

    def pf(t):
        return np.array([0.004 + 0.002 * math.sin(2 * math.pi * t / 5),
                         0.0004 * math.sin(2 * math.pi * t / 2.5)])

    ref = open_loop_reference(ctrl, "u", pf, duration + 1.0, 0.01, [0.7, 0, 0, 1.0, 1.0, 0])
    return _case(ctrl, "u", u_box(), ref, 0.1, 10, 4, solver, duration, (0.02, -0.02, 0.1), kw)
