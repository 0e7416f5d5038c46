"""The field, the sensor, the GP estimate and the target density (SPEC §10)."""

from __future__ import annotations

import numpy as np
import pytest

from fishexp.exploration.field import Peak, ScalarField, Sensor, SensorOptions
from fishexp.exploration.gp import EstimateOptions, GPEstimator, thin_readings
from fishexp.exploration.target import TargetOptions, build_target, grid_mass

SIZE = (6.0, 2.0)


def _field() -> ScalarField:
    return ScalarField(SIZE, 15.0, (Peak(5.0, (4.5, 1.4), 0.3), Peak(3.0, (1.5, 0.6), 0.4)))


def _estimate(**kw: object) -> EstimateOptions:
    base: dict[str, object] = dict(kernel="rbf", length_scale=0.4, signal_std=None, noise_std=None,
                                   fit=False, grid=(60, 20), thin=0.1, max_readings=400)
    base.update(kw)
    return EstimateOptions(**base)  # type: ignore[arg-type]


def test_field_argmax_and_grid_field() -> None:
    f = _field()
    ax, ay = f.argmax()
    assert abs(ax - 4.5) <= 0.01 and abs(ay - 1.4) <= 0.01
    x, y = np.linspace(0, 6, 61), np.linspace(0, 2, 21)
    g = ScalarField(SIZE, values=f.on_grid(x, y))  # a grid field is the bilinear interpolant
    assert np.allclose(g(x[5], y[7]), f(x[5], y[7]))
    assert np.allclose(g(0.5 * (x[5] + x[6]), y[7]), 0.5 * (f(x[5], y[7]) + f(x[6], y[7])))


def test_sensor_noise_is_indexed_by_reading_number() -> None:
    f = _field()
    s1 = Sensor(f, SensorOptions(0.05, 1.0), 600, np.random.default_rng(3))
    s2 = Sensor(f, SensorOptions(0.05, 1.0), 600, np.random.default_rng(3))
    t = s1.times(0.0, 30.0)
    assert t.size == 30 and t[0] == 0.0
    d1 = s1.read(t, np.full(30, 1.0), np.full(30, 1.0)) - f(1.0, 1.0)
    d2 = s2.read(t, np.full(30, 3.0), np.full(30, 1.5)) - f(3.0, 1.5)
    assert np.allclose(d1, d2)  # the same noise whatever the path


def test_gp_recovers_a_smooth_field_from_dense_noiseless_readings() -> None:
    f = _field()
    X, Y = np.meshgrid(np.linspace(0, 6, 31), np.linspace(0, 2, 11))
    P = np.column_stack([X.ravel(), Y.ravel()])
    est = GPEstimator(_estimate(signal_std=3.0, thin=0.0), SIZE, 0.0)
    post = est.update(P, f(P[:, 0], P[:, 1]))
    truth = f.on_grid(est.x, est.y)
    assert np.sqrt(np.mean((post.mean - truth) ** 2)) < 0.05
    ax, ay = post.argmax()
    assert np.hypot(ax - 4.5, ay - 1.4) < 0.05
    assert post.std.max() < 0.2
    # Far fewer readings: a clearly worse map (the test can fail).
    sparse = est.update(P[::9], f(P[::9, 0], P[::9, 1]))
    assert np.sqrt(np.mean((sparse.mean - truth) ** 2)) > 0.2


def test_thinning_averages_bins_and_respects_the_cap() -> None:
    P = np.array([[0.01, 0.01], [0.02, 0.03], [1.0, 1.0]])
    Pt, vt, n = thin_readings(P, np.array([1.0, 3.0, 5.0]), 0.1)
    order = np.argsort(Pt[:, 0])
    assert np.allclose(vt[order], [2.0, 5.0]) and np.allclose(n[order], [2, 1])
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(0, 6, 2000), rng.uniform(0, 2, 2000)])
    Pt, vt, n = thin_readings(P, np.ones(2000), 0.05, max_points=300)
    assert Pt.shape[0] <= 300 and n.sum() == 2000 and np.allclose(vt, 1.0)


@pytest.mark.parametrize("kind", ["ucb", "variance", "argmax"])
def test_target_is_a_density_with_its_floor(kind: str) -> None:
    f = _field()
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(0, 6, 80), rng.uniform(0, 2, 80)])
    post = GPEstimator(_estimate(), SIZE, 0.05).update(P, f(P[:, 0], P[:, 1]))
    opts = TargetOptions(kind, 2.0, 0.2, 0.1, 128, 0.1)  # type: ignore[arg-type]
    d = build_target(post, opts, SIZE, rng)
    assert abs(grid_mass(d, SIZE) - 1.0) < 1e-9
    assert d.min() >= 0.2 / 12.0 - 1e-12
    if kind != "variance":  # the hotspot's cell carries more than its uniform share
        j, i = np.argmin(np.abs(post.y - 1.4)), np.argmin(np.abs(post.x - 4.5))
        assert d[j, i] > 1.0 / 12.0
