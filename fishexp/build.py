"""From a validated spec to the objects the computations take (pure: no I/O)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from fishexp.config import ExperimentSpec, GridSpec
from fishexp.model import FishModel, TableI, alpha_to_u


def fish_model(spec: ExperimentSpec) -> FishModel:
    """The simplified model of the spec (planner and controller)."""
    m = spec.model
    return FishModel(
        params=TableI(**m.params.model_dump()),
        preset=m.preset,
        tail_frequency=m.tail_frequency,
        k_force=m.k_force,
        k_moment_offset=m.k_moment.offset,
        k_moment_slope_per_deg=m.k_moment.slope_per_deg,
        k_moment_simplified=m.k_moment.simplified,
        simplified=True,
        eps_v=m.eps_v,
        eps_w=m.eps_w,
    )


def plant_model(spec: ExperimentSpec) -> FishModel:
    """The non-simplified plant, with the track's model mismatch applied."""
    base = fish_model(spec).plant()
    mm = spec.track.mismatch
    return replace(
        base,
        params=base.params.scaled(mm.params),
        k_force=base.k_force * mm.k_force,
        k_moment_offset=base.k_moment_offset * mm.k_moment,
        k_moment_slope_per_deg=base.k_moment_slope_per_deg * mm.k_moment,
    )


def initial_inputs(spec: ExperimentSpec, inputs: str) -> np.ndarray:
    s = spec.plan.initial_state
    a0, aa = math.radians(s.alpha0_deg), math.radians(s.alpha_a_deg)
    if inputs == "alpha":
        return np.array([a0, aa])
    return np.array(alpha_to_u(a0, aa))


def initial_augmented_state(spec: ExperimentSpec) -> np.ndarray:
    """``z0 = [vx, vy, omega, X, Y, psi, p1, p2]`` of the planner."""
    s = spec.plan.initial_state
    return np.concatenate([[s.vx, s.vy, s.omega, s.X, s.Y, s.psi], initial_inputs(spec, spec.plan.inputs)])


def pdf(spec: ExperimentSpec):
    """The target PDF object of ``fishexp.ergodic``."""
    from fishexp import ergodic

    p = spec.pdf
    if p.kind == "gaussian":
        return ergodic.GaussianPDF(tuple(p.mean), tuple(map(tuple, p.cov)))
    if p.kind == "mixture":
        return ergodic.MixturePDF(tuple((c.weight, tuple(c.mean), tuple(map(tuple, c.cov)))
                                        for c in p.components))
    if p.kind == "uniform":
        return ergodic.UniformPDF()
    if isinstance(p, GridSpec):
        return ergodic.GridPDF(p.values())
    raise ValueError(f"unknown pdf kind {p.kind!r}")
