"""The ``plan`` section of a spec (SPEC §4, §6)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator

from fishexp.config.base import Spec, Weight2, diag_weight, divides, non_negative_weights, with_sibling


class InitialStateSpec(Spec):
    X: float = Field(1.5, description="initial position X [m]")
    Y: float = Field(0.5, description="initial position Y [m]")
    psi: float = Field(0.0, description="initial heading [rad]")
    vx: float = Field(0.0, description="initial surge speed [m/s]")
    vy: float = Field(0.0, description="initial sway speed [m/s]")
    omega: float = Field(0.0, description="initial yaw rate [rad/s]")
    alpha0_deg: float = Field(0.0, description="initial tail bias [deg]")
    alpha_a_deg: float = Field(15.0, description="initial tail amplitude [deg]")


class PlanSpec(Spec):
    method: Literal["pto", "direct"] = Field("pto", description="pto (paper) or direct (IPOPT)")
    descent: Literal["newton", "riccati"] = Field("newton", description="PTO descent metric")
    inputs: Literal["alpha", "u"] = Field(
        "alpha", description="input parametrisation (default: alpha for corrected, u for paper_literal)"
    )
    horizon: float = Field(5.0, gt=0, description="planning horizon T [s]")
    dt: float = Field(0.1, gt=0, description="sample interval [s]; must divide the horizon")
    substeps: int = Field(8, ge=1, description="RK4 sub-steps per dt")
    harmonics: int = Field(20, ge=1, le=200, description="K: k_i in 0..K, (K+1)^2 coefficients")
    ergodic_weight: float = Field(20.0, gt=0, description="q of eq. 20")
    control_weight: Weight2 = Field(0.01, description="R of eq. 20: a scalar (R = r I) or its diagonal")
    barrier_weight: float = Field(1000.0, ge=0, description="weight of the box, rate and domain barrier")
    domain_barrier: bool = Field(True, description="penalise leaving the domain (the basis is blind to it)")
    initial_state: InitialStateSpec = Field(default_factory=InitialStateSpec)
    max_iterations: int = Field(100, ge=1, description=(
        "iteration limit of pto (and of the pto plan direct starts from); direct's IPOPT gets "
        "max(500, 10 x this): an interior point method needs more iterations than pto"))
    tolerance: float = Field(1e-6, gt=0, description="stop when |directional derivative| falls below")
    input_margin: float = Field(
        0.0, ge=0, lt=0.5, description="fraction of each input box width the plan leaves free on both sides "
        "(authority the tracker keeps to catch up and to absorb model mismatch)")
    u_box_margin: float | tuple[float, float] | None = Field(
        None, description="with constraints.u_box_in_alpha: fraction of the u1 and u2 box widths the plan "
        "leaves free on both sides (a scalar: both; default: input_margin); the tracker's authority to turn")
    k_moment: Literal["simplified", "plant"] = Field(
        "simplified", description="K_moment of the planner's model: the simplified constant (the paper) "
        "or the plant's law affine in |alpha0| (eq. 17), so the plan is one the plant can swim")
    rate_margin: float = Field(
        0.0, ge=0, lt=0.5, description="fraction of the rate box width the plan leaves free on both sides")
    starts: int | None = Field(
        None, ge=1, description="multi-start (PTO, and direct on short horizons): initial guesses "
        "tried (default: 8, fewer on long horizons)"
    )
    jit: bool = Field(True, description="compile the planner's step functions with gcc (cached on disk; "
                      "falls back to CasADi's VM when no compiler works)")
    workers: int | None = Field(
        None, ge=1, description="processes the planner's candidates (multi-start, global search, direct's "
        "starts) run on; the plan is the same for any count (default: this machine's cores, one inside "
        "a sweep's or Dask's workers)")

    _w = field_validator("control_weight")(classmethod(lambda cls, v: non_negative_weights(v)))

    @field_validator("dt")
    @classmethod
    def _dt(cls, v: float, info: ValidationInfo) -> float:
        horizon = info.data.get("horizon")
        if horizon is not None:
            if v > horizon:
                raise ValueError(with_sibling("horizon", f"dt = {v} is larger than the horizon {horizon}"))
            if not divides(v, horizon):
                raise ValueError(with_sibling("horizon", f"dt = {v} does not divide the horizon {horizon}"))
        return v

    @field_validator("u_box_margin")
    @classmethod
    def _u_box_margin(cls, v: float | tuple[float, float] | None) -> float | tuple[float, float] | None:
        if v is not None and not all(0 <= x < 0.5 for x in ([v] if isinstance(v, int | float) else v)):
            raise ValueError(f"margins must be in [0, 0.5), got {v}")
        return v

    @property
    def R(self) -> np.ndarray:
        return diag_weight(self.control_weight, 2)

    @property
    def samples(self) -> int:
        return round(self.horizon / self.dt)
