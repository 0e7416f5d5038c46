"""From a validated spec to the objects the computations take (pure: no I/O)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fishexp.config import ExperimentSpec, GaussianSpec, GridSpec, MixtureSpec
from fishexp.constraints import InputBox, UBox
from fishexp.model import FishModel, TableI, alpha_to_u

if TYPE_CHECKING:  # heavy modules are imported lazily
    from fishexp.ergodic import ErgodicBasis
    from fishexp.exploration import ExplorationOptions
    from fishexp.pdfs import TargetPDF
    from fishexp.planning import DirectOptions, PlanProblem, PtoOptions
    from fishexp.tracking import ControlProblem, NmpcOptions, Reference, Scenario
    from fishexp.tracking.estimation import EkfOptions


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


def pdf(spec: ExperimentSpec) -> TargetPDF:
    """The target PDF object (:mod:`fishexp.pdfs`)."""
    from fishexp import pdfs

    p = spec.pdf
    if isinstance(p, GaussianSpec):
        return pdfs.GaussianPDF(p.mean, p.cov)
    if isinstance(p, MixtureSpec):
        return pdfs.MixturePDF(tuple((c.weight, c.mean, c.cov) for c in p.components))
    if p.kind == "uniform":
        return pdfs.UniformPDF()
    if isinstance(p, GridSpec):
        return pdfs.GridPDF(p.values())
    raise ValueError(f"unknown pdf kind {p.kind!r}")


def ergodic_target(spec: ExperimentSpec) -> tuple[ErgodicBasis, np.ndarray]:
    """The cosine basis of the spec's domain and the target PDF's coefficients."""
    from fishexp.ergodic import ErgodicBasis

    basis = ErgodicBasis(spec.domain.size, spec.plan.harmonics)
    return basis, pdf(spec).coefficients(basis)


def _shrunk(box: InputBox, margin: float | tuple[float, float]) -> InputBox:
    """The box with ``margin`` (one, or one per input) of its width removed on each side (rates
    unchanged)."""
    if np.all(np.asarray(margin) == 0):
        return box
    lo, hi = box.lo, box.hi
    pad = np.asarray(margin, dtype=float) * (hi - lo)
    return replace(box, lower=tuple(lo + pad), upper=tuple(hi - pad))


def _shrunk_rates(box: InputBox, margin: float) -> InputBox:
    """The box with ``margin`` of its rate box's width removed on each side."""
    if margin == 0:
        return box
    lo, hi = box.rate_lo, box.rate_hi
    pad = margin * (hi - lo)
    return replace(box, rate_lower=tuple(lo + pad), rate_upper=tuple(hi - pad))


def u_box(spec: ExperimentSpec, inputs: str, margin: float | tuple[float, float] = 0.0) -> UBox | None:
    """The u box of eq. 45 as an extra constraint of the alpha parametrisation
    (``constraints.u_box_in_alpha``), shrunk by ``margin`` like the input box; ``None`` when it
    does not apply."""
    if inputs != "alpha" or not spec.constraints.u_box_in_alpha:
        return None
    box = _shrunk(spec.constraints.box("u"), margin)
    return UBox(box.lower, box.upper)


def planner_model(spec: ExperimentSpec) -> FishModel:
    """The planner's model: the simplified one, or with ``plan.k_moment: plant`` the plant's
    ``K_moment`` law (eq. 17; no mismatch: that is the plant's secret)."""
    model = fish_model(spec)
    return model.plant() if spec.plan.k_moment == "plant" else model


def plan_problem(spec: ExperimentSpec) -> PlanProblem:
    """The planner's problem (SPEC §4) for the spec."""
    from fishexp.planning import PlanProblem

    basis, phi = ergodic_target(spec)
    p = spec.plan
    return PlanProblem(
        model=planner_model(spec),
        inputs=p.inputs,
        box=_shrunk_rates(_shrunk(spec.constraints.box(p.inputs), p.input_margin), p.rate_margin),
        basis=basis,
        phi=phi,
        z0=initial_augmented_state(spec),
        horizon=p.horizon,
        dt=p.dt,
        substeps=p.substeps,
        ergodic_weight=p.ergodic_weight,
        control_weight=p.R,
        barrier_weight=p.barrier_weight,
        domain_barrier=p.domain_barrier,
        u_box=u_box(spec, p.inputs, p.input_margin if p.u_box_margin is None else p.u_box_margin),
    )


def plan_options(spec: ExperimentSpec) -> PtoOptions | DirectOptions:
    """The options of the spec's planning method."""
    from fishexp.planning import DirectOptions, PtoOptions

    p = spec.plan
    if p.method == "direct":
        return DirectOptions(max_iterations=p.max_iterations, tolerance=p.tolerance, jit=p.jit,
                             starts=p.starts, workers=p.workers)
    return PtoOptions(descent=p.descent, max_iterations=p.max_iterations, tolerance=p.tolerance,
                      starts=p.starts, jit=p.jit, workers=p.workers)


def plans_alike(a: ExperimentSpec, b: ExperimentSpec) -> bool:
    """Whether the two specs pose the same planning problem to the same planner settings (so
    they give the same plan): the problem's every field, and the plan options but the
    execution settings (``plan.workers``, ``plan.jit``). Keys the planner never reads (the
    tracker's boxes, say) may differ."""
    pa, pb = a.plan, b.plan
    settings = ("method", "descent", "max_iterations", "tolerance", "starts")
    if any(getattr(pa, k) != getattr(pb, k) for k in settings):
        return False
    qa, qb = plan_problem(a), plan_problem(b)
    return all(_same(getattr(qa, f.name), getattr(qb, f.name)) for f in dataclasses.fields(qa))


def _same(x: Any, y: Any) -> bool:
    from fishexp.ergodic import ErgodicBasis

    if isinstance(x, ErgodicBasis) and isinstance(y, ErgodicBasis):
        return x.K == y.K and x.size == y.size
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return type(x) is type(y) and all(_same(getattr(x, f.name), getattr(y, f.name))
                                          for f in dataclasses.fields(x))
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return bool(np.shape(x) == np.shape(y) and np.array_equal(x, y))
    return bool(x == y)


def control_problem(spec: ExperimentSpec) -> ControlProblem:
    """The NMPC's control problem (SPEC §5): the simplified model as the controller's."""
    from fishexp.tracking import ControlProblem
    from fishexp.tracking.parametric import ParametricModel
    from fishexp.tracking.stability import stable_substeps

    t = spec.track
    model = fish_model(spec)
    box = spec.constraints.box(t.inputs)
    # ``substeps: null``: the fewest RK4 sub-steps stable at the box's top speed (at least 2).
    substeps = t.substeps if t.substeps is not None else max(
        2, stable_substeps(model, box, t.sample_time))
    return ControlProblem(
        controller=model,
        inputs=t.inputs,
        box=box,
        sample_time=t.sample_time,
        horizon_steps=round(t.horizon / t.sample_time),
        control_horizon_steps=round((t.control_horizon or t.horizon) / t.sample_time),
        substeps=substeps,
        Q=np.asarray(t.Q, dtype=float),
        R=np.asarray(t.R, dtype=float),
        parametric=ParametricModel(t.ekf.smoothing_deg) if t.estimator != "none" else None,
        u_box=u_box(spec, t.inputs),
        alpha_box=spec.constraints.box("alpha") if (
            t.inputs == "u" and spec.constraints.alpha_rates_in_u) else None,
    )


def estimator_options(spec: ExperimentSpec, problem: ControlProblem) -> EkfOptions | None:
    """The offset-free NMPC's filter (``track.estimator``, ``track.ekf``) for ``problem``;
    ``None`` for the paper's controller. The yaw bias's spec stds are in units of the largest tail
    yaw acceleration the problem's input box allows; here they become rad/s^2."""
    from fishexp.tracking.estimation import EkfOptions
    from fishexp.tracking.parametric import state_of, theta_names, yaw_acceleration_scale

    t = spec.track
    if t.estimator == "none":
        return None
    e = t.ekf
    names = theta_names(e.states)
    yaw = yaw_acceleration_scale(problem.controller, problem.box, problem.u_box)

    def per_state(stds: Any) -> tuple[float, ...]:
        return tuple(getattr(stds, state_of(n)) * (yaw if n == "yaw_bias" else 1.0) for n in names)

    def six(v: float | tuple[float, ...]) -> tuple[float, float, float, float, float, float]:
        a = np.broadcast_to(np.asarray(v, dtype=float), (6,))
        return (float(a[0]), float(a[1]), float(a[2]), float(a[3]), float(a[4]), float(a[5]))

    return EkfOptions(states=names, initial_std=per_state(e.initial_std),
                      random_walk_std=per_state(e.random_walk_std), process_std=six(e.process_std),
                      measurement_std=six(e.measurement_std), filtered_state=e.filtered_state)


def nmpc_options(spec: ExperimentSpec, cache_dir: Path | None = None) -> NmpcOptions:
    """How the spec's NMPC is solved."""
    from fishexp.tracking import NmpcOptions

    t = spec.track
    return NmpcOptions(solver=t.solver, jit=t.jit, tol=t.tol, rti_iterations=t.rti_iterations,
                       rti_regularization=t.rti_regularization, cache_dir=cache_dir)


def scenario(spec: ExperimentSpec) -> Scenario:
    """The closed-loop scenario (SPEC §5): the mismatched plant and the disturbances."""
    from fishexp.tracking import Scenario

    t = spec.track
    if t.sim_dt is None or t.duration is None:  # filled in by the spec's validation
        raise ValueError("track.sim_dt and track.duration must be resolved")
    return Scenario(
        plant=plant_model(spec),
        sim_dt=t.sim_dt,
        duration=t.duration,
        initial_offset=(t.initial_offset.X, t.initial_offset.Y, t.initial_offset.psi),
        current=(t.current[0], t.current[1]),
        noise_std=tuple(float(v) for v in t.noise.std),  # type: ignore[arg-type]
        max_consecutive_failures=t.max_consecutive_failures,
    )


def reference_from_plan(spec: ExperimentSpec, plan: Mapping[str, np.ndarray]) -> Reference:
    """The tracker's reference from the columns of a ``plan.csv``.

    With ``track.reference_end: swim`` (SPEC §5) it continues past the plan's end through the
    planner's model (:func:`fishexp.tracking.reference.continue_plan`) for as long as the run and
    its last prediction horizon need; ``hold`` holds the last pose.
    """
    from fishexp.tracking import Reference
    from fishexp.tracking.reference import continue_plan

    tr = spec.track
    p0 = (plan["alpha0"][0], plan["alpha_a"][0]) if tr.inputs == "alpha" else (plan["u1"][0], plan["u2"][0])
    cols: Mapping[str, np.ndarray] = plan
    if tr.reference_end == "swim":
        t = np.asarray(plan["t"], dtype=float)
        t_end = float(t[-1])
        dt = float(t[-1] - t[-2]) if t.size > 1 else spec.plan.dt
        extra = max(0.0, (tr.duration or t_end) - t_end) + tr.horizon + 2 * tr.sample_time
        cols = continue_plan(plan, planner_model(spec), dt, spec.plan.substeps, extra)
    return Reference(t=cols["t"], X=cols["X"], Y=cols["Y"], psi=cols["psi"], p0=p0,
                     vx0=float(plan["vx"][0]), vy0=float(plan["vy"][0]), omega0=float(plan["omega"][0]))


def explore_options(spec: ExperimentSpec) -> ExplorationOptions:
    """The exploration's options (SPEC §10) from the spec's ``field``, ``sensor``, ``estimate``,
    ``target`` and ``explore`` sections; ValueError without a ``field``."""
    from fishexp.config.grids import load_field_grid
    from fishexp.exploration import ExplorationOptions, ExploreOptions
    from fishexp.exploration.field import FieldOptions, Peak, RandomPeaks, SensorOptions
    from fishexp.exploration.gp import EstimateOptions
    from fishexp.exploration.target import TargetOptions

    f = spec.field
    if f is None:
        raise ValueError("field: fishexp explore needs a field section (the unknown field, SPEC §10)")
    r = f.random
    values = load_field_grid(Path(f.file)) if f.kind == "grid" and f.file is not None else None
    field = FieldOptions(
        kind=f.kind, background=f.background,
        peaks=tuple(Peak(p.amplitude, (p.centre[0], p.centre[1]), p.scale) for p in f.peaks),
        random=RandomPeaks(r.n_peaks, (r.amplitude[0], r.amplitude[1]), (r.scale[0], r.scale[1])),
        values=values,
    )
    est, tg, e = spec.estimate, spec.target, spec.explore
    return ExplorationOptions(
        field=field,
        sensor=SensorOptions(spec.sensor.noise, spec.sensor.period),
        estimate=EstimateOptions(est.kernel, est.length_scale, est.signal_std, est.noise_std, est.fit,
                                 (est.grid[0], est.grid[1]), est.thin, est.max_readings),
        target=TargetOptions(tg.kind, tg.beta, tg.floor, tg.variance_share, tg.samples, tg.smooth),
        explore=ExploreOptions(e.strategy, e.duration, e.replan_period, e.horizon, e.memory,
                               e.localize_radius, e.row_spacing, e.replan_iterations,
                               e.static_polish_iterations),
        size=(spec.domain.size[0], spec.domain.size[1]),
        seed=spec.seed,
    )
