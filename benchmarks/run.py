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

from common import EXPERIMENTS, PROBLEMS, ROOT, machine, pin_threads
from run_goals import flat_keys, goals
from run_tables import print_tables

pin_threads()  # before numpy / casadi are imported

SECTIONS = ("plan", "growth", "nmpc", "dompc", "pipeline", "sweep", "reference", "explore")
#: Run by default (``reference``, the direct multi-start of issue 11, takes ~20-60 min, and
#: ``explore``, issue 12's strategy comparison (bench_explore.py --run), ~25 min: ask for them).
DEFAULT_SECTIONS = ("plan", "growth", "nmpc", "dompc", "pipeline", "sweep")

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


def run_sweep_bench(prof: dict[str, Any]) -> dict[str, Any]:
    import bench_sweep

    return bench_sweep.bench_sweep(prof["sweep_cases"], log=log)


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
