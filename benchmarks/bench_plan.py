"""Planner benchmarks (issue goal 2): methods side by side, and cost growth in K and N.

Every solve goes through the public API: ``fishexp.config.load_spec`` ->
``fishexp.build.plan_problem`` and the method's options (``PtoOptions`` / ``DirectOptions`` with
the spec's settings, ``descent`` and ``max_iterations`` as benchmarked) ->
``fishexp.planning.solve(problem, options, callback)``.

Timing of iterations: the callback stamps ``time.perf_counter()`` on every record. PTO calls it
live, once per iteration, so the stamps are real. ``direct`` (IPOPT) hands its records over only
after the solve, so its per-iteration times are *interpolated* uniformly over the measured solve
time (IPOPT iterations of one problem cost about the same); such figures are flagged
``interpolated``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from common import EXPERIMENTS, loglog_slope, median, stats

if TYPE_CHECKING:
    from fishexp.planning import PlanSolution

METHODS: dict[str, tuple[str, str]] = {
    # benchmark name -> (fishexp method, descent metric)
    "pto_newton": ("pto", "newton"),
    # pto/newton as the default, its candidates on one core (PtoOptions.workers=1): the ratio to
    # pto_newton, side by side, is what the forked workers buy on this machine
    "pto_newton_1core": ("pto", "newton-1core"),
    # pto/newton from the single best initial guess (initial_rates given: no multi-start)
    "pto_newton_1start": ("pto", "newton1"),
    "pto_riccati": ("pto", "riccati"),
    "direct": ("direct", "newton"),
}


#: Callback gaps below this are records delivered in a burst, not iterations.
BURST_S = 5e-5


def options_for(problem: Any, method: str, descent: str, max_iterations: int | None,
                budget: int | None = None) -> Any:
    """The options of one benchmarked method (``descent="newton1"``: pto/newton without
    multi-start, the best initial guess passed as ``initial_rates``; ``"newton-1core"``: the
    default on one core); ``max_iterations`` a cap, else ``budget`` (the spec's), else the
    default budget."""
    from fishexp.config import PlanSpec
    from fishexp.planning import DirectOptions, PtoOptions
    from fishexp.planning.dynamics import horizon
    from fishexp.planning.guesses import initial_guess

    defaults = PlanSpec()  # the shipped specs keep the default tolerance
    its = int(max_iterations if max_iterations is not None else budget or defaults.max_iterations)
    tol = defaults.tolerance
    if method == "direct":
        opts = DirectOptions(max_iterations=its, tolerance=tol, jit=True)
        if max_iterations is not None:  # a cap: IPOPT's own limit (lifted's default is 10x the budget)
            opts = dataclasses.replace(opts, lifted=dataclasses.replace(opts.lifted, max_iter=its))
        return opts
    rates = None
    if descent == "newton1":
        hz, _ = horizon(problem.model, problem.inputs, problem.dt, problem.substeps,
                        problem.n_intervals, True)
        _, rates = initial_guess(problem, None, hz)
    return PtoOptions(descent="newton" if descent.startswith("newton") else descent,  # type: ignore[arg-type]
                      max_iterations=its, tolerance=tol, starts=None, jit=True,
                      initial_rates=rates, workers=1 if descent == "newton-1core" else None)


def problem_for(spec_path: Path, overrides: list[str] | None = None) -> Any:
    from fishexp.build import plan_problem
    from fishexp.config import load_spec

    return plan_problem(load_spec(spec_path, overrides or []))


def _cpu_s() -> float:
    """CPU seconds of this process and of its finished children (the planner's forked workers)."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def timed_solve(problem: Any, method: str, descent: str, max_iterations: int | None = None,
                budget: int | None = None) -> dict[str, Any]:
    """One solve with a timestamp per callback record (``max_iterations`` None: ``budget``, the
    spec's, else the default budget)."""
    from fishexp.planning import PlanningError, solve

    opts = options_for(problem, method, descent, max_iterations, budget)
    stamps: list[float] = []
    t_call, c_call = time.perf_counter(), _cpu_s()
    error = None
    r: PlanSolution | None
    try:
        r = solve(problem, opts, lambda rec: stamps.append(time.perf_counter()))
    except PlanningError as exc:  # record the failure, keep benchmarking
        r, error = exc.result, str(exc)
    wall, cpu = time.perf_counter() - t_call, _cpu_s() - c_call
    if r is None:
        return {"wall_s": wall, "cpu_s": cpu, "error": error}
    import numpy as np

    path = float(np.sum(np.hypot(*np.diff(r.z[:, 3:5], axis=0).T)))
    objs = [float(h["objective"]) for h in r.history]
    if method == "pto":
        # Time from the start of the iterations (build excluded) to each record.
        t_hist = [s - t_call - r.build_time_s for s in stamps]
        interpolated = False
    else:
        n = max(len(objs) - 1, 1)
        t_hist = [r.solve_time_s * i / n for i in range(len(objs))]
        interpolated = True
    # Multi-start PTO reports the winner's early records in one burst after the selection; those
    # gaps (microseconds) are not iterations and are left out of the per-iteration time.
    iter_times = [b - a for a, b in itertools.pairwise(t_hist) if b - a > BURST_S]
    return {
        "wall_s": wall, "cpu_s": cpu, "solve_s": r.solve_time_s, "build_s": r.build_time_s,
        "iterations": r.iterations, "objective": r.objective, "E": r.ergodic_metric,
        "control_effort": r.control_effort, "barrier": r.barrier, "converged": r.converged,
        "message": r.message, "error": error, "max_iterations": opts.max_iterations,
        "history_objective": objs, "history_t_s": t_hist, "interpolated": interpolated,
        "live_iterations": len(iter_times),
        "iteration_time_median_s": median(iter_times) if not interpolated else (
            r.solve_time_s / r.iterations if r.iterations else None),
        "ms_per_iteration": 1e3 * r.solve_time_s / r.iterations if r.iterations else None,
        "path_m": path, "initial_guess": r.info.get("initial_guess"),
        "stages": r.info.get("stages"), "search_iterations": r.info.get("search_iterations"),
        "search_s": r.info.get("search_time_s"),
    }


def time_to_within(run: dict[str, Any], best: float, rel: float = 0.01) -> float | None:
    """First time after which the objective stays within ``rel`` of ``best`` (``None``: never).

    "Stays" matters for IPOPT, whose intermediate iterates are infeasible and can score below the
    feasible optimum; PTO iterates are feasible and monotone, so there it is the first time."""
    objs, ts = run.get("history_objective") or [], run.get("history_t_s") or []
    thr = best + rel * abs(best)
    idx = None
    for i in range(len(objs) - 1, -1, -1):
        if math.isfinite(objs[i]) and objs[i] <= thr:
            idx = i
        else:
            break
    return None if idx is None else float(ts[idx])


def bench_methods(
    name: str, spec_path: Path, reps: dict[str, int], caps: dict[str, int | None],
    overrides: list[str] | None = None, log: Any = print,
) -> dict[str, Any]:
    """Each method on one problem: a warm-up solve (its build time is the reported build), then
    ``reps`` timed solves; medians over them."""
    from fishexp.config import load_spec

    problem = problem_for(spec_path, overrides)
    budget = load_spec(spec_path, overrides or []).plan.max_iterations  # (mixture.yaml: 300)
    out: dict[str, Any] = {"problem": name, "spec": str(spec_path.relative_to(EXPERIMENTS.parent)),
                           "N": problem.n_intervals, "K": problem.basis.K, "dt": problem.dt,
                           "methods": {}}
    for bench_name, (method, descent) in METHODS.items():
        n_rep = reps.get(bench_name, 0)
        if n_rep <= 0:
            continue
        cap = caps.get(bench_name)
        # Warm-up: pays the one-off builds (CasADi functions, direct's NLP) and imports. For the
        # expensive physical solves it is a 2-iteration solve of the same shape (the direct NLP
        # is cached per max_iterations, so its warm-up uses the same cap).
        t0 = time.perf_counter()
        if method == "direct" and problem.n_intervals > 200:
            warm = _direct_build_only(problem, cap)  # a capped solve would double a long run
        else:
            warm = timed_solve(problem, method, descent, 2 if problem.n_intervals > 200 else cap, budget)
        log(f"  plan {name:8s} {bench_name:11s} warm-up {time.perf_counter() - t0:6.2f} s")
        runs = []
        for i in range(n_rep):
            r = timed_solve(problem, method, descent, cap, budget)
            log(f"  plan {name:8s} {bench_name:11s} rep {i + 1}/{n_rep}  {r['wall_s']:7.2f} s  "
                f"it {r.get('iterations')}  J {r.get('objective', float('nan')):.5g}")
            runs.append(r)
        out["methods"][bench_name] = {"warmup": _strip(warm), "runs": runs, "capped_at": cap,
                                      "first_build_s": warm.get("build_s")}
    # Best objective found by any method, any run, any iterate that is a final answer.
    finals = [r["objective"] for m in out["methods"].values() for r in m["runs"]
              if r.get("objective") is not None and math.isfinite(r["objective"])]
    best = min(finals) if finals else math.nan
    out["best_objective"] = best
    for m in out["methods"].values():
        runs = m["runs"]
        m["summary"] = {
            "wall_s": median(r["wall_s"] for r in runs),
            "cpu_s": median(r.get("cpu_s") for r in runs),
            "solve_s": median(r.get("solve_s") for r in runs),
            "solve_s_stats": stats(r.get("solve_s") for r in runs),
            "build_s": m["first_build_s"],
            "iterations": median(r.get("iterations") for r in runs),
            "objective": median(r.get("objective") for r in runs),
            "E": median(r.get("E") for r in runs),
            "path_m": median(r.get("path_m") for r in runs),
            "initial_guess": runs[-1].get("initial_guess"),
            "search_iterations": runs[-1].get("search_iterations"),
            "converged": all(bool(r.get("converged")) for r in runs),
            "message": runs[-1].get("message"),
            "ms_per_iteration": median(r.get("ms_per_iteration") for r in runs),
            "iteration_time_median_s": median(r.get("iteration_time_median_s") for r in runs),
            "time_to_1pct_s": median(time_to_within(r, best) for r in runs),
            "reached_1pct": any(time_to_within(r, best) is not None for r in runs),
            "interpolated": runs[0].get("interpolated", False),
            "reps": len(runs),
            "capped_at": m["capped_at"],
        }
        for r in runs:  # keep the JSON small: histories of the first run only
            if r is not runs[0]:
                r.pop("history_objective", None)
                r.pop("history_t_s", None)
    return out


def _direct_build_only(problem: Any, cap: int | None) -> dict[str, Any]:
    from fishexp.planning import lifted

    t0 = time.perf_counter()
    lifted.build(problem, options_for(problem, "direct", "", cap))  # builds (and caches) the NLP
    return {"build_s": time.perf_counter() - t0, "build_only": True}


def _strip(r: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in r.items() if not k.startswith("history")}


def bench_growth(
    spec_path: Path, harmonics: list[int], samples: list[int], max_iterations: int, log: Any = print,
) -> dict[str, Any]:
    """pto/newton per-iteration time on the paper problem over K x N (N = samples, dt fixed).

    Single start (see :func:`single_start`), so that every callback is one live iteration."""
    from fishexp.config import load_spec

    dt = load_spec(spec_path).plan.dt
    grid: list[dict[str, Any]] = []
    # Warm-up on the smallest shape.
    timed_solve(problem_for(spec_path, [f"plan.harmonics={harmonics[0]}",
                                        f"plan.horizon={samples[0] * dt!r}"]), "pto", "newton1", 2)
    for K in harmonics:
        for N in samples:
            pr = problem_for(spec_path, [f"plan.harmonics={K}", f"plan.horizon={round(N * dt, 10)!r}"])
            r = timed_solve(pr, "pto", "newton1", max_iterations)
            cell = {"K": K, "N": N, "iterations": r.get("iterations"), "solve_s": r.get("solve_s"),
                    "iteration_s": r.get("iteration_time_median_s"), "build_s": r.get("build_s"),
                    "objective": r.get("objective"), "error": r.get("error")}
            log(f"  growth K={K:3d} N={N:4d}  {1e3 * (cell['iteration_s'] or math.nan):8.2f} ms/it  "
                f"({cell['iterations']} it)")
            grid.append(cell)
    slopes_n = {str(K): loglog_slope([c["N"] for c in grid if c["K"] == K],
                                     [c["iteration_s"] for c in grid if c["K"] == K]) for K in harmonics}
    slopes_k = {str(N): loglog_slope([c["K"] for c in grid if c["N"] == N],
                                     [c["iteration_s"] for c in grid if c["N"] == N]) for N in samples}
    return {"dt": dt, "max_iterations": max_iterations, "harmonics": harmonics, "samples": samples,
            "grid": grid, "slope_vs_N": slopes_n, "slope_vs_K": slopes_k,
            "slope_vs_N_median": median(v for v in slopes_n.values() if v is not None),
            "slope_vs_K_median": median(v for v in slopes_k.values() if v is not None)}


def bench_growth_physical(samples: list[int], max_iterations: int, log: Any = print) -> dict[str, Any]:
    """pto/newton ms per live iteration on the physical problem (K = 20, dt = 0.5) against N
    (horizon varied), single start (no search, no multi-start): the goal's growth figure."""
    spec = EXPERIMENTS / "physical.yaml"
    timed_solve(problem_for(spec, [f"plan.horizon={samples[0] * 0.5!r}"]), "pto", "newton1", 2)
    rows = []
    for N in samples:
        pr = problem_for(spec, [f"plan.horizon={round(N * 0.5, 10)!r}"])
        r = timed_solve(pr, "pto", "newton1", max_iterations)
        its = r.get("iterations") or 0
        rows.append({"N": N, "iteration_s": r.get("iteration_time_median_s"),
                     "cpu_s_per_iteration": r["cpu_s"] / its if its else None,
                     "iterations": its, "objective": r.get("objective"), "error": r.get("error")})
        log(f"  growth physical N={N:5d}  {1e3 * (rows[-1]['iteration_s'] or math.nan):8.2f} ms/it")
    return {"samples": samples, "rows": rows, "max_iterations": max_iterations,
            "slope_vs_N": loglog_slope([r["N"] for r in rows], [r["iteration_s"] for r in rows])}


def full_plan_rss(spec: str, overrides: list[str], log: Any = print) -> dict[str, Any]:
    """One default ``fishexp plan`` in a subprocess under ``/usr/bin/time -v``: wall, peak RSS and
    the run's metrics (solve time, J, path, initial guess)."""
    import json
    import os
    import re
    import subprocess
    import sys
    import tempfile

    exe = Path(sys.executable).parent / "fishexp"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = [str(exe), "plan", str(EXPERIMENTS / spec), "--out", str(out), "-q"]
        for o in overrides:
            cmd += ["--set", o]
        timer = ["/usr/bin/time", "-v"] if Path("/usr/bin/time").exists() else []
        t0 = time.perf_counter()
        p = subprocess.run(timer + cmd, capture_output=True, text=True, env=dict(os.environ))
        wall = time.perf_counter() - t0
        rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)
        cpu = [float(v) for v in re.findall(r"(?:User|System) time \(seconds\): ([0-9.]+)", p.stderr)]
        m = {}
        if (out / "metrics.json").exists():
            m = json.loads((out / "metrics.json").read_text()).get("plan", {})
    res = {"spec": spec, "overrides": overrides, "wall_s": wall, "returncode": p.returncode,
           "peak_rss_mb": int(rss.group(1)) / 1024 if rss else None, "cpu_s": sum(cpu) if cpu else None,
           **{k: m.get(k) for k in ("solve_time_s", "objective", "ergodic_metric", "iterations",
                                     "path_length_m", "initial_guess", "search_iterations")}}
    log(f"  full plan {spec} {' '.join(overrides)}: solve {res['solve_time_s']} s (process CPU "
        f"{res['cpu_s']} s), peak RSS {res['peak_rss_mb']} MB, J {res['objective']}")
    return res


def reference_order(G: list[Any]) -> list[Any]:
    """The reference's starts, round-robin over the guess families (coverage law, spiral,
    lawnmowers, peak tours, constant turns) and, within a family, over the cruise thrusts, so
    that a short list spans them all."""
    families: dict[str, dict[str, list[Any]]] = {}
    for g in G:
        fam = "constant" if g.name.startswith("constant") else g.name.split("-")[0].rstrip("01")
        thrust = g.name.rsplit("-", 1)[-1] if fam != "constant" else ""
        families.setdefault(fam, {}).setdefault(thrust, []).append(g)
    queues = []
    for by_thrust in families.values():
        q, lists = [], list(by_thrust.values())
        for k in range(max(len(lst) for lst in lists)):
            q += [lst[k] for lst in lists if k < len(lst)]
        queues.append(q)
    order = []
    for k in range(max(len(q) for q in queues)):
        order += [q[k] for q in queues if k < len(q)]
    return order


def bench_reference(name: str, spec_path: Path, starts: int, wall_cap_s: float, log: Any = print,
                    polish: bool = True) -> dict[str, Any]:
    """The direct (lifted IPOPT) multi-start reference: IPOPT from ``starts`` PDF-shaped and
    constant-turn initial guesses (:mod:`fishexp.planning.rollout`, ``search``), each capped at
    ``wall_cap_s``; with ``polish``, also IPOPT from the default planner's plan (for "the best
    any method finds")."""
    from fishexp.config import load_spec
    from fishexp.planning import lifted, search, solve
    from fishexp.planning.dynamics import horizon
    from fishexp.planning.options import GuessOptions
    from fishexp.planning.rollout import pdf_guesses

    problem = problem_for(spec_path)
    hz, _ = horizon(problem.model, problem.inputs, problem.dt, problem.substeps, problem.n_intervals, True)
    G = pdf_guesses(problem, GuessOptions(), True) + search.constant_turn_guesses(problem, hz, 2)
    order = reference_order(G)
    base = options_for(problem, "direct", "", None)
    opts = dataclasses.replace(base, lifted=dataclasses.replace(base.lifted, max_wall_s=wall_cap_s))
    t0 = time.perf_counter()
    lifted.build(problem, opts)
    build_s = time.perf_counter() - t0
    starts_list = [(g.name, g.z, g.w) for g in order[:starts]]
    best, records = lifted.multi_start(problem, opts, starts_list, log=lambda m: log(f"  {name}" + m))
    out: dict[str, Any] = {"problem": name, "starts": len(starts_list), "build_s": build_s,
                           "records": records, "best_objective": best.objective, "best_guess": None}
    for rec in records:
        if rec.get("objective") == best.objective:
            out["best_guess"] = rec["guess"]
    if polish:
        pto = solve(problem, options_for(problem, "pto", "newton", None,
                                         load_spec(spec_path).plan.max_iterations))
        c0 = time.process_time()
        r = lifted.solve_lifted(problem, opts, initial=(pto.z, pto.w))
        out["polish"] = {"from": "pto_newton", "pto_objective": pto.objective, "objective": r.objective,
                         "solve_s": r.solve_time_s, "cpu_s": time.process_time() - c0,
                         "iterations": r.iterations, "message": r.message,
                         "max_gap": r.info.get("max_gap")}
        log(f"  {name} IPOPT from the default plan (J {pto.objective:.6g}): J {r.objective:.6g} "
            f"({r.solve_time_s:.1f} s)")
        if r.info.get("max_gap", 1.0) < 1e-6:
            out["best_any_objective"] = min(best.objective, r.objective)
    out.setdefault("best_any_objective", best.objective)
    return out
