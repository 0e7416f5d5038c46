"""The route a physical-size plan takes (N = 600: the global search, then the O(N) structured
newton polish; no condensed matrix, no dense QP, one BLAS thread) gives a true, feasible plan
that swims the PDF: checked independently from the files `fishexp plan` writes (E recomputed
from plan.csv by quadrature, re-integration of every row, boxes, domain). Slow (a 5-minute plan),
still run by ``make test``."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from typer.testing import CliRunner

import fishexp
from fishexp import build
from fishexp.cli import app
from fishexp.csvio import read_csv
from fishexp.planning import search
from tests.helpers import EXPERIMENTS, check_written_plan


@pytest.mark.slow
def test_physical_plan_of_600_samples(tmp_path) -> None:
    spec = fishexp.load_spec(EXPERIMENTS / "physical.yaml")
    problem, options = build.plan_problem(spec), build.plan_options(spec)
    n = problem.n_intervals
    assert n == 600
    # The default options take the long-horizon route.
    assert search.use_search(problem, options) and n >= options.structured.min_n
    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["plan", str(EXPERIMENTS / "physical.yaml"), "--out", str(out), "-q"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())["plan"]
    # What the search did is recorded.
    assert isinstance(m["initial_guess"], str) and m["initial_guess"]
    assert [s["harmonics"] for s in m["stages"]][-1] <= spec.plan.harmonics
    assert m["iterations"] + m["search_iterations"] <= spec.plan.max_iterations
    # Independent checks of the written plan.
    plan = read_csv(out / "plan.csv")
    check_written_plan(plan, spec, m["ergodic_metric"])
    assert m["max_input_violation"] == 0 and m["max_rate_violation"] == 0 and m["max_domain_violation"] == 0
    # The good basin (issue 11): a long path, not the slow circle around the peak (6.8 m).
    path = float(np.sum(np.hypot(np.diff(plan["X"]), np.diff(plan["Y"]))))
    assert m["path_length_m"] == pytest.approx(path, rel=1e-6) and path >= 12.0
    assert m["ergodic_metric"] < 1e-4
    # The polish is a monotone descent from the search's winner.
    J = read_csv(out / "plan_iterations.csv")["objective"]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(J))
    assert np.all(np.diff(plan["t"]) > 0) and plan["t"][-1] == pytest.approx(spec.plan.horizon)


def test_a_riccati_plan_through_its_coarse_polish_is_a_true_plan_in_its_boxes(tmp_path) -> None:
    # riccati's search hands its finalists through the coarse polish (regrid there and back) and
    # its own unsaturated projection; the written plan is checked as the newton one above.
    sets = ["plan.horizon=100", "plan.harmonics=8", "plan.max_iterations=80", "plan.descent=riccati"]
    spec = fishexp.load_spec(EXPERIMENTS / "physical.yaml", sets)
    out = tmp_path / "run"
    args = ["plan", str(EXPERIMENTS / "physical.yaml"), "--out", str(out), "-q"]
    res = CliRunner().invoke(app, [*args, *itertools.chain.from_iterable(("--set", s) for s in sets)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())["plan"]
    assert "descent: riccati" in (out / "config.yaml").read_text()
    assert m["stages"][-1]["coarse_polish"] is True
    check_written_plan(read_csv(out / "plan.csv"), spec, m["ergodic_metric"])
