"""Helpers shared by the tests: domain objects built from the spec's defaults (their one home),
and independent re-derivations of what fishexp writes. The model here is re-written from SPEC §1
and §5, apart from the production code, and integrated with an accurate ODE solver."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fishexp import build
from fishexp.config import ExperimentSpec
from fishexp.constraints import InputBox
from fishexp.model import FishModel, rk4_step
from fishexp.tracking import (
    NMPC,
    ClosedLoopSolution,
    ControlProblem,
    NmpcOptions,
    Reference,
    Scenario,
    simulate_closed_loop,
    track_metrics,
)
from fishexp.tracking.estimation import EkfOptions

Columns = Mapping[str, np.ndarray]

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = REPO / "experiments"


def plan_setup(spec_file: str, *overrides: str) -> tuple[Any, Any]:
    """The planning problem and options of ``experiments/<spec_file>`` with ``--set`` overrides."""
    from fishexp.config import load_spec

    spec = load_spec(EXPERIMENTS / spec_file, list(overrides))
    return build.plan_problem(spec), build.plan_options(spec)


def searched_plan(problem: Any, options: Any) -> tuple[Any, dict[str, Any], list[dict[str, Any]]]:
    """``solve(problem, options)`` with the global search's progress records kept: the
    solution, its metrics (:func:`fishexp.planning.plan_metrics`) and the records in order."""
    from fishexp.planning import plan_metrics, solve

    events: list[dict[str, Any]] = []
    r = solve(problem, options, search_callback=events.append)
    return r, plan_metrics(problem, r), events


def spec_of(**sections: Any) -> ExperimentSpec:
    """A validated spec: the defaults with some sections given, e.g. ``model={"preset": ...}``."""
    return ExperimentSpec.model_validate(sections)


def fish(preset: str = "corrected", simplified: bool = True) -> FishModel:
    """The model of a preset with the spec's default parameters."""
    model = build.fish_model(spec_of(model={"preset": preset}))
    return model if simplified else model.plant()


def alpha_box() -> InputBox:
    return spec_of().constraints.box("alpha")


def u_box() -> InputBox:
    return spec_of().constraints.box("u")


# ----------------------------------------------------------------------------- SPEC §1 again
def eq23(alpha0: Any, alpha_a: Any) -> tuple[Any, Any]:
    s = alpha_a**2
    return s * (3 - 1.5 * alpha0**2 - 0.375 * s), s * alpha0


def spec_rhs(x: np.ndarray, alpha0: float, u1: float, u2: float, spec: ExperimentSpec,
             simplified: bool, plant_law: bool = False) -> np.ndarray:
    """SPEC §1 for the planner/controller (``simplified``) or the plant of SPEC §5 (affine
    ``K_moment``, the track's mismatch and current). ``plant_law`` (with ``simplified``): the
    affine ``K_moment`` law without mismatch or current (a plan made with ``plan.k_moment:
    plant``)."""
    par = spec.model.params.model_dump()
    kf, km = spec.model.k_force, spec.model.k_moment
    k0, k1 = km.offset, km.slope_per_deg
    cx = cy = 0.0
    affine = plant_law or not simplified
    if not simplified:
        mm = spec.track.mismatch
        par = {k: v * mm.params.get(k, 1.0) for k, v in par.items()}
        kf, k0, k1 = kf * mm.k_force, k0 * mm.k_moment, k1 * mm.k_moment
        cx, cy = spec.track.current
    m = math.pi / 4 * par["rho"] * par["d"] ** 2
    m1, m2, J3 = par["m_b"] - par["m_ax"], par["m_b"] - par["m_ay"], par["J_bz"] - par["J_az"]
    L, c = par["L"], par["c"]
    c1, c2 = par["rho"] * par["S"] * par["C_D"] / 2, par["rho"] * par["S"] * par["C_L"] / 2
    c4 = par["K_D"] / J3
    if spec.model.preset == "paper_literal":
        G, b1, b2, b3 = 1.0, m / (12 * m1 * L**2), m / (4 * m2 * L**2), m * c / (4 * J3 * L**2)
    else:
        G, b1, b2, b3 = 1 / J3, m * L**2 / (12 * m1), m * L**2 / (4 * m2), m * L**2 * c / (4 * J3)
    Km = k0 + k1 * math.degrees(math.sqrt(alpha0**2 + 1e-8)) if affine else km.simplified
    vx, vy, om, _, _, psi = x
    V = math.sqrt(vx**2 + vy**2 + spec.model.eps_v**2)
    beta = math.atan2(vy, vx) if abs(vx) + abs(vy) > 0 else 0.0
    w2 = spec.model.tail_frequency**2
    return np.array([
        m2 / m1 * vy * om - c1 / m1 * vx * V + c2 / m1 * vy * V * beta + kf * b1 * w2 * u1,
        -m1 / m2 * vx * om - c1 / m2 * vy * V - c2 / m2 * vx * V * beta + kf * b2 * w2 * u2,
        G * (m1 - m2) * vx * vy - c4 * om * math.sqrt(om**2 + spec.model.eps_w**2) - Km * b3 * w2 * u2,
        vx * math.cos(psi) - vy * math.sin(psi) + cx,
        vx * math.sin(psi) + vy * math.cos(psi) + cy,
        om,
    ])


def plan_reintegration_error(plan: Columns, spec: ExperimentSpec) -> float:
    """Largest position gap (m) between each row of ``plan.csv`` and an accurate re-integration
    of the previous row under its rates; the inputs must land on the next row exactly. The model
    is the planner's (``plan.k_moment``)."""
    inputs = spec.plan.inputs
    plant_law = spec.plan.k_moment == "plant"
    p_cols = ("alpha0", "alpha_a") if inputs == "alpha" else ("u1", "u2")
    worst = 0.0
    for i in range(len(plan["t"]) - 1):
        z0 = np.array([plan[k][i] for k in ("vx", "vy", "omega", "X", "Y", "psi", *p_cols)])
        w = np.array([plan["w1"][i], plan["w2"][i]])

        def f(_t: float, z: np.ndarray, w: np.ndarray = w) -> np.ndarray:
            a0 = z[6] if inputs == "alpha" else 0.0
            u1, u2 = eq23(z[6], z[7]) if inputs == "alpha" else (z[6], z[7])
            return np.concatenate([spec_rhs(z[:6], a0, u1, u2, spec, simplified=True,
                                            plant_law=plant_law), w])

        end = solve_ivp(f, (plan["t"][i], plan["t"][i + 1]), z0, method="DOP853", rtol=1e-10,
                        atol=1e-12).y[:, -1]
        worst = max(worst, math.hypot(end[3] - plan["X"][i + 1], end[4] - plan["Y"][i + 1]))
        if not np.allclose(end[6:], [plan[p_cols[0]][i + 1], plan[p_cols[1]][i + 1]], rtol=0, atol=1e-9):
            return math.inf
    return worst


def track_reintegration_error(track: Columns, spec: ExperimentSpec, rows: int | None = 150) -> float:
    """Largest position gap (m) between rows of ``track.csv`` and an accurate re-integration of
    the plant (SPEC §5) from the row before under its applied inputs; ``rows`` spread over the
    run keep it quick (``None``: every row)."""
    n = len(track["t"])
    stride = 1 if rows is None else max(1, (n - 1) // rows)
    worst = 0.0
    for i in range(0, n - 1, stride):
        x0 = np.array([track[k][i] for k in ("vx", "vy", "omega", "X", "Y", "psi")])
        a0, u1, u2 = track["alpha0"][i], track["u1"][i], track["u2"][i]
        sol = solve_ivp(lambda _t, x, a0=a0, u1=u1, u2=u2: spec_rhs(x, a0, u1, u2, spec, simplified=False),
                        (track["t"][i], track["t"][i + 1]), x0, method="DOP853", rtol=1e-10, atol=1e-12)
        worst = max(worst, math.hypot(sol.y[3, -1] - track["X"][i + 1], sol.y[4, -1] - track["Y"][i + 1]))
    return worst


def max_plant_reintegration_error(track: Columns, preset: str, stride: int = 1) -> float:
    """:func:`track_reintegration_error` for a plant of ``preset`` with default parameters."""
    n = len(track["t"])
    return track_reintegration_error(track, spec_of(model={"preset": preset}), rows=(n - 1) // stride)


# ----------------------------------------------------------------------------- closed-loop cases
def open_loop_reference(model: FishModel, inputs: str, pfun: Any, duration: float, dt: float,
                        x0: Any) -> Reference:
    """A dynamically feasible reference: ``model`` driven open loop by ``pfun(t)``."""

    def f(x: np.ndarray, p: np.ndarray) -> np.ndarray:
        return np.asarray(model.rhs_inputs(x, p, inputs), dtype=float)  # type: ignore[arg-type]

    t = np.arange(0.0, duration + dt / 2, dt)
    xs = [np.asarray(x0, dtype=float)]
    for tk in t[:-1]:
        xs.append(rk4_step(f, xs[-1], pfun(tk), dt, 4))
    arr = np.array(xs)
    return Reference(t, arr[:, 3], arr[:, 4], arr[:, 5], p0=tuple(pfun(0.0)),
                     vx0=arr[0, 0], vy0=arr[0, 1], omega0=arr[0, 2])


@dataclass(frozen=True)
class Case:
    """A control problem, its solver options and a scenario, with a reference to track (and,
    for the offset-free NMPC, the estimator's options)."""

    problem: ControlProblem
    options: NmpcOptions
    scenario: Scenario
    ref: Reference
    estimator: EkfOptions | None = None

    def with_(self, **kw: Any) -> Case:
        """A copy with fields of the problem, options, scenario or estimator changed, by name
        (``estimator=...`` replaces the estimator)."""
        parts: dict[str, dict[str, Any]] = {"problem": {}, "options": {}, "scenario": {}}
        estimator = kw.pop("estimator", self.estimator)
        for key, value in kw.items():
            owner = next((n for n in parts if key in {f.name for f in fields(getattr(self, n))}), None)
            if owner is None:
                raise KeyError(key)
            parts[owner][key] = value
        return Case(replace(self.problem, **parts["problem"]), replace(self.options, **parts["options"]),
                    replace(self.scenario, **parts["scenario"]), self.ref, estimator)

    @property
    def steps_per_sample(self) -> int:
        return self.scenario.steps_per_sample(self.problem.sample_time)

    def nmpc(self, warm_start: bool = True) -> NMPC:
        return NMPC(self.problem, self.options, warm_start)

    def run(self, seed: int = 0, **kw: Any) -> ClosedLoopSolution:
        return simulate_closed_loop(self.problem, self.options, self.scenario, self.ref,
                                    np.random.default_rng(seed), estimator=self.estimator, **kw)

    def metrics(self, res: ClosedLoopSolution, **kw: Any) -> dict[str, Any]:
        return track_metrics(self.problem, res, **kw)


def weave_alpha(t: float) -> np.ndarray:
    """A paper_literal tail schedule inside the u box, swinging |alpha0| over 0-35 deg."""
    return np.array([math.radians(30) * math.sin(2 * math.pi * t / 2.0) + math.radians(5),
                     math.radians(2.0)])


def paper_alpha(duration: float = 2.0, solver: str = "ipopt", **kw: Any) -> Case:
    """Paper-literal preset, alpha inputs, delta = 0.1 s, a reference the *plant* swims (so only
    the controller's model is wrong): the offset-free NMPC's test case."""
    ctrl = fish("paper_literal")
    ref = open_loop_reference(ctrl.plant(), "alpha", weave_alpha, duration + 2.0, 0.01,
                              [0.6, 0, 0, 1.0, 1.0, 0])
    problem = ControlProblem(controller=ctrl, inputs="alpha", box=alpha_box(), sample_time=0.1,
                             horizon_steps=10, control_horizon_steps=10, substeps=4, Q=0.9, R=0.001,
                             parametric=None, u_box=None, alpha_box=None)
    options = NmpcOptions(solver=solver, jit=False, tol=1e-6, rti_iterations=1,  # type: ignore[arg-type]
                          rti_regularization=0.0)
    scenario = Scenario(plant=ctrl.plant(), sim_dt=0.005, duration=duration,
                        initial_offset=(0.02, -0.02, 0.05), current=(0.0, 0.0), noise_std=(0.0,) * 6,
                        max_consecutive_failures=5)
    return Case(problem, options, scenario, ref).with_(**kw)


# ----------------------------------------------------------------------------- SPEC §3 again
def gaussian_phi(spec, K: int) -> np.ndarray:
    """phi_k of the spec's Gaussian (or Gaussian mixture) by brute-force quadrature on a fine grid."""
    L1, L2 = spec.domain.size
    x = np.linspace(0, L1, 1201)
    y = np.linspace(0, L2, 1201 if spec.pdf.kind == "mixture" else 401)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    parts = ([(c.weight, c.mean, c.cov) for c in spec.pdf.components] if spec.pdf.kind == "mixture"
             else [(1.0, spec.pdf.mean, spec.pdf.cov)])
    dens = np.zeros_like(gx)
    for weight, mean, cov in parts:
        mean, cov = np.array(mean), np.array(cov)
        d = np.stack([gx - mean[0], gy - mean[1]], -1)
        g = np.exp(-0.5 * np.einsum("...i,ij,...j->...", d, np.linalg.inv(cov), d))
        dens += weight * g / (2 * math.pi * math.sqrt(np.linalg.det(cov)))
    wx = np.full(x.size, x[1] - x[0])
    wx[[0, -1]] /= 2
    wy = np.full(y.size, y[1] - y[0])
    wy[[0, -1]] /= 2
    W = np.outer(wx, wy)
    dens /= np.sum(dens * W)
    phi = np.zeros((K + 1, K + 1))
    for k1 in range(K + 1):
        for k2 in range(K + 1):
            h = math.sqrt((L1 if k1 == 0 else L1 / 2) * (L2 if k2 == 0 else L2 / 2))
            F = np.cos(k1 * np.pi * gx / L1) * np.cos(k2 * np.pi * gy / L2) / h
            phi[k1, k2] = np.sum(dens * F * W)
    return phi


def ergodic_metric(X: np.ndarray, Y: np.ndarray, phi: np.ndarray, L1: float, L2: float) -> float:
    K = phi.shape[0] - 1
    w = np.ones(X.size)
    w[[0, -1]] = 0.5
    w /= w.sum()
    E = 0.0
    for k1 in range(K + 1):
        for k2 in range(K + 1):
            h = math.sqrt((L1 if k1 == 0 else L1 / 2) * (L2 if k2 == 0 else L2 / 2))
            c = np.sum(w * np.cos(k1 * np.pi * X / L1) * np.cos(k2 * np.pi * Y / L2)) / h
            E += (1 + k1**2 + k2**2) ** -1.5 * (c - phi[k1, k2]) ** 2
    return E


def check_written_plan(plan: Columns, spec: ExperimentSpec, ergodic_metric_written: float) -> None:
    """The independent checks of a plan as ``plan.csv`` holds it (alpha inputs): its E
    recomputed from the spec's PDF by quadrature (1%), every row re-integrated by an ODE solver
    (< 0.5 mm), inputs and rates inside their boxes, positions inside the domain."""
    L1, L2 = spec.domain.size
    E = ergodic_metric(plan["X"], plan["Y"], gaussian_phi(spec, spec.plan.harmonics), L1, L2)
    assert ergodic_metric_written == pytest.approx(E, rel=0.01)
    assert plan_reintegration_error(plan, spec) < 5e-4
    c = spec.constraints
    assert np.all(np.abs(np.degrees(plan["alpha0"])) <= c.alpha0_deg[1] + 1e-9)
    assert np.all(np.degrees(plan["alpha_a"]) >= c.alpha_a_deg[0] - 1e-9)
    assert np.all(np.degrees(plan["alpha_a"]) <= c.alpha_a_deg[1] + 1e-9)
    assert np.all(np.abs(plan["w1"]) <= c.rate + 1e-9) and np.all(np.abs(plan["w2"]) <= c.rate + 1e-9)
    assert plan["X"].min() >= 0 and plan["X"].max() <= L1 and plan["Y"].min() >= 0 and plan["Y"].max() <= L2


# ----------------------------------------------------------------------------- the CLI
def cli_run(command: str, spec: Path, out: Path, *sets: str) -> Path:
    """``fishexp COMMAND SPEC --out OUT -q --set ...`` in-process; fails the test unless exit 0."""
    from typer.testing import CliRunner

    from fishexp.cli import app

    args = [command, str(spec), "--out", str(out), "-q"]
    for s in sets:
        args += ["--set", s]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return out
