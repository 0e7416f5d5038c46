"""Checks of what the pipeline is given or made, as one-line messages (no I/O): a written plan
against the spec that tracks it, and a plan the planner returned anyway."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from fishexp import build
from fishexp.config import ExperimentSpec

#: The sections whose differing keys a refusal lists (what may change the plan).
_PLAN_SECTIONS = ("model", "domain", "pdf", "constraints", "plan")


def plan_differences(theirs: ExperimentSpec, spec: ExperimentSpec) -> str | None:
    """``None`` when a plan made for ``theirs`` is the one ``spec`` would make
    (:func:`fishexp.build.plans_alike`); else the first differing keys, ``key (a there, b here)``."""
    from fishexp.config.overrides import flatten_dotted

    if build.plans_alike(theirs, spec):
        return None
    ra, rb = theirs.resolved(), spec.resolved()
    a = flatten_dotted({k: ra[k] for k in _PLAN_SECTIONS})
    b = flatten_dotted({k: rb[k] for k in _PLAN_SECTIONS})
    differ = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)] or ["(the planning problem)"]
    shown = ", ".join(f"{k} ({a.get(k)!r} there, {b.get(k)!r} here)" if k in a or k in b else k
                      for k in differ[:3])
    return shown + (f" and {len(differ) - 3} more" if len(differ) > 3 else "")


#: A plan one of whose intervals its RK4 steps integrate worse than this (m) is warned about: the
#: check of SPEC §7 re-integrates plan.csv row by row with an accurate ODE solver, within 0.5 mm.
#: (From the first sample the fish's open-loop instability grows any per-interval error:
#: ``integration_drift_m`` is recorded, not judged.)
INTEGRATION_WARNING_M = 5e-4


def plan_problems(spec: ExperimentSpec, metrics: dict[str, Any]) -> list[str]:
    """What is wrong with a plan that the planner returned anyway: outside its boxes or the
    domain (pto keeps those by a barrier), or integrated too coarsely for its model."""
    out = []
    L = max(spec.domain.size)
    if metrics.get("max_domain_violation", 0.0) > 1e-6 * L:
        out.append(f"the plan leaves the domain by {metrics['max_domain_violation']:.3g} m (the planner's "
                   "barrier could not keep it in from this start: see plan.csv)")
    for key, what in (("max_input_violation", "input box"), ("max_rate_violation", "rate box"),
                      ("max_u_box_violation", "u box (eq. 45)")):
        if metrics.get(key, 0.0) > 1e-6:
            out.append(f"the plan leaves its {what} by {metrics[key]:.3g} ({key})")
    err = metrics.get("integration_error_m", 0.0)
    if not err <= INTEGRATION_WARNING_M:  # (inf and NaN too)
        out.append(f"the plan's RK4 steps are coarse for this model (plan.substeps = {spec.plan.substeps} "
                   f"per dt = {spec.plan.dt:g} s): one interval integrated finely ends up to "
                   f"{err * 1e3:.3g} mm away (integration_error_m); raise plan.substeps")
    return out


def plan_outside_tracker_box(spec: ExperimentSpec, plan: Mapping[str, np.ndarray]) -> str:
    """Where a ``u`` tracker's eq. 45 box excludes the plan's inputs (``""``: nowhere); an alpha
    plan ignores that box unless ``u_box_in_alpha`` (an alpha tracker's box is the plan's own)."""
    if spec.track.inputs != "u":
        return ""
    c, parts = spec.constraints, []
    for name, (lo, hi) in (("u1", c.u1), ("u2", c.u2)):
        v = np.asarray(plan[name], dtype=float)
        tol = 1e-6 * max(hi - lo, 1e-12)
        if v.min() < lo - tol or v.max() > hi + tol:
            parts.append(f"{name} in [{v.min():.4g}, {v.max():.4g}] against [{lo:g}, {hi:g}]")
    return "; ".join(parts)
