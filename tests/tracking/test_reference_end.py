"""Issue 10 on the tracker: past the plan's end the reference keeps swimming (SPEC §5), and the
tracking metrics are scored over the plan's [0, T]."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fishexp import build
from fishexp.model import alpha_to_u, rk4_step
from fishexp.tracking.reference import continue_plan
from tests.helpers import fish, paper_alpha, spec_of, weave_alpha

PAPER = fish("paper_literal")


def _plan_columns(duration: float) -> dict[str, np.ndarray]:
    """plan.csv-like columns of an open-loop run of the controller model under weave_alpha."""
    def f(x, p):
        return np.asarray(PAPER.rhs_inputs(x, p, "alpha"), dtype=float)

    t = np.arange(0.0, duration + 0.05, 0.1)
    xs = [np.array([0.6, 0, 0, 1.0, 1.0, 0])]
    for tk in t[:-1]:
        xs.append(rk4_step(f, xs[-1], weave_alpha(tk), 0.1, 4))
    x = np.array(xs)
    a = np.array([weave_alpha(tk) for tk in t])
    u1, u2 = alpha_to_u(a[:, 0], a[:, 1])
    return {"t": t, "vx": x[:, 0], "vy": x[:, 1], "omega": x[:, 2], "X": x[:, 3], "Y": x[:, 4],
            "psi": x[:, 5], "alpha0": a[:, 0], "alpha_a": a[:, 1], "u1": u1, "u2": u2}


def test_reference_continues_through_the_model():
    plan = _plan_columns(1.0)
    out = continue_plan(plan, PAPER, 0.1, 4, 0.5)
    assert out["t"].size == plan["t"].size + 5
    np.testing.assert_allclose(np.diff(out["t"]), 0.1)
    x = np.array([plan[k][-1] for k in ("vx", "vy", "omega", "X", "Y", "psi")])
    a_last = np.array([plan["alpha0"][-1], plan["alpha_a"][-1]])
    for _ in range(5):
        x = rk4_step(lambda xx, p: np.asarray(PAPER.rhs(xx, *p), dtype=float), x, a_last, 0.1, 4)
    assert out["X"][-1] == pytest.approx(x[3], abs=1e-12)
    assert out["psi"][-1] == pytest.approx(x[5], abs=1e-12)
    np.testing.assert_array_equal(out["X"][: plan["t"].size], plan["X"])


def test_reference_from_plan_swims_or_holds():
    plan = _plan_columns(1.0)
    spec = spec_of(model={"preset": "paper_literal"}, plan={"inputs": "alpha", "horizon": 1.0},
                   track={"horizon": 0.5, "sample_time": 0.1})
    swim = build.reference_from_plan(spec, plan)
    hold = build.reference_from_plan(spec.model_copy(update={"track": spec.track.model_copy(
        update={"reference_end": "hold"})}), plan)
    assert hold.t_end == pytest.approx(1.0)
    assert swim.t_end >= 1.0 + 0.5 + 0.1  # the last prediction horizon is covered
    assert np.allclose(swim.pose(plan["t"]), hold.pose(plan["t"]))
    assert not np.allclose(swim.pose(1.4), hold.pose(1.4))


def test_metrics_score_over_the_plans_horizon():
    case = paper_alpha(duration=1.0)
    res = case.with_(plant=PAPER).run()
    m_all = case.metrics(res)
    m_half = case.metrics(res, score_until=0.5)
    pos = np.hypot(res.err[:, 0], res.err[:, 1])
    keep = res.t <= 0.5 + 1e-12
    assert m_half["rmse_position"] == pytest.approx(math.sqrt(np.mean(pos[keep] ** 2)), rel=1e-12)
    assert m_half["final_position_error"] == pytest.approx(pos[keep][-1], rel=1e-12)
    assert m_all["rmse_position"] == pytest.approx(math.sqrt(np.mean(pos**2)), rel=1e-12)
    # The effort too is scored over [0, T] (SPEC §5), the violations over every row.
    n = int(np.count_nonzero(keep))
    u = np.stack([res.u1, res.u2], axis=1)
    stage = np.einsum("ij,jk,ik->i", u, np.asarray(case.problem.R), u)
    assert m_half["control_effort"] == pytest.approx(float(np.sum(stage[: n - 1] * np.diff(res.t)[: n - 1])),
                                                     rel=1e-12)
    assert m_half["control_effort"] < m_all["control_effort"]
    assert m_half["max_input_violation"] == m_all["max_input_violation"]
    k = case.steps_per_sample
    a = np.stack([res.alpha0[:-1:k], res.alpha_a[:-1:k]], 1)
    assert m_all["max_alpha_rate"] == pytest.approx(np.abs(np.diff(a, axis=0)).max() / 0.1)
