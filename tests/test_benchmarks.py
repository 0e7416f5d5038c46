"""Smoke test of the benchmark harness (benchmarks/run.py) at its smallest sizes (< 20 s)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture(scope="module")
def bench_run():
    sys.path.insert(0, str(BENCH))
    try:
        import run  # benchmarks/run.py

        yield run
    finally:
        sys.path.remove(str(BENCH))


def test_harness_smallest(bench_run, tmp_path):
    out = tmp_path / "bench.json"
    settings = {
        "plan_reps": {"paper": {"pto_newton_1start": 1, "pto_riccati": 1}, "physical": {}},
        "growth_K": [5], "growth_N": [25, 50], "growth_iters": 2,
        "growth_physical_N": [50, 100], "growth_physical_iters": 2,
        "nmpc_duration": 4.0, "nmpc_warmup": 2.0, "nmpc_reps": 1,
    }
    argv = ["--quick", "--out", str(out), "--only", "growth,nmpc", "--nmpc-configs", "rti",
            "--cache-dir", str(tmp_path / "jit")]
    for k, v in settings.items():
        argv += ["--set", f"{k}={json.dumps(v)}"]
    assert bench_run.main(argv) == 0
    res = json.loads(out.read_text())
    k = res["keys"]
    assert k["nmpc.rti_median_s"] > 0
    rti = res["nmpc"]["rti"]
    assert rti["n_steps"] == 4 and rti["failures"] == 0  # 4 s of closed loop at delta = 1 s
    assert rti["median_s"] == k["nmpc.rti_median_s"]
    g = res["growth"]
    assert [c["N"] for c in g["grid"]] == [25, 50]
    assert all(c["iterations"] == 2 and c["iteration_s"] > 0 for c in g["grid"])
    assert g["slope_vs_N"]["5"] is not None
    gp = g["physical"]
    assert [r["N"] for r in gp["rows"]] == [50, 100] and all(r["iteration_s"] > 0 for r in gp["rows"])
    assert k["plan.growth.physical_slope_vs_N"] == gp["slope_vs_N"] is not None


def test_helpers(bench_run):
    import bench_plan
    from common import loglog_slope, stats

    assert abs(loglog_slope([1, 2, 4], [3, 6, 12]) - 1.0) < 1e-12
    s = stats([1.0, 2.0, 3.0, float("nan")])
    assert s["median"] == 2.0 and s["n"] == 3
    run = {"history_objective": [5.0, 1.2, 0.9, 1.005, 1.0], "history_t_s": [0, 1, 2, 3, 4]}
    # first time after which the objective stays within 1% of the best (1.0)
    assert bench_plan.time_to_within(run, 1.0) == 2
    assert bench_plan.time_to_within({"history_objective": [2.0], "history_t_s": [0]}, 1.0) is None


def test_draws_give_the_spread_of_j_and_compare_configs_side_by_side(tmp_path):
    sys.path.insert(0, str(BENCH))
    try:
        import bench_draws
    finally:
        sys.path.remove(str(BENCH))
    # --five in mixture.yaml's 3 m tank: the start states of benchmarks/long-horizon.md's draw statistics.
    five = bench_draws.draws(BENCH.parent / "experiments" / "mixture.yaml", 2, True, [])
    assert len(five) == 10 and five[0][1] == ["plan.initial_state.X=0.4", "plan.initial_state.Y=0.3",
                                              "plan.initial_state.psi=0.6"]
    assert five[1][1][0] == f"plan.initial_state.X={0.4 + 1e-9!r}"
    out = tmp_path / "draws.json"
    smoke = str(BENCH.parent / "experiments" / "smoke.yaml")
    assert bench_draws.main([smoke, "--reps", "2", "--config", "", "--config", "max_iterations=2",
                             "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert [s["n"] for s in res["summary"]] == [2, 2] and len(res["draws"]) == 2
    # The default configuration is the spec's plan: the same J as fishexp's own solve.
    import fishexp
    from fishexp import build
    from fishexp.planning import solve

    spec = fishexp.load_spec(smoke)
    own = solve(build.plan_problem(spec), build.plan_options(spec))
    assert res["draws"][0]["config0"]["J"] == own.objective
    # The second configuration is applied: its plans stop at two iterations.
    assert all(d["config1"]["iterations"] <= 2 < d["config0"]["iterations"] for d in res["draws"])
    with pytest.raises(SystemExit, match="no field 'nope'"):
        bench_draws.configured(build.plan_options(spec), "search.nope=1")
    # The winner's rank after each stage, in stage order (stage 10 after stage 2); none unsearched.
    info = {"initial_guess": "b", "search_candidates": [
        {"guess": "a", "rank_stage1": 0},
        {"guess": "b", "rank_stage10": 1, "rank_stage1": 3, "rank_stage2": 0}]}
    assert bench_draws.winner_ranks(info) == [3, 0, 1] and bench_draws.winner_ranks({}) == []
