"""The ``track`` section of a spec (SPEC §5, §6)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from fishexp.config.base import (
    FrozenDict,
    Pair,
    Spec,
    Weight2,
    Weight3,
    at_path,
    divides,
    non_negative_weights,
    with_sibling,
)
from fishexp.config.physics import ParamsSpec

#: The most plant steps a closed loop (or ``fishexp simulate``) writes: ~0.2 GB of columns.
MAX_ROWS = 2_000_000
#: ``track.sim_dt`` by default: the control period over this many plant RK4 steps.
PLANT_STEPS_PER_DELTA = 20


class OffsetSpec(Spec):
    X: float = Field(0.0, description="[m]")
    Y: float = Field(0.0, description="[m]")
    psi: float = Field(0.0, description="[rad]")


_TABLE_I = tuple(ParamsSpec.model_fields)


class MismatchSpec(Spec):
    k_force: float = Field(1.0, gt=0, description="plant K_force = this x model.k_force")
    k_moment: float = Field(1.0, gt=0, description="plant K_moment law scaled by this factor")
    params: dict[str, float] = Field(
        default_factory=dict, description="scale factors on Table I values of the plant"
    )

    @field_validator("params")
    @classmethod
    def _names(cls, v: dict[str, float]) -> dict[str, float]:
        for name, factor in v.items():
            if name not in _TABLE_I:
                raise at_path(name, f"not a Table I parameter (one of {', '.join(_TABLE_I)})")
            if not factor > 0:
                raise at_path(name, f"scale factor must be positive, got {factor}")
        return FrozenDict(v)


class NoiseSpec(Spec):
    """Standard deviations of Gaussian measurement noise on the state the controller sees."""

    vx: float = Field(0.0, ge=0, description="[m/s]")
    vy: float = Field(0.0, ge=0, description="[m/s]")
    omega: float = Field(0.0, ge=0, description="[rad/s]")
    X: float = Field(0.0, ge=0, description="[m]")
    Y: float = Field(0.0, ge=0, description="[m]")
    psi: float = Field(0.0, ge=0, description="[rad]")

    @property
    def std(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.omega, self.X, self.Y, self.psi])


EstimatorState = Literal["k_moment", "k_moment_slope", "yaw_bias", "current"]
DEFAULT_EKF_STATES: tuple[EstimatorState, ...] = ("k_moment", "k_moment_slope")
Std6 = float | tuple[float, float, float, float, float, float]


_YAW_UNIT = ("in units of the largest tail yaw acceleration the input box allows (about 10.6 rad/s^2 on "
             "the paper spec, 0.17 on the physical one), so one number suits both presets")


class EkfInitialStdSpec(Spec):
    """Prior standard deviation of each estimator state."""

    k_moment: float = Field(0.1, ge=0, description="K_m at |alpha0| = 25 deg [-]")
    k_moment_slope: float = Field(0.01, ge=0, description="dK_m/d|alpha0| [1/deg]")
    yaw_bias: float = Field(0.1, ge=0, description=f"yaw acceleration bias on domega/dt, {_YAW_UNIT}")
    current: float = Field(0.02, ge=0, description="each component of the current [m/s]")


class EkfRandomWalkStdSpec(Spec):
    """Random-walk standard deviation per sqrt(s) of each estimator state."""

    k_moment: float = Field(0.02, ge=0, description="K_m at |alpha0| = 25 deg [1/sqrt(s)]")
    k_moment_slope: float = Field(1e-3, ge=0, description="dK_m/d|alpha0| [1/(deg sqrt(s))]")
    yaw_bias: float = Field(0.05, ge=0, description=f"yaw acceleration bias per sqrt(s), {_YAW_UNIT}")
    current: float = Field(0.002, ge=0, description="each component of the current [m/s/sqrt(s)]")


class EkfSpec(Spec):
    """The offset-free NMPC's extended Kalman filter (``track.estimator: ekf``, SPEC §5)."""

    states: tuple[EstimatorState, ...] = Field(
        default_factory=lambda: tuple(DEFAULT_EKF_STATES), min_length=1,
        description="what the filter estimates: k_moment (K_m at |alpha0| = 25 deg), k_moment_slope "
        "(dK_m/d|alpha0| per deg: with k_moment the plant's affine law), yaw_bias (rad/s^2 on "
        "domega/dt), current (m/s on dX/dt, dY/dt)")
    initial_std: EkfInitialStdSpec = Field(default_factory=EkfInitialStdSpec)
    random_walk_std: EkfRandomWalkStdSpec = Field(default_factory=EkfRandomWalkStdSpec)
    process_std: Std6 = Field(
        (1e-3, 1e-3, 1e-2, 1e-4, 1e-4, 1e-3),
        description="model error per sqrt(s) on vx, vy, omega, X, Y, psi")
    measurement_std: Std6 = Field(
        (1e-5, 1e-5, 1e-4, 1e-6, 1e-6, 1e-5),
        description="floor of the measurement std on the six states (track.noise is added in quadrature)")
    filtered_state: bool = Field(True, description="the NMPC starts from the filtered state "
                                 "(false: from the raw measurement)")
    smoothing_deg: float = Field(
        2.0, ge=0, description="|alpha0| in the predicted K_m law smoothed as sqrt(alpha0^2 + eps^2), eps "
        "in deg: eq. 17's K_m < 0 below 0.88 deg makes the yaw moment non-monotone (a trap at 0.44 deg)")

    @field_validator("states")
    @classmethod
    def _distinct(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(dict.fromkeys(v))

    @field_validator("process_std", "measurement_std")
    @classmethod
    def _non_negative(cls, v: Std6) -> Std6:
        if any(x < 0 for x in ([v] if isinstance(v, int | float) else v)):
            raise ValueError(f"standard deviations must be >= 0, got {v}")
        return v


class TrackSpec(Spec):
    inputs: Literal["alpha", "u"] = Field("alpha", description="input parametrisation (default: as the plan)")
    horizon: float = Field(15.0, gt=0, description="prediction horizon Tp [s]")
    control_horizon: float | None = Field(None, gt=0, description="Tc <= Tp [s]; default Tp")
    sample_time: float = Field(1.0, gt=0, description="control period delta [s]")
    substeps: int | None = Field(
        4, ge=1, description="RK4 sub-steps per delta in the prediction; null: the fewest that are stable "
        "at the top speed the input box allows (fast paper_literal fish need 10-20)")
    Q: Weight3 = Field(0.9, description="weight of [e_X, e_Y, e_psi]: scalar or diagonal")
    R: Weight2 = Field(0.001, description="weight of u = (u1, u2) (eq. 43): scalar or diagonal")
    solver: Literal["ipopt", "fatrop", "rti"] = Field("ipopt", description="NMPC solver")
    jit: bool = Field(False, description="compile the solver with gcc (cached on disk)")
    sim_dt: float | None = Field(None, gt=0,
                                 description=f"plant RK4 step [s]; default delta/{PLANT_STEPS_PER_DELTA}")
    duration: float | None = Field(None, gt=0, description="closed loop [s]; default plan horizon")
    initial_offset: OffsetSpec = Field(default_factory=OffsetSpec)
    mismatch: MismatchSpec = Field(default_factory=MismatchSpec)
    current: Pair = Field((0.0, 0.0), description="uniform water current (cx, cy) [m/s]")
    noise: NoiseSpec = Field(default_factory=NoiseSpec)
    max_consecutive_failures: int = Field(5, ge=1, description="failed NMPC solves in a row a run "
                                          "tolerates (one more fails it)")
    tol: float = Field(1e-6, gt=0, description="convergence tolerance of ipopt and fatrop")
    rti_iterations: int = Field(1, ge=1, description="rti: Gauss-Newton QPs per control step (1 = pure RTI)")
    rti_regularization: float = Field(
        0.0, ge=0, description="rti: Levenberg-Marquardt damping rho I added to the Gauss-Newton Hessian "
        "(0 = plain RTI; 0.2 tracked best on the physical preset, see benchmarks/README.md)")

    estimator: Literal["none", "ekf"] = Field(
        "none", description="offset-free NMPC: none (the paper's controller) or ekf (an extended Kalman "
        "filter of the plant mismatch, track.ekf, that the NMPC predicts with)")
    ekf: EkfSpec = Field(default_factory=EkfSpec)
    reference_end: Literal["swim", "hold"] = Field(
        "swim", description="past the plan's end the reference keeps swimming (the plan's last inputs "
        "held through the planner's model, SPEC §5) or holds the final pose (the old behaviour)")

    _q = field_validator("Q", "R")(classmethod(lambda cls, v: non_negative_weights(v)))

    @property
    def plant_step(self) -> float:
        """``sim_dt``, or its default when left out."""
        return self.sim_dt if self.sim_dt is not None else self.sample_time / PLANT_STEPS_PER_DELTA

    @model_validator(mode="after")
    def _horizons(self) -> TrackSpec:
        if not divides(self.sample_time, self.horizon) or self.sample_time > self.horizon:
            raise at_path("sample_time", with_sibling(
                "horizon", f"{self.sample_time} does not divide the horizon {self.horizon}"))
        if self.control_horizon is not None:
            if self.control_horizon > self.horizon + 1e-12:
                raise at_path("control_horizon", f"{self.control_horizon} is longer than the prediction "
                          f"horizon {self.horizon}")
            if not divides(self.sample_time, self.control_horizon):
                raise at_path("control_horizon", f"sample_time {self.sample_time} does not divide "
                          f"{self.control_horizon}")
        if self.sim_dt is not None and (self.sim_dt > self.sample_time
                                        or not divides(self.sim_dt, self.sample_time)):
            raise at_path("sim_dt", f"{self.sim_dt} does not divide sample_time {self.sample_time}")
        sim_dt = self.plant_step
        if self.duration is not None and not divides(sim_dt, self.duration):
            # (the closed loop would silently run a rounded duration, or no step at all)
            raise at_path("duration", f"{self.duration} is not a multiple of the plant step "
                          f"track.sim_dt = {sim_dt:g}")
        if self.duration is not None and self.duration / sim_dt > MAX_ROWS:
            raise at_path("duration", f"{self.duration:g} s is {self.duration / sim_dt:.3g} plant steps of "
                          f"track.sim_dt = {sim_dt:g} s (at most {MAX_ROWS:.0e} rows in track.csv)")
        return self
