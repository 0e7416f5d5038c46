"""What a run writes can be re-derived independently (SPEC §7): the ergodic metric from plan.csv,
the dynamics by re-integrating plan.csv and track.csv with an accurate ODE solver, the RMSE from
track.csv. The model here is re-written from SPEC §1, apart from the production code."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

from fishexp.cli import app
from fishexp.config import load_spec
from fishexp.results import read_csv

REPO = Path(__file__).resolve().parents[1]
runner = CliRunner()

SMALL_PHYSICAL = [
    "plan.horizon=60", "plan.dt=0.5", "plan.harmonics=8", "plan.max_iterations=8",
    "track.horizon=5", "track.control_horizon=5", "track.duration=30",
]


# ----------------------------------------------------------------------------- SPEC §1 again
def spec_rhs(x: np.ndarray, alpha0: float, u1: float, u2: float, spec, simplified: bool) -> np.ndarray:
    p = spec.model.params
    m = math.pi / 4 * p.rho * p.d**2
    m1, m2, J3 = p.m_b - p.m_ax, p.m_b - p.m_ay, p.J_bz - p.J_az
    c1, c2, c4 = p.rho * p.S * p.C_D / 2, p.rho * p.S * p.C_L / 2, p.K_D / J3
    if spec.model.preset == "paper_literal":
        G, b1, b2, b3 = 1.0, m / (12 * m1 * p.L**2), m / (4 * m2 * p.L**2), m * p.c / (4 * J3 * p.L**2)
    else:
        G, b1, b2, b3 = 1 / J3, m * p.L**2 / (12 * m1), m * p.L**2 / (4 * m2), m * p.L**2 * p.c / (4 * J3)
    km = spec.model.k_moment
    if simplified:
        Km = km.simplified
    else:
        Km = km.offset + km.slope_per_deg * math.degrees(math.sqrt(alpha0**2 + 1e-8))
    vx, vy, om, _, _, psi = x
    V = math.sqrt(vx**2 + vy**2 + spec.model.eps_v**2)
    beta = math.atan2(vy, vx) if abs(vx) + abs(vy) > 0 else 0.0
    w2 = spec.model.tail_frequency**2
    kf = spec.model.k_force
    return np.array([
        m2 / m1 * vy * om - c1 / m1 * vx * V + c2 / m1 * vy * V * beta + kf * b1 * w2 * u1,
        -m1 / m2 * vx * om - c1 / m2 * vy * V - c2 / m2 * vx * V * beta + kf * b2 * w2 * u2,
        G * (m1 - m2) * vx * vy - c4 * om * math.sqrt(om**2 + spec.model.eps_w**2) - Km * b3 * w2 * u2,
        vx * math.cos(psi) - vy * math.sin(psi),
        vx * math.sin(psi) + vy * math.cos(psi),
        om,
    ])


def eq23(alpha0: np.ndarray, alpha_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = alpha_a**2
    return s * (3 - 1.5 * alpha0**2 - 0.375 * s), s * alpha0


def gaussian_phi(spec, K: int) -> np.ndarray:
    """phi_k of the spec's Gaussian by brute-force quadrature on a fine grid."""
    L1, L2 = spec.domain.size
    x = np.linspace(0, L1, 1201)
    y = np.linspace(0, L2, 401)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    mean = np.array(spec.pdf.mean)
    inv = np.linalg.inv(np.array(spec.pdf.cov))
    d = np.stack([gx - mean[0], gy - mean[1]], -1)
    dens = np.exp(-0.5 * np.einsum("...i,ij,...j->...", d, inv, d))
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


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module", params=["smoke", "physical"])
def run_dir(request, tmp_path_factory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp(request.param) / "run"
    spec_path = REPO / "experiments" / f"{request.param}.yaml"
    overrides = SMALL_PHYSICAL if request.param == "physical" else []
    args = ["run", str(spec_path), "--out", str(out), "-q"]
    for o in overrides:
        args += ["--set", o]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return out, load_spec(out / "config.yaml")


def test_run_json_ok_and_files_present(run_dir) -> None:
    out, _ = run_dir
    assert json.loads((out / "run.json").read_text())["status"] == "ok"
    for name in ("config.yaml", "metrics.json", "plan.csv", "plan_iterations.csv", "track.csv",
                 "track_solver.csv"):
        assert (out / name).is_file(), name
    for fig in ("pdf_surface", "plan", "tracking", "tracking_errors", "plan_inputs", "track_inputs",
                "plan_convergence", "track_rates"):
        assert (out / "figures" / f"{fig}.png").is_file(), fig


def test_plan_ergodic_metric_recomputed_from_plan_csv(run_dir) -> None:
    out, spec = run_dir
    plan = read_csv(out / "plan.csv")
    phi = gaussian_phi(spec, spec.plan.harmonics)
    E = ergodic_metric(plan["X"], plan["Y"], phi, *spec.domain.size)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["plan"]["ergodic_metric"] == pytest.approx(E, rel=0.01)
    assert metrics["track"]["ergodic_metric"] == pytest.approx(
        ergodic_metric(*(read_csv(out / "track.csv")[k] for k in ("X", "Y")), phi, *spec.domain.size),
        rel=0.01)
    iterations = read_csv(out / "plan_iterations.csv")
    assert metrics["plan"]["ergodic_metric"] < iterations["ergodic_metric"][0]


def test_plan_csv_is_a_true_trajectory(run_dir) -> None:
    out, spec = run_dir
    plan = read_csv(out / "plan.csv")
    inputs = spec.plan.inputs
    p_cols = ("alpha0", "alpha_a") if inputs == "alpha" else ("u1", "u2")
    n = len(plan["t"])
    worst = 0.0
    for i in range(n - 1):
        z0 = np.array([plan[k][i] for k in ("vx", "vy", "omega", "X", "Y", "psi", *p_cols)])
        w = np.array([plan["w1"][i], plan["w2"][i]])

        def f(t, z, w=w):
            a0 = z[6] if inputs == "alpha" else None
            u1, u2 = eq23(z[6], z[7]) if inputs == "alpha" else (z[6], z[7])
            return np.concatenate([spec_rhs(z[:6], a0 or 0.0, u1, u2, spec, simplified=True), w])

        sol = solve_ivp(f, (plan["t"][i], plan["t"][i + 1]), z0, method="DOP853", rtol=1e-10, atol=1e-12)
        end = sol.y[:, -1]
        worst = max(worst, math.hypot(end[3] - plan["X"][i + 1], end[4] - plan["Y"][i + 1]))
        assert end[6:] == pytest.approx([plan[p_cols[0]][i + 1], plan[p_cols[1]][i + 1]], abs=1e-9)
    assert worst < 5e-4


def test_plan_inputs_consistent_and_inside_bounds(run_dir) -> None:
    out, spec = run_dir
    plan = read_csv(out / "plan.csv")
    u1, u2 = eq23(plan["alpha0"], plan["alpha_a"])
    np.testing.assert_allclose(u1, plan["u1"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(u2, plan["u2"], rtol=1e-9, atol=1e-12)
    c = spec.constraints
    if spec.plan.inputs == "u":
        assert c.u1[0] <= plan["u1"].min() and plan["u1"].max() <= c.u1[1]
        assert c.u2[0] <= plan["u2"].min() and plan["u2"].max() <= c.u2[1]
        assert c.du1[0] <= plan["w1"].min() and plan["w1"].max() <= c.du1[1]
    else:
        assert np.all(np.abs(np.degrees(plan["alpha0"])) <= c.alpha0_deg[1] + 1e-9)
        assert np.all(np.degrees(plan["alpha_a"]) >= c.alpha_a_deg[0] - 1e-9)
        assert np.all(np.abs(plan["w1"]) <= c.rate + 1e-9)
    L1, L2 = spec.domain.size
    assert plan["X"].min() >= 0 and plan["X"].max() <= L1 and plan["Y"].min() >= 0 and plan["Y"].max() <= L2


def test_track_csv_is_a_true_plant_trajectory(run_dir) -> None:
    out, spec = run_dir
    tr = read_csv(out / "track.csv")
    n = len(tr["t"])
    worst = 0.0
    for i in range(0, n - 1, max(1, (n - 1) // 150)):  # a spread of rows keeps the test quick
        x0 = np.array([tr[k][i] for k in ("vx", "vy", "omega", "X", "Y", "psi")])
        a0, u1, u2 = tr["alpha0"][i], tr["u1"][i], tr["u2"][i]
        sol = solve_ivp(lambda t, x, a0=a0, u1=u1, u2=u2: spec_rhs(x, a0, u1, u2, spec, simplified=False),
                        (tr["t"][i], tr["t"][i + 1]), x0, method="DOP853", rtol=1e-10, atol=1e-12)
        worst = max(worst, math.hypot(sol.y[3, -1] - tr["X"][i + 1], sol.y[4, -1] - tr["Y"][i + 1]))
    assert worst < 5e-4


def test_track_metrics_recomputed_from_track_csv(run_dir) -> None:
    out, _ = run_dir
    tr = read_csv(out / "track.csv")
    m = json.loads((out / "metrics.json").read_text())["track"]
    e = np.hypot(tr["X"] - tr["X_ref"], tr["Y"] - tr["Y_ref"])
    np.testing.assert_allclose(tr["e_X"], tr["X"] - tr["X_ref"], atol=1e-12)
    assert m["rmse_position"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-9)
    late = tr["t"] >= tr["t"][-1] / 2
    assert m["rmse_position_late"] == pytest.approx(math.sqrt(np.mean(e[late] ** 2)), rel=1e-9)
    assert m["solver_failures"] == 0


def test_applied_inputs_inside_box_and_rate_limits(run_dir) -> None:
    out, spec = run_dir
    tr = read_csv(out / "track.csv")
    c = spec.constraints
    delta = spec.track.sample_time
    step = round(delta / spec.track.sim_dt)
    cols = ("alpha0", "alpha_a") if spec.track.inputs == "alpha" else ("u1", "u2")
    held = np.stack([tr[k][:-1:step] for k in cols], 1)
    rates = np.diff(held, axis=0) / delta
    if spec.track.inputs == "u":
        lo, hi = np.array([c.u1[0], c.u2[0]]), np.array([c.u1[1], c.u2[1]])
        rlo, rhi = np.array([c.du1[0], c.du2[0]]), np.array([c.du1[1], c.du2[1]])
    else:
        lo = np.radians([c.alpha0_deg[0], c.alpha_a_deg[0]])
        hi = np.radians([c.alpha0_deg[1], c.alpha_a_deg[1]])
        rlo, rhi = -c.rate * np.ones(2), c.rate * np.ones(2)
    tol = 1e-9
    assert np.all(held >= lo - tol) and np.all(held <= hi + tol)
    assert np.all(rates >= rlo - 1e-6) and np.all(rates <= rhi + 1e-6)
    # Inputs are held between control updates (zero-order hold).
    for k in cols:
        blocks = tr[k][: (len(tr[k]) - 1) // step * step].reshape(-1, step)
        assert np.all(blocks == blocks[:, :1])
