"""The route a physical-size plan takes (N = 600: adjoint-sweep condensing, barrier-only bounds
above the QP size, threaded BLAS above the single-thread limit) gives a true, feasible,
converging plan. Slow (a 5-minute plan), still run by ``make test``."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import fishexp
from fishexp import build
from fishexp.planning.condensing import choose_route
from tests.helpers import EXPERIMENTS, plan_reintegration_error


@pytest.mark.slow
def test_physical_plan_of_600_samples() -> None:
    spec = fishexp.load_spec(EXPERIMENTS / "physical.yaml")
    problem, options = build.plan_problem(spec), build.plan_options(spec)
    n = problem.n_intervals
    assert n == 600
    # The default options take the long-horizon route: sweeps, no dense QP, threaded BLAS.
    rows = (spec.plan.harmonics + 1) ** 2
    assert choose_route(options.condensing, n, rows, 4, options.sweep_min_n) == "sweep"
    assert 2 * n > options.qp_max_variables and n > options.single_thread_max_n
    seen: list[dict[str, float]] = []
    plan = fishexp.plan(spec, callback=seen.append)
    m = plan.metrics
    J = [h["objective"] for h in seen]
    assert J[-1] < 0.5 * J[0] and all(b <= a + 1e-12 for a, b in itertools.pairwise(J))
    assert m["max_input_violation"] == 0 and m["max_rate_violation"] == 0 and m["max_domain_violation"] == 0
    assert m["ergodic_metric"] < 1e-3
    cols = plan.columns()
    assert plan_reintegration_error(cols, spec) < 5e-4
    assert np.all(np.diff(cols["t"]) > 0) and cols["t"][-1] == pytest.approx(spec.plan.horizon)
