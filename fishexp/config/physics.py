"""Spec sections of the fish, its domain and target PDF, and the input limits (SPEC §1-3, §6)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from fishexp.config.base import Pair, Spec, at_path, ordered
from fishexp.config.grids import load_grid


class ParamsSpec(Spec):
    """Paper Table I (SI units; added masses negative by the hydrodynamic-derivative convention)."""

    m_b: float = Field(0.311, gt=0, description="body mass [kg]")
    m_ax: float = Field(-0.0621, description="added mass along x [kg] (hydrodynamic derivative)")
    m_ay: float = Field(-0.2299, description="added mass along y [kg] (hydrodynamic derivative)")
    J_bz: float = Field(5.0797e-4, gt=0, description="body inertia about z [kg m^2]")
    J_az: float = Field(-1.0413e-4, description="added inertia about z [kg m^2]")
    L: float = Field(0.08, gt=0, description="tail length [m]")
    d: float = Field(0.025, gt=0, description="tail depth [m]")
    c: float = Field(0.07, gt=0, description="body centre to tail joint [m]")
    rho: float = Field(1000.0, gt=0, description="water density [kg/m^3]")
    S: float = Field(0.0108, gt=0, description="body reference area [m^2]")
    C_D: float = Field(0.386, gt=0, description="drag coefficient [-]")
    C_L: float = Field(4.50, ge=0, description="lift coefficient [-]")
    K_D: float = Field(7.82e-4, gt=0, description="drag moment coefficient [kg m^2]")

    @model_validator(mode="after")
    def _positive_inertia(self) -> ParamsSpec:
        if self.m_b - self.m_ax <= 0:
            raise at_path("m_ax", "m_b - m_ax must be positive")
        if self.m_b - self.m_ay <= 0:
            raise at_path("m_ay", "m_b - m_ay must be positive")
        if self.J_bz - self.J_az <= 0:
            raise at_path("J_az", "J_bz - J_az must be positive")
        return self


class KMomentSpec(Spec):
    offset: float = Field(-0.0074, description="k0 of eq. 17, K_m = k0 + k1 |alpha0 in deg| (plant)")
    slope_per_deg: float = Field(0.008432, description="k1 of eq. 17 [1/deg] (plant)")
    simplified: float = Field(
        0.2034, description="constant K_m of planner and controller (mean over |alpha0| in [0, 50] deg)"
    )


class ModelSpec(Spec):
    preset: Literal["paper_literal", "corrected"] = Field(
        "corrected", description="paper_literal: eqs. 14-16 as printed; corrected: dimensionally consistent"
    )
    tail_frequency: float = Field(2 * math.pi, gt=0, description="tail-beat frequency w_a [rad/s]")
    k_force: float = Field(1.0, gt=0, description="K_force scaling [-]")
    k_moment: KMomentSpec = Field(default_factory=KMomentSpec)
    params: ParamsSpec = Field(default_factory=ParamsSpec)
    eps_v: float = Field(1e-3, gt=0, description="speed smoothing in V = sqrt(vx^2 + vy^2 + eps_v^2) [m/s]")
    eps_w: float = Field(1e-3, gt=0, description="yaw-rate smoothing of omega |omega| [rad/s]")


class DomainSpec(Spec):
    size: Pair = Field((6.0, 2.0), description="domain [0, L1] x [0, L2], sides [m]")

    @field_validator("size")
    @classmethod
    def _positive(cls, v: Pair) -> Pair:
        for i, side in enumerate(v):
            if not side > 0:
                raise ValueError(f"side {i + 1} is {side}: domain sides must be positive")
        return v


Cov = tuple[Pair, Pair]


def check_cov(cov: Cov) -> Cov:
    from fishexp.pdfs import check_cov as rule

    rule(cov)
    return cov


class GaussianSpec(Spec):
    kind: Literal["gaussian"] = "gaussian"
    mean: Pair = Field((3.0, 1.0), description="mean [m]")
    cov: Cov = Field(((0.15, 0.0), (0.0, 0.09)), description="covariance [m^2], 2x2 SPD")

    _cov = field_validator("cov")(classmethod(lambda cls, v: check_cov(v)))


class ComponentSpec(Spec):
    weight: float = Field(gt=0, description="mixture weight (> 0, renormalised)")
    mean: Pair
    cov: Cov

    _cov = field_validator("cov")(classmethod(lambda cls, v: check_cov(v)))


class MixtureSpec(Spec):
    kind: Literal["mixture"] = "mixture"
    components: list[ComponentSpec] = Field(min_length=1)


class UniformSpec(Spec):
    kind: Literal["uniform"] = "uniform"


class GridSpec(Spec):
    kind: Literal["grid"] = "grid"
    file: str = Field(
        description="a .npy or .csv file of values on a regular grid over the domain, "
        "rows = Y (row 0 at Y = 0), columns = X, nodes on the domain's edges; relative to the spec"
    )

    @field_validator("file")
    @classmethod
    def _load(cls, v: str, info: ValidationInfo) -> str:
        base = Path((info.context or {}).get("base_dir", "."))
        path = Path(v).expanduser()
        path = path if path.is_absolute() else (base / path)
        load_grid(path)  # raises ValueError with the reason
        return str(path.resolve())

    def values(self) -> np.ndarray:
        return load_grid(Path(self.file))


PdfSpec = Annotated[
    GaussianSpec | MixtureSpec | UniformSpec | GridSpec, Field(discriminator="kind")
]


class ConstraintsSpec(Spec):
    alpha0_deg: Pair = Field((-50.0, 50.0), description="tail bias box [deg]")
    alpha_a_deg: Pair = Field(
        (1.2, 30.0), description="tail amplitude box [deg]; > 0 (alpha_a = 0 is a stationary point)"
    )
    rate: float = Field(math.pi / 2, gt=0, description="|d alpha0/dt|, |d alpha_a/dt| limit [rad/s] (eq. 44)")
    u1: Pair = Field((0.0013, 0.7038), description="u1 box (eq. 45)")
    u2: Pair = Field((-0.0006, 0.0006), description="u2 box (eq. 45)")
    du1: Pair = Field((-3.0, 3.4), description="du1/dt box [1/s] (eq. 46)")
    du2: Pair = Field((-1.1, 1.2), description="du2/dt box [1/s] (eq. 46)")
    u_box_in_alpha: bool = Field(
        False, description="alpha parametrisation (planner and tracker): also keep u(alpha) inside the u1, "
        "u2 box of eq. 45 (an extra nonlinear constraint)")
    alpha_rates_in_u: bool = Field(
        False, description="u parametrisation (tracker): also bound the implied |d alpha0/dt|, "
        "|d alpha_a/dt| by rate (eq. 44) and alpha inside its box (extra nonlinear constraints)")

    @field_validator("alpha0_deg", "u1", "u2", "du1", "du2")
    @classmethod
    def _order(cls, v: Pair) -> Pair:
        return ordered(v)

    @field_validator("alpha_a_deg")
    @classmethod
    def _amplitude(cls, v: Pair) -> Pair:
        ordered(v)
        if not v[0] > 0:
            raise ValueError("the amplitude's lower bound must be > 0 deg: alpha_a = 0 is a spurious "
                             "stationary point (SPEC §2)")
        return v

    @model_validator(mode="after")
    def _within_eq23(self) -> ConstraintsSpec:
        # u1 = s (3 - 1.5 alpha0^2 - 0.375 s), s = alpha_a^2 (eq. 23, an expansion in the tail
        # angles): thrust grows with the amplitude only while 1.5 alpha0^2 + 0.75 s < 3 (rad^2).
        # Beyond, the fitted model inverts (alpha_a = 300 deg validated, then the NMPC failed).
        a0 = math.radians(max(abs(self.alpha0_deg[0]), abs(self.alpha0_deg[1])))
        aa = math.radians(self.alpha_a_deg[1])
        if 1.5 * a0 * a0 + 0.75 * aa * aa >= 3.0:
            top = math.degrees(math.sqrt(max(3.0 - 1.5 * a0 * a0, 0.0) / 0.75))
            raise at_path("alpha_a_deg", f"up to {self.alpha_a_deg[1]:g} deg with |alpha0| up to "
                          f"{math.degrees(a0):g} deg leaves eq. 23's range, where thrust grows with the "
                          f"amplitude (1.5 alpha0^2 + 0.75 alpha_a^2 < 3 rad^2: alpha_a below {top:.3g} deg "
                          "here)")
        return self

    def box(self, inputs: str) -> Any:
        from fishexp.constraints import InputBox

        if inputs == "alpha":
            return InputBox.alpha(self.alpha0_deg, self.alpha_a_deg, self.rate)
        return InputBox.u(self.u1, self.u2, self.du1, self.du2)
