"""fishexp benchmarks: the single entry point (``make bench`` runs it).

    .venv/bin/python benchmarks/run.py [--quick] [--out PATH] [--only plan,growth,nmpc,dompc,pipeline]
    .venv/bin/python benchmarks/run.py --only reference     # direct multi-start, not in the default run
    .venv/bin/python benchmarks/run.py --only explore       # issue 12's sweeps (~30 min), not by default

Prints rich tables and writes one JSON file (default ``results/bench-<YYYYmmdd-HHMMSS>.json``).
See ``benchmarks/README.md`` for what every figure means.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import EXPERIMENTS, ROOT, fmt, machine, ms, pin_threads

pin_threads()  # before numpy / casadi are imported

SECTIONS = ("plan", "growth", "nmpc", "dompc", "pipeline", "sweep", "reference", "explore")
#: Run by default (``reference``, the direct multi-start of issue 11, takes ~20-60 min, and
#: ``explore``, issue 12's strategy comparison (bench_explore.py --run), ~25 min: ask for them).
DEFAULT_SECTIONS = ("plan", "growth", "nmpc", "dompc", "pipeline", "sweep")
PROBLEMS = ("paper", "physical", "mixture")

#: Repetition counts. Full: ~8-10 min on the 2-core machine; quick: ~3 min.
PROFILES: dict[str, dict[str, Any]] = {
    "full": {
        "plan_reps": {"paper": {"pto_newton": 5, "pto_newton_1start": 5, "pto_riccati": 5, "direct": 3,
                                "pto_newton_1core": 5},
                      "physical": {"pto_newton": 3, "pto_newton_1start": 1, "pto_riccati": 1,
                                   "direct": 1, "pto_newton_1core": 3},
                      "mixture": {"pto_newton": 3, "pto_riccati": 0, "direct": 0, "pto_newton_1core": 1}},
        # riccati: issue 10 item 4's budget of 500 iterations; direct (lifted) on its own
        # iteration limit (physical: ~100 s; mixture: with --direct-mixture).
        "plan_caps": {"paper": {"pto_riccati": 500}, "physical": {"pto_riccati": 500},
                      "mixture": {}},
        "direct_build_samples": [50, 100, 200, 400, 600, 1200],
        "growth_K": [5, 10, 20, 40], "growth_N": [25, 50, 100, 200], "growth_iters": 10,
        "growth_physical_N": [50, 100, 200, 400, 600, 1200, 2400], "growth_physical_iters": 6,
        "full_plans": [["physical.yaml", []], ["physical.yaml", ["plan.horizon=1200"]],
                       ["mixture.yaml", []]],
        "reference_starts": 8, "reference_wall_s": 600.0, "reference_polish": True,
        "reference_problems": ["physical", "mixture"],
        "nmpc_duration": 120.0, "nmpc_warmup": 10.0, "nmpc_reps": 3,
        "pipeline_reps": 3,
        "sweep_cases": 4,
    },
    "quick": {
        "plan_reps": {"paper": {"pto_newton": 2, "pto_newton_1start": 2, "pto_riccati": 2, "direct": 1},
                      "physical": {"pto_newton": 1, "pto_newton_1start": 1, "pto_riccati": 1,
                                   "direct": 0},
                      "mixture": {"pto_newton": 1}},
        "plan_caps": {"paper": {}, "physical": {"pto_newton": 3, "pto_newton_1start": 3, "pto_riccati": 20,
                                                "direct": 10}, "mixture": {}},
        "direct_build_samples": [],
        "growth_K": [5, 20], "growth_N": [25, 50, 100], "growth_iters": 5,
        "growth_physical_N": [50, 100], "growth_physical_iters": 2,
        "full_plans": [],
        "reference_starts": 8, "reference_wall_s": 300.0, "reference_polish": True,
        "reference_problems": ["physical"],
        "nmpc_duration": 30.0, "nmpc_warmup": 5.0, "nmpc_reps": 1,
        "pipeline_reps": 1,
        "sweep_cases": 2,
    },
}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- sections
def run_plan(prof: dict[str, Any]) -> dict[str, Any]:
    import bench_plan

    out: dict[str, Any] = {}
    for name in PROBLEMS:
        reps = prof["plan_reps"].get(name, {})
        if not reps:
            continue
        out[name] = bench_plan.bench_methods(name, EXPERIMENTS / f"{name}.yaml", reps,
                                             prof["plan_caps"].get(name, {}), log=log)
        if name != "paper" and reps.get("direct", 0) == 0:
            out[name]["methods"]["direct"] = {"skipped": (
                f"direct (lifted IPOPT) on {name} not run in this profile (~100 s at N = 600); "
                "--set plan_reps=... or the reference section")}
    if prof["direct_build_samples"]:
        out["direct_build"] = direct_build_scaling(prof["direct_build_samples"])
    return out


def direct_build_scaling(samples: list[int]) -> dict[str, Any]:
    """Build time of the direct (lifted) NLP on the physical problem against N (dt fixed)."""
    import bench_plan
    from common import loglog_slope

    from fishexp.planning import lifted

    rows = []
    for n in samples:
        pr = bench_plan.problem_for(EXPERIMENTS / "physical.yaml", [f"plan.horizon={n * 0.5!r}"])
        lifted._CACHE.clear()  # private: force the build
        t0 = time.perf_counter()
        lifted.build(pr, bench_plan.options_for(pr, "direct", "", 3))
        rows.append({"N": n, "build_s": time.perf_counter() - t0})
        log(f"  direct NLP build, physical N={n}: {rows[-1]['build_s']:.2f} s")
    slope = loglog_slope([r["N"] for r in rows], [r["build_s"] for r in rows])
    # Extrapolate from the last two points (the smallest is dominated by fixed costs).
    a, b = rows[-2], rows[-1]
    local = math.log(b["build_s"] / a["build_s"]) / math.log(b["N"] / a["N"]) if len(rows) > 1 else None
    est = b["build_s"] * (600 / b["N"]) ** local if local else None
    return {"rows": rows, "slope": slope, "local_slope": local, "estimated_build_s_N600": est}


def run_growth(prof: dict[str, Any]) -> dict[str, Any]:
    import bench_plan

    g = bench_plan.bench_growth(EXPERIMENTS / "paper.yaml", prof["growth_K"], prof["growth_N"],
                                prof["growth_iters"], log=log)
    if prof.get("growth_physical_N"):
        g["physical"] = bench_plan.bench_growth_physical(prof["growth_physical_N"],
                                                         prof["growth_physical_iters"], log=log)
    g["full_plans"] = [bench_plan.full_plan_rss(spec, ov, log=log) for spec, ov in prof.get("full_plans", [])]
    return g


def run_reference(prof: dict[str, Any]) -> dict[str, Any]:
    """Issue 11's reference: direct (lifted IPOPT) multi-start on physical and mixture, and IPOPT
    from the default planner's plan."""
    import bench_plan

    out = {}
    for name in prof["reference_problems"]:
        out[name] = bench_plan.bench_reference(name, EXPERIMENTS / f"{name}.yaml", prof["reference_starts"],
                                               prof["reference_wall_s"], log=log,
                                               polish=prof["reference_polish"])
    return out


def run_nmpc(prof: dict[str, Any], cache_dir: Path | None, configs: list[str] | None) -> dict[str, Any]:
    import bench_nmpc

    sel = tuple(c for c in bench_nmpc.CONFIGS if configs is None or c[0] in configs)
    return bench_nmpc.bench_fishexp(prof["nmpc_duration"], prof["nmpc_warmup"], prof["nmpc_reps"],
                                    cache_dir, sel, log=log)


def run_dompc(prof: dict[str, Any]) -> dict[str, Any]:
    import bench_nmpc

    return bench_nmpc.bench_dompc(prof["nmpc_duration"], prof["nmpc_warmup"], prof["nmpc_reps"], log=log)


def run_pipeline(prof: dict[str, Any]) -> dict[str, Any]:
    import bench_pipeline

    return bench_pipeline.bench_pipeline(prof["pipeline_reps"], log=log)


# ----------------------------------------------------------------------------- keys and goals
def run_sweep_bench(prof: dict[str, Any]) -> dict[str, Any]:
    import bench_sweep

    return bench_sweep.bench_sweep(prof["sweep_cases"], log=log)


def flat_keys(res: dict[str, Any]) -> dict[str, Any]:
    """The stable keys of the issue (``nmpc.<solver>_median_s``, ``plan.<problem>.<method>_s``...)."""
    k: dict[str, Any] = {}
    plan = res.get("plan", {})
    for prob in PROBLEMS:
        for meth, m in plan.get(prob, {}).get("methods", {}).items():
            s = m.get("summary")
            if not s:
                continue
            for suffix, key in (("_s", "solve_s"), ("_objective", "objective"), ("_E", "ergodic"),
                                ("_path_m", "path_m"),
                                ("_iterations", "iterations"), ("_ms_per_iteration", "ms_per_iteration"),
                                ("_time_to_1pct_s", "time_to_1pct_s"), ("_build_s", "build_s")):
                val = s.get("E") if key == "ergodic" else s.get(key)
                k[f"plan.{prob}.{meth}{suffix}"] = val
                if prob == "paper":
                    k[f"plan.{meth}{suffix}"] = val
    g = res.get("growth")
    if g:
        k["plan.growth.slope_vs_N"] = g["slope_vs_N_median"]
        k["plan.growth.slope_vs_K"] = g["slope_vs_K_median"]
        if g.get("physical"):
            k["plan.growth.physical_slope_vs_N"] = g["physical"]["slope_vs_N"]
        for fp in g.get("full_plans", []):
            ov = "_".join(fp["overrides"]).replace("plan.horizon=", "T")
            tag = fp["spec"].removesuffix(".yaml") + ("_" + ov if ov else "")
            k[f"plan.full.{tag}.solve_s"] = fp.get("solve_time_s")
            k[f"plan.full.{tag}.peak_rss_mb"] = fp.get("peak_rss_mb")
            k[f"plan.full.{tag}.objective"] = fp.get("objective")
    for name, ref in res.get("reference", {}).items():
        k[f"plan.reference.{name}.direct_multistart_best_objective"] = ref.get("best_objective")
        k[f"plan.reference.{name}.starts"] = ref.get("starts")
        k[f"plan.reference.{name}.best_any_objective"] = ref.get("best_any_objective")
        k[f"plan.reference.{name}.polish_objective"] = (ref.get("polish") or {}).get("objective")
    nm = res.get("nmpc", {})
    best = None
    for name, e in nm.items():
        if not isinstance(e, dict) or "median_s" not in e:
            continue
        for fld in ("median_s", "p95_s", "max_s", "rmse", "failures", "iterations_median",
                    "first_build_s", "compile_s", "cached_build_s"):
            if fld in e:
                k[f"nmpc.{name}_{fld}"] = e[fld]
        if e.get("median_s") is not None and (best is None or e["median_s"] < nm[best]["median_s"]):
            best = name
    d = res.get("dompc", {})
    if "median_s" in d:
        for fld in ("median_s", "p95_s", "max_s", "rmse", "failures", "iterations_median", "first_build_s"):
            k[f"nmpc.dompc_{fld}"] = d[fld]
        k["nmpc.dompc_version"] = d.get("version")
    dr = d.get("rmse")
    ok = [n for n, e in nm.items() if isinstance(e, dict) and e.get("median_s") is not None
          and dr is not None and e["rmse"] <= 1.02 * dr]
    if ok:
        b2 = min(ok, key=lambda n: nm[n]["median_s"])
        k["nmpc.fastest_no_worse_rmse"] = b2
        k["nmpc.fastest_no_worse_rmse_median_s"] = nm[b2]["median_s"]
        k["nmpc.fastest_no_worse_rmse_rmse"] = nm[b2]["rmse"]
    if best is not None:
        k["nmpc.fastest"] = best
        k["nmpc.fastest_median_s"] = nm[best]["median_s"]
        k["nmpc.fastest_rmse"] = nm[best]["rmse"]
    p = res.get("pipeline")
    if p:
        for name, v in p["split"].items():
            k[f"pipeline.{name}"] = v
        k["pipeline.import_fishexp_cli_s"] = p["startup"]["import_fishexp_cli"]["median_s"]
        k["pipeline.fishexp_help_s"] = p["startup"]["fishexp_help"]["median_s"]
        k["pipeline.real_time_factor"] = p["real_time_factor"]
        k["pipeline.real_time_factor_incl_build"] = p["real_time_factor_incl_build"]
    for name, v in res.get("sweep", {}).items():
        k[f"sweep.{name}"] = v
    return k


def goals(k: dict[str, Any]) -> list[dict[str, Any]]:
    out = []

    def add(name: str, measured: Any, target: str, met: bool | None, note: str = "") -> None:
        out.append({"goal": name, "measured": measured, "target": target, "met": met, "note": note})

    fast, dm = k.get("nmpc.fastest_median_s"), k.get("nmpc.dompc_median_s")
    if fast is not None and dm is not None:
        ratio = dm / fast
        rm_ok = k["nmpc.fastest_rmse"] <= 1.02 * k["nmpc.dompc_rmse"]
        add("fastest fishexp NMPC vs do-mpc median", f"{ratio:.1f}x ({k['nmpc.fastest']}), RMSE "
            f"{100 * k['nmpc.fastest_rmse']:.2f} vs {100 * k['nmpc.dompc_rmse']:.2f} cm",
            ">= 20x, RMSE no worse (<= +2%)", ratio >= 20 and rm_ok,
            "" if rm_ok else "speed met but RMSE worse" if ratio >= 20 else "")
    b2 = k.get("nmpc.fastest_no_worse_rmse")
    if dm is not None and fast is not None:
        if b2 is None:
            add("fastest fishexp NMPC with RMSE no worse than do-mpc", "none is", ">= 20x", False)
        else:
            r2 = dm / k["nmpc.fastest_no_worse_rmse_median_s"]
            add("fastest fishexp NMPC with RMSE no worse than do-mpc",
                f"{r2:.1f}x ({b2}), RMSE {100 * k['nmpc.fastest_no_worse_rmse_rmse']:.2f} cm", ">= 20x",
                r2 >= 20, f"{20 / r2:.1f}x short" if r2 < 20 else "")
    rti = [v for v in (k.get("nmpc.rti_median_s"), k.get("nmpc.rti_jit_median_s")) if v is not None]
    if rti:
        add("rti median step", f"{1e3 * min(rti):.3f} ms", "<= 1 ms", min(rti) <= 1e-3,
            f"{min(rti) / 1e-3:.2f}x the target" if min(rti) > 1e-3 else "")
    pn = k.get("plan.paper.pto_newton_s")
    if pn is not None:
        add("paper plan, pto/newton", f"{pn:.3f} s", "< 0.5 s", pn < 0.5,
            f"{pn / 0.5:.2f}x the target" if pn >= 0.5 else "")
    sl = k.get("plan.growth.slope_vs_N")
    if sl is not None:
        add("cost growth in N (time/iteration, log-log slope)", f"{sl:.2f}", "~1 (<= 1.3)", sl <= 1.3)
    sp = k.get("plan.growth.physical_slope_vs_N")
    if sp is not None:
        add("newton ms/iteration vs N, physical K = 20, N = 50..2400 (slope)", f"{sp:.2f}", "<= 1.15",
            sp <= 1.15)
    for prob, t_max in (("physical", 5.0), ("mixture", 15.0)):
        j, t = k.get(f"plan.{prob}.pto_newton_objective"), k.get(f"plan.{prob}.pto_newton_s")
        if j is None or t is None:
            continue
        # Issue 11: physical against the direct multi-start's best, mixture against the best any
        # method found (here: the multi-start, IPOPT from the default plan, direct in the plan section).
        ref = k.get(f"plan.reference.{prob}.direct_multistart_best_objective")
        cands = (j, ref) if prob == "physical" else (
            j, ref, k.get(f"plan.reference.{prob}.best_any_objective"),
            k.get(f"plan.{prob}.direct_objective"))
        best = min(v for v in cands if v is not None)
        path = k.get(f"plan.{prob}.pto_newton_path_m")
        met: bool | None = t <= t_max and j <= 1.1 * best and (prob != "physical" or (path or 0) >= 12)
        if met and ref is None:
            met = None  # the J part needs the reference: not judged in this run
        any_best = k.get(f"plan.reference.{prob}.best_any_objective")
        note = "no direct multi-start in this run: J not judged" if ref is None else (
            f"best any method: {any_best:.4g} ({j / any_best:.3f}x)" if any_best is not None else "")
        add(f"{prob} plan, default pto/newton", f"{t:.2f} s, J {j:.4g} ({j / best:.3f}x best), path "
            f"{fmt(path, 3)} m", f"<= {t_max:g} s, J <= 1.1x best " + (
                "direct multi-start, path >= 12 m" if prob == "physical" else "of any method"), met, note)
    for prob in PROBLEMS:  # what the forked workers buy: the same plan, measured side by side
        t2, t1 = k.get(f"plan.{prob}.pto_newton_s"), k.get(f"plan.{prob}.pto_newton_1core_s")
        j2, j1 = k.get(f"plan.{prob}.pto_newton_objective"), k.get(f"plan.{prob}.pto_newton_1core_objective")
        if t2 and t1 and j2 is not None and j1 is not None:
            add(f"{prob} plan: default on all cores vs one (same J)", f"{t1 / t2:.2f}x faster, J "
                f"{'same' if j1 == j2 else f'{j2 / j1:.6f}x'}", "same J", j1 == j2,
                f"{t2:.3f} s against {t1:.3f} s")
    jd, jn = k.get("plan.physical.direct_objective"), k.get("plan.physical.pto_newton_objective")
    if jd is not None and jn is not None:
        bd, sd = k.get("plan.physical.direct_build_s") or 0.0, k.get("plan.physical.direct_s") or 0.0
        add("physical: direct (lifted) build, solve, J vs default", f"{bd:.2f} s, {sd:.1f} s, "
            f"{jd / jn:.3f}x", "<= 10 s, <= 120 s, <= 1x", bd <= 10 and sd <= 120 and jd <= jn)
    fp = k.get("plan.full.physical_T1200.solve_s")
    if fp is not None:
        rss = k.get("plan.full.physical_T1200.peak_rss_mb")
        add("20-minute physical plan (N = 2400)", f"{fp:.1f} s, {fmt(rss, 3)} MB", "<= 20 s, < 1 GB",
            fp <= 20 and (rss or 0) < 1024)
    for prob, lim in (("paper", 0.10), ("physical", 0.25)):
        jr, jn = k.get(f"plan.{prob}.pto_riccati_objective"), k.get(f"plan.{prob}.pto_newton_objective")
        if jr is not None and jn is not None:
            add(f"{prob}: riccati within {100 * lim:.0f}% of newton", f"{jr / jn:.3f}x",
                f"<= {1 + lim:.2f}x", jr <= (1 + lim) * jn)
    return out


# ----------------------------------------------------------------------------- tables
def print_tables(res: dict[str, Any], k: dict[str, Any], console: Any) -> None:
    from rich.table import Table

    mc = res["machine"]
    console.print(f"[bold]fishexp benchmarks[/bold]  {res['profile']}  {res['started']}  "
                  f"{mc.get('cpu_model', '?')}, {mc.get('cpus')} CPUs  commit {mc.get('git_commit')}"
                  f"{' (fishexp/ modified)' if mc.get('fishexp_dirty') else ''}  casadi "
                  f"{mc.get('casadi_version')}  do-mpc {mc.get('do_mpc_version')}  load "
                  f"{mc.get('load_average_start')}")
    for prob in PROBLEMS:
        pr = res.get("plan", {}).get(prob)
        if not isinstance(pr, dict) or "methods" not in pr:
            continue
        t = Table(title=f"Planner: {prob} (N = {pr['N']}, K = {pr['K']}), "
                        f"best J = {fmt(pr['best_objective'])}")
        for c in ("method", "reps", "build s", "solve s", "cpu s", "iters", "ms/iter", "live ms/it", "J",
                  "E", "path m", "t to 1% s", "note"):
            t.add_column(c, justify="right" if c not in ("method", "note") else "left")
        for meth, m in pr["methods"].items():
            s = m.get("summary")
            if not s:
                t.add_row(meth, *["-"] * 12, m.get("skipped", "")[:60])
                continue
            note = []
            if s["capped_at"]:
                note.append(f"capped at {s['capped_at']} it")
            if not s["converged"]:
                note.append("not converged")
            if s["interpolated"]:
                note.append("t interpolated")
            if not s["reached_1pct"]:
                note.append("never within 1%")
            t.add_row(meth, str(s["reps"]), fmt(s["build_s"], 3), fmt(s["solve_s"], 4),
                      fmt(s.get("cpu_s"), 3),
                      fmt(s["iterations"]), fmt(s["ms_per_iteration"], 3),
                      ms(s["iteration_time_median_s"], 1), fmt(s["objective"], 5),
                      fmt(s["E"], 4), fmt(s.get("path_m"), 3), fmt(s["time_to_1pct_s"], 3),
                      ", ".join(note))
        console.print(t)
    db = res.get("plan", {}).get("direct_build")
    if db:
        console.print("direct NLP build on the physical problem: " + ", ".join(
            f"N={r['N']}: {r['build_s']:.2f} s" for r in db["rows"])
            + f"; local slope {fmt(db['local_slope'], 3)}, N=600 extrapolated "
              f"{fmt(db['estimated_build_s_N600'], 3)} s")
    g = res.get("growth")
    if g:
        t = Table(title=f"Cost growth: pto/newton ms per iteration, paper problem, dt = {g['dt']} "
                        f"(median over <= {g['max_iterations']} iterations)")
        t.add_column("K \\ N")
        for n in g["samples"]:
            t.add_column(str(n), justify="right")
        t.add_column("slope vs N", justify="right")
        for K in g["harmonics"]:
            cells = {c["N"]: c for c in g["grid"] if c["K"] == K}
            t.add_row(str(K), *[ms(cells[n]["iteration_s"]) if n in cells else "-" for n in g["samples"]],
                      fmt(g["slope_vs_N"][str(K)], 3))
        t.add_row("slope vs K", *[fmt(g["slope_vs_K"][str(n)], 3) for n in g["samples"]], "")
        console.print(t)
        gp = g.get("physical")
        if gp:
            t = Table(title="Cost growth: pto/newton ms per live iteration, physical problem, K = 20, "
                            f"dt = 0.5 (median over <= {gp['max_iterations']} iterations)")
            for c in ("N", *[str(r["N"]) for r in gp["rows"]], "slope"):
                t.add_column(c, justify="right")
            t.add_row("ms/it", *[ms(r["iteration_s"]) for r in gp["rows"]], fmt(gp["slope_vs_N"], 3))
            t.add_row("CPU ms/it (whole call)", *[ms(r.get("cpu_s_per_iteration")) for r in gp["rows"]], "")
            console.print(t)
        for fp in g.get("full_plans", []):
            console.print(f"full default plan {fp['spec']} {' '.join(fp['overrides'])}: solve "
                          f"{fmt(fp.get('solve_time_s'), 3)} s (process {fmt(fp['wall_s'], 3)} s wall, "
                          f"{fmt(fp.get('cpu_s'), 3)} s CPU), peak RSS "
                          f"{fmt(fp.get('peak_rss_mb'), 4)} MB, J {fmt(fp.get('objective'), 4)}, path "
                          f"{fmt(fp.get('path_length_m'), 3)} m, guess {fp.get('initial_guess')}")
    for name, ref in res.get("reference", {}).items():
        per = ", ".join(f"{r['guess']} {fmt(r.get('objective'), 4)} ({fmt(r.get('solve_s'), 3)} s)"
                        for r in ref["records"])
        console.print(f"reference {name}: direct (lifted IPOPT) multi-start, {ref['starts']} starts, best J "
                      f"{fmt(ref['best_objective'], 5)} from {ref.get('best_guess')}; per start: {per}")
        pol = ref.get("polish")
        if pol:
            console.print(f"reference {name}: IPOPT from the default plan (J "
                          f"{fmt(pol['pto_objective'], 5)}): J {fmt(pol['objective'], 5)} "
                          f"({fmt(pol['solve_s'], 3)} s)")
    nm, d = res.get("nmpc"), res.get("dompc")
    if nm or d:
        t = Table(title="NMPC: physical preset, Tp = 15 x 1 s, figure-eight reference, "
                        f"{res['profile_settings']['nmpc_duration']:g} s closed loop x "
                        f"{res['profile_settings']['nmpc_reps']}")
        for c in ("solver", "first build s", "compile s", "cached build s", "median ms", "p95 ms",
                  "max ms", "step wall ms", "iters", "RMSE cm", "late cm", "fails"):
            t.add_column(c, justify="left" if c == "solver" else "right")
        rows = [(n, e) for n, e in (nm or {}).items() if isinstance(e, dict) and "first_build_s" in e]
        if d and "median_s" in d:
            rows.append((f"do-mpc {d.get('version')}", d))
        for name, e in rows:
            if "median_s" not in e:
                t.add_row(name, fmt(e.get("first_build_wall_s"), 3), "-", "-", e.get("error", "")[:40])
                continue
            t.add_row(name, fmt(e.get("first_build_wall_s"), 3), fmt(e.get("compile_s"), 3),
                      fmt(e.get("cached_build_wall_s"), 3), ms(e["median_s"], 3), ms(e["p95_s"], 3),
                      ms(e["max_s"], 2), ms(e["step_wall_median_s"], 3), fmt(e["iterations_median"]),
                      f"{100 * e['rmse']:.2f}", f"{100 * e['rmse_late']:.2f}", str(e["failures"]))
        console.print(t)
        if d and "error" in d:
            console.print(f"do-mpc: {d['error']}")
    p = res.get("pipeline")
    if p:
        t = Table(title="Pipeline: fishexp run experiments/paper.yaml")
        t.add_column("phase")
        t.add_column("seconds", justify="right")
        st, ip, sp = p["startup"], p["in_process"], p.get("subprocess", {})
        for label, v in (
            ("python -c pass", st["python_bare"]["median_s"]),
            ("python -c 'import fishexp.cli'", st["import_fishexp_cli"]["median_s"]),
            ("fishexp --help", st["fishexp_help"]["median_s"]),
            ("fishexp run ... --quiet (process wall)", sp.get("wall_median_s")),
            ("  its run.json wall_time_s", sp.get("run_json_wall_median_s")),
            ("phases, one cold process (wall)", ip["process_wall_s"]),
            ("  interpreter start-up", ip["interpreter_s"]),
            ("  imports (fishexp.commands, build, report)", ip["import_s"]),
            ("  spec + problems + run directory", ip["setup_s"]),
            ("  plan (solve + plan CSVs)", ip["plan_s"]),
            ("    of which plan.solve_time_s", ip["plan_solve_s"]),
            ("  track (NMPC build + closed loop + CSVs)", ip["track_s"]),
            ("    of which NMPC build", ip["track_build_s"]),
            ("  writing figures (report.draw, PNGs)", ip["figures_s"]),
            ("  writing the animation (tracking.gif)", ip["animation_s"]),
            ("  writing report.html", ip["report_html_s"]),
        ):
            t.add_row(label, fmt(v, 4))
        t.add_row(f"closed-loop real-time factor ({fmt(ip['simulated_s'])} s simulated)",
                  f"{fmt(p['real_time_factor'], 3)}x "
                  f"({fmt(p['real_time_factor_incl_build'], 3)}x with build)")
        console.print(t)
    gl = res.get("goals", [])
    if gl:
        t = Table(title="Goals")
        for c in ("goal", "measured", "target", "met", "note"):
            t.add_column(c)
        for g_ in gl:
            t.add_row(g_["goal"], g_["measured"], g_["target"],
                      "n/a" if g_["met"] is None else "[green]yes[/green]" if g_["met"] else "[red]NO[/red]",
                      g_["note"])
        console.print(t)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="JSON output (default results/bench-<stamp>.json)")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions and smaller sizes (~3 min)")
    ap.add_argument("--only", default=",".join(DEFAULT_SECTIONS),
                    help=f"comma list of {', '.join(SECTIONS)} (default: all but reference)")
    ap.add_argument("--nmpc-configs", default=None,
                    help="comma list of ipopt,ipopt_jit,fatrop,fatrop_jit,rti,rti_jit (default all)")
    ap.add_argument("--cache-dir", type=Path, default=None,
                    help="JIT cache to reuse (default: a fresh temporary one, so compile time is measured)")
    ap.add_argument("--direct-physical", type=int, default=0, metavar="MAX_ITER",
                    help="cap direct on the physical problem at MAX_ITER IPOPT iterations")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a profile setting, e.g. --set nmpc_reps=1 (JSON value)")
    args = ap.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    bad = set(only) - set(SECTIONS)
    if bad:
        ap.error(f"unknown sections {sorted(bad)}")
    profile = "quick" if args.quick else "full"
    prof = json.loads(json.dumps(PROFILES[profile]))
    for kv in args.set:
        key, _, val = kv.partition("=")
        if key not in prof:
            ap.error(f"--set: unknown setting {key!r} (one of {sorted(prof)})")
        prof[key] = json.loads(val)
    if args.direct_physical:
        prof["plan_reps"]["physical"]["direct"] = 1
        prof["plan_caps"]["physical"]["direct"] = args.direct_physical
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = args.out or ROOT / "results" / f"bench-{stamp}.json"

    from rich.console import Console

    console = Console(width=max(160, Console().width))
    res: dict[str, Any] = {"started": datetime.now().astimezone().isoformat(timespec="seconds"),
                           "profile": profile, "profile_settings": prof, "sections": only,
                           "command": " ".join([Path(sys.executable).name, *sys.argv]),
                           "machine": machine(), "section_wall_s": {}}
    t_all = time.perf_counter()
    configs = args.nmpc_configs.split(",") if args.nmpc_configs else None
    for sec in SECTIONS:
        if sec not in only:
            continue
        log(f"== {sec}")
        t0 = time.perf_counter()
        if sec == "plan":
            res["plan"] = run_plan(prof)
        elif sec == "growth":
            res["growth"] = run_growth(prof)
        elif sec == "nmpc":
            res["nmpc"] = run_nmpc(prof, args.cache_dir, configs)
        elif sec == "dompc":
            res["dompc"] = run_dompc(prof)
        elif sec == "pipeline":
            res["pipeline"] = run_pipeline(prof)
        elif sec == "sweep":
            res["sweep"] = run_sweep_bench(prof)
        elif sec == "reference":
            res["reference"] = run_reference(prof)
        elif sec == "explore":
            import bench_explore

            explore_json = out.with_suffix(".explore.json")
            bench_explore.main(["--run", "--json", str(explore_json)])
            res["explore"] = json.loads(explore_json.read_text())
        res["section_wall_s"][sec] = time.perf_counter() - t0
        _write(out, res)  # partial results survive a crash in a later section
    res["total_wall_s"] = time.perf_counter() - t_all
    try:
        res["machine"]["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        pass
    keys = flat_keys(res)
    res["keys"] = keys
    res["goals"] = goals(keys)
    # Nested mirror of the flat keys, so that e.g. res["nmpc"]["rti_median_s"] also resolves.
    for dotted, v in keys.items():
        head, _, rest = dotted.partition(".")
        node = res.setdefault(head, {})
        if "." in rest and head == "plan":
            prob, _, leaf = rest.partition(".")
            node = node.setdefault(prob, {})
            rest = leaf
        if isinstance(node, dict):
            node.setdefault(rest, v)
    _write(out, res)
    print_tables(res, keys, console)
    if "sweep" in res:
        sw = res["sweep"]
        console.print(
            f"Sweep engines, {sw['cases']} smoke cases of {sw['case_s']:.2f} s, one worker each: "
            f"overhead per case: pool {sw['pool_overhead_per_case_s'] * 1e3:.0f} ms "
            f"({sw['pool_overhead_pct']:.1f}%), Dask {sw['dask_overhead_per_case_s'] * 1e3:.0f} ms "
            f"({sw['dask_overhead_pct']:.1f}%); fixed cost per sweep (worker start, cold solvers): "
            f"pool {sw['pool_fixed_s']:.2f} s, Dask {sw['dask_fixed_s']:.2f} s "
            f"(+ LocalCluster start {sw['dask_cluster_start_s']:.2f} s)")
    console.print(f"total {res['total_wall_s']:.1f} s; JSON: {out}")
    return 0


def _write(path: Path, res: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_finite(res), indent=1, default=_default, allow_nan=False))
    tmp.replace(path)


def _finite(o: Any) -> Any:
    """Standard JSON: non-finite floats become null."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    return o


def _default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    return str(o)


if __name__ == "__main__":
    raise SystemExit(main())
