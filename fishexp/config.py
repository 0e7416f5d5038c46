"""Experiment specs: Pydantic models of every stable key (SPEC §6) and their YAML loading.

Specs are plain YAML mappings, read with safe-loader semantics only (no python tags) and with
duplicate keys refused. Validation problems come out one per line as ``FILE:LINE: key.path:
message``: line numbers are recovered from the YAML node tree. Keys ending in ``_deg`` are in
degrees; the ``*_rad`` properties convert them once.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from fishexp.errors import InputError

Pair = tuple[float, float]

_PATH_TAG = re.compile(r"^\[([A-Za-z0-9_.]+)\] ")


def _at(path: str, message: str) -> ValueError:
    """A ValueError whose message carries a sub-path of the field that failed.

    Cross-field validators can only raise at the level of the model that holds both fields;
    the prefix lets the error formatter point at the exact key anyway."""
    return ValueError(f"[{path}] {message}")


class _Spec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)


def _ordered(v: Pair, what: str = "bounds") -> Pair:
    if not v[0] < v[1]:
        raise ValueError(f"{what} [{v[0]}, {v[1]}]: the low end must be below the high end")
    return v


# ----------------------------------------------------------------------------- model
class ParamsSpec(_Spec):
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
            raise _at("m_ax", "m_b - m_ax must be positive")
        if self.m_b - self.m_ay <= 0:
            raise _at("m_ay", "m_b - m_ay must be positive")
        if self.J_bz - self.J_az <= 0:
            raise _at("J_az", "J_bz - J_az must be positive")
        return self


class KMomentSpec(_Spec):
    offset: float = Field(-0.0074, description="k0 of eq. 17, K_m = k0 + k1 |alpha0 in deg| (plant)")
    slope_per_deg: float = Field(0.008432, description="k1 of eq. 17 [1/deg] (plant)")
    simplified: float = Field(
        0.2034, description="constant K_m of planner and controller (mean over |alpha0| in [0, 50] deg)"
    )


class ModelSpec(_Spec):
    preset: Literal["paper_literal", "corrected"] = Field(
        "corrected", description="paper_literal: eqs. 14-16 as printed; corrected: dimensionally consistent"
    )
    tail_frequency: float = Field(2 * math.pi, gt=0, description="tail-beat frequency w_a [rad/s]")
    k_force: float = Field(1.0, gt=0, description="K_force scaling [-]")
    k_moment: KMomentSpec = Field(default_factory=KMomentSpec)
    params: ParamsSpec = Field(default_factory=ParamsSpec)
    eps_v: float = Field(1e-3, gt=0, description="speed smoothing in V = sqrt(vx^2 + vy^2 + eps_v^2) [m/s]")
    eps_w: float = Field(1e-3, gt=0, description="yaw-rate smoothing of omega |omega| [rad/s]")


# ----------------------------------------------------------------------------- domain and PDF
class DomainSpec(_Spec):
    size: Pair = Field((6.0, 2.0), description="domain [0, L1] x [0, L2], sides [m]")

    @field_validator("size")
    @classmethod
    def _positive(cls, v: Pair) -> Pair:
        for i, side in enumerate(v):
            if not side > 0:
                raise ValueError(f"side {i + 1} is {side}: domain sides must be positive")
        return v


Cov = tuple[Pair, Pair]


def _check_cov(cov: Cov) -> Cov:
    a = np.asarray(cov, dtype=float)
    if not np.allclose(a, a.T, rtol=1e-12, atol=1e-15):
        raise ValueError(f"covariance {a.tolist()} is not symmetric")
    if not np.all(np.linalg.eigvalsh(a) > 0):
        raise ValueError(f"covariance {a.tolist()} is not positive definite")
    return cov


class GaussianSpec(_Spec):
    kind: Literal["gaussian"] = "gaussian"
    mean: Pair = Field((3.0, 1.0), description="mean [m]")
    cov: Cov = Field(((0.15, 0.0), (0.0, 0.09)), description="covariance [m^2], 2x2 SPD")

    _cov = field_validator("cov")(classmethod(lambda cls, v: _check_cov(v)))


class ComponentSpec(_Spec):
    weight: float = Field(gt=0, description="mixture weight (> 0, renormalised)")
    mean: Pair
    cov: Cov

    _cov = field_validator("cov")(classmethod(lambda cls, v: _check_cov(v)))


class MixtureSpec(_Spec):
    kind: Literal["mixture"] = "mixture"
    components: list[ComponentSpec] = Field(min_length=1)


class UniformSpec(_Spec):
    kind: Literal["uniform"] = "uniform"


class GridSpec(_Spec):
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


def load_grid(path: Path) -> np.ndarray:
    """Read a PDF grid file; ValueError says what is wrong with it."""
    if not path.is_file():
        raise ValueError(f"grid file {path} does not exist")
    try:
        if path.suffix == ".npy":
            values = np.load(path, allow_pickle=False)
        elif path.suffix == ".csv":
            values = np.loadtxt(path, delimiter=",", ndmin=2)
        else:
            raise ValueError(f"grid file {path}: expected a .npy or .csv file")
    except (OSError, ValueError) as exc:
        raise ValueError(f"grid file {path} cannot be read: {exc}") from None
    values = np.asarray(values, dtype=float)
    if values.ndim != 2 or min(values.shape) < 2:
        raise ValueError(f"grid file {path}: expected a 2-D array of at least 2x2, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"grid file {path}: values must be finite")
    if np.any(values < 0):
        raise ValueError(f"grid file {path}: values must be non-negative (min {values.min():g})")
    if not values.sum() > 0:
        raise ValueError(f"grid file {path}: values sum to zero")
    return values


# ----------------------------------------------------------------------------- constraints
class ConstraintsSpec(_Spec):
    alpha0_deg: Pair = Field((-50.0, 50.0), description="tail bias box [deg]")
    alpha_a_deg: Pair = Field(
        (1.2, 30.0), description="tail amplitude box [deg]; > 0 (alpha_a = 0 is a stationary point)"
    )
    rate: float = Field(math.pi / 2, gt=0, description="|d alpha0/dt|, |d alpha_a/dt| limit [rad/s] (eq. 44)")
    u1: Pair = Field((0.0013, 0.7038), description="u1 box (eq. 45)")
    u2: Pair = Field((-0.0006, 0.0006), description="u2 box (eq. 45)")
    du1: Pair = Field((-3.0, 3.4), description="du1/dt box [1/s] (eq. 46)")
    du2: Pair = Field((-1.1, 1.2), description="du2/dt box [1/s] (eq. 46)")

    @field_validator("alpha0_deg", "u1", "u2", "du1", "du2")
    @classmethod
    def _order(cls, v: Pair) -> Pair:
        return _ordered(v)

    @field_validator("alpha_a_deg")
    @classmethod
    def _amplitude(cls, v: Pair) -> Pair:
        _ordered(v)
        if not v[0] > 0:
            raise ValueError("the amplitude's lower bound must be > 0 deg: alpha_a = 0 is a spurious "
                             "stationary point (SPEC §2)")
        return v

    def box(self, inputs: str) -> Any:
        from fishexp.constraints import InputBox

        if inputs == "alpha":
            return InputBox.alpha(self.alpha0_deg, self.alpha_a_deg, self.rate)
        return InputBox.u(self.u1, self.u2, self.du1, self.du2)


# ----------------------------------------------------------------------------- plan
class InitialStateSpec(_Spec):
    X: float = Field(1.5, description="initial position X [m]")
    Y: float = Field(0.5, description="initial position Y [m]")
    psi: float = Field(0.0, description="initial heading [rad]")
    vx: float = Field(0.0, description="initial surge speed [m/s]")
    vy: float = Field(0.0, description="initial sway speed [m/s]")
    omega: float = Field(0.0, description="initial yaw rate [rad/s]")
    alpha0_deg: float = Field(0.0, description="initial tail bias [deg]")
    alpha_a_deg: float = Field(15.0, description="initial tail amplitude [deg]")


Weight2 = float | tuple[float, float]
Weight3 = float | tuple[float, float, float]


def _diag(v: float | tuple[float, ...], n: int) -> np.ndarray:
    return np.diag(np.full(n, float(v)) if isinstance(v, int | float) else np.asarray(v, dtype=float))


def _positive_weights(v: Any) -> Any:
    values = [v] if isinstance(v, int | float) else list(v)
    if any(not x >= 0 for x in values):
        raise ValueError(f"weights must be non-negative, got {v}")
    return v


def _divides(step: float, span: float) -> bool:
    n = span / step
    return abs(n - round(n)) < 1e-9 * max(1.0, n)


class PlanSpec(_Spec):
    method: Literal["pto", "direct"] = Field("pto", description="pto (paper) or direct (IPOPT)")
    descent: Literal["newton", "riccati"] = Field("newton", description="PTO descent metric")
    inputs: Literal["alpha", "u"] | None = Field(
        None, description="input parametrisation (default: alpha for corrected, u for paper_literal)"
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
    max_iterations: int = Field(100, ge=1, description="iteration limit")
    tolerance: float = Field(1e-6, gt=0, description="stop when |directional derivative| falls below")
    input_margin: float = Field(
        0.0, ge=0, lt=0.5, description="fraction of each input box width the plan leaves free on both sides "
        "(authority the tracker keeps to catch up and to absorb model mismatch)")
    starts: int | None = Field(
        None, ge=1, description="PTO multi-start: initial guesses tried (default: 8, fewer on long horizons)"
    )
    jit: bool = Field(True, description="compile the planner's step functions with gcc (cached on disk; "
                      "falls back to CasADi's VM when no compiler works)")

    _w = field_validator("control_weight")(classmethod(lambda cls, v: _positive_weights(v)))

    @field_validator("dt")
    @classmethod
    def _dt(cls, v: float, info: ValidationInfo) -> float:
        horizon = info.data.get("horizon")
        if horizon is not None:
            if v > horizon:
                raise ValueError(f"dt = {v} is larger than the horizon {horizon}")
            if not _divides(v, horizon):
                raise ValueError(f"dt = {v} does not divide the horizon {horizon}")
        return v

    @property
    def R(self) -> np.ndarray:
        return _diag(self.control_weight, 2)

    @property
    def samples(self) -> int:
        return round(self.horizon / self.dt)


# ----------------------------------------------------------------------------- track
class OffsetSpec(_Spec):
    X: float = Field(0.0, description="[m]")
    Y: float = Field(0.0, description="[m]")
    psi: float = Field(0.0, description="[rad]")


_TABLE_I = tuple(ParamsSpec.model_fields)


class MismatchSpec(_Spec):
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
                raise _at(name, f"not a Table I parameter (one of {', '.join(_TABLE_I)})")
            if not factor > 0:
                raise _at(name, f"scale factor must be positive, got {factor}")
        return v


class NoiseSpec(_Spec):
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


class TrackSpec(_Spec):
    inputs: Literal["alpha", "u"] | None = Field(None, description="default: as the plan")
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
    sim_dt: float | None = Field(None, gt=0, description="plant RK4 step [s]; default delta/20")
    duration: float | None = Field(None, gt=0, description="closed loop [s]; default plan horizon")
    initial_offset: OffsetSpec = Field(default_factory=OffsetSpec)
    mismatch: MismatchSpec = Field(default_factory=MismatchSpec)
    current: Pair = Field((0.0, 0.0), description="uniform water current (cx, cy) [m/s]")
    noise: NoiseSpec = Field(default_factory=NoiseSpec)
    max_consecutive_failures: int = Field(5, ge=1, description="fail the run after this many in a row")
    tol: float = Field(1e-6, gt=0, description="convergence tolerance of ipopt and fatrop")
    rti_iterations: int = Field(1, ge=1, description="rti: Gauss-Newton QPs per control step (1 = pure RTI)")
    rti_regularization: float = Field(
        0.0, ge=0, description="rti: Levenberg-Marquardt damping rho I added to the Gauss-Newton Hessian "
        "(0 = plain RTI; 0.2 tracked best on the physical preset, see benchmarks/README.md)")

    _q = field_validator("Q", "R")(classmethod(lambda cls, v: _positive_weights(v)))

    @model_validator(mode="after")
    def _horizons(self) -> TrackSpec:
        if not _divides(self.sample_time, self.horizon) or self.sample_time > self.horizon:
            raise _at("sample_time", f"{self.sample_time} does not divide the horizon {self.horizon}")
        if self.control_horizon is not None:
            if self.control_horizon > self.horizon + 1e-12:
                raise _at("control_horizon", f"{self.control_horizon} is longer than the prediction "
                          f"horizon {self.horizon}")
            if not _divides(self.sample_time, self.control_horizon):
                raise _at("control_horizon", f"sample_time {self.sample_time} does not divide "
                          f"{self.control_horizon}")
        if self.sim_dt is not None and (self.sim_dt > self.sample_time
                                        or not _divides(self.sim_dt, self.sample_time)):
            raise _at("sim_dt", f"{self.sim_dt} does not divide sample_time {self.sample_time}")
        return self


# ----------------------------------------------------------------------------- experiment
class ExperimentSpec(_Spec):
    name: str = Field("experiment", pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
                      description="run name, used in the result directory's name")
    seed: int = Field(0, ge=0, description="seed of every random draw (noise, multi-start)")
    model: ModelSpec = Field(default_factory=ModelSpec)
    domain: DomainSpec = Field(default_factory=DomainSpec)
    pdf: PdfSpec = Field(default_factory=GaussianSpec)
    constraints: ConstraintsSpec = Field(default_factory=ConstraintsSpec)
    plan: PlanSpec = Field(default_factory=PlanSpec)
    track: TrackSpec = Field(default_factory=TrackSpec)

    @model_validator(mode="before")
    @classmethod
    def _defaults_from_preset(cls, data: Any) -> Any:
        """Fill the preset-dependent defaults so config.yaml states them explicitly."""
        if not isinstance(data, Mapping):
            return data
        data = dict(data)
        model = data.get("model") if isinstance(data.get("model"), Mapping) else {}
        preset = model.get("preset", "corrected")
        default_inputs = "u" if preset == "paper_literal" else "alpha"
        plan = dict(data["plan"]) if isinstance(data.get("plan"), Mapping) else {}
        if plan.get("inputs") is None:
            plan["inputs"] = default_inputs
        data["plan"] = plan
        track = dict(data["track"]) if isinstance(data.get("track"), Mapping) else {}
        if track.get("inputs") is None:
            track["inputs"] = plan["inputs"]
        # State the time defaults explicitly, so config.yaml says what ran. Raw values that are
        # not numbers are left for the field validators to report.
        fields = TrackSpec.model_fields
        num = (int, float)
        tp = track.get("horizon", fields["horizon"].default)
        delta = track.get("sample_time", fields["sample_time"].default)
        horizon = plan.get("horizon", PlanSpec.model_fields["horizon"].default)
        if track.get("control_horizon") is None and isinstance(tp, num):
            track["control_horizon"] = tp
        if track.get("sim_dt") is None and isinstance(delta, num) and delta > 0:
            track["sim_dt"] = delta / 20
        if track.get("duration") is None and isinstance(horizon, num):
            track["duration"] = horizon
        data["track"] = track
        return data

    @model_validator(mode="after")
    def _cross(self) -> ExperimentSpec:
        s = self.plan.initial_state
        L1, L2 = self.domain.size
        if not (0 <= s.X <= L1):
            raise _at("plan.initial_state.X", f"{s.X} is outside the domain [0, {L1}]")
        if not (0 <= s.Y <= L2):
            raise _at("plan.initial_state.Y", f"{s.Y} is outside the domain [0, {L2}]")
        c = self.constraints
        if not c.alpha0_deg[0] <= s.alpha0_deg <= c.alpha0_deg[1]:
            raise _at("plan.initial_state.alpha0_deg", f"{s.alpha0_deg} is outside constraints.alpha0_deg")
        if not c.alpha_a_deg[0] <= s.alpha_a_deg <= c.alpha_a_deg[1]:
            raise _at("plan.initial_state.alpha_a_deg",
                      f"{s.alpha_a_deg} is outside constraints.alpha_a_deg")
        if self.plan.inputs == "u":
            from fishexp.model import alpha_to_u

            u1, u2 = alpha_to_u(math.radians(s.alpha0_deg), math.radians(s.alpha_a_deg))
            if not (c.u1[0] <= u1 <= c.u1[1] and c.u2[0] <= u2 <= c.u2[1]):
                raise _at("plan.initial_state.alpha_a_deg",
                          f"the initial inputs give u = ({u1:.4g}, {u2:.4g}), outside the u box "
                          f"u1 in {list(c.u1)}, u2 in {list(c.u2)}")
        return self

    def resolved(self) -> dict[str, Any]:
        """The spec as a plain dict with every default filled in (what config.yaml holds)."""
        return self.model_dump(mode="json")


# ----------------------------------------------------------------------------- YAML and errors
class _UniqueKeyLoader(yaml.SafeLoader):
    """Safe loader that refuses duplicate keys (a silent last-one-wins hides typos)."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first on line {seen[key] + 1})", key_node.start_mark
            )
        seen[key] = key_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _line_map(node: yaml.Node | None, prefix: tuple[str, ...] = ()) -> dict[tuple[str, ...], int]:
    """Map every key path of a YAML node tree to its 1-based line."""
    lines: dict[tuple[str, ...], int] = {}
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            path = (*prefix, str(key_node.value))
            lines[path] = key_node.start_mark.line + 1
            lines.update(_line_map(value_node, path))
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            path = (*prefix, str(i))
            lines[path] = item.start_mark.line + 1
            lines.update(_line_map(item, path))
    return lines


def read_yaml(path: Path) -> tuple[dict[str, Any], dict[tuple[str, ...], int]]:
    """Read a YAML mapping and the line of each key path; InputError for every way it can fail."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read: {exc}") from None
    try:
        node = yaml.compose(text, Loader=_UniqueKeyLoader)
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f"{mark.line + 1}:" if mark is not None else ""
        problem = exc.problem or str(exc)
        if "could not determine a constructor" in problem:
            tag = re.search(r"'([^']*)'", problem)
            problem = f"tag {tag.group(1) if tag else '?'} is not allowed (plain YAML only)"
        raise InputError(f"{path}:{line} YAML error: {problem}") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: YAML error: {exc}") from None
    if data is None:
        raise InputError(f"{path}:1: the file is empty; expected a mapping of spec keys")
    if not isinstance(data, dict):
        raise InputError(f"{path}:1: expected a mapping of spec keys, got a {type(data).__name__}")
    return data, _line_map(node)


def apply_overrides(
    data: dict[str, Any], overrides: list[str]
) -> tuple[dict[str, Any], set[tuple[str, ...]]]:
    """Apply ``--set a.b=VALUE`` overrides (VALUE parsed as YAML) to a copy of ``data``."""
    import copy

    data = copy.deepcopy(data)
    touched: set[tuple[str, ...]] = set()
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise InputError(f"--set {item}: expected KEY=VALUE with KEY like plan.dt")
        try:
            value = yaml.load(raw, Loader=_UniqueKeyLoader)
        except yaml.YAMLError as exc:
            raise InputError(f"--set {item}: VALUE is not valid YAML: {exc}") from None
        parts = key.split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                raise InputError(f"--set {item}: {'.'.join(parts[: i + 1])} is not a mapping")
            node = child
        node[parts[-1]] = value
        touched.add(tuple(parts))
    return data, touched


def _format_errors(
    exc: ValidationError,
    source: str,
    data: Mapping[str, Any],
    lines: Mapping[tuple[str, ...], int],
    overridden: set[tuple[str, ...]],
) -> list[str]:
    problems = []
    for err in exc.errors(include_url=False):
        # Map pydantic's location (which may include union tags) onto the path in the data.
        path: list[str] = []
        node: Any = data
        for part in err["loc"]:
            key = str(part)
            if isinstance(node, Mapping) and key in node:
                path.append(key)
                node = node[key]
            elif isinstance(node, list) and isinstance(part, int) and part < len(node):
                path.append(key)
                node = node[part]
            elif err["type"] in ("extra_forbidden", "missing") and part == err["loc"][-1]:
                path.append(key)
        msg = err["msg"].removeprefix("Value error, ")
        tagged = _PATH_TAG.match(msg)
        if tagged:
            path.extend(tagged.group(1).split("."))
            msg = msg[tagged.end():]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            msg = "pdf kind must be one of gaussian, mixture, uniform, grid"
            if isinstance(node, Mapping) and "kind" in node:
                path.append("kind")
        keypath = ".".join(path) or "(top level)"
        origin = next((p for p in overridden if tuple(path[: len(p)]) == p), None)
        if origin is not None:
            where = "--set"
        else:
            line = next((lines[tuple(path[:n])] for n in range(len(path), 0, -1)
                         if tuple(path[:n]) in lines), 1)
            where = f"{source}:{line}"
        problems.append(f"{where}: {keypath}: {msg}")
    return problems


def validate_data(
    data: dict[str, Any],
    source: str = "<spec>",
    lines: Mapping[tuple[str, ...], int] | None = None,
    base_dir: Path | None = None,
    overridden: set[tuple[str, ...]] | None = None,
) -> ExperimentSpec:
    """Validate a spec mapping; InputError lists every problem, one line each."""
    try:
        return ExperimentSpec.model_validate(data, context={"base_dir": str(base_dir or Path("."))})
    except ValidationError as exc:
        raise InputError(_format_errors(exc, source, data, lines or {}, overridden or set())) from None


def load_spec(path: Path | str, overrides: list[str] | None = None) -> ExperimentSpec:
    """Read, override and validate a spec file."""
    path = Path(path)
    data, lines = read_yaml(path)
    data, touched = apply_overrides(data, overrides or [])
    return validate_data(data, str(path), lines, path.parent, touched)


def dump_spec(spec: ExperimentSpec) -> str:
    """The resolved spec as YAML; loading it again gives the same spec."""
    return yaml.safe_dump(spec.resolved(), sort_keys=False, default_flow_style=None, width=100)
