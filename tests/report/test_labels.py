"""What the figures and pages say: the input figures draw the boxes the planner or tracker
enforces, and only those (a box drawn but not enforced, the eq. 45 u box of an alpha plan
without ``u_box_in_alpha``, reads as a violation); metrics carry their units."""

from __future__ import annotations

from pathlib import Path

from fishexp.config import load_spec
from fishexp.report.figures import _bounds


def test_an_alpha_run_without_the_u_box_draws_only_the_alpha_box(experiments: Path) -> None:
    spec = load_spec(experiments / "physical.yaml")
    assert not spec.constraints.u_box_in_alpha
    assert set(_bounds(spec, "alpha")) == {"alpha0", "alpha_a"}


def test_the_u_box_is_drawn_where_it_is_enforced(experiments: Path) -> None:
    spec = load_spec(experiments / "paper.yaml")  # alpha inputs with the u box on u(alpha)
    assert spec.constraints.u_box_in_alpha
    boxes = _bounds(spec, "alpha")
    assert set(boxes) == {"alpha0", "alpha_a", "u1", "u2"} and boxes["u2"] == spec.constraints.u2
    u_spec = load_spec(experiments / "physical.yaml", ["plan.inputs=u", "track.inputs=u"])
    assert set(_bounds(u_spec, "u")) == {"u1", "u2"}


def test_metrics_carry_their_units() -> None:
    from fishexp.report.formatting import unit_of, with_unit

    assert with_unit("track.rmse_position") == "track.rmse_position [m]"
    assert unit_of("plan.solve_time_s") == "s" and unit_of("explore.hotspot_error_final_m") == "m"
    assert unit_of("simulate.steady_speed") == "m/s" and unit_of("track.rmse_heading") == "rad"
    assert with_unit("plan.ergodic_metric") == "plan.ergodic_metric"  # dimensionless
