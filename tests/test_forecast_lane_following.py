"""Lane-following object forecasts: vehicles follow their lane (and the successor their yaw rate points to)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.planners.forecast import (
    EgoBox,
    ForecastSettings,
    LaneFollowingConfig,
    ObjectForecast,
    constant_velocity_forecast,
    lane_following_forecast,
    measured_accelerations,
    step_forecast,
)
from gcpgp_opt.types import AgentTracks, AgentType

R = 15.0  # [m] left-turn radius
T = np.arange(81) * 0.1  # [s]


def _left_arc(n: int = 40) -> np.ndarray:
    th = np.linspace(0.0, np.pi / 2, n)
    return np.stack([R * np.sin(th), R - R * np.cos(th)], axis=-1)


@pytest.fixture(scope="module")
def junction() -> LaneGraph:
    """Eastbound approach "a" splitting into straight "s" (-> "sn") and a left quarter circle "l" (-> "ln")."""
    lanes = {
        "a": lane_from_centerline("a", straight((-60, 0), (0, 0)), 3.5, successors=("s", "l")),
        "s": lane_from_centerline("s", straight((0, 0), (30, 0)), 3.5, successors=("sn",), is_connector=True),
        "l": lane_from_centerline("l", _left_arc(), 3.5, successors=("ln",), is_connector=True),
        "sn": lane_from_centerline("sn", straight((30, 0), (120, 0)), 3.5),
        "ln": lane_from_centerline("ln", straight((R, R), (R, 120)), 3.5),
    }
    return LaneGraph(lanes=link_lanes(lanes))


def _track(x: float, y: float, heading: float, speed: float, yaw_rate: float = 0.0, typ: int = 0) -> AgentTracks:
    """One object with 21 samples of history ending at (x, y, heading) with the given yaw rate."""
    n = 21
    tt = (np.arange(n) - (n - 1)) * 0.1
    h = np.asarray(heading + yaw_rate * tt, np.float64)
    one = np.ones((1, n))
    return AgentTracks(
        track_id=np.array([7]),
        agent_type=np.array([typ]),
        x=x + speed * np.cos(heading) * tt[None],
        y=y + speed * np.sin(heading) * tt[None],
        heading=h[None],
        vx=speed * np.cos(h)[None],
        vy=speed * np.sin(h)[None],
        length=4.5 * one,
        width=2.0 * one,
        valid=np.ones((1, n), bool),
    )


def _forecast(graph: LaneGraph, agents: AgentTracks, **kw: Any) -> tuple[ObjectForecast, ObjectForecast, int]:
    cv = constant_velocity_forecast(agents, (0.0, 0.0), T, radius=200.0)
    lf, moved = lane_following_forecast(graph, agents, cv, LaneFollowingConfig(**kw))
    return cv, lf, moved


def test_vehicle_inside_a_turn_finishes_the_turn(junction: LaneGraph) -> None:
    th = np.pi / 4
    agents = _track(R * np.sin(th), R - R * np.cos(th), th, 5.0)
    cv, lf, moved = _forecast(junction, agents)
    assert moved == 1
    # 40 m along: the rest of the quarter circle (R pi / 4) then north on x = R
    north = 40.0 - R * np.pi / 4
    assert lf.x[0, -1] == pytest.approx(R, abs=0.3) and lf.y[0, -1] == pytest.approx(R + north, abs=0.5)
    assert lf.heading[0, -1] == pytest.approx(np.pi / 2, abs=0.05)
    # the constant-velocity forecast drives straight on to the north-east
    assert cv.x[0, -1] == pytest.approx(agents.x[0, -1] + 40.0 * np.cos(th))
    assert np.all(lf.speed == cv.speed)


@pytest.mark.parametrize(("yaw_rate", "lane_x_end"), [(0.0, None), (0.4, R)])
def test_successor_at_a_split_follows_the_yaw_rate(junction: LaneGraph, yaw_rate: float, lane_x_end: float) -> None:
    agents = _track(-10.0, 0.0, 0.0, 8.0, yaw_rate=yaw_rate)
    _, lf, moved = _forecast(junction, agents, junctions_only=False)
    assert moved == 1
    if lane_x_end is None:  # no yaw rate: the straightest successor
        assert np.allclose(lf.y[0], 0.0, atol=1e-6) and lf.x[0, -1] == pytest.approx(-10.0 + 64.0)
    else:  # turning left: the left connector, then north
        assert lf.x[0, -1] == pytest.approx(lane_x_end, abs=0.3) and lf.y[0, -1] > 20.0


def test_lateral_offset_decays_to_the_centreline(junction: LaneGraph) -> None:
    agents = _track(-30.0, 0.8, 0.0, 10.0)
    _, lf, _ = _forecast(junction, agents, offset_decay_s=2.0, junctions_only=False)
    assert lf.y[0, 0] == pytest.approx(0.8)
    assert lf.y[0, 10] == pytest.approx(0.4, abs=1e-6)
    assert np.allclose(lf.y[0, 20:], 0.0, atol=1e-6)


@pytest.mark.parametrize(
    ("case", "agents"),
    [
        ("off the map", _track(-30.0, 10.0, 0.0, 10.0)),
        ("against the lane", _track(-30.0, 0.0, np.pi, 10.0)),
        ("too slow", _track(-30.0, 0.0, 0.0, 0.5)),
        ("pedestrian", _track(-30.0, 0.0, 0.0, 1.5, typ=int(AgentType.PEDESTRIAN))),
    ],
)
def test_unmatched_objects_keep_the_constant_velocity_path(junction: LaneGraph, case: str, agents: AgentTracks) -> None:
    cv, lf, moved = _forecast(junction, agents)
    assert moved == 0, case
    assert np.array_equal(cv.x, lf.x) and np.array_equal(cv.y, lf.y) and np.array_equal(cv.heading, lf.heading)


def test_step_forecast_mode_switch_and_validation(junction: LaneGraph) -> None:
    agents = _track(10.6, 4.4, np.pi / 4, 5.0)
    kw: dict[str, Any] = dict(
        radius=200.0, max_vehicles=5, max_pedestrians=5, max_bicycles=5, max_static=5, red_light_depth=2.0
    )
    args: tuple[Any, ...] = (junction, set(), agents, set(), EgoBox(-40.0, 0.0, 0.0, 4.5, 2.0), T, set())
    cv = step_forecast(*args, ForecastSettings(**kw))
    lf = step_forecast(*args, ForecastSettings(mode="lane_following", **kw))
    assert cv.x[0, -1] != pytest.approx(lf.x[0, -1], abs=1.0)
    with pytest.raises(ValueError, match="unknown forecast mode"):
        ForecastSettings(mode="telepathy", **kw)
    with pytest.raises(ValueError, match="max_lateral_m"):
        LaneFollowingConfig(max_lateral_m=0.0)


def test_by_default_only_objects_in_junctions_follow_their_lane(junction: LaneGraph) -> None:
    # driving straight on the ordinary approach lane: constant velocity (no lane match needed there) ...
    approach = _track(-10.0, 0.0, 0.0, 8.0, yaw_rate=0.05)
    cv, lf, moved = _forecast(junction, approach)
    assert moved == 0 and np.array_equal(cv.x, lf.x) and np.array_equal(cv.y, lf.y)
    # ... but turning there (yaw rate above turning_yaw_rate_radps): along the lane it turns into
    _, lf_t, moved_t = _forecast(junction, _track(-10.0, 0.0, 0.0, 8.0, yaw_rate=0.4))
    assert moved_t == 1 and lf_t.x[0, -1] == pytest.approx(R, abs=0.3)
    # on the left-turn connector: follows it
    th = np.pi / 4
    _, lf2, moved2 = _forecast(junction, _track(R * np.sin(th), R - R * np.cos(th), th, 5.0))
    assert moved2 == 1 and lf2.x[0, -1] == pytest.approx(R, abs=0.3)


def _accelerating_track(x: float, speed: float, accel: float, heading: float = 0.0) -> AgentTracks:
    """One vehicle on y = 0 whose speed changed at ``accel`` [m/s^2] over its 2 s history, ending at ``speed``."""
    n = 21
    tt = (np.arange(n) - (n - 1)) * 0.1
    v = np.maximum(speed + accel * tt, 0.0)
    s = x + speed * tt + 0.5 * accel * tt**2
    one = np.ones((1, n))
    return AgentTracks(
        track_id=np.array([7]),
        agent_type=np.array([0]),
        x=(s * np.cos(heading))[None],
        y=(s * np.sin(heading))[None],
        heading=np.full((1, n), heading),
        vx=(v * np.cos(heading))[None],
        vy=(v * np.sin(heading))[None],
        length=4.5 * one,
        width=2.0 * one,
        valid=np.ones((1, n), bool),
    )


def test_travel_distance_of_the_decaying_acceleration() -> None:
    from gcpgp_opt.planners.forecast import _travel

    assert np.allclose(_travel(5.0, 2.0, T, 0.0), 5.0 * T)  # tau 0: constant speed
    assert np.allclose(_travel(5.0, 0.0, T, 2.0), 5.0 * T)
    tau = 2.0
    d = _travel(5.0, 1.0, T, tau)
    expected = 5.0 * T + tau * (T - tau * (1.0 - np.exp(-T / tau)))
    assert np.allclose(d, expected)
    # the speed gain is bounded by a tau (= 2 m/s): never more than 2 m/s x t ahead of constant speed
    assert np.all(d - 5.0 * T <= 2.0 * T + 1e-9) and d[-1] - 40.0 > 0.5 * 1.0 * 8.0**2 / 4
    # braking: it stops where the speed reaches 0 and stays (never backwards)
    stop = _travel(3.0, -3.0, T, 10.0)
    assert np.all(np.diff(stop) >= 0.0) and stop[-1] == pytest.approx(stop[40])
    assert stop[-1] < 3.0 * 1.5  # roughly v^2 / 2a = 1.5 m with the slowly decaying deceleration


@pytest.mark.parametrize("accel", [1.5, -1.5])
def test_acceleration_forecast_on_and_off_the_lane(junction: LaneGraph, accel: float) -> None:
    # on the approach lane (not a junction: junctions_only moves it straight on) and off the map alike
    for y in (0.0, 30.0):
        agents = _accelerating_track(-50.0, 6.0, accel)
        agents = AgentTracks(**{**{f: getattr(agents, f) for f in agents.__dataclass_fields__}, "y": agents.y + y})
        cv = constant_velocity_forecast(agents, (0.0, 0.0), T, radius=200.0)
        lf, _ = lane_following_forecast(junction, agents, cv, LaneFollowingConfig(accel_decay_s=2.0))
        k = 20  # 2 s
        expected = 6.0 * 2.0 + accel * 2.0 * (2.0 - 2.0 * (1.0 - np.exp(-1.0)))
        assert lf.x[0, k] - agents.x[0, -1] == pytest.approx(expected, abs=0.05)
        assert np.allclose(lf.y[0], y, atol=1e-6)
        # constant speed without it
        lf0, _ = lane_following_forecast(junction, agents, cv, LaneFollowingConfig())
        assert lf0.x[0, k] - agents.x[0, -1] == pytest.approx(12.0, abs=0.05)
    with pytest.raises(ValueError, match="accel_decay_s"):
        LaneFollowingConfig(accel_decay_s=-1.0)


def test_lane_hold_keeps_last_steps_lane_while_it_matches(junction: LaneGraph) -> None:
    from gcpgp_opt.planners.forecast import ForecastMemory, lane_following_forecast_tracked

    # just past the split, 0.1 m right of the straight connector: nearer to "s" than to the left arc (0.13 m to
    # the left there), both within the match limits, so without memory the straight one is taken
    agents = _track(2.0, -0.1, 0.05, 6.0)
    cv = constant_velocity_forecast(agents, (0.0, 0.0), T, radius=200.0)
    free, _, mem = lane_following_forecast_tracked(junction, agents, cv, LaneFollowingConfig(), ForecastMemory())
    assert mem.lanes == {7: "s"} and free.y[0, -1] == pytest.approx(0.0, abs=0.01)
    held_cfg = LaneFollowingConfig(hold_lane=True)
    prev = ForecastMemory({7: "l"})  # last step it was matched to the left connector
    held, _, mem2 = lane_following_forecast_tracked(junction, agents, cv, held_cfg, prev)
    assert mem2.lanes == {7: "l"} and held.y[0, -1] > 10.0  # it goes on turning left
    # without hold_lane the memory is ignored
    again, _, mem3 = lane_following_forecast_tracked(junction, agents, cv, LaneFollowingConfig(), prev)
    assert mem3.lanes == {7: "s"} and np.array_equal(again.y, free.y)
    # memory of the approach lane "a" (no longer matching): a successor of it that matches is taken, nearest first
    _, _, mem4 = lane_following_forecast_tracked(junction, agents, cv, held_cfg, ForecastMemory({7: "a"}))
    assert mem4.lanes[7] in ("s", "l")


def test_measured_acceleration_is_the_speed_slope_and_0_without_a_whole_window() -> None:
    agents = _accelerating_track(0.0, 10.0, -2.0)
    ids = np.array([7, 99])  # 99: not tracked (e.g. a red-light pseudo-object)
    np.testing.assert_allclose(measured_accelerations(agents, ids, 2.0, 0.1), [-2.0, 0.0], atol=1e-9)
    gap = AgentTracks(**{**{f: getattr(agents, f) for f in agents.__dataclass_fields__}, "valid": agents.valid.copy()})
    gap.valid[0, 5] = False  # 1.5 s ago: inside a 2 s window, outside a 1 s one
    assert measured_accelerations(gap, ids[:1], 2.0, 0.1)[0] == 0.0
    assert measured_accelerations(gap, ids[:1], 1.0, 0.1)[0] == pytest.approx(-2.0)
    assert measured_accelerations(agents, ids[:1], 3.0, 0.1)[0] == 0.0  # a window longer than the history
