"""The condensed Newton system of PTO (SPEC §4 ``newton``): every condensing route gives the
matrix a dense, uncondensed computation gives."""

from __future__ import annotations

import numpy as np
import pytest

from fishexp.planning.condensing import closed_loop_sensitivities, newton_system
from fishexp.planning.dynamics import horizon, lqr_gains
from fishexp.planning.lq import projection_weights
from fishexp.planning.problem import derivatives
from tests.planning.test_pto import paper_like, pto


def _system(n_horizon: float) -> tuple:
    p = paper_like(horizon=n_horizon)
    hz, _ = horizon(p.model, p.inputs, p.dt, p.substeps, p.n_intervals, True)
    w = np.full((p.n_intervals, 2), 0.01)
    z = hz.rollout(p.z0, w)
    A, B = hz.linearize(z, w)
    q, rr = projection_weights(p, pto())
    K = lqr_gains(A, B, p.dt * np.diag(q), p.dt * np.diag(rr))
    d = derivatives(p, z, w, hessian=True)
    d.hz_diag[:, 3] += 5.0  # a domain-barrier column active
    d.hw_diag[::3, 1] += 2.0  # and a rate-barrier one
    return p, A, B, K, d


def _dense_reference(p, A, B, K, d, lm_z, lm_w):
    """``M = S^T H S + T^T Hw T`` with the full (uncondensed) Hessians, ``S``/``T`` from a
    simulation of the linearised closed loop, one unit ``dv`` at a time."""
    n = p.n_intervals
    m = 2 * n
    S = np.zeros((n + 1, 8, m))
    T = np.zeros((n, 2, m))
    for j in range(m):
        dv = np.zeros(m)
        dv[j] = 1.0
        dz = np.zeros(8)
        for i in range(n):
            dw = -K[i] @ dz + dv[2 * i : 2 * i + 2]
            T[i, :, j] = dw
            dz = A[i] @ dz + B[i] @ dw
            S[i + 1, :, j] = dz
    # State Hessian: Gauss-Newton part + per-sample (X, Y) blocks (second derivatives plus the
    # diagonal barrier there) clipped PSD + the other diagonal terms.
    H = np.zeros((8 * (n + 1), 8 * (n + 1)))
    xy = np.array([[8 * i + 3, 8 * i + 4] for i in range(n + 1)]).ravel()
    H[np.ix_(xy, xy)] += d.hess_gn.T @ d.hess_gn
    hz = d.hz_diag + lm_z
    for i in range(n + 1):
        lam, V = np.linalg.eigh(d.hess_blocks[i] + np.diag(hz[i, 3:5]))
        H[np.ix_(xy[2 * i : 2 * i + 2], xy[2 * i : 2 * i + 2])] += (V * np.maximum(lam, 0)) @ V.T
    hz[:, 3:5] = 0.0
    H[np.diag_indices_from(H)] += hz.ravel()
    if d.hz_cross is not None:  # the u barrier's (p1, p2) coupling
        for i in range(n + 1):
            H[8 * i + 6, 8 * i + 7] += d.hz_cross[i]
            H[8 * i + 7, 8 * i + 6] += d.hz_cross[i]
    Hw = np.zeros((m, m))
    for i in range(n):
        Hw[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = p.dt * p.control_weight + np.diag(d.hw_diag[i] + lm_w)
    Sm, Tm = S.reshape(-1, m), T.reshape(-1, m)
    return Sm.T @ H @ Sm + Tm.T @ Hw @ Tm, Sm.T @ d.gz.ravel() + Tm.T @ d.gw.ravel(), Sm, Tm


@pytest.mark.parametrize(("n_horizon", "coupled"), [(1.0, False), (2.5, False), (2.5, True)])
def test_every_route_matches_the_dense_reference(n_horizon: float, coupled: bool) -> None:
    p, A, B, K, d = _system(n_horizon)
    if coupled:  # an active u box on u(alpha): its Gauss-Newton block couples p1 and p2
        rng = np.random.default_rng(3)
        d.hz_diag[::2, 6:8] += 4.0
        d.hz_cross = np.where(np.arange(p.n_intervals + 1) % 2 == 0,
                              rng.uniform(-1.5, 1.5, p.n_intervals + 1), 0.0)
    lm_z = np.zeros(8)
    lm_z[6:8] = 1e-3
    lm_w = np.full(2, 1e-3)
    M_ref, g_ref, S_ref, T_ref = _dense_reference(p, A, B, K, d, lm_z, lm_w)
    scale = np.max(np.abs(M_ref))
    for route in ("rows", "hessian", "sweep"):
        M, g, Sm, Tm = newton_system(A, B, K, d, p.dt * p.control_weight, lm_z, lm_w, route)
        np.testing.assert_allclose(Sm, S_ref, rtol=1e-10, atol=1e-12 * np.max(np.abs(S_ref)))
        np.testing.assert_allclose(Tm, T_ref, rtol=1e-10, atol=1e-12 * np.max(np.abs(T_ref)))
        np.testing.assert_allclose(g, g_ref, rtol=1e-9, atol=1e-12 * np.max(np.abs(g_ref)))
        np.testing.assert_allclose(M, M_ref, rtol=1e-8, atol=1e-11 * scale, err_msg=route)


def test_auto_route_picks_sweep_on_long_horizons() -> None:
    from fishexp.planning.condensing import choose_route

    assert choose_route("auto", 600, 441, 4, 300) == "sweep"
    assert choose_route("auto", 50, 441, 4, 300) in ("rows", "hessian")
    assert choose_route("rows", 600, 441, 4, 300) == "rows"


def test_sensitivities_are_causal() -> None:
    p, A, B, K, _ = _system(1.0)
    S, _ = closed_loop_sensitivities(A, B, K)
    n = p.n_intervals
    for i in range(n + 1):
        assert np.all(S[i, :, 2 * i :] == 0.0)  # dz_i cannot depend on dv_j, j >= i
