"""The finalists' coarse polish (``SearchOptions.polish_coarsen``): all ``K`` harmonics on a
grid with the rates held over ``m`` samples, before the polish on the problem's grid.

Why: on mixture.yaml the polish on the problem's grid (N = 1200) stops on the tolerance while
J still falls by ~0.1% an iteration, and a few hundred more iterations cost ~20 s. The same
descent with rates held over four samples (N = 300) costs a quarter of that per iteration and
ends where the fine one would: a coarse plan is exactly a fine plan with piecewise-constant
rates (but for the trapezoid rule of ``c_k``: its J moved by 0.03% on the fine grid), so the
fine polish that follows needs few iterations.

The coarse descent is the caller's (``new_context``, ``new_run``: :mod:`fishexp.planning.pto`'s
``_Context`` and ``_Run``), as in :mod:`fishexp.planning.search`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from fishexp import parallel
from fishexp.planning import halving, search
from fishexp.planning.options import PtoOptions
from fishexp.planning.problem import PlanProblem, objective_parts


def polish_factor(problem: PlanProblem, requested: int, min_samples: int) -> int:
    """The coarsening of the coarse polish: ``requested`` halved until it divides ``N`` and
    leaves at least ``min_samples`` intervals (1: no coarse polish)."""
    m, n = max(int(requested), 1), problem.n_intervals
    while m > 1 and (n % m or n // m < min_samples):
        m //= 2
    return m


def _survivors(options: search.SearchOptions, finalists: int) -> int:
    """How many of ``finalists`` go on to the fine polish: the last halving round's survivors
    (all of them without rounds)."""
    return options.polish_halving[-1][1] if options.polish_halving else finalists


def coarse_polished(
    ctx: search.Context,
    finalists: list[search.Finalist],
    new_context: Callable[[PlanProblem, PtoOptions], search.Context],
    new_run: Callable[[Any, Any, Any], search.Run],
    on_event: search.SearchCallback | None = None,
) -> tuple[list[search.Finalist], list[dict[str, Any]], float]:
    """``finalists`` after their coarse polish (on several cores when there are), the survivors
    of its halving rounds (``SearchOptions.polish_halving``) best first, each with one more
    entry in its lineage (``coarse_polish: true``; its iterations count against
    ``max_iterations``, leaving ``polish_fine_iterations`` to the fine polish); one record per
    finalist (``guess``, ``objective_coarse`` where its coarse descent ended or was cut,
    ``coarse_iterations``, ``rank_coarse``); and the compile time it took. When the option is
    off, the budget leaves a finalist no room or the horizon is too short: the first
    ``finalists``, as many as the rounds keep, and no records. A coarse descent that fails
    hands on its last good iterate; one whose plan is worse on the problem's grid than the
    finalist was hands on the finalist (``kept: false``; ``objective_full`` is then the
    finalist's).

    ``on_event`` hears ``event: "coarse_polish"`` (``finalists``' names, ``harmonics``,
    ``coarsen``) before and ``"coarse_polish_done"`` (the same, the survivors' names as
    ``survivors`` and their ``objectives`` on the problem's grid, ``time_s``) after."""
    problem, options = ctx.problem, ctx.options
    sopts = search.search_options(options)
    keep = _survivors(sopts, len(finalists))
    m = polish_factor(problem, sopts.polish_coarsen, sopts.min_samples)
    budgets = [options.max_iterations - f.iterations - sopts.polish_fine_iterations for f in finalists]
    if m == 1 or min(budgets) < 1:  # (all or none: one who cannot descend cannot be ranked)
        return finalists[:keep], [], 0.0
    sp = search.stage_problem(problem, problem.basis.K, m)
    copts = dataclasses.replace(options, structured=sopts.structured,
                                tolerance=options.tolerance * sopts.polish_tolerance,
                                extrapolate_every=sopts.polish_extrapolate_every)
    t0 = time.perf_counter()
    cctx = new_context(sp, copts)
    names = [f.name for f in finalists]
    event = {"finalists": names, "harmonics": sp.basis.K, "coarsen": m}
    if on_event is not None:
        on_event({"event": "coarse_polish", **event})
    runs = [new_run(cctx, *search.regrid(cctx, f.z, f.w, 1.0 / m)) for f in finalists]
    # Successive halving: which finalist ends lowest is seen early on the coarse grid (over 13
    # mixture.yaml draws the best of four finalists was first or second after 10 iterations in
    # 12), and the rest need not crawl to the end.

    def advance(i: int, iterations: int | None) -> dict[str, Any]:
        run = runs[i]
        more = options.max_iterations if iterations is None else iterations
        end = min(budgets[i], len(run.history) - 1 + more)
        while run.done is None and len(run.history) <= end:
            run.iterate()
        return run.state()

    rounds = [*sopts.polish_halving, (None, len(finalists))]
    alive = halving.halved(runs, rounds, advance, parallel.workers(options.workers))
    ranked = sorted(range(len(runs)), key=lambda i: (alive.index(i) if i in alive else len(runs),
                                                     *halving.rank_key(runs[i], i)))
    records = [{"guess": finalists[i].name, "objective_coarse": float(runs[i].objective),
                "coarse_iterations": len(runs[i].history) - 1, "rank_coarse": rank}
               for rank, i in enumerate(ranked)]
    done = [_handed_on(problem, ctx, finalists[i], runs[i], sp, m, len(finalists)) for i in alive]
    if on_event is not None:
        on_event({"event": "coarse_polish_done", **event, "time_s": time.perf_counter() - t0,
                  "survivors": [f.name for f in done],
                  "objectives": [float(f.stages[-1]["objective_full"]) for f in done]})
    return done, records, cctx.compile_time_s


def _handed_on(problem: PlanProblem, ctx: search.Context, f: search.Finalist, run: search.Run,
               sp: PlanProblem, m: int, candidates: int) -> search.Finalist:
    """Finalist ``f`` after its coarse descent ``run``: its plan back on the problem's grid when
    that is no worse than ``f`` was, else ``f``; either with the coarse polish's lineage entry."""
    zf, wf = search.regrid(ctx, run.z, run.w, m)
    Jf = float(objective_parts(problem, zf, wf).objective)
    J0 = float(objective_parts(problem, f.z, f.w).objective)
    # Never a worse start for the fine polish than the finalist itself (the rates averaged
    # onto the coarse grid lose some J that a short or failed descent may not win back).
    kept = bool(np.isfinite(Jf) and (Jf <= J0 or not np.isfinite(J0)))
    stage = {"harmonics": sp.basis.K, "coarsen": m, "dt": sp.dt,
             "iterations": len(run.history) - 1, "objective": float(run.objective),
             "objective_full": Jf if kept else J0, "candidates": candidates,
             "thrust_floor": 0.0, "error": None if run.error is None else str(run.error),
             "coarse_polish": True, "kept": kept}
    return search.Finalist(f.name, zf, wf, [*f.stages, stage]) if kept else \
        search.Finalist(f.name, f.z, f.w, [*f.stages, stage])
