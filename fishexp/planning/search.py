"""Global search before polish on long horizons (SPEC §4, last paragraph).

Long plans have many local minima (a slow, short path circling the peak is one). Before PTO
polishes at the problem's ``K``, this module

1. makes candidate initial guesses: the PDF-shaped ones of :mod:`fishexp.planning.rollout`
   (coverage laws, spiral, lawnmowers, and on a density with several peaks the tours of its
   peaks) plus the best few constant-turn guesses of :mod:`fishexp.planning.guesses`;
2. runs a coarse-to-fine continuation with successive halving: stage ``s`` optimises every
   surviving candidate for a few PTO iterations on the same problem with only harmonics
   ``0..K_s`` (the same ``phi_k``, ``Lambda_k`` truncated: a smoother landscape, a Hessian of
   rank ``(K_s+1)^2``) and, where the wavelength and the fish's turning allow, rates held over
   several samples (:func:`coarsen_factor`), then keeps the best ``survivors`` by the *full*
   objective; the guesses of ``SearchOptions.floored`` (the peak tours) also run with the
   thrust input held above a floor in all but the last stage (``SearchOptions.thrust_floor``:
   no coasting by a peak that the polish cannot end), a guess and its twin in one place;
3. hands the last stage's survivors, the finalists (on the problem's grid), to the caller's
   polish at ``K`` (:mod:`fishexp.planning.coarse` first: a coarse descent with successive
   halving), which keeps the best polished plan.

What it did is a :class:`SearchReport`: the finalists, the winning guess's name and one entry per stage
(harmonics, coarsening, iterations, objective at those harmonics, full objective, candidates,
the thrust floor applied as a fraction of the thrust input's box),
written to ``metrics.json`` as ``plan.initial_guess``, ``plan.stages``, ...

The PTO descent itself is passed in (``new_context``, ``new_run``: :mod:`fishexp.planning.pto`'s
``_Context`` and ``_Run``), so this module does not import the loop that calls it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from fishexp import parallel
from fishexp.planning import guesses, rollout
from fishexp.planning.dynamics import Horizon, lqr_gains
from fishexp.planning.options import PtoOptions, SearchOptions
from fishexp.planning.problem import THRUST_INDEX, PlanningError, PlanProblem, objective_parts

#: Receives the search's progress records (``SearchReport``'s events; see :func:`global_search`).
SearchCallback = Callable[[dict[str, Any]], None]


class Context(Protocol):
    """What the search reads of a PTO context (``pto._Context``)."""

    @property
    def problem(self) -> PlanProblem: ...
    @property
    def options(self) -> PtoOptions: ...
    @property
    def hz(self) -> Horizon: ...
    @property
    def n(self) -> int: ...
    @property
    def Qp(self) -> np.ndarray: ...
    @property
    def Rp(self) -> np.ndarray: ...
    @property
    def limits(self) -> np.ndarray: ...
    @property
    def compile_time_s(self) -> float: ...


class Run(Protocol):
    """What the search needs of a PTO descent (``pto._Run``)."""

    @property
    def z(self) -> np.ndarray: ...
    @property
    def w(self) -> np.ndarray: ...
    @property
    def history(self) -> list[dict[str, float]]: ...
    @property
    def done(self) -> str | None: ...
    @property
    def error(self) -> Exception | None: ...
    @property
    def objective(self) -> float: ...

    def iterate(self) -> None: ...
    def state(self) -> dict[str, Any]: ...


@dataclass
class Finalist:
    """A survivor of the last stage: its plan on the problem's grid and its lineage."""

    name: str
    z: np.ndarray
    w: np.ndarray
    stages: list[dict[str, Any]]

    @property
    def iterations(self) -> int:
        """PTO iterations it spent in the stages (they count against the budget)."""
        return sum(int(st["iterations"]) for st in self.stages)


@dataclass
class SearchReport:
    """What the search did: its finalists (best first), every candidate's record, and which
    finalist the polish chose (``winner``)."""

    finalists: list[Finalist]
    candidates: list[dict[str, Any]]
    time_s: float
    compile_time_s: float
    winner: int = 0

    @property
    def initial_guess(self) -> str:
        """The winning finalist's guess."""
        return self.finalists[self.winner].name

    @property
    def stages(self) -> list[dict[str, Any]]:
        """The winning finalist's lineage, one entry per stage."""
        return self.finalists[self.winner].stages

    @property
    def iterations(self) -> int:
        """PTO iterations the winner spent in the stages (they count against the budget)."""
        return self.finalists[self.winner].iterations

    def polished(self, name: str, objective: float, iterations: int, error: str | None) -> None:
        """Record a finalist's polish in its candidate record: its objective (at the last good
        iterate when it failed), iterations and error (``None``: none; a failed finalist is
        not chosen while another succeeded)."""
        for c in self.candidates:
            if c["guess"] == name:
                c.update(objective_polished=float(objective), polish_iterations=int(iterations),
                         polish_error=error)

    def coarse_ranked(self, records: list[dict[str, Any]]) -> None:
        """Record the coarse polish's ranking of the finalists (:func:`fishexp.planning.coarse.
        coarse_polished`'s records: ``objective_coarse``, ``coarse_iterations``, ``rank_coarse``)."""
        for r in records:
            for c in self.candidates:
                if c["guess"] == r["guess"]:
                    c.update({k: v for k, v in r.items() if k != "guess"})

    def metrics(self) -> dict[str, Any]:
        return {"initial_guess": self.initial_guess, "stages": self.stages,
                "search_iterations": self.iterations, "search_candidates": self.candidates,
                "search_finalists": [f.name for f in self.finalists], "search_time_s": self.time_s}


def search_options(options: PtoOptions) -> SearchOptions:
    """The search of a descent metric: ``riccati`` (scaled) with its own, longer stages and
    coarse polish."""
    if options.descent == "riccati":
        return dataclasses.replace(options.search, stages=options.riccati.search_stages,
                                   polish_coarsen=options.riccati.search_polish_coarsen)
    return options.search


def use_search(problem: PlanProblem, options: PtoOptions) -> bool:
    """Whether PTO searches before it polishes: no user guess, a long horizon, ``newton`` or the
    scaled ``riccati`` metric, and an iteration budget with room for one iteration a stage and
    one of polish (each takes at least one: ``plan.max_iterations=1`` ran four)."""
    scaled = options.descent == "riccati" and options.riccati.metric == "scaled"
    return (options.initial_rates is None and problem.n_intervals >= options.search.min_n
            and (options.descent == "newton" or scaled)
            and options.max_iterations > len(search_options(options).stages))


def stage_problem(
    problem: PlanProblem, harmonics: int, coarsen: int = 1, thrust_floor: float = 0.0
) -> PlanProblem:
    """``problem`` with only harmonics ``0..harmonics`` (``phi`` truncated; same ``Lambda_k``), its
    rates held over ``coarsen`` samples (``dt`` and ``substeps`` scaled: a coarse plan is exactly
    a fine plan with piecewise-constant rates, but for the trapezoid rule of ``c_k``) and the
    thrust input's lower bound raised to ``thrust_floor`` of its box, never above the initial
    thrust (``SearchOptions.thrust_floor``)."""
    from fishexp.ergodic import ErgodicBasis

    K = min(int(harmonics), problem.basis.K)
    changes: dict[str, Any] = {}
    if K != problem.basis.K:
        changes.update(basis=ErgodicBasis(problem.basis.size, K),
                       phi=problem.phi[: K + 1, : K + 1].copy())
    if coarsen > 1:
        changes.update(dt=problem.dt * coarsen, substeps=problem.substeps * coarsen)
    floor = applied_floor(problem, thrust_floor)
    if floor > 0:
        box, thrust = problem.box, THRUST_INDEX[problem.inputs]
        lower = list(box.lower)
        lower[thrust] = box.lower[thrust] + floor * (box.upper[thrust] - box.lower[thrust])
        changes.update(box=dataclasses.replace(box, lower=(lower[0], lower[1])))
    return dataclasses.replace(problem, **changes) if changes else problem


def applied_floor(problem: PlanProblem, thrust_floor: float) -> float:
    """The thrust floor a stage can apply, as a fraction of the thrust input's box: at most
    ``thrust_floor`` and never above the initial thrust (the start must stay inside the box)."""
    if thrust_floor <= 0:
        return 0.0
    box, thrust = problem.box, THRUST_INDEX[problem.inputs]
    lo, hi = box.lower[thrust], box.upper[thrust]
    return float(min(thrust_floor, max((float(problem.z0[6 + thrust]) - lo) / (hi - lo), 0.0)))


def coarsen_factor(
    problem: PlanProblem, harmonics: int, speed: float, options: SearchOptions, turn_rate: float = 0.0
) -> int:
    """The time coarsening ``m`` of a stage at ``harmonics`` (see :class:`SearchOptions`);
    ``speed`` and ``turn_rate`` (rad/s, full turn) at the cruise thrust."""
    n = problem.n_intervals
    wavelength = 2.0 * min(problem.domain) / max(min(harmonics, problem.basis.K), 1)
    dt_max = wavelength / options.samples_per_wavelength / max(speed, 1e-9)
    if turn_rate > 0:
        dt_max = min(dt_max, options.max_turn_per_sample / turn_rate)
    m = 1
    while (2 * m <= options.max_coarsen and n % (2 * m) == 0 and n // (2 * m) >= options.min_samples
           and problem.dt * 2 * m <= dt_max):
        m *= 2
    return m


def regrid(ctx: Context, z: np.ndarray, w: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """A plan on another sample grid of the same horizon, mapped onto ``ctx``'s dynamics by the
    PTO projection (LQR feedback along the resampled curve): ``ratio`` = old ``dt`` / new ``dt``
    (> 1: refine, coarse rates repeated and the fine states re-simulated interval by interval;
    < 1: coarsen, states subsampled and rates averaged). Saturated whatever the descent metric:
    the regridded plan keeps inputs and rates in their boxes."""
    if ratio == 1:
        return z, w
    n_new = ctx.n
    if ratio > 1:
        r = round(ratio)
        w_new = np.repeat(w, r, axis=0)
        alpha = np.empty((n_new + 1, 8))
        alpha[::r] = z
        x = z[:-1]
        for j in range(1, r):  # each coarse interval re-simulated on the fine grid
            x = np.asarray(ctx.hz.F.map(x.shape[0])(x.T, w.T)).T
            alpha[j::r] = x
    else:
        r = round(1 / ratio)
        alpha = z[::r].copy()
        w_new = w.reshape(n_new, r, 2).mean(axis=1)
    A, B = ctx.hz.linearize(alpha, w_new)
    K = lqr_gains(A, B, ctx.Qp, ctx.Rp, ctx.options.jit)
    return ctx.hz.project(ctx.problem.z0, alpha, w_new, K, ctx.limits)


def constant_turn_guesses(problem: PlanProblem, hz: Horizon, count: int) -> list[rollout.Guess]:
    """The ``count`` lowest-J constant-turn guesses (``constant-turn-<index>``)."""
    scored = []
    for j, w in enumerate(guesses.candidate_rates(problem)):
        z = hz.rollout(problem.z0, w)
        if not np.all(np.isfinite(z)):
            continue
        J = objective_parts(problem, z, w).objective
        if np.isfinite(J):
            scored.append((J, j, z, w))
    scored.sort(key=lambda s: (s[0], s[1]))
    return [rollout.Guess(f"constant-turn-{j}", z, w) for _, j, z, w in scored[:count]]


@dataclass(frozen=True)
class _Stage:
    """One continuation stage: what each candidate's descent in it needs."""

    problem: PlanProblem  # the full problem (the ranking objective)
    sp: PlanProblem  # the stage's truncated, coarsened problem
    ctx: Context
    ctx_full: Context
    new_run: Callable[[Any, np.ndarray, np.ndarray], Run]
    m: int
    iters: int
    candidates: int
    floor: float  # the thrust floor of ``sp`` (SearchOptions.thrust_floor; 0: none)

    def advance(self, p: dict[str, Any]) -> dict[str, Any]:
        """Candidate ``p`` regridded onto the stage, ``iters`` PTO iterations, and its plan on
        the problem's grid with the full objective; its lineage entry under ``"stage"``."""
        m, sp = self.m, self.sp
        z, w = regrid(self.ctx, p["z"], p["w"], p["m"] / m)
        run = self.new_run(self.ctx, z, w)
        for _ in range(self.iters):
            run.iterate()
            if run.done is not None:
                break
        zf, wf = (run.z, run.w) if m == 1 else regrid(self.ctx_full, run.z, run.w, m)
        Jf = objective_parts(self.problem, zf, wf).objective
        return {"z": run.z, "w": run.w, "m": m, "J": Jf, "Js": float(run.objective),
                "zf": zf, "wf": wf, "stage": {
                    "harmonics": sp.basis.K, "coarsen": m, "dt": sp.dt,
                    "iterations": len(run.history) - 1, "objective": float(run.objective),
                    "objective_full": float(Jf), "candidates": self.candidates,
                    "thrust_floor": self.floor,
                    "error": None if run.error is None else str(run.error)}}


def global_search(
    problem: PlanProblem,
    options: PtoOptions,
    new_context: Callable[[PlanProblem, PtoOptions], Context],
    new_run: Callable[[Any, np.ndarray, np.ndarray], Run],
    on_event: SearchCallback | None = None,
) -> SearchReport:
    """The continuation / successive-halving search above: the last stage's survivors (best
    first) on the problem's grid, not yet polished at ``K``, and what the search did.

    ``on_event`` receives a record as each stage starts (``event: "stage"``: ``stage``,
    ``stages``, ``harmonics``, ``coarsen``, ``iterations`` each, ``candidates``) and ends
    (``event: "stage_done"``: the same and ``best_guess``, ``best_objective``, its full objective,
    ``time_s`` since the search began): a long search is not silent."""
    sopts = search_options(options)
    t0 = time.perf_counter()
    ctx_full = new_context(problem, options)
    compile_s = ctx_full.compile_time_s
    workers = parallel.workers(options.workers)
    cands = rollout.pdf_guesses(problem, sopts.guesses, options.jit, workers)
    cands += constant_turn_guesses(problem, ctx_full.hz, sopts.constant_turns)
    turn_rate, speed = rollout.cruise(problem, max(sopts.guesses.thrusts), options.jit)
    floor = applied_floor(problem, sopts.thrust_floor)
    pool: list[dict[str, Any]] = []
    for g in cands:
        J = objective_parts(problem, g.z, g.w).objective
        if not np.isfinite(J):
            continue
        floors = [0.0]
        if floor > 0 and g.name.startswith(sopts.floored):  # (a floor it cannot raise: no twin)
            floors.append(floor)
        for f in floors:
            name = g.name if f == 0 else f"{g.name}+floor{round(100 * f)}"
            pool.append({"name": name, "guess": g.name, "z": g.z, "w": g.w, "m": 1, "J0": J,
                         "lineage": [], "floor": f})
    if not pool:
        raise PlanningError("pto: global search: no finite initial guess")
    records: dict[str, dict[str, Any]] = {
        p["name"]: {"guess": p["name"], "objective_initial": p["J0"]} for p in pool}
    # The stages' iterations count against max_iterations: scaled down when the budget is
    # small (at most budget_share of it, each stage keeps at least one iteration).
    total = sum(it for _, it, _ in sopts.stages)
    shrink = min(1.0, sopts.budget_share * options.max_iterations / max(total, 1))
    budget = [max(1, int(it * shrink)) for _, it, _ in sopts.stages]
    # The polish keeps at least one: the stages get at most max_iterations - 1 together, whatever
    # budget_share or the stages' shape (use_search leaves room for one a stage).
    while sum(budget) > options.max_iterations - 1 and max(budget) > 1:
        budget[budget.index(max(budget))] -= 1
    stage_options = dataclasses.replace(options, structured=sopts.structured)
    for index, (Ks, _, keep) in enumerate(sopts.stages):
        iters = budget[index]
        m = coarsen_factor(problem, Ks, speed, sopts, turn_rate)
        last = index == len(sopts.stages) - 1  # (the thrust floor is off in the last stage)
        applied = {f: 0.0 if last else f for f in {p["floor"] for p in pool}}
        made: dict[float, _Stage] = {}
        for f in sorted(set(applied.values())):
            sp = stage_problem(problem, Ks, m, f)
            ctx = new_context(sp, stage_options)
            compile_s += ctx.compile_time_s
            made[f] = _Stage(problem, sp, ctx, ctx_full, new_run, m, iters, len(pool), f)
        by_floor = {f: made[a] for f, a in applied.items()}

        event = {"stage": index + 1, "stages": len(sopts.stages), "harmonics": min(Ks, problem.basis.K),
                 "coarsen": m, "iterations": iters, "candidates": len(pool)}
        if on_event is not None:
            on_event({"event": "stage", **event})

        def advance(p: dict[str, Any], by_floor: dict[float, _Stage] = by_floor) -> dict[str, Any]:
            return by_floor[p["floor"]].advance(p)

        # Independent descents: on several cores when there are (parallel.py; same numbers).
        for p, done in zip(pool, parallel.map_ordered(advance, pool, workers), strict=True):
            p["lineage"].append(done.pop("stage"))
            p.update(done)
        key = "J" if sopts.rank_by == "full" else "Js"
        pool.sort(key=lambda p: p[key] if np.isfinite(p[key]) else np.inf)
        for rank, p in enumerate(pool):
            # Keyed by stage, not by harmonics: stages capped at a small K share one.
            records[p["name"]][f"objective_stage{index + 1}"] = float(p["J"])
            records[p["name"]][f"rank_stage{index + 1}"] = rank
        if on_event is not None:
            on_event({"event": "stage_done", **event, "best_guess": pool[0]["name"],
                      "best_objective": float(pool[0]["J"]), "time_s": time.perf_counter() - t0})
        # The floored twins are a track of their own, with as many survivors as the rest, up to
        # the last stage: sharing places, they crowded other guesses out (a two-peak mixture lost
        # its best tour: J 8% worse; sharing one place per guess, the same).
        keep = max(int(keep), 1)
        if last:
            pool = pool[:keep]
        else:
            pool = [p for p in pool if p["floor"] == 0][:keep] + [p for p in pool if p["floor"] > 0][:keep]
    finalists = [Finalist(p["name"], p["zf"], p["wf"], p["lineage"]) for p in pool]
    return SearchReport(finalists, list(records.values()), time.perf_counter() - t0, compile_s)
