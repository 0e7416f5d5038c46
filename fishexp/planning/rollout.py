"""PDF-shaped initial guesses: the coverage patterns of :mod:`fishexp.planning.coverage` swum
closed loop through the planner's own discrete dynamics (SPEC §4, global search).

The constant-turn guesses of :mod:`fishexp.planning.guesses` all lead to slow, short paths that
circle the peak on long horizons. Here the fish *swims the PDF* at a cruise speed it can hold:
a PD heading law scaled by the fish's own measured top turn rate turns the heading error into
the turn input (``alpha0`` or ``u2``), the thrust input is held at its cruise value, and rates
and inputs are saturated inside the barrier edges, so every guess is dynamically feasible and
inside the input and rate boxes by construction. Names: ``smc-k<K>-t<thrust %>``,
``spiral-t<%>``, ``sweep<axis>-t<%>``.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from fishexp import parallel
from fishexp.planning import coverage
from fishexp.planning.buffered import BufferedFunction
from fishexp.planning.dynamics import step_functions
from fishexp.planning.options import GuessOptions
from fishexp.planning.problem import THRUST_INDEX, TURN_INDEX, PlanProblem

#: A heading law with its cruise thrust (fraction of the box) and heading filter constant.
Law = tuple[coverage.Heading, float, float]

_CAL_CACHE: dict[tuple[object, ...], tuple[float, float]] = {}
_MAP_CACHE: dict[tuple[object, ...], BufferedFunction] = {}


class Guess(NamedTuple):
    name: str
    z: np.ndarray
    w: np.ndarray


class _Sim:
    """One-step simulation through the planner's discrete dynamics, inside the input and rate
    boxes shrunk by twice the barrier margin."""

    def __init__(self, problem: PlanProblem, jit: bool) -> None:
        steps, _ = step_functions(problem.model, problem.inputs, problem.dt, problem.substeps, jit)
        self.F = BufferedFunction(steps.F)
        self.problem, self.jit = problem, jit
        m, box = problem.barrier_margin, problem.box
        width, rw = box.hi - box.lo, box.rate_hi - box.rate_lo
        self.plo, self.phi = (box.lo + 2 * m * width).tolist(), (box.hi - 2 * m * width).tolist()
        self.rlo, self.rhi = (box.rate_lo + 2 * m * rw).tolist(), (box.rate_hi - 2 * m * rw).tolist()
        self.ti, self.fi = TURN_INDEX[problem.inputs], THRUST_INDEX[problem.inputs]

    def rates(self, z: np.ndarray, target: list[float], h: float) -> list[float]:
        """Rates that move the inputs toward ``target`` (first order, time constant ``h``), inside
        the rate and input boxes (scalar arithmetic: ``np.clip`` on 2-vectors costs more)."""
        dt, out = self.problem.dt, []
        for j in (0, 1):
            lo, hi, p = self.plo[j], self.phi[j], float(z[6 + j])
            r = min(max((min(max(target[j], lo), hi) - p) / h, self.rlo[j]), self.rhi[j])
            out.append(min(max(r, (lo - p) / dt), (hi - p) / dt))
        return out

    def thrust(self, frac: float) -> float:
        lo, hi = self.plo[self.fi], self.phi[self.fi]
        return float(lo + frac * (hi - lo))

    def turn(self, frac: float) -> float:
        """Turn input for ``frac`` in ``[-1, 1]`` of the box around its centre."""
        lo, hi = self.plo[self.ti], self.phi[self.ti]
        mid = 0.5 * (lo + hi)
        return float(mid + frac * (hi - mid if frac >= 0 else mid - lo))


def calibrate(sim: _Sim, thrust: float) -> tuple[float, float]:
    """``(omega_max, speed)``: signed yaw rate at full positive turn input (steady part of a hold)
    and the cruise speed at zero turn, both at ``thrust``, from the problem's initial state."""
    pr = sim.problem
    n = max(int(min(pr.n_intervals, 80)), 8)
    key = (pr.model, pr.inputs, pr.dt, pr.substeps, pr.box, round(thrust, 12), tuple(pr.z0), n, sim.jit)
    if key in _CAL_CACHE:
        return _CAL_CACHE[key]
    out = []
    for frac in (1.0, 0.0):
        z = pr.z0.copy()
        tgt = [0.0, 0.0]
        tgt[sim.fi], tgt[sim.ti] = thrust, sim.turn(frac)
        om, sp = [], []
        for _ in range(n):
            z = sim.F(z, np.array(sim.rates(z, tgt, pr.dt)))[0].ravel()
            om.append(z[2])
            sp.append(math.hypot(z[0], z[1]))
        out.append((float(np.mean(om[n // 2:])), float(np.mean(sp[n // 2:]))))
    omega_max = out[0][0] if abs(out[0][0]) >= 1e-9 else 1e-9
    _CAL_CACHE[key] = (omega_max, max(out[1][1], 1e-6))
    return _CAL_CACHE[key]


def cruise(problem: PlanProblem, thrust_frac: float, jit: bool) -> tuple[float, float]:
    """``(|omega_max|, speed)`` at thrust ``thrust_frac`` of the box (see :func:`calibrate`)."""
    sim = _Sim(problem, jit)
    om, speed = calibrate(sim, sim.thrust(thrust_frac))
    return abs(om), speed


def steer_many(
    problem: PlanProblem, laws: list[Law], options: GuessOptions, jit: bool
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Closed-loop roll-outs of several heading laws: at sample ``i`` with state ``z`` each fish
    steers toward ``heading(i, z)`` at its cruise thrust; all advance in lockstep through one
    mapped call of the dynamics per sample. Returns ``(z (N+1, 8), w (N, 2))`` per law."""
    sim = _Sim(problem, jit)
    n, dt, g = problem.n_intervals, problem.dt, len(laws)
    key = (problem.model, problem.inputs, float(dt), int(problem.substeps), g, jit)
    if key not in _MAP_CACHE:
        steps, _ = step_functions(problem.model, problem.inputs, dt, problem.substeps, jit)
        _MAP_CACHE[key] = BufferedFunction(steps.F.map(g))
    Fm = _MAP_CACHE[key]
    par: list[dict[str, Any]] = []
    for _, th, hf in laws:
        thrust = sim.thrust(th)
        om, speed = calibrate(sim, thrust)
        oa = abs(om)
        par.append({"thrust": thrust, "oa": oa, "sign": 1.0 if om > 0 else -1.0,
                    "h": max(dt, options.smoothing / oa), "wall": options.wall_margin * speed / oa,
                    "gain": dt / max(hf / oa, dt), "psi_f": None})
    Z = np.empty((g, n + 1, 8))
    Wr = np.empty((g, n, 2))
    Z[:, 0] = problem.z0
    W = np.empty((2, g))
    for i in range(n):
        for k, (heading, _, _) in enumerate(laws):
            z, q = Z[k, i], par[k]
            psi_d = heading(i, z)
            if q["psi_f"] is None:
                q["psi_f"] = z[5] + math.remainder(psi_d - z[5], 2 * math.pi)
            else:
                q["psi_f"] += q["gain"] * math.remainder(psi_d - q["psi_f"], 2 * math.pi)
            err = math.remainder(
                coverage.wall_heading(problem, z[3:5], q["psi_f"], q["wall"]) - z[5], 2 * math.pi)
            oa = q["oa"]
            om_cmd = min(max(options.heading_gain * oa * err, -oa), oa)
            frac = (om_cmd + options.rate_damping * (om_cmd - float(z[2]))) / oa
            tgt = [0.0, 0.0]
            tgt[sim.fi], tgt[sim.ti] = q["thrust"], sim.turn(min(max(q["sign"] * frac, -1.0), 1.0))
            W[:, k] = sim.rates(z, tgt, q["h"])
        Wr[:, i] = W.T
        Z[:, i + 1] = Fm(Z[:, i].T, W)[0].T
    return [(Z[k], Wr[k]) for k in range(g)]


def pdf_guesses(problem: PlanProblem, options: GuessOptions, jit: bool, workers: int = 1) -> list[Guess]:
    """The PDF-shaped guesses of the module docstring (each dynamically feasible, finite), their
    roll-outs split over ``workers`` processes (each law's roll-out is the same numbers in any
    group: the mapped dynamics evaluate every column alike)."""
    names: list[str] = []
    laws: list[Law] = []
    sim = _Sim(problem, jit)
    start = problem.z0[3:5].copy()
    tours = coverage.tour_paths(problem, start, options.max_peaks, options.tours) if options.tours > 0 else []
    for th in dict.fromkeys([*options.thrusts, *options.tour_thrusts]):  # ordered union
        tag = f"t{round(100 * th)}"
        om, speed = calibrate(sim, sim.thrust(th))
        radius = speed / abs(om)  # turning radius at full turn
        length = 0.9 * speed * problem.horizon
        la = options.lookahead * radius
        paths = []
        if th in options.thrusts:
            # Cut-offs at or above the problem's K are one law (physical.yaml at K = 8 ran
            # smc-k8 twice: a wasted candidate under one name).
            K = problem.basis.K
            for Kh in dict.fromkeys(K if k is None else min(int(k), K) for k in options.smc_harmonics):
                names.append(f"smc-k{Kh}-{tag}")
                laws.append((coverage.smc_heading(problem, Kh), th, options.heading_filter))
            if options.spirals:
                paths.append((f"spiral-{tag}", coverage.spiral_path(problem, length, start)))
            if options.sweeps:
                paths += [(f"sweep{ax}-{tag}", coverage.sweep_path(problem, length, start, ax, 2.5 * radius))
                          for ax in (0, 1)]
        if th in options.tour_thrusts:
            paths += [(f"{name}-{tag}", path) for name, path in tours]
        for name, path in paths:
            names.append(name)
            laws.append((coverage.pursuit_heading(coverage.resample(path, 0.05 * la), la), th, 0.0))
    k = max(1, min(workers, len(laws)))
    groups = [laws[len(laws) * j // k: len(laws) * (j + 1) // k] for j in range(k)]
    rolled = parallel.map_ordered(lambda ls: steer_many(problem, ls, options, jit), groups, k)
    out = [Guess(nm, z, w) for nm, (z, w) in zip(names, [r for g in rolled for r in g], strict=True)]
    return [g for g in out if np.all(np.isfinite(g.z)) and np.all(np.isfinite(g.w))]
