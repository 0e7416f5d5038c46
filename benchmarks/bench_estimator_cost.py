"""What the offset-free NMPC costs per control step (issue 10): the same closed loop with and
without the EKF, run side by side (interleaved repetitions, so load changes hit both alike).

    .venv/bin/python benchmarks/bench_estimator_cost.py --spec experiments/paper.yaml \\
        --plan RUN_DIR --set track.solver=rti --set track.jit=true --reps 3

Each configuration is built like ``fishexp run`` builds it (``fishexp.build``: control problem,
NMPC options, scenario, estimator options) and tracks the run directory's plan. Reports per-step
medians (ms) of the solver call without the estimator, with it, of the estimator update alone, and
of solver call + estimator update; their ratios; and the medians of the per-repetition medians
(the load-robust figure).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common import pin_threads

pin_threads()  # before numpy / casadi are imported

import numpy as np  # noqa: E402


@dataclass(frozen=True)
class Setup:
    """One tracking configuration as the pipeline builds it, with its reference."""

    problem: Any
    options: Any
    scenario: Any
    estimator: Any
    reference: Any
    seed: int

    def run(self, controller: Any) -> Any:
        from fishexp.tracking import simulate_closed_loop

        return simulate_closed_loop(self.problem, self.options, self.scenario, self.reference,
                                    np.random.default_rng(self.seed), controller=controller,
                                    estimator=self.estimator)


def setup(spec: Any, plan: dict[str, np.ndarray]) -> Setup:
    from fishexp import build

    problem = build.control_problem(spec)
    return Setup(problem, build.nmpc_options(spec), build.scenario(spec),
                 build.estimator_options(spec, problem), build.reference_from_plan(spec, plan), spec.seed)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spec", required=True)
    ap.add_argument("--plan", required=True, help="run directory holding plan.csv")
    ap.add_argument("--set", action="append", default=[], dest="overrides")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import fishexp
    from fishexp.tracking import NMPC, track_metrics

    plan_result = fishexp.read_run(args.plan).plan
    if plan_result is None:
        raise SystemExit(f"{args.plan}: no plan.csv")
    plan = plan_result.data
    T = float(plan["t"][-1])
    out: dict[str, dict[str, list[float]]] = {}
    setups: dict[str, tuple[Setup, Any]] = {}
    for est in ("none", "ekf"):
        s = setup(fishexp.load_spec(args.spec, [*args.overrides, f"track.estimator={est}"]), plan)
        t0 = time.perf_counter()
        ctrl = NMPC(s.problem, s.options)  # builds (and, with JIT, compiles or loads) the solver
        setups[est] = (s, ctrl)
        print(f"{est}: solver ready in {time.perf_counter() - t0:.1f} s "
              f"(compile {ctrl.backend.compile_time_s:.1f} s)", flush=True)
        out[est] = {"solve": [], "est": [], "step": [], "rep_solve": [], "rep_step": [],
                    "rmse_late": [], "final": [], "failures": []}
    for _ in range(args.reps):
        for est in ("none", "ekf"):
            s, ctrl = setups[est]
            res = s.run(ctrl)
            solve = np.array([r["solve_time_s"] for r in res.solver_log])
            e = np.array([r.get("estimator_time_s", 0.0) for r in res.solver_log])
            o = out[est]
            o["solve"] += solve.tolist()
            o["est"] += e.tolist()
            o["step"] += (solve + e).tolist()
            o["rep_solve"].append(float(np.median(solve)))
            o["rep_step"].append(float(np.median(solve + e)))
            m = track_metrics(s.problem, res, score_until=T)
            o["rmse_late"].append(m["rmse_position_late"])
            o["final"].append(m["final_position_error"])
            o["failures"].append(m["solver_failures"])
    ms = 1e3
    print(f"# {args.spec} {' '.join(args.overrides)}, {args.reps} repetitions interleaved")
    print("| estimator | solver call median [ms] | estimator median [ms] | solver + estimator median "
          "[ms] | median of rep medians (solve+est) [ms] | p95 solve+est [ms] | late RMSE [cm] "
          "| final [cm] | failures |")
    print("|---|---|---|---|---|---|---|---|---|")
    for est in ("none", "ekf"):
        o = out[est]
        print(f"| {est} | {ms * np.median(o['solve']):.3g} | {ms * np.median(o['est']):.3g} | "
              f"{ms * np.median(o['step']):.3g} | {ms * np.median(o['rep_step']):.3g} | "
              f"{ms * np.percentile(o['step'], 95):.3g} | {100 * np.median(o['rmse_late']):.3g} | "
              f"{100 * np.median(o['final']):.3g} | {max(o['failures'])} |")
    r_solve = np.median(out["ekf"]["solve"]) / np.median(out["none"]["solve"])
    r_step = np.median(out["ekf"]["step"]) / np.median(out["none"]["solve"])
    share = np.median(out["ekf"]["est"]) / np.median(out["ekf"]["step"])
    print(f"\nratios: solver call ekf/none {r_solve:.3f}; (solver + estimator) ekf / solver none "
          f"{r_step:.3f}; estimator share of the ekf step {share:.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out))


if __name__ == "__main__":
    main()
