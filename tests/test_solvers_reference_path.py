"""ReferencePath: resampling, curvature, projection and Frenet -> Cartesian round trips."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.reference_path import ReferencePath

R = 50.0


def _arc() -> ReferencePath:
    th = np.linspace(0, np.pi / 2, 40)
    return ReferencePath.from_polyline(np.column_stack([R * np.sin(th), R * (1 - np.cos(th))]), ds=0.5)


def test_straight_line_projection_exact():
    rp = ReferencePath.from_polyline(np.array([[0.0, 0.0], [100.0, 0.0]]), ds=1.0)
    s, l = rp.project(np.array([[10.3, 2.0], [55.0, -1.5]]))
    np.testing.assert_allclose(s, [10.3, 55.0], atol=1e-9)
    np.testing.assert_allclose(l, [2.0, -1.5], atol=1e-9)
    assert np.allclose(rp.curvature, 0.0)


def test_arc_curvature_and_length():
    rp = _arc()
    assert rp.length == pytest.approx(np.pi / 2 * R, abs=0.6)
    np.testing.assert_allclose(rp.curvature[10:-10], 1.0 / R, rtol=3e-2)  # spline ripple between vertices


def test_frenet_round_trip_on_arc():
    rp = _arc()
    s = np.linspace(5, 70, 20)
    l = np.linspace(-2, 2, 20)
    x, y, h, k = rp.frenet_to_cartesian(s, l, np.zeros(20), np.zeros(20))
    s2, l2 = rp.project(np.column_stack([x, y]))
    np.testing.assert_allclose(s2, s, atol=2e-2)  # linear interpolation between 0.5 m vertices
    np.testing.assert_allclose(l2, l, atol=2e-2)
    # constant offset on a circle: curvature 1/(R - l), heading = reference heading
    np.testing.assert_allclose(k, 1.0 / (R - l), rtol=3e-2)
    np.testing.assert_allclose(h, rp.interpolate(s)[2], atol=1e-9)


def test_invalid_polyline_raises():
    with pytest.raises(ValueError):
        ReferencePath.from_polyline(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        ReferencePath.from_polyline(np.array([[0.0, 0.0], [0.0, 0.0]]))
