"""Arc length of the planned path: station <-> arc-length maps and the composed plan's speed / acceleration."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcpgp_opt.opt.smoothing import ArcLength, PathPlan, SampledProfile, compose, compose_stations
from solvers.reference_path import ReferencePath
from solvers.ruckig_profile import LongitudinalLimits, RuckigProfiler

R = 40.0  # [m] radius of the curved reference


def _circle() -> ReferencePath:
    th = np.linspace(0.0, np.pi, 200)
    return ReferencePath.from_polyline(np.column_stack([R * np.sin(th), R * (1.0 - np.cos(th))]), ds=0.5)


def _const_path(l: float, length: float = 120.0) -> PathPlan:
    s = np.linspace(0.0, length, 121)
    return PathPlan(s, np.full_like(s, l), np.zeros_like(s), np.zeros_like(s))


def _frame(ref: ReferencePath) -> Any:
    return SimpleNamespace(ref=ref)  # compose only uses the frame's reference path


@pytest.mark.parametrize("l", [-1.5, 0.0, 1.5])  # outside of the (left) curve, on it, inside
def test_constant_offset_on_a_circle_scales_the_arc_length_by_one_minus_kappa_l(l: float) -> None:
    arc = ArcLength.build(_circle(), _const_path(l), 5.0, 80.0)
    inner = arc.s[(arc.s > 5.0) & (arc.s < 75.0)]
    np.testing.assert_allclose(arc.factor_at(inner), 1.0 - l / R, rtol=5e-3)
    sigma = arc.to_sigma(np.array([20.0, 60.0]))
    assert float(sigma[1] - sigma[0]) == pytest.approx(40.0 * (1.0 - l / R), rel=5e-3)


def test_straight_reference_without_offset_is_the_identity() -> None:
    ref = ReferencePath.from_polyline(np.array([[0.0, 0.0], [200.0, 0.0]]), ds=0.5)
    arc = ArcLength.build(ref, _const_path(0.0), 0.0, 100.0)
    q = np.array([0.0, 3.3, 50.0, 99.9, 130.0])  # 130 m lies beyond the table: continued with the last factor
    np.testing.assert_allclose(arc.to_sigma(q), q, atol=1e-9)
    np.testing.assert_allclose(arc.to_station(q), q, atol=1e-9)


def test_a_lateral_shift_adds_length() -> None:
    ref = ReferencePath.from_polyline(np.array([[0.0, 0.0], [200.0, 0.0]]), ds=0.5)
    s = np.linspace(0.0, 100.0, 201)
    l = np.where(s < 20.0, 0.0, np.minimum((s - 20.0) * 0.2, 3.0))  # 3 m over 15 m, then straight
    dl = np.gradient(l, s)
    arc = ArcLength.build(ref, PathPlan(s, l, dl, np.gradient(dl, s)), 0.0, 100.0)
    extra = float(arc.to_sigma(np.array([60.0]))[0]) - 60.0
    assert extra == pytest.approx(15.0 * (np.sqrt(1.0 + 0.2**2) - 1.0), rel=0.05)


@given(st.floats(-2.0, 2.0), st.lists(st.floats(-5.0, 150.0), min_size=1, max_size=20))
def test_to_station_inverts_to_sigma(l: float, stations: list[float]) -> None:
    arc = ArcLength.build(_circle(), _const_path(l), 0.0, 100.0)
    q = np.asarray(stations)
    np.testing.assert_allclose(arc.to_station(arc.to_sigma(q)), q, atol=1e-9)
    srt = np.sort(q)
    assert np.all(np.diff(arc.to_sigma(srt)) >= -1e-12)


def test_invalid_tables_are_rejected() -> None:
    with pytest.raises(ValueError):
        ArcLength(np.array([0.0, 1.0]), np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError):
        ArcLength(np.array([0.0]), np.array([0.0]), np.array([1.0]))


@pytest.mark.parametrize("l", [-1.5, 1.5])
def test_composed_plan_speed_and_acceleration_are_the_profile_and_match_the_poses(l: float) -> None:
    ref = _circle()
    path = _const_path(l)
    arc = ArcLength.build(ref, path, 10.0, 100.0)
    prof = RuckigProfiler(
        limits=LongitudinalLimits(v_max=15.0, a_max=2.0, a_min=-4.0, j_max=4.0),
        emergency_limits=LongitudinalLimits(v_max=40.0, a_max=2.0, a_min=-4.0, j_max=4.0),
        dt=0.1,
        n_samples=81,
    ).cruise(5.0, 0.0, 12.0)
    plan = compose(_frame(ref), path, 10.0, prof, arc)
    np.testing.assert_array_equal(plan.velocity, prof.v)
    np.testing.assert_array_equal(plan.acceleration, prof.a)
    # the distance the poses travel per step is the profile's arc length (and so the plan's speed)
    step = np.hypot(np.diff(plan.x), np.diff(plan.y))
    np.testing.assert_allclose(step, np.diff(prof.s), rtol=2e-3, atol=1e-4)
    assert np.all(np.abs(np.diff(plan.acceleration)) / 0.1 <= 4.0 * (1 + 1e-6))


def test_composed_station_profile_uses_the_frenet_factor_and_its_derivative() -> None:
    ref = _circle()
    path = _const_path(-2.0)  # outside of the curve: 5 % longer than the reference
    arc = ArcLength.build(ref, path, 10.0, 100.0)
    t = np.arange(81, dtype=np.float64) * 0.1
    v_st: np.ndarray[Any, np.dtype[np.float64]] = 4.0 + 0.5 * t
    prof = SampledProfile(t, 4.0 * t + 0.25 * t**2, v_st, np.full_like(t, 0.5))
    plan = compose_stations(_frame(ref), path, 10.0, prof, arc)
    step = np.hypot(np.diff(plan.x), np.diff(plan.y)) / 0.1
    np.testing.assert_allclose(0.5 * (plan.velocity[1:] + plan.velocity[:-1]), step, rtol=3e-3)
    np.testing.assert_allclose(plan.velocity, v_st * (1.0 + 2.0 / R), rtol=5e-3)
    np.testing.assert_allclose(plan.acceleration[5:-5], 0.5 * (1.0 + 2.0 / R), rtol=2e-2)
