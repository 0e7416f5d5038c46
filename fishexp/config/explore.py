"""Spec sections of online exploration (SPEC §10): the unknown field, the sensor, the estimator,
the target density and the exploration strategy. All optional for the other commands;
``fishexp explore`` needs ``field``."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from fishexp.config.base import Pair, Spec, at_path
from fishexp.config.grids import load_field_grid


class PeakSpec(Spec):
    amplitude: float = Field(description="height above the background (may be negative: a cold spot)")
    centre: Pair = Field(description="centre [m], inside the domain")
    scale: float = Field(gt=0, description="width s of a exp(-|p - c|^2 / (2 s^2)) [m]")


class RandomPeaksSpec(Spec):
    n_peaks: int = Field(3, ge=1, le=50, description="number of peaks, drawn from the spec's seed")
    amplitude: Pair = Field((2.0, 6.0), description="uniform range of the amplitudes")
    scale: Pair = Field((0.2, 0.5), description="uniform range of the widths [m]")

    @field_validator("amplitude", "scale")
    @classmethod
    def _range(cls, v: Pair, info: ValidationInfo) -> Pair:
        if not v[0] <= v[1]:
            raise ValueError(f"range [{v[0]}, {v[1]}]: the low end must not exceed the high end")
        if info.field_name == "scale" and not v[0] > 0:
            raise ValueError(f"widths must be positive, got {v[0]}")
        return v


class FieldSpec(Spec):
    """The true scalar field f(X, Y); the estimator and the planner never see it."""

    kind: Literal["peaks", "grid", "random"] = Field("peaks", description="peaks | grid (file) | random")
    background: float = Field(15.0, description="value far from every peak")
    # (tuples, not lists: a spec is immutable all the way down)
    peaks: tuple[PeakSpec, ...] = Field(default_factory=tuple, description="kind peaks: the peaks")
    random: RandomPeaksSpec = Field(default_factory=RandomPeaksSpec, description="kind random")
    file: str | None = Field(None, description="kind grid: a .npy or .csv file, relative to the spec")

    @field_validator("file")
    @classmethod
    def _load(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is None:
            return v
        base = Path((info.context or {}).get("base_dir", "."))
        path = Path(v).expanduser()
        path = path if path.is_absolute() else base / path
        load_field_grid(path)
        return str(path.resolve())

    @model_validator(mode="after")
    def _kind(self) -> FieldSpec:
        if self.kind == "peaks" and not self.peaks:
            raise at_path("peaks", "kind peaks needs at least one peak")
        if self.kind == "grid" and self.file is None:
            raise at_path("file", "kind grid needs a file")
        return self


class SensorSpec(Spec):
    noise: float = Field(0.05, ge=0, description="standard deviation of the reading noise (0: none)")
    period: float = Field(1.0, gt=0, description="time between readings [s], a multiple of track.sim_dt")


class EstimateSpec(Spec):
    kernel: Literal["rbf", "matern52"] = Field("rbf", description="Gaussian-process kernel")
    length_scale: float = Field(0.4, gt=0, description="kernel length scale [m] (start value when fitted)")
    signal_std: float | None = Field(None, gt=0, description="kernel amplitude; null: the readings' spread")
    noise_std: float | None = Field(None, gt=0, description="noise of the GP; null: sensor.noise")
    fit: bool = Field(False, description="fit the hyperparameters (marginal likelihood) at each replan")
    grid: tuple[int, int] = Field((60, 20), description="estimate grid: points along X and Y")
    thin: float = Field(0.1, ge=0, description="readings are averaged in square bins of this side [m] "
                        "before a fit (a bin of n readings counts with noise variance noise^2 / n); 0: off")
    max_readings: int = Field(400, ge=10, description="at most this many (binned) readings enter a fit: "
                              "the bins are doubled until they fit (along-track readings repeat)")

    @field_validator("grid")
    @classmethod
    def _grid(cls, v: tuple[int, int]) -> tuple[int, int]:
        if min(v) < 2 or max(v) > 1000:
            raise ValueError(f"grid {list(v)}: need 2 to 1000 points per side")
        return v


class TargetSpec(Spec):
    kind: Literal["ucb", "variance", "argmax"] = Field("ucb", description="the density the planner covers")
    beta: float = Field(2.0, ge=0, description="ucb: weight of the posterior std")
    floor: float = Field(0.05, ge=0, le=1, description="share of a uniform density mixed in")
    variance_share: float = Field(
        0.0, ge=0, le=1, description="share of the normalised posterior variance mixed in (coverage where "
        "the map is unknown); the target is (1 - floor - variance_share) g + variance_share v + floor u")
    samples: int = Field(256, ge=1, le=4096, description="argmax: joint posterior samples per target")
    smooth: float = Field(0.1, ge=0, description="argmax: Gaussian blur of the sample histogram [m]")

    @model_validator(mode="after")
    def _shares(self) -> TargetSpec:
        if self.floor + self.variance_share > 1.0 + 1e-12:
            raise at_path("variance_share", f"floor + variance_share = {self.floor + self.variance_share:g} "
                          "exceeds 1")
        return self


Strategy = Literal["ergodic", "lawnmower", "static", "greedy"]


class ExploreSpec(Spec):
    strategy: Strategy = Field("ergodic", description="ergodic | lawnmower | static | greedy")
    duration: float = Field(600.0, gt=0, description="exploration time [s] (replaces track.duration)")
    replan_period: float = Field(30.0, gt=0, description="time between replans [s], <= horizon")
    horizon: float = Field(90.0, gt=0, description="each plan's horizon [s] (replaces plan.horizon)")
    memory: bool = Field(True, description="score the path already travelled plus the new plan")
    localize_radius: float = Field(0.2, gt=0, description="hotspot found within this distance [m]")
    row_spacing: float | None = Field(None, gt=0, description="lawnmower rows [m]; null: the narrowest "
                                      "that finishes within the duration, not below 2 localize_radius")
    replan_iterations: int = Field(
        20, ge=1, description="PTO iterations of each warm-started replan (real time: a fifth of the replan "
        "period); the first, cold plan gets plan.max_iterations")
    static_polish_iterations: int = Field(
        10, ge=0, description="static: PTO iterations over the whole duration that polish the plan built "
        "by receding horizon on the uniform density (0: none)")

    @model_validator(mode="after")
    def _periods(self) -> ExploreSpec:
        if self.replan_period > self.horizon:
            raise at_path("replan_period", f"{self.replan_period} is longer than the horizon {self.horizon}")
        if self.replan_period > self.duration:
            raise at_path("replan_period",
                          f"{self.replan_period} is longer than the duration {self.duration}")
        return self

