"""Reactive IDM agents: spawning rules, following and stopping, traffic lights, route growth, removal."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from test_sim_fixtures import (
    expert_along,
    intersection_graph,
    make_agents,
    make_scenario,
    straight_graph,
    time_axis,
)

from gcpgp_opt.planners.log_replay import LogReplayPlanner
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.sim.history import SimulationHistory, SimulationMode
from gcpgp_opt.sim.observation import IDMAgentsObservation, box_polygons
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.types import AgentType, TrafficLights, TrafficLightStatus

EGO_REAR_TO_BACK = 1.127


def _vehicle(
    track_id: int, x: float, y: float = 0.0, v: float = 8.0, heading: float = 0.0, **kw: object
) -> dict[str, object]:
    row: dict[str, object] = {
        "id": track_id,
        "x": x,
        "y": y,
        "heading": heading,
        "vx": v * np.cos(heading),
        "vy": v * np.sin(heading),
        "length": 4.5,
        "width": 2.0,
    }
    row.update(kw)
    return row


def _straight(ego_s: float, ego_speed: float, rows: list[dict[str, object]], n: int = 150) -> Scenario:
    t = time_axis(n)
    g = straight_graph(length=1000.0)
    ego = expert_along(g, ["a"], ego_s, np.full(len(t), ego_speed), t)
    return make_scenario(g, ego, ["a"], agents=make_agents(len(t), rows), num_iterations=n)


def _run(sc: Scenario) -> SimulationHistory:
    hist = simulate(sc, LogReplayPlanner(scenario=sc), SimulationMode.CLOSED_LOOP_REACTIVE)
    assert hist.error is None, hist.error
    assert not hist.failures
    return hist


def test_agent_stops_behind_stopped_ego() -> None:
    sc = _straight(200.0, 0.0, [_vehicle(1, 60.0)])  # ego rear axle at x = 100, agent 40 m behind at 8 m/s
    hist = _run(sc)
    x, v = hist.agents.x[0], hist.agents.vx[0]
    assert hist.agents.valid[0].all()
    front = x + 2.25
    ego_back = 100.0 - EGO_REAR_TO_BACK
    assert np.all(front < ego_back)  # never touches the ego
    assert ego_back - front[-1] < 3.0  # ... but closes up
    assert v[-1] < 0.3 and v.max() <= 8.0 + 1e-9
    assert np.all(np.diff(v) <= 1e-9)  # brakes monotonically towards the stopped ego


def test_agent_follows_moving_ego_and_queue_does_not_collide() -> None:
    sc = _straight(200.0, 5.0, [_vehicle(1, 80.0, v=9.0), _vehicle(2, 65.0, v=9.0)])
    hist = _run(sc)
    # leader converges to the ego speed, follower to the leader; nobody overlaps anybody
    assert hist.agents.vx[0, -1] == pytest.approx(5.0, abs=0.6)
    assert hist.agents.vx[1, -1] == pytest.approx(5.0, abs=0.8)
    ego_back = hist.ego.x - EGO_REAR_TO_BACK
    assert np.all(hist.agents.x[0] + 2.25 < ego_back)
    assert np.all(hist.agents.x[1] + 2.25 < hist.agents.x[0] - 2.25)


def test_free_road_accelerates_towards_speed_limit() -> None:
    sc = _straight(100.0, 8.0, [_vehicle(1, 50.0, v=6.0)])  # ego 50 m behind, road limit 15 m/s
    hist = _run(sc)
    v = hist.agents.vx[0]
    assert np.all(np.diff(v) > 0) and v[-1] < 15.0
    assert v[-1] > 11.0  # a_max = 1 m/s^2 (IDM with exponent 4 approaches v0 slowly)
    assert np.allclose(hist.agents.y[0], 0.0)


def test_spawning_rules() -> None:
    t = time_axis(40)
    late_valid = np.arange(len(t)) >= 30
    rows = [
        _vehicle(1, 140.0, y=0.8, heading=0.1),  # snapped to the lane baseline
        _vehicle(2, 150.0, y=30.0),  # off the map -> dropped
        _vehicle(3, 102.0),  # overlaps the ego -> dropped
        _vehicle(4, 170.0, v=0.5),
        _vehicle(5, 172.0, v=0.5),  # overlaps vehicle 4 (placed first) -> dropped
        _vehicle(6, 160.0, valid=late_valid),  # appears after iteration 0 -> never spawns
        _vehicle(7, 120.0, v=5.0, type=AgentType.BICYCLE),  # cyclists vanish (nuPlan quirk)
        {
            "id": 8,
            "x": np.linspace(130.0, 135.0, len(t)),
            "y": 3.0,
            "heading": 0.0,
            "vx": 5.0,
            "length": 0.6,
            "width": 0.6,
            "type": AgentType.PEDESTRIAN,
        },  # replayed from the log
        {"id": 9, "x": 180.0, "y": 2.5, "length": 1.0, "width": 1.0, "type": AgentType.STATIC},
    ]
    g = straight_graph(length=1000.0)
    ego = expert_along(g, ["a"], 200.0, np.zeros(len(t)), t)
    sc = make_scenario(g, ego, ["a"], agents=make_agents(len(t), rows), num_iterations=40)
    obs = IDMAgentsObservation(sc)
    obs.reset()
    first = obs.observe(0)
    assert first.valid[:, 0].tolist() == [True, False, False, True, False, False, False, True, True]
    assert first.y[0, 0] == pytest.approx(0.0) and first.heading[0, 0] == pytest.approx(0.0)
    assert first.x[0, 0] == pytest.approx(140.0, abs=0.1)
    assert obs.num_dropped_off_map == 1 and obs.num_dropped_overlap == 2
    hist = _run(sc)
    k0 = sc.num_history
    assert not hist.agents.valid[[1, 2, 4, 5, 6]].any()
    np.testing.assert_array_equal(hist.agents.x[7], sc.agents.x[7, k0 : k0 + 40])
    np.testing.assert_array_equal(hist.agents.x[8], sc.agents.x[8, k0 : k0 + 40])
    assert hist.agents.valid[[0, 3, 7, 8]].all()


def test_agents_far_from_ego_are_removed_for_good() -> None:
    # ego at rear axle x = 100 stopped; agent 1 starts 150 m ahead; agent 2 drives away at 14 m/s
    sc = _straight(200.0, 0.0, [_vehicle(1, 252.0), _vehicle(2, 180.0, v=14.0)])
    hist = _run(sc)
    assert hist.agents.valid[0, 0] and not hist.agents.valid[0, 1:].any()
    valid2 = hist.agents.valid[1]
    gone = int(np.argmin(valid2))
    assert valid2[:gone].all() and not valid2[gone:].any()
    ego_center = 101.461
    assert hist.agents.x[1, gone - 1] - ego_center <= 100.0 + 14.5 * 0.1
    assert hist.agents.x[1, gone - 1] - ego_center > 100.0 - 14.5 * 0.1


def _intersection_scenario(
    status: np.ndarray, rows: list[dict[str, object]], signalised: bool = True, stop_line: bool = True
) -> Scenario:
    n = 150
    t = time_axis(n)
    g = intersection_graph(signalised=signalised, stop_line=stop_line)
    ego = expert_along(g, ["out_n"], 40.0, np.zeros(len(t)), t)  # parked on the north road, off the agents' path
    lights = (
        TrafficLights(lane_ids=("straight", "left"), status=np.repeat(status[None].astype(np.int8), 2, axis=0))
        if signalised
        else TrafficLights.none(len(t))
    )
    return make_scenario(g, ego, ["out_n"], agents=make_agents(len(t), rows), lights=lights, num_iterations=n)


def test_agent_stops_at_red_light_end_of_lane() -> None:
    t = time_axis(150)
    red = np.full(len(t), TrafficLightStatus.RED)
    sc = _intersection_scenario(red, [_vehicle(1, -60.0, v=10.0)])
    hist = _run(sc)
    x, v = hist.agents.x[0], hist.agents.vx[0]
    assert np.all(x + 2.25 <= 0.0 + 1e-6)  # never enters the connector
    assert x[-1] + 2.25 > -2.5  # stops close to the end of the lane
    assert v[-1] < 0.3


@pytest.mark.parametrize("mapped_stop_line", [True, False])
def test_agent_stops_at_stop_line_when_light_turns_red(mapped_stop_line: bool) -> None:
    t = time_axis(150)
    status = np.where(t < 2.0, TrafficLightStatus.GREEN, TrafficLightStatus.RED)
    sc = _intersection_scenario(status, [_vehicle(1, -50.0, v=9.0)], stop_line=mapped_stop_line)
    hist = _run(sc)
    x, v = hist.agents.x[0], hist.agents.vx[0]
    # the connector was appended while green; the red stop line then stops the agent: the mapped polygon
    # covers x in [-0.5, 0]; without one a 0.5 m polygon at the connector entry (x in [0, 0.5]) is used
    line_start = -0.5 if mapped_stop_line else 0.0
    assert np.all(x + 2.25 < line_start + 1e-6)
    assert v[-1] < 0.3
    assert x[-1] + 2.25 > line_start - 3.5


def test_green_light_passes_straight_through() -> None:
    t = time_axis(150)
    green = np.full(len(t), TrafficLightStatus.GREEN)
    sc = _intersection_scenario(green, [_vehicle(1, -60.0, v=10.0)])
    hist = _run(sc)
    valid = hist.agents.valid[0]
    assert valid[:100].all()  # (later it is > 100 m from the parked ego and removed)
    assert hist.agents.x[0, valid].max() > 40.0  # least curvature: straight, not the left turn
    assert np.abs(hist.agents.y[0, valid]).max() < 1e-6


def test_unsignalised_connector_is_taken_without_lights() -> None:
    t = time_axis(150)
    sc = _intersection_scenario(np.zeros(len(t)), [_vehicle(1, -60.0, v=10.0)], signalised=False)
    hist = _run(sc)
    assert hist.agents.x[0, hist.agents.valid[0]].max() > 40.0


def test_observation_geometry_helpers() -> None:
    polys = box_polygons([0.0, 10.0], [0.0, 0.0], [0.0, np.pi / 2], [4.0, 4.0], [2.0, 2.0])
    assert polys[0].area == pytest.approx(8.0)
    assert shapely.bounds(polys[1]).tolist() == pytest.approx([9.0, -2.0, 11.0, 2.0])
    sc = _straight(200.0, 0.0, [_vehicle(1, 60.0)], n=10)
    obs = IDMAgentsObservation(sc)
    obs.reset()
    with pytest.raises(ValueError, match="iteration"):
        obs.observe(3)
