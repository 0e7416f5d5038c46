"""Offset-free NMPC benchmark (issue 10): estimator variants x start offsets on one plan.

Plans the spec once (its own planner settings; or reads ``--plan RUN_DIR``), then closes the
loop for every estimator variant and start offset on that same plan through the pipeline
(``fishexp.track``: the reference continued past ``T``, metrics scored over the plan's
``[0, T]``, exactly as ``fishexp run``). Prints a Markdown table and writes JSON (``--json``).

    .venv/bin/python benchmarks/bench_offset_free.py --spec experiments/paper.yaml \\
        --variants none,kfactor,kaffine --offsets 5 --json out.json [--set KEY=VALUE ...]

Variants (``track.ekf.states``): ``none`` (the paper's controller), ``kfactor`` (K_m at 25 deg:
an effective K_moment), ``kaffine`` (K_m and its slope in |alpha0|: the plant's law, what the
specs ship), ``yawbias`` (a yaw-acceleration bias), ``kfactor+yawbias``, ``kaffine+yawbias``,
``kaffine+current``, ``current``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from common import pin_threads

pin_threads()  # before numpy / casadi are imported

VARIANTS: dict[str, list[str] | None] = {
    "none": None,
    "kfactor": ["k_moment"],
    "kaffine": ["k_moment", "k_moment_slope"],
    "yawbias": ["yaw_bias"],
    "kfactor+yawbias": ["k_moment", "yaw_bias"],
    "kaffine+yawbias": ["k_moment", "k_moment_slope", "yaw_bias"],
    "kaffine+current": ["k_moment", "k_moment_slope", "current"],
    "current": ["current"],
}

#: Start offsets (dX, dY, dpsi) added to the plan's first pose, after the spec's own.
OFFSETS: list[tuple[float, float, float]] = [
    (0.05, -0.05, -0.1), (0.1, 0.1, 0.2), (-0.1, 0.0, -0.2), (0.0, -0.1, 0.3), (0.0, 0.0, 0.0),
]


def variant_overrides(variant: str, offset: tuple[float, float, float]) -> list[str]:
    """``--set`` strings of one variant and start offset."""
    states = VARIANTS[variant]
    out = [f"track.estimator={'none' if states is None else 'ekf'}",
           f"track.initial_offset={{X: {offset[0]!r}, Y: {offset[1]!r}, psi: {offset[2]!r}}}"]
    if states is not None:
        out.append(f"track.ekf.states=[{', '.join(states)}]")
    return out


def track_once(spec_path: str, overrides: list[str], plan: Any, variant: str,
               offset: tuple[float, float, float]) -> dict[str, Any]:
    import fishexp

    spec = fishexp.load_spec(spec_path, [*overrides, *variant_overrides(variant, offset)])
    t0 = time.perf_counter()
    try:
        res = fishexp.track(spec, plan)
    except fishexp.ComputationError as exc:
        return {"variant": variant, "offset": list(offset), "error": str(exc)}
    m = dict(res.metrics)
    m["wall_s"] = time.perf_counter() - t0
    est = {k: float(v[-1]) for k, v in res.data.items() if k.endswith("_est")}
    return {"variant": variant, "offset": list(offset), "metrics": m, "final_estimates": est}


def _cm(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.3g}"


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.3g}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spec", required=True)
    ap.add_argument("--variants", default="none,kfactor,kaffine,yawbias,kfactor+yawbias,kaffine+yawbias")
    ap.add_argument("--offsets", type=int, default=1, help="how many start offsets (the spec's first)")
    ap.add_argument("--set", action="append", default=[], dest="overrides")
    ap.add_argument("--json", default=None)
    ap.add_argument("--plan", default=None, help="a run directory whose plan to track (no planning)")
    args = ap.parse_args()

    import fishexp

    spec = fishexp.load_spec(args.spec, args.overrides)
    t0 = time.perf_counter()
    plan = fishexp.read_run(args.plan).plan if args.plan else fishexp.plan(spec)
    if plan is None:
        raise SystemExit(f"{args.plan}: no plan.csv")
    pm = plan.metrics
    print(f"# {args.spec} {' '.join(args.overrides)}")
    print(f"plan: J {pm.get('objective', math.nan):.5g}, E {pm.get('ergodic_metric', math.nan):.4g}, "
          f"{pm.get('iterations')} it, {time.perf_counter() - t0:.1f} s")
    print()
    print("| variant | offset (dX, dY, dpsi) | RMSE [cm] | late RMSE [cm] | final [cm] | max [cm] "
          "| failures | max alpha rate [rad/s] | solve median [ms] | estimator median [ms] "
          "| solve+estimator median [ms] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    o = spec.track.initial_offset
    own = (o.X, o.Y, o.psi)
    offsets = [own, *(v for v in OFFSETS if v != own)]
    rows = []
    for variant in args.variants.split(","):
        for off in offsets[: args.offsets]:
            r = track_once(args.spec, args.overrides, plan, variant, off)
            rows.append(r)
            if "error" in r:
                print(f"| {variant} | {off} | failed: {r['error'][:60]} |", flush=True)
                continue
            m = r["metrics"]
            step = m.get("step_time_median_s", m["solve_time_median_s"])
            print(f"| {variant} | {off} | {_cm(m['rmse_position'])} | {_cm(m['rmse_position_late'])} | "
                  f"{_cm(m['final_position_error'])} | {_cm(m['max_position_error'])} | "
                  f"{m['solver_failures']} | {m['max_alpha_rate']:.4g} | {_ms(m['solve_time_median_s'])} | "
                  f"{_ms(m.get('estimator_time_median_s'))} | {_ms(step)} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"spec": args.spec, "overrides": args.overrides, "plan": pm, "rows": rows}, indent=1,
            default=str))


if __name__ == "__main__":
    main()
