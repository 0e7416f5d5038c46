"""The tables ``benchmarks/run.py`` prints (rich), from its result and flat keys."""

from __future__ import annotations

from typing import Any

from common import PROBLEMS, fmt, ms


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
