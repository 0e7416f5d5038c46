"""The stable keys of a benchmark result (``plan.physical.pto_newton_s``, ...) and the issues'
goals judged on them (``benchmarks/run.py`` writes both into its JSON)."""

from __future__ import annotations

from typing import Any

from common import PROBLEMS, fmt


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
