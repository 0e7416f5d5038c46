"""Issue 12's comparison: the four exploration strategies on the 12 random fields of
``experiments/sweep-explore.yaml``, the lawnmower's wider spacings of
``experiments/sweep-explore-rows.yaml``, and the real-time split of ``experiments/explore.yaml``.

    .venv/bin/python benchmarks/bench_explore.py --run          # runs what is missing, then the tables
    .venv/bin/python benchmarks/bench_explore.py --sweep results/sweep-explore \\
        --rows results/sweep-explore-rows --explore-run results/<stamp>-explore

``--run`` runs both sweeps (resumable: finished cases are skipped) with ``--workers 2`` and
``fishexp explore experiments/explore.yaml``; without it only the given directories are read.
A section of its own, not in the default ``make bench`` (``benchmarks/run.py --only explore``).

Printed: per strategy the median [IQR] of ``time_to_localize_s`` (never localised counted as the
duration), ``readings_near_hotspot``, ``hotspot_error_final_m`` and ``map_rmse_final``; the paired
wins/ties/losses per field (ergodic against the lawnmower and against static; a tie is within
half a second on time, 0.005 on the share, 1 mm on the error); issue 12's goals as pass/miss
with their ratios; the best of three lawnmower spacings beside the default; and explore.yaml's
realtime factor with the replan time split into estimate, target and plan.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import EXPERIMENTS, ROOT, pin_threads

pin_threads()

STRATEGIES = ("ergodic", "lawnmower", "static", "greedy")
METRICS = ("time_to_localize_s", "readings_near_hotspot", "hotspot_error_final_m", "map_rmse_final")
TIES = {"time_to_localize_s": 0.5, "readings_near_hotspot": 0.005, "hotspot_error_final_m": 1e-3,
        "map_rmse_final": 1e-3}
HIGHER_BETTER = {"readings_near_hotspot"}


def read_summary(sweep_dir: Path) -> list[dict[str, Any]]:
    """The ok rows of a sweep's ``summary.csv``: every column, and the ``explore.*`` ones also
    without their prefix."""
    from fishexp.csvio import read_csv

    cols = read_csv(Path(sweep_dir) / "summary.csv")
    rows = []
    for i in range(len(cols["case"])):
        if str(cols["status"][i]) != "ok":
            continue
        row = {k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in cols.items()}
        row.update({k.removeprefix("explore."): row[k] for k in list(row) if k.startswith("explore.")})
        rows.append(row)
    return rows


def ttl(row: dict[str, Any], duration: float) -> float:
    """time_to_localize_s with never (NaN in summary.csv) counted as the duration."""
    v = row.get("time_to_localize_s")
    return duration if v is None or not math.isfinite(float(v)) else float(v)


def values(rows: list[dict[str, Any]], metric: str, duration: float) -> np.ndarray:
    if metric == "time_to_localize_s":
        return np.array([ttl(r, duration) for r in rows])
    return np.array([float(r[metric]) for r in rows])


def quartiles(a: np.ndarray) -> dict[str, float]:
    q1, m, q3 = np.percentile(a, [25, 50, 75]) if a.size else (math.nan,) * 3
    return {"median": float(m), "q25": float(q1), "q75": float(q3), "n": int(a.size)}


def by_strategy(rows: list[dict[str, Any]]) -> dict[str, dict[int, dict[str, Any]]]:
    """``strategy -> seed -> row``."""
    out: dict[str, dict[int, dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(str(r["explore.strategy"]), {})[int(r["seed"])] = r
    return out


def wtl(a: np.ndarray, b: np.ndarray, tol: float, higher_better: bool) -> tuple[int, int, int]:
    """Wins / ties / losses of ``a`` against ``b`` per field."""
    d = (a - b) * (1.0 if higher_better else -1.0)
    return int(np.sum(d > tol)), int(np.sum(np.abs(d) <= tol)), int(np.sum(d < -tol))


def analyse(rows: list[dict[str, Any]], duration: float, period: float,
            rows_sweep: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Everything the tables print, as data (see the module docstring)."""
    groups = by_strategy(rows)
    res: dict[str, Any] = {"strategies": {}, "paired": {}, "goals": {}}
    for s in STRATEGIES:
        g = groups.get(s, {})
        seeds = sorted(g)
        res["strategies"][s] = {m: quartiles(values([g[k] for k in seeds], m, duration)) for m in METRICS}
        res["strategies"][s]["never"] = sum(1 for k in seeds if ttl(g[k], math.inf) == math.inf)
    erg = groups.get("ergodic", {})
    for base in ("lawnmower", "static"):
        other = groups.get(base, {})
        common = sorted(set(erg) & set(other))
        res["paired"][base] = {
            m: wtl(values([erg[k] for k in common], m, duration),
                   values([other[k] for k in common], m, duration), TIES[m], m in HIGHER_BETTER)
            for m in METRICS}
        res["paired"][base]["fields"] = len(common)
    st = res["strategies"]
    e, lm, sa = st["ergodic"], st["lawnmower"], st["static"]

    def ratio(a: float, b: float) -> float | None:
        return a / b if b else None

    def med(st_: dict[str, Any], m: str) -> float:
        return float(st_[m]["median"])

    goals = {
        "sooner_than_lawnmower": (ratio(med(e, "time_to_localize_s"), med(lm, "time_to_localize_s")),
                                  "<= 0.7"),
        "share_vs_static": (ratio(med(e, "readings_near_hotspot"), med(sa, "readings_near_hotspot")), ">= 2"),
        "final_error_vs_static": (ratio(med(e, "hotspot_error_final_m"), med(sa, "hotspot_error_final_m")),
                                  "< 1"),
        "localise_no_later_than_static_s": (med(e, "time_to_localize_s") - med(sa, "time_to_localize_s"),
                                            f"<= {period:g}"),
        "map_rmse_vs_lawnmower": (ratio(med(e, "map_rmse_final"), med(lm, "map_rmse_final")), "<= 2"),
    }
    checks = {"sooner_than_lawnmower": lambda v: v <= 0.7, "share_vs_static": lambda v: v >= 2.0,
              "final_error_vs_static": lambda v: v < 1.0,
              "localise_no_later_than_static_s": lambda v: v <= period,
              "map_rmse_vs_lawnmower": lambda v: v <= 2.0}
    for k, (v, rule) in goals.items():
        res["goals"][k] = {"value": v, "rule": rule, "pass": v is not None and bool(checks[k](v))}
    lm_rows = list(groups.get("lawnmower", {}).values())
    default = next((float(r["row_spacing_m"]) for r in lm_rows if r.get("row_spacing_m") is not None), None)
    res["default_row_spacing_m"] = default
    spacings: dict[str, float] = {f"{default:g} m (default)": lm["time_to_localize_s"]["median"]}
    never = {f"{default:g} m (default)": st["lawnmower"]["never"]}
    for sp in sorted({float(r["explore.row_spacing"]) for r in rows_sweep or []}):
        sel = [r for r in rows_sweep or [] if float(r["explore.row_spacing"]) == sp]
        spacings[f"{sp:g} m"] = quartiles(values(sel, "time_to_localize_s", duration))["median"]
        never[f"{sp:g} m"] = sum(1 for r in sel if ttl(r, math.inf) == math.inf)
    res["lawnmower_spacings_never"] = never
    res["lawnmower_spacings_median_time_s"] = spacings
    best = min(spacings.items(), key=lambda kv: kv[1])
    res["lawnmower_best"] = {"spacing": best[0], "median_time_s": best[1],
                             "ergodic_ratio": ratio(e["time_to_localize_s"]["median"], best[1])}
    return res


def realtime_split(run_dir: Path) -> dict[str, Any]:
    """explore.yaml's realtime factor and the warm replans' time split (median and max, s)."""
    from fishexp.csvio import read_csv

    m = json.loads((Path(run_dir) / "metrics.json").read_text())["explore"]
    rp = read_csv(Path(run_dir) / "replans.csv")
    warm = slice(1, len(rp["t"]) - 1)  # not the cold first plan, not the end row
    split = {k: {"median": float(np.median(rp[f"{k}_time_s"][warm])),
                 "max": float(np.max(rp[f"{k}_time_s"][warm]))} for k in ("estimate", "target", "plan")}
    info = json.loads((Path(run_dir) / "run.json").read_text())
    keys = ("realtime_factor", "replan_time_max_s", "replan_time_median_s", "replan_time_first_s",
            "time_to_localize_s")
    return {**{k: m[k] for k in keys}, "split": split, "wall_time_s": info["wall_time_s"],
            "run_dir": str(run_dir)}


def _fmt(q: dict[str, float], digits: str = ".3g") -> str:
    return f"{q['median']:{digits}} [{q['q25']:{digits}}-{q['q75']:{digits}}]"


def print_tables(res: dict[str, Any], rt: dict[str, Any] | None) -> None:
    print("| strategy | n | time_to_localize_s | never | readings_near_hotspot | hotspot_error_final_m "
          "| map_rmse_final |")
    print("|---|---|---|---|---|---|---|")
    for s, st in res["strategies"].items():
        print(f"| {s} | {st['time_to_localize_s']['n']} | {_fmt(st['time_to_localize_s'], '.0f')} | "
              f"{st['never']} | {_fmt(st['readings_near_hotspot'])} | {_fmt(st['hotspot_error_final_m'])} | "
              f"{_fmt(st['map_rmse_final'])} |")
    print("\nPaired per field (wins/ties/losses of ergodic):")
    print("| against | fields | " + " | ".join(METRICS) + " |")
    print("|---|---|" + "---|" * len(METRICS))
    for base, p in res["paired"].items():
        print(f"| {base} | {p['fields']} | " + " | ".join("/".join(map(str, p[m])) for m in METRICS) + " |")
    print("\nGoals of issue 12:")
    for k, g in res["goals"].items():
        v = g["value"]
        print(f"- {k}: {'n/a' if v is None else format(v, '.3g')} (goal {g['rule']}): "
              f"{'pass' if g['pass'] else 'MISS'}")
    sp = res["lawnmower_spacings_median_time_s"]
    print("\nLawnmower median time_to_localize_s by row spacing: "
          + ", ".join(f"{k}: {v:.0f} s ({res['lawnmower_spacings_never'][k]} never)" for k, v in sp.items())
          + f"; best {res['lawnmower_best']['spacing']}, ergodic at "
          f"{res['lawnmower_best']['ergodic_ratio']:.2f}x of it")
    if rt is not None:
        s = rt["split"]
        print(f"\nexplore.yaml ({rt['run_dir']}): wall {rt['wall_time_s']:.1f} s, time_to_localize_s "
              f"{rt['time_to_localize_s']}, realtime_factor {rt['realtime_factor']:.3g} (replan period / "
              f"the slowest warm replan {rt['replan_time_max_s']:.3g} s; median "
              f"{rt['replan_time_median_s']:.3g} s; first, cold {rt['replan_time_first_s']:.3g} s)")
        print("  split of the warm replans, median / max [s]: " + ", ".join(
            f"{k} {v['median']:.3g} / {v['max']:.3g}" for k, v in s.items()))


def _fishexp(*args: str) -> None:
    exe = Path(sys.executable).with_name("fishexp")
    t0 = time.perf_counter()
    print(f"$ fishexp {' '.join(args)}", file=sys.stderr, flush=True)
    subprocess.run([str(exe), *args, "-q"], check=False, env={**os.environ, "OMP_NUM_THREADS": "1"})
    print(f"  ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sweep", type=Path, default=ROOT / "results" / "sweep-explore")
    ap.add_argument("--rows", type=Path, default=ROOT / "results" / "sweep-explore-rows")
    ap.add_argument("--explore-run", type=Path, default=None,
                    help="run directory of fishexp explore experiments/explore.yaml (--run: runs it)")
    ap.add_argument("--run", action="store_true", help="run the sweeps (resumable) and explore.yaml first")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    a = ap.parse_args(argv)
    if a.run:
        _fishexp("sweep", str(EXPERIMENTS / "sweep-explore.yaml"), "--workers", str(a.workers),
                 "--out", str(a.sweep))
        _fishexp("sweep", str(EXPERIMENTS / "sweep-explore-rows.yaml"), "--workers", str(a.workers),
                 "--out", str(a.rows))
        if a.explore_run is None:
            a.explore_run = ROOT / "results" / f"bench-explore-{time.strftime('%Y%m%d-%H%M%S')}"
            _fishexp("explore", str(EXPERIMENTS / "explore.yaml"), "--out", str(a.explore_run))
    from fishexp.config import load_spec

    base = load_spec(EXPERIMENTS / "explore.yaml")
    rows = read_summary(a.sweep)
    extra = read_summary(a.rows) if (a.rows / "summary.csv").is_file() else None
    res = analyse(rows, base.explore.duration, base.explore.replan_period, extra)
    rt = realtime_split(a.explore_run) if a.explore_run is not None else None
    print_tables(res, rt)
    if a.json is not None:
        a.json.write_text(json.dumps({"comparison": res, "realtime": rt}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
