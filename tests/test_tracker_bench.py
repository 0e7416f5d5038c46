"""NMPC timing benchmark (SPEC §5 targets), opt-in because it JIT-compiles and takes minutes.

Run with ``FISHEXP_BENCH=1 .venv/bin/pytest tests/test_tracker_bench.py -s``: Np = 15 on the
physical preset (delta = 1 s, 120 s) and on the paper preset (delta = 0.1 s, 5 s), every solver
with and without JIT (compiled code cached in ``$FISHEXP_BENCH_CACHE`` or a temporary directory).
Targets on the 2-core machine: median RTI step <= 1 ms, best converged solver <= 6 ms.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from test_tracker import paper, physical

from fishexp.tracker import simulate_closed_loop, track_metrics

pytestmark = pytest.mark.skipif(not os.environ.get("FISHEXP_BENCH"), reason="set FISHEXP_BENCH=1")


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    env = os.environ.get("FISHEXP_BENCH_CACHE")
    return Path(env) if env else tmp_path_factory.mktemp("jit")


@pytest.mark.parametrize("which", ["physical", "paper"])
def test_solver_timings(which, cache):
    medians = {}
    for solver in ("ipopt", "fatrop", "rti"):
        for jit in (False, True):
            if which == "physical":
                pr, ref = physical(solver, duration=120.0, horizon_steps=15, substeps=4,
                                   jit=jit, cache_dir=cache)
            else:
                pr, ref = paper(solver, duration=5.0, horizon_steps=15, jit=jit, cache_dir=cache)
            res = simulate_closed_loop(pr, ref, np.random.default_rng(0))
            m = track_metrics(pr, res)
            it = [r["iterations"] for r in res.solver_log]
            medians[solver, jit] = m["solve_time_median_s"]
            print(  # the benchmark's report
                f"{which} {solver:6s} jit={jit!s:5s} median {m['solve_time_median_s'] * 1e3:6.2f} ms"
                f"  p95 {m['solve_time_p95_s'] * 1e3:6.2f} ms  iterations median {np.median(it):.0f}"
                f"  build {res.build_time_s:5.2f} s (compile {res.compile_time_s:5.2f} s)"
                f"  rmse {m['rmse_position'] * 100:.2f} cm, late {m['rmse_position_late'] * 100:.2f} cm"
                f"  failures {m['solver_failures']}"
            )
            assert m["solver_failures"] == 0
    assert min(medians["rti", False], medians["rti", True]) <= 1e-3
    assert min(medians["ipopt", True], medians["fatrop", True]) <= 6e-3
