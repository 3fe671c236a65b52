"""Drivable area (0.3 m), driving direction (2 m / 6 m), speed limit (2.23 m/s) on hand-built maps."""

from dataclasses import replace

import numpy as np
import pytest
from handbuilt import LANE_WIDTH_M, ego_states, two_lane_map
from shapely.geometry import box

from gcpgp_opt.metrics.boxes import ego_footprint
from gcpgp_opt.metrics.drivable_area import compute_drivable_area
from gcpgp_opt.metrics.driving_direction import compute_driving_direction, windowed_sum
from gcpgp_opt.metrics.route_objects import compute_route_objects
from gcpgp_opt.metrics.speed_limit import compute_speed_limit, entry_speed_limit
from gcpgp_opt.types import VehicleParameters

P = VehicleParameters()
G = two_lane_map()


def _route(ego):
    corners = ego_footprint(ego, P)
    centers = ego.center_xy(P)
    return centers, corners, compute_route_objects(G, centers, corners)


# ------------------------------------------------------------------ drivable area
@pytest.mark.parametrize(("outside_m", "score"), [(0.0, 1.0), (0.29, 1.0), (0.31, 0.0), (2.0, 0.0)])
def test_drivable_area_corner_threshold(outside_m: float, score: float) -> None:
    # right corners `outside_m` beyond the right edge of lane A0 (y = -1.75)
    y = -LANE_WIDTH_M / 2 - outside_m + P.width / 2
    ego = ego_states(np.arange(3) * 0.1, 50.0, y, 0.0, 0.0)
    _, corners, route = _route(ego)
    r = compute_drivable_area(G, corners, route)
    assert r.score == score
    assert r.max_outside_distance_m == pytest.approx(outside_m, abs=1e-6)


def test_drivable_area_layer_beyond_the_lanes_counts_as_drivable() -> None:
    # right corners 1 m beyond lane A0: violation on the bare map, fine with a shoulder polygon there
    y = -LANE_WIDTH_M / 2 - 1.0 + P.width / 2
    ego = ego_states(np.array([0.0]), 50.0, y, 0.0, 0.0)
    _, corners, route = _route(ego)
    assert route.corner_off_lane[0].tolist() == [False, False, True, True]
    assert compute_drivable_area(G, corners, route).score == 0.0
    shoulder = replace(G, extra_drivable=(box(30.0, -4.0, 70.0, -LANE_WIDTH_M / 2),))
    r = compute_drivable_area(shoulder, corners, compute_route_objects(shoulder, ego.center_xy(P), corners))
    assert r.score == 1.0 and r.max_outside_distance_m == 0.0


# ------------------------------------------------------------------ driving direction
def _backwards(distance_m: float):
    """1 s stopped on B0, then `distance_m` backwards within 0.5 s, then stopped for 1 s."""
    t = np.arange(26) * 0.1
    x = np.full(len(t), 200.0)
    move = (t > 1.0) & (t <= 1.5)
    x[move] = 200.0 - distance_m * (t[move] - 1.0) / 0.5
    x[t > 1.5] = 200.0 - distance_m
    return ego_states(t, x, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(("dist", "score"), [(1.9, 1.0), (2.1, 0.5), (5.9, 0.5), (6.1, 0.0)])
def test_driving_direction_thresholds(dist: float, score: float) -> None:
    ego = _backwards(dist)
    centers, _, route = _route(ego)
    r = compute_driving_direction(G, centers, route.center, ego.time_s)
    assert r.max_backwards_m == pytest.approx(dist, abs=1e-9)
    assert r.score == score


def test_driving_direction_forward_driving_and_window() -> None:
    t = np.arange(50) * 0.1
    ego = ego_states(t, 10.0 + 10.0 * t, 0.0, 0.0, 10.0)
    centers, _, route = _route(ego)
    assert compute_driving_direction(G, centers, route.center, ego.time_s).score == 1.0
    # the devkit window sums steps max(0, i - n) .. i (n + 1 values)
    np.testing.assert_allclose(windowed_sum(np.ones(5), 2), [1, 2, 3, 3, 3])


def test_driving_direction_slow_reversing_spread_over_long_time_is_compliant() -> None:
    # 6 m backwards over 4 s at 0.15 m per step: the 11-step window (n + 1) sees 1.65 m
    t = np.arange(60) * 0.1
    x = 200.0 - np.clip(t - 1.0, 0.0, 4.0) * 1.5
    ego = ego_states(t, x, 0.0, 0.0, 0.0)
    centers, _, route = _route(ego)
    r = compute_driving_direction(G, centers, route.center, ego.time_s)
    assert r.max_backwards_m == pytest.approx(1.65, abs=1e-6) and r.score == 1.0


# ------------------------------------------------------------------ speed limit
def _speed_history(speed: np.ndarray, x0: float = 10.0):
    t = np.arange(len(speed)) * 0.1
    ego = ego_states(t, x0 + np.concatenate([[0.0], np.cumsum(speed[:-1]) * 0.1]), 0.0, 0.0, speed)
    _, _, route = _route(ego)
    return ego, route


def test_speed_limit_within_limit() -> None:
    ego, route = _speed_history(np.full(101, 15.0))
    assert compute_speed_limit(G, route.center, ego.speed, ego.time_s).score == 1.0


def test_speed_limit_overspeed_integral() -> None:
    speed = np.where(np.arange(101) < 50, 16.0, 14.0)
    ego, route = _speed_history(speed)
    r = compute_speed_limit(G, route.center, ego.speed, ego.time_s)
    # sum(o) * dt = 50 * 1 * 0.1 = 5 m over T = 10 s
    assert r.score == pytest.approx(1.0 - 5.0 / (2.23 * 10.0))
    assert r.max_overspeed_mps == pytest.approx(1.0)
    big = compute_speed_limit(G, route.center, ego.speed + 10.0, ego.time_s)
    assert big.score == 0.0


def test_speed_limit_on_connectors_and_missing_limits() -> None:
    assert entry_speed_limit(G, ("C0",)) == 15.0
    assert np.isnan(entry_speed_limit(G, ()))
    g = two_lane_map(speed_limit_mps=None)
    assert np.isnan(entry_speed_limit(g, ("A0",))) and np.isnan(entry_speed_limit(g, ("C0",)))
    ego, route = _speed_history(np.full(30, 40.0))
    assert compute_speed_limit(g, route.center, ego.speed, ego.time_s).score == 1.0
