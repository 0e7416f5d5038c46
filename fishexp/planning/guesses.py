"""Initial guesses of PTO: inputs ramped to constant-turn targets inside the box.

The landscape has many local minima (NOTES): a cheap multi-start over these guesses pays for
itself.
"""

from __future__ import annotations

import numpy as np

from fishexp.input_limits import into_u_box
from fishexp.planning.dynamics import Horizon
from fishexp.planning.problem import (
    THRUST_INDEX,
    TURN_INDEX,
    PlanningError,
    PlanProblem,
    objective_parts,
)


def ramp_rates(problem: PlanProblem, target: np.ndarray) -> np.ndarray:
    """Rates that drive the inputs from ``z0`` to ``target`` as fast as the rate box allows
    (with the barrier margin), then hold them."""
    n, dt = problem.n_intervals, problem.dt
    m = problem.barrier_margin
    rw = problem.box.rate_hi - problem.box.rate_lo
    rlo = problem.box.rate_lo + 2 * m * rw
    rhi = problem.box.rate_hi - 2 * m * rw
    p = problem.z0[6:8].copy()
    w = np.zeros((n, 2))
    for i in range(n):
        if np.array_equal(p, target):  # arrived: the remaining rates are exactly zero
            break
        w[i] = np.clip((target - p) / dt, rlo, rhi)
        p = p + dt * w[i]
    return w


def candidate_rates(problem: PlanProblem) -> list[np.ndarray]:
    """Constant-turn candidates — inputs ramped to a grid of (thrust, turn) targets inside the
    box (and inside the u box when there is one) — then the zero rates, by priority for the
    multi-start: low thrust first and, per thrust, the tightest turns first (the best plans found
    spiral around the peak with the turn input bang-bang on its bounds); second, the tightest
    turn at the initial state's own thrust.

    Without that second start every start of a short plan stopped swimming near ``alpha_a``'s
    lower bound, where thrust (~ ``alpha_a^2``) has almost no gradient: a fish that starts toward
    a wall coasted into the corner (physical.yaml, T = 60 s from (0.35, 0.35) heading -2.3 rad:
    J 7.78 and 0.5 m of path; with it 1.20). Over eleven short plans (physical.yaml T = 60 s from
    six start states, paper.yaml from four, smoke.yaml) it changed two: that one, and one 12%
    worse (0.1124 against 0.1002); paper.yaml's plan is the same. Alternating the own and the
    lowest thrust over all turns did better on four of the eleven (paper.yaml J 0.01283 against
    0.01347) but made paper.yaml's plan 1.23x slower (67 iterations against 47)."""
    box, m = problem.box, problem.barrier_margin
    lo, hi = box.lo + 2 * m * (box.hi - box.lo), box.hi - 2 * m * (box.hi - box.lo)
    ti, fi = TURN_INDEX[problem.inputs], THRUST_INDEX[problem.inputs]
    cands = []
    turns = [lo[ti] + f * (hi[ti] - lo[ti]) for f in (0.0, 1.0, 0.15, 0.85, 0.3, 0.7, 0.5)]
    p0 = problem.z0[6:8]
    own = float(np.clip(p0[fi], lo[fi], hi[fi]))
    thrusts = sorted({own, *(lo[fi] + f * (hi[fi] - lo[fi]) for f in (0.0, 0.02, 0.1, 0.3))})
    own_first = 0
    for th in thrusts:
        for tu in turns:
            target = np.empty(2)
            target[ti], target[fi] = tu, th
            if problem.u_box is not None:  # targets inside the u box too
                b = problem.bounds
                if b.u_lo is not None and b.u_hi is not None:
                    pad = m * (b.u_hi - b.u_lo)
                    target = np.clip(into_u_box(target, b.u_lo + pad, b.u_hi - pad), lo, hi)
            cands.append(ramp_rates(problem, target))
            if th == own and tu == turns[0]:
                own_first = len(cands) - 1
    if own_first > 1:  # (the own thrust is the lowest: already first)
        cands.insert(1, cands.pop(own_first))
    cands.append(np.zeros((problem.n_intervals, 2)))
    return cands


def starts(
    problem: PlanProblem, initial_rates: np.ndarray | None, hz: Horizon, by_priority: bool = False,
    limit: int | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Distinct finite initial guesses ``(z, w)`` (the user's only, when given): lowest objective
    first, or in the priority order of :func:`candidate_rates` (``by_priority``, the
    multi-start; then only the first ``limit`` distinct ones are simulated)."""
    if initial_rates is not None:
        w = np.asarray(initial_rates, float).reshape(problem.n_intervals, 2)
        return [(hz.rollout(problem.z0, w), w)]
    scored: list[tuple[float, int, np.ndarray, np.ndarray]] = []
    for w in candidate_rates(problem):
        if by_priority and limit is not None and len(scored) >= limit:
            break
        if by_priority and any(np.array_equal(w, s[3]) for s in scored):
            continue  # a duplicate (e.g. a zero-turn target = the zero rates)
        z = hz.rollout(problem.z0, w)
        if not np.all(np.isfinite(z)):
            continue
        J = objective_parts(problem, z, w).objective
        if np.isfinite(J):
            scored.append((J, len(scored), z, w))
    if not by_priority:
        scored.sort(key=lambda s: (s[0], s[1]))
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for _, _, z, w in scored:  # drop duplicates (e.g. a zero-turn target = the zero rates)
        if not any(np.array_equal(w, w2) for _, w2 in out):
            out.append((z, w))
    return out


def initial_guess(
    problem: PlanProblem, initial_rates: np.ndarray | None, hz: Horizon
) -> tuple[np.ndarray, np.ndarray]:
    """The user's rates if given, else the lowest-J candidate of :func:`candidate_rates`."""
    found = starts(problem, initial_rates, hz)
    if not found:
        raise PlanningError("pto: every initial guess gives a non-finite trajectory")
    return found[0]
