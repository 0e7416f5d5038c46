"""The planner's lottery, measured: J and time over draws of the start state (issue 11).

Which finalist wins a long plan is decided by rounding as much as by the problem
(``SearchOptions.stages``): a 1e-9 m move of the start, or another CPU's BLAS kernels, changes
the plan (mixture.yaml's default plan was J 0.001086 on one AMD EPYC and 0.001494 on another, at
the same commit). One plan is one draw; this script gives the distribution, and compares planner
configurations side by side in one process, alternating their order draw by draw (this 2-core
guest's speed drifts by 1.5x within the hour, so separate runs mislead)::

    .venv/bin/python benchmarks/bench_draws.py experiments/mixture.yaml --five --reps 2
    .venv/bin/python benchmarks/bench_draws.py experiments/physical.yaml --reps 4 --config "" \\
        --config "search.guesses.thrusts=(1.0, 0.5, 0.25); search.guesses.tour_thrusts=(0.5, 0.25)"

Draws: the spec's own start with its heading turned by ``k * 1e-9`` rad (``k = 0 .. reps-1``),
or with ``--five`` five start states placed in the domain (corners and centre, as fractions of
its size: the mixture's tank gives (0.4, 0.3), (1.5, 1.5), (2.6, 0.4), (0.4, 2.6), (2.6, 2.6))
each moved by ``k * 1e-9`` m in X. A configuration is ``;``-separated ``path=literal`` settings
of the spec's ``PtoOptions`` (``search.stages=((4, 16, 12), (8, 16, 6), (12, 8, 2))``); ``""`` is
the default. Prints each draw and per configuration the geometric mean, median and range of J and
the mean time; ``--out`` writes them as JSON. Not part of ``run.py``: ten mixture draws of one
configuration take ~2.5 min.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import machine, pin_threads

pin_threads()  # before numpy / casadi are imported

#: ``--five``: start states (X, Y in a 3 m x 3 m tank, scaled by the domain's size / 3 m; heading
#: rad): in mixture.yaml's tank exactly the states of benchmarks/long-horizon.md's draw statistics.
FIVE = ((0.4, 0.3, 0.6), (1.5, 1.5, 0.0), (2.6, 0.4, 2.5), (0.4, 2.6, -1.0), (2.6, 2.6, 3.9))


def _put(obj: Any, keys: list[str], value: Any, item: str) -> Any:
    """``obj`` (a frozen dataclass) with the field at the dotted path ``keys`` set to ``value``."""
    if not dataclasses.is_dataclass(obj) or keys[0] not in {f.name for f in dataclasses.fields(obj)}:
        raise SystemExit(f"--config {item!r}: no field {keys[0]!r} in {type(obj).__name__}")
    inner = value if len(keys) == 1 else _put(getattr(obj, keys[0]), keys[1:], value, item)
    return dataclasses.replace(obj, **{keys[0]: inner})  # type: ignore[type-var]


def configured(options: Any, config: str) -> Any:
    """``options`` with the settings of ``config`` (``path=literal; ...``) applied."""
    for item in (s.strip() for s in config.split(";")):
        if item:
            path, _, literal = item.partition("=")
            options = _put(options, path.strip().split("."), ast.literal_eval(literal.strip()), item)
    return options


def draws(spec_path: Path, reps: int, five: bool, overrides: list[str]) -> list[tuple[str, list[str]]]:
    """``(label, spec overrides)`` of every draw."""
    import fishexp

    spec = fishexp.load_spec(spec_path, overrides)
    z0 = spec.plan.initial_state
    out = []
    if five:
        L1, L2 = spec.domain.size
        for x, y, psi in FIVE:
            for k in range(reps):
                X, Y = x * (L1 / 3.0) + k * 1e-9, y * (L2 / 3.0)
                out.append((f"({x * L1 / 3.0:.2f}, {Y:.2f}, {psi}) +{k}e-9 m",
                            [f"plan.initial_state.X={X!r}", f"plan.initial_state.Y={Y!r}",
                             f"plan.initial_state.psi={psi!r}"]))
    else:
        for k in range(reps):
            out.append((f"psi {z0.psi} +{k}e-9 rad", [f"plan.initial_state.psi={z0.psi + k * 1e-9!r}"]))
    return out


def winner_ranks(info: dict[str, Any]) -> list[int]:
    """The winning guess's rank after each search stage (0: best; which cut would have lost it)."""
    winner = info.get("initial_guess")
    record: dict[str, Any] = next((c for c in info.get("search_candidates", []) if c["guess"] == winner), {})
    return [record[k] for k in sorted((k for k in record if k.startswith("rank_stage")),
                                      key=lambda k: int(k.removeprefix("rank_stage")))]


def summary(J: list[float], T: list[float]) -> dict[str, float]:
    logs = [math.log(j) for j in J if j > 0 and math.isfinite(j)]
    s = sorted(J)
    return {"geo_mean": math.exp(sum(logs) / len(logs)) if logs else math.nan,
            "median": s[len(s) // 2] if len(s) % 2 else 0.5 * (s[len(s) // 2 - 1] + s[len(s) // 2]),
            "min": s[0], "max": s[-1], "time_mean_s": sum(T) / len(T), "n": len(J)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("spec", type=Path)
    ap.add_argument("--reps", type=int, default=2, help="perturbations per start state")
    ap.add_argument("--five", action="store_true", help="five start states over the domain")
    ap.add_argument("--config", action="append", help="a planner configuration (repeatable; '' = default)")
    ap.add_argument("--set", action="append", default=[], help="a spec override, as fishexp --set")
    ap.add_argument("--out", type=Path, help="JSON output")
    args = ap.parse_args(argv)
    import fishexp
    from fishexp import build
    from fishexp.planning import solve

    configs = args.config or [""]
    J: dict[int, list[float]] = {i: [] for i in range(len(configs))}
    T: dict[int, list[float]] = {i: [] for i in range(len(configs))}
    rows = []
    plan = draws(args.spec, args.reps, args.five, args.set)
    # Untimed warm-up: compiled code loaded from the disk cache, the first fork's pages.
    spec = fishexp.load_spec(args.spec, [*args.set, *plan[0][1]])
    solve(build.plan_problem(spec), configured(build.plan_options(spec), configs[0]))
    for n, (label, overrides) in enumerate(plan):
        spec = fishexp.load_spec(args.spec, [*args.set, *overrides])
        problem, base = build.plan_problem(spec), build.plan_options(spec)
        order = list(range(len(configs)))
        row: dict[str, Any] = {"draw": label}
        for i in order if n % 2 == 0 else order[::-1]:
            t = time.perf_counter()
            r = solve(problem, configured(base, configs[i]))
            dt = time.perf_counter() - t
            J[i].append(r.objective)
            T[i].append(dt)
            row[f"config{i}"] = {"J": r.objective, "time_s": dt, "iterations": r.iterations,
                                 "winner": r.info.get("initial_guess"), "winner_ranks": winner_ranks(r.info)}
        rows.append(row)
        print(label, " | ".join(f"c{i} J {row[f'config{i}']['J']:.7g} {row[f'config{i}']['time_s']:.1f} s"
                                for i in order), flush=True)
    summaries = [summary(J[i], T[i]) for i in range(len(configs))]
    for i, (c, s) in enumerate(zip(configs, summaries, strict=True)):
        print(f"c{i} {c or '(default)'}: geo mean J {s['geo_mean']:.7g}, median "
              f"{s['median']:.7g}, range {s['min']:.7g}-{s['max']:.7g}, time mean {s['time_mean_s']:.2f} s")
    result = {"spec": str(args.spec), "machine": machine(), "configs": configs, "draws": rows,
              "summary": summaries}
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
