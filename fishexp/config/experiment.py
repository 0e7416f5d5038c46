"""A whole experiment spec (SPEC §6): every section, the preset-dependent defaults stated
explicitly, and the rules that span sections."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from pydantic import Field, ValidationInfo, model_validator

from fishexp.config.base import Spec, at_path, divides, raise_all
from fishexp.config.explore import EstimateSpec, ExploreSpec, FieldSpec, SensorSpec, TargetSpec
from fishexp.config.physics import ConstraintsSpec, DomainSpec, GaussianSpec, ModelSpec, PdfSpec
from fishexp.config.plan import PlanSpec
from fishexp.config.track import PLANT_STEPS_PER_DELTA, TrackSpec


class ReportSpec(Spec):
    """What a run directory's report holds beyond its figures (SPEC §6 ``report.*``)."""

    animation: bool = Field(True, description="draw figures/tracking.gif and figures/explore.gif "
                            "(matplotlib animation, Pillow writer)")


class ExperimentSpec(Spec):
    name: str = Field("experiment", pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
                      description="run name, used in the result directory's name")
    seed: int = Field(0, ge=0, description="seed of every random draw (noise, multi-start)")
    model: ModelSpec = Field(default_factory=ModelSpec)
    domain: DomainSpec = Field(default_factory=DomainSpec)
    pdf: PdfSpec = Field(default_factory=GaussianSpec)
    constraints: ConstraintsSpec = Field(default_factory=ConstraintsSpec)
    plan: PlanSpec = Field(default_factory=PlanSpec)
    track: TrackSpec = Field(default_factory=TrackSpec)
    report: ReportSpec = Field(default_factory=ReportSpec)
    field: FieldSpec | None = Field(None, description="the unknown field of fishexp explore (SPEC §10)")
    sensor: SensorSpec = Field(default_factory=SensorSpec)
    estimate: EstimateSpec = Field(default_factory=EstimateSpec)
    target: TargetSpec = Field(default_factory=TargetSpec)
    explore: ExploreSpec = Field(default_factory=ExploreSpec)

    @model_validator(mode="before")
    @classmethod
    def _defaults_from_preset(cls, data: Any) -> Any:
        """Fill the preset-dependent defaults so config.yaml states them explicitly."""
        if not isinstance(data, Mapping):
            return data
        data = dict(data)
        model = data.get("model") if isinstance(data.get("model"), Mapping) else {}
        preset = model.get("preset", "corrected")
        default_inputs = "u" if preset == "paper_literal" else "alpha"
        # A section that is not a mapping is left as it is, for its validator to report.
        if data.get("plan") is not None and not isinstance(data["plan"], Mapping):
            return data
        if data.get("track") is not None and not isinstance(data["track"], Mapping):
            return data
        plan = dict(data.get("plan") or {})
        if plan.get("inputs") is None:  # the field's own default is the corrected preset's
            plan["inputs"] = default_inputs
        data["plan"] = plan
        track = dict(data.get("track") or {})
        # Copied only when valid: an invalid plan value is reported once, at plan's key.
        if track.get("inputs") is None and plan["inputs"] in ("alpha", "u"):
            track["inputs"] = plan["inputs"]
        # State the time defaults explicitly, so config.yaml says what ran. Raw values that are
        # not numbers are left for the field validators to report.
        fields = TrackSpec.model_fields

        def number(v: object) -> bool:  # (a boolean is reported at its own key, not copied)
            return isinstance(v, int | float) and not isinstance(v, bool)

        tp = track.get("horizon", fields["horizon"].default)
        delta = track.get("sample_time", fields["sample_time"].default)
        horizon = plan.get("horizon", PlanSpec.model_fields["horizon"].default)
        if track.get("control_horizon") is None and number(tp) and tp > 0:
            track["control_horizon"] = tp
        if track.get("sim_dt") is None and number(delta) and delta > 0:
            track["sim_dt"] = delta / PLANT_STEPS_PER_DELTA
        if track.get("duration") is None and number(horizon) and horizon > 0:
            track["duration"] = horizon
        data["track"] = track
        return data

    @model_validator(mode="after")
    def _cross(self, info: ValidationInfo) -> ExperimentSpec:
        found: list[ValueError] = []  # every problem at once (raise_all)
        s = self.plan.initial_state
        L1, L2 = self.domain.size
        if not (0 <= s.X <= L1):
            found.append(at_path("plan.initial_state.X", f"{s.X} is outside the domain [0, {L1}]"))
        if not (0 <= s.Y <= L2):
            found.append(at_path("plan.initial_state.Y", f"{s.Y} is outside the domain [0, {L2}]"))
        off = self.track.initial_offset  # the plant starts there: inside the tank too
        for axis, start, L in (("X", s.X, L1), ("Y", s.Y, L2)):
            at = start + getattr(off, axis)
            if 0 <= start <= L and not 0 <= at <= L:
                found.append(at_path(f"track.initial_offset.{axis}", f"the plant would start at {axis} = "
                                     f"{at:.6g} m (plan.initial_state.{axis} + this), outside the domain "
                                     f"[0, {L}]"))
        c = self.constraints
        if not c.alpha0_deg[0] <= s.alpha0_deg <= c.alpha0_deg[1]:
            found.append(at_path("plan.initial_state.alpha0_deg",
                                 f"{s.alpha0_deg} is outside constraints.alpha0_deg"))
        if not c.alpha_a_deg[0] <= s.alpha_a_deg <= c.alpha_a_deg[1]:
            found.append(at_path("plan.initial_state.alpha_a_deg",
                                 f"{s.alpha_a_deg} is outside constraints.alpha_a_deg"))
        if self.plan.inputs == "u" and self.plan.k_moment == "plant":
            found.append(at_path("plan.k_moment",
                                 "the plant's K_moment law needs alpha0: plan with inputs alpha"))
        if self.plan.inputs == "u" and c.alpha_rates_in_u:
            found.append(at_path("constraints.alpha_rates_in_u", "the planner does not bound implied "
                                 "alpha rates in the u parametrisation: plan with inputs alpha and "
                                 "u_box_in_alpha instead"))
        if self.plan.inputs == "u" or c.u_box_in_alpha:
            from fishexp.model import alpha_to_u

            u1, u2 = alpha_to_u(math.radians(s.alpha0_deg), math.radians(s.alpha_a_deg))
            if not (c.u1[0] <= u1 <= c.u1[1] and c.u2[0] <= u2 <= c.u2[1]):
                found.append(at_path("plan.initial_state.alpha_a_deg",
                                     f"the initial inputs give u = ({u1:.4g}, {u2:.4g}), outside the u box "
                                     f"u1 in {list(c.u1)}, u2 in {list(c.u2)}"))
        found += self._exploration_problems()
        if (info.context or {}).get("command") == "explore":
            found += self._explore_only_problems()
        raise_all(found)
        return self

    def _explore_only_problems(self) -> list[ValueError]:
        """What ``fishexp explore`` cannot use and the other commands can (SPEC §10: the
        exploration sections are optional for them, and a field section alone changes nothing)."""
        found = []
        if self.field is None:
            found.append(at_path("field", "fishexp explore needs a field section (the unknown field, "
                                 "SPEC §10)"))
        if self.plan.method != "pto":
            found.append(at_path("plan.method", "the exploration re-plans with pto (warm-started), "
                                 f"not {self.plan.method}"))
        if self.plan.inputs != self.track.inputs:
            found.append(at_path("track.inputs", "the exploration needs the tracker and the planner on "
                                 f"the same inputs (plan.inputs is {self.plan.inputs})"))
        return found

    def _exploration_problems(self) -> list[ValueError]:
        """The rules of SPEC §10 that span sections (only when there is a field to explore)."""
        if self.field is None:
            return []
        found = []
        L1, L2 = self.domain.size
        if self.field.kind == "peaks":  # (the peaks of another kind are not used)
            for i, peak in enumerate(self.field.peaks):
                if not (0 <= peak.centre[0] <= L1 and 0 <= peak.centre[1] <= L2):
                    found.append(at_path(f"field.peaks.{i}.centre",
                                         f"{list(peak.centre)} is outside the domain [0, {L1}] x [0, {L2}]"))
        dt, e = self.plan.dt, self.explore
        for key in ("horizon", "duration", "replan_period"):
            value = getattr(e, key)
            if not divides(dt, value):
                found.append(at_path(f"explore.{key}", f"{value} is not a multiple of plan.dt = {dt}"))
        delta = self.track.sample_time
        for key in ("duration", "replan_period"):  # a new plan takes over at a control step
            value = getattr(e, key)
            if not divides(delta, value):
                found.append(at_path(f"explore.{key}",
                                     f"{value} is not a multiple of track.sample_time = {delta}"))
        sim_dt = self.track.plant_step
        if not divides(sim_dt, self.sensor.period):
            found.append(at_path("sensor.period",
                                 f"{self.sensor.period} is not a multiple of track.sim_dt = {sim_dt}"))
        return found

    def resolved(self) -> dict[str, Any]:
        """The spec as a plain dict with every default filled in (what config.yaml holds)."""
        return self.model_dump(mode="json")

    def __repr__(self) -> str:
        # One short line, as the result objects print (pydantic's was ~2,900 characters);
        # dump_spec(spec) or spec.resolved() give everything.
        p, t = self.plan, self.track
        field = f", field={self.field.kind}" if self.field is not None else ""
        return (f"ExperimentSpec(name={self.name!r}, model={self.model.preset}, pdf={self.pdf.kind}, "
                f"domain={list(self.domain.size)}, plan={p.method}/{p.inputs} T={p.horizon:g} s "
                f"dt={p.dt:g} K={p.harmonics}, track={t.solver}/{t.inputs} {t.duration:g} s{field})")

    __str__ = __repr__
