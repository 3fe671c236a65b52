"""ReferencePath: resampling, curvature, projection and Frenet -> Cartesian round trips."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


def _kinked(angle_deg: float = 60.0, step: float = 0.5, leg: float = 15.0) -> np.ndarray:
    """Two straight legs meeting at one vertex with a heading jump (a lanelet join of a recorded map)."""
    n = int(leg / step)
    a = np.column_stack([np.arange(-n, 1) * step, np.zeros(n + 1)])
    th = np.radians(angle_deg)
    b = np.arange(1, n + 1)[:, None] * step * np.array([[np.cos(th), np.sin(th)]])
    return np.vstack([a, b])


def test_kinked_join_is_refitted_under_the_curvature_bound():
    pts = _kinked(angle_deg=30.0)  # a 5 m fillet would deviate 0.18 m at the corner
    raw = ReferencePath.from_polyline(pts, ds=0.5)
    assert np.abs(raw.curvature).max() > 1.0  # the interpolating spline spikes at the join
    fit = ReferencePath.from_polyline(pts, ds=0.5, max_curvature=0.2, max_deviation=0.5)
    assert fit.smoothing > 0
    assert np.abs(fit.curvature).max() <= 0.2 + 1e-9
    assert 0 < fit.fit_deviation_m <= 0.5
    s, l = fit.project(pts)  # every vertex stays within the deviation cap (projection onto 0.5 m chords)
    assert np.abs(l).max() <= 0.5 + 1e-2
    assert fit.length == pytest.approx(raw.length)


def test_bound_on_both_sides_of_the_interpolating_maximum():
    th = np.linspace(0, np.pi / 2, 40)
    pts = np.column_stack([R * np.sin(th), R * (1 - np.cos(th))])
    raw = ReferencePath.from_polyline(pts, ds=0.5)
    k_max = float(np.abs(raw.curvature).max())
    above = ReferencePath.from_polyline(pts, ds=0.5, max_curvature=k_max * 1.001)
    assert above.smoothing == 0.0 and above.fit_deviation_m == 0.0
    np.testing.assert_array_equal(above.curvature, raw.curvature)  # smooth roads keep the exact interpolant
    np.testing.assert_array_equal(above.x, raw.x)
    below = ReferencePath.from_polyline(pts, ds=0.5, max_curvature=k_max * 0.999)
    assert below.smoothing > 0
    assert np.abs(below.curvature).max() <= k_max * 0.999 + 1e-12


def test_curvature_rate_bound_smooths_a_small_kink_below_the_curvature_bound():
    # a 2 deg join (NGSIM Lankershim): the interpolant's curvature stays far below the steering bound but jumps
    # within a metre, which the path QP's knots never see; the rate bound refits it, on both sides of the bound
    pts = _kinked(angle_deg=2.0)
    raw = ReferencePath.from_polyline(pts, ds=0.5)
    rate = float(np.abs(np.gradient(raw.curvature, raw.s)).max())
    assert np.abs(raw.curvature).max() < 0.2 and rate > 0.04
    kept = ReferencePath.from_polyline(pts, ds=0.5, max_curvature=0.2, max_curvature_rate=rate * 1.001)
    assert kept.smoothing == 0.0
    np.testing.assert_array_equal(kept.curvature, raw.curvature)
    fit = ReferencePath.from_polyline(pts, ds=0.5, max_curvature=0.2, max_curvature_rate=0.04, max_deviation=0.5)
    assert fit.smoothing > 0 and 0 < fit.fit_deviation_m <= 0.5
    assert np.abs(np.gradient(fit.curvature, fit.s)).max() <= 0.04 + 1e-9
    alone = ReferencePath.from_polyline(pts, ds=0.5, max_curvature_rate=0.04)  # without a curvature bound
    np.testing.assert_allclose(alone.curvature, fit.curvature)
    # a tight cap for rate-only refits: the kink still spreads within it
    tight = ReferencePath.from_polyline(pts, ds=0.5, max_curvature_rate=0.04, rate_max_deviation=0.05)
    assert 0 < tight.fit_deviation_m <= 0.05
    assert np.abs(np.gradient(tight.curvature, tight.s)).max() <= 0.04 + 1e-9
    with pytest.raises(ValueError, match="max_curvature_rate"):
        ReferencePath.from_polyline(pts, max_curvature_rate=0.0)
    with pytest.raises(ValueError, match="rate_max_deviation"):
        ReferencePath.from_polyline(pts, max_curvature_rate=0.04, rate_max_deviation=0.0)


def test_rate_only_refit_keeps_the_tight_cap_but_a_curvature_refit_uses_the_wide_one():
    # a smooth 20 m-radius quarter turn entered from a straight: its curvature ramps faster than 0.005 1/m^2, a
    # bound it can only meet metres off the lane; with the tight cap it moves at most 5 cm. A 30 deg kink breaks
    # the curvature bound too and may use the wide cap
    th = np.linspace(0.0, np.pi / 2, 60)
    arc = np.column_stack([20.0 * np.sin(th), 20.0 * (1 - np.cos(th))])
    lead = np.column_stack([np.linspace(-20.0, -0.5, 40), np.zeros(40)])
    turn = np.vstack([lead, arc])
    fit = ReferencePath.from_polyline(turn, 0.5, 0.2, 0.5, max_curvature_rate=0.005, rate_max_deviation=0.05)
    assert 0 < fit.fit_deviation_m <= 0.05
    kink = ReferencePath.from_polyline(_kinked(30.0), 0.5, 0.2, 0.5, max_curvature_rate=0.005, rate_max_deviation=0.05)
    assert kink.fit_deviation_m > 0.05
    assert np.abs(kink.curvature).max() <= 0.2 + 1e-9


def test_unreachable_bound_keeps_the_deviation_cap():
    pts = _kinked(angle_deg=90.0, leg=10.0)
    raw = ReferencePath.from_polyline(pts, ds=0.5)
    fit = ReferencePath.from_polyline(pts, ds=0.5, max_curvature=0.01, max_deviation=0.3)
    assert 0 < fit.fit_deviation_m <= 0.3  # a 90 deg corner at 0.01 1/m would need metres of deviation
    assert np.abs(fit.curvature).max() > 0.01
    assert np.abs(fit.curvature).max() < np.abs(raw.curvature).max()


def test_refit_arguments_are_validated():
    with pytest.raises(ValueError, match="max_curvature"):
        ReferencePath.from_polyline(_kinked(), max_curvature=0.0)
    with pytest.raises(ValueError, match="max_deviation"):
        ReferencePath.from_polyline(_kinked(), max_curvature=0.2, max_deviation=-1.0)
    short = np.array([[0.0, 0.0], [1.0, 0.0], [1.5, 1.0], [1.5, 2.0]])  # < 5 vertices: interpolated as before
    assert ReferencePath.from_polyline(short, max_curvature=0.01).smoothing == 0.0


@settings(max_examples=30, deadline=None)
@given(
    angle=st.floats(min_value=-120.0, max_value=120.0),
    bound=st.floats(min_value=0.05, max_value=0.5),
    cap=st.floats(min_value=0.05, max_value=1.0),
)
def test_refit_never_exceeds_the_deviation_cap(angle: float, bound: float, cap: float) -> None:
    pts = _kinked(angle_deg=angle, leg=8.0)
    raw = ReferencePath.from_polyline(pts, ds=0.5)
    fit = ReferencePath.from_polyline(pts, ds=0.5, max_curvature=bound, max_deviation=cap)
    assert fit.fit_deviation_m <= cap
    k_raw, k_fit = np.abs(raw.curvature).max(), np.abs(fit.curvature).max()
    if k_raw <= bound:
        assert fit.smoothing == 0.0
    else:
        assert k_fit <= max(bound, k_raw) + 1e-9
