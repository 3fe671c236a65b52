"""CommonRoad reader: a synthetic file written with commonroad-io (intersection, light, stop line, no speed signs)
and the 25 shared NGSIM scenes (marked ``shared_data``)."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest

from gcpgp_opt.scenarios.commonroad import (
    DEFAULT_SPEED_LIMIT_MPS,
    CommonRoadError,
    consistent_roadblocks,
    ego_candidates,
    load_commonroad_map,
    load_commonroad_scenario,
    load_commonroad_scenarios,
    split_time_axis,
)
from gcpgp_opt.scenarios.commonroad_compat import circle_shape, make_incoming, rect_shape
from gcpgp_opt.scenarios.io import load_scenario, save_scenario
from gcpgp_opt.scenarios.scenario import ScenarioType
from gcpgp_opt.types import AgentType, TrafficLightStatus, VehicleParameters

EGO_ID, SHORT_CAR_ID, PED_ID, CONE_ID = 7, 8, 9, 10


def write_synthetic_commonroad(path: Path) -> Path:
    """A T junction: lanelets 1 (with light 100 and a stop line) / 11 eastbound, straight connectors 2 / 12,
    right-turn connector 3, exits 4 / 14 / 5 (southbound); intersection 200; a car driving 1 -> 2 -> 4 for 8 s
    at 10 m/s (the only ego candidate), a 3 s car, a 7 s pedestrian and a static construction zone."""
    from commonroad.common.common_lanelet import LaneletType
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.common.util import FileFormat
    from commonroad.planning.planning_problem import PlanningProblemSet
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.intersection import Intersection
    from commonroad.scenario.lanelet import Lanelet, LaneletNetwork, LineMarking, StopLine
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType, StaticObstacle
    from commonroad.scenario.scenario import Scenario
    from commonroad.scenario.state import ExtendedPMState, InitialState
    from commonroad.scenario.traffic_light import (
        TrafficLight,
        TrafficLightCycle,
        TrafficLightCycleElement,
        TrafficLightState,
    )
    from commonroad.scenario.trajectory import Trajectory

    def lanelet(lid: int, centre: np.ndarray, **kw: object) -> Lanelet:
        c = np.asarray(centre, float)
        d = np.gradient(c, axis=0)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        n = np.stack([-d[:, 1], d[:, 0]], 1)
        urban = {LaneletType.URBAN}
        return Lanelet(c + n * 1.75, c, c - n * 1.75, lid, lanelet_type=urban, **kw)  # type: ignore[arg-type]

    def line(p0: tuple[float, float], p1: tuple[float, float]) -> np.ndarray:
        return np.linspace(p0, p1, 6)

    a = np.linspace(np.pi / 2, 0, 12)
    arc = np.stack([50 + 10 * np.cos(a), -10 + 10 * np.sin(a)], 1)
    stop = StopLine(np.array([50.0, -1.75]), np.array([50.0, 1.75]), LineMarking.SOLID, traffic_light_ref={100})
    lanelets = [
        lanelet(1, line((0, 0), (50, 0)), successor=[2, 3], adjacent_left=11, adjacent_left_same_direction=True,
                stop_line=stop, traffic_lights={100}),
        lanelet(11, line((0, 3.5), (50, 3.5)), successor=[12], adjacent_right=1, adjacent_right_same_direction=True),
        lanelet(2, line((50, 0), (70, 0)), predecessor=[1], successor=[4]),
        lanelet(12, line((50, 3.5), (70, 3.5)), predecessor=[11], successor=[14]),
        lanelet(3, arc, predecessor=[1], successor=[5]),
        lanelet(4, line((70, 0), (120, 0)), predecessor=[2]),
        lanelet(14, line((70, 3.5), (120, 3.5)), predecessor=[12]),
        lanelet(5, line((60, -10), (60, -60)), predecessor=[3]),
    ]  # fmt: skip
    net = LaneletNetwork()
    for ll in lanelets:
        net.add_lanelet(ll)
    cycle = TrafficLightCycle(
        [
            TrafficLightCycleElement(TrafficLightState.RED, 20),
            TrafficLightCycleElement(TrafficLightState.GREEN, 30),
            TrafficLightCycleElement(TrafficLightState.YELLOW, 10),
        ],
        time_offset=0,
    )
    net.add_traffic_light(TrafficLight(100, np.array([50.0, -2.0]), cycle), {1})
    net.add_intersection(Intersection(200, [make_incoming(201, {1, 11}, straight={2, 12}, right={3})]))
    sc = Scenario(0.1)
    sc.add_objects(net)

    def init(t: int, xy: tuple[float, float], h: float, v: float) -> InitialState:
        return InitialState(time_step=t, position=np.array(xy), orientation=h, velocity=v, acceleration=0.0,
                            yaw_rate=0.0, slip_angle=0.0)  # fmt: skip

    def dyn(
        oid: int, kind: ObstacleType, shape: object, t0: int, xy: np.ndarray, h: float, v: float
    ) -> DynamicObstacle:
        states = [
            ExtendedPMState(time_step=t0 + i, position=xy[i], velocity=v, orientation=h, acceleration=0.0)
            for i in range(1, len(xy))
        ]
        pred = TrajectoryPrediction(Trajectory(t0 + 1, states), shape)  # type: ignore[arg-type]
        return DynamicObstacle(oid, kind, shape, init(t0, tuple(xy[0]), h, v), pred)  # type: ignore[arg-type]

    k = np.arange(81)[:, None]
    sc.add_objects(dyn(EGO_ID, ObstacleType.CAR, rect_shape(4.5, 1.8), 0, np.hstack([5.0 + k, 0 * k]), 0.0, 10.0))
    k = np.arange(31)[:, None]
    sc.add_objects(
        dyn(
            SHORT_CAR_ID,
            ObstacleType.CAR,
            rect_shape(4.0, 1.7),
            10,
            np.hstack([20 + 0.8 * k, 3.5 + 0 * k]),
            0.0,
            8.0,
        )
    )
    k = np.arange(71)[:, None]
    sc.add_objects(
        dyn(
            PED_ID,
            ObstacleType.PEDESTRIAN,
            circle_shape(0.3),
            0,
            np.hstack([73.5 + 0 * k, -3.0 + 0.1 * k]),
            np.pi / 2,
            1.0,
        )
    )
    sc.add_objects(
        StaticObstacle(CONE_ID, ObstacleType.CONSTRUCTION_ZONE, rect_shape(2.0, 1.0), init(0, (100.0, 3.5), 0.0, 0.0))
    )
    writer = CommonRoadFileWriter(sc, PlanningProblemSet(), author="t", affiliation="t", source="t", tags=set(),
                                  file_format=FileFormat.XML)  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        writer.write_to_file(str(path), OverwriteExistingFile.ALWAYS)
    return path


@pytest.fixture(scope="module")
def synthetic_xml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_commonroad(tmp_path_factory.mktemp("cr") / "ZAM_Synthetic-1.xml")


# ------------------------------------------------------------------------------------------- time axis rule
@pytest.mark.parametrize(
    ("future", "expected"),
    [(4, (2, 2)), (40, (20, 20)), (41, (21, 20)), (80, (40, 40)), (160, (80, 80)), (161, (81, 80)),
     (230, (150, 80)), (231, (150, 80)), (400, (150, 80))],
)  # fmt: skip
def test_split_time_axis(future: int, expected: tuple[int, int]) -> None:
    it, fut = split_time_axis(future)
    assert (it, fut) == expected
    assert it + fut <= future  # never past the recorded expert


# ------------------------------------------------------------------------------------------- synthetic file
def test_synthetic_map(synthetic_xml: Path) -> None:
    g = load_commonroad_map(synthetic_xml)
    assert set(g.lanes) == {"1", "11", "2", "12", "3", "4", "14", "5"}
    assert g.lanes["1"].successors == ("2", "3")
    assert g.lanes["2"].predecessors == ("1",)
    assert g.lanes["1"].left_neighbor == "11" and g.lanes["11"].right_neighbor == "1"
    assert g.lanes["1"].roadblock_id == g.lanes["11"].roadblock_id != g.lanes["2"].roadblock_id
    assert {lid for lid, ln in g.lanes.items() if ln.is_connector} == {"2", "12", "3"}
    assert {lid for lid, ln in g.lanes.items() if ln.has_traffic_light} == {"2", "3"}  # successors of lanelet 1
    assert len(g.intersections) == 1
    assert np.all(g.in_intersection([[60.0, 0.0], [57.0, -3.0]])) and not g.in_intersection([[10.0, 0.0]])[0]
    (stop,) = g.stop_lines
    assert stop.lane_ids == ("1",) and stop.kind.name == "TRAFFIC_LIGHT"
    assert stop.polygon.area == pytest.approx(3.5 * 0.5)
    # no speed sign in the scene: the documented default everywhere
    assert all(ln.speed_limit_mps == DEFAULT_SPEED_LIMIT_MPS for ln in g.lanes.values())
    # centreline = mean of the boundaries, resampled to <= 1 m
    c = g.lanes["1"].centerline
    np.testing.assert_allclose(c[:, 1], 0.0, atol=1e-9)
    assert np.hypot(*np.diff(c, axis=0).T).max() <= 1.0 + 1e-9
    assert all(ln.polygon.is_valid for ln in g.lanes.values())


def test_synthetic_candidates_threshold(synthetic_xml: Path) -> None:
    assert ego_candidates(synthetic_xml) == [EGO_ID]  # the 3 s car is too short, the pedestrian is no vehicle
    # the ego has exactly 8.0 s of track: 2 + 6 s is enough, 2 + 6.1 s is not
    assert ego_candidates(synthetic_xml, min_history_s=2.0, min_future_s=6.0) == [EGO_ID]
    assert ego_candidates(synthetic_xml, min_history_s=2.0, min_future_s=6.1) == []
    assert ego_candidates(synthetic_xml, min_history_s=0.5, min_future_s=2.0) == [EGO_ID, SHORT_CAR_ID]
    with pytest.raises(ValueError, match="min_future_s"):
        ego_candidates(synthetic_xml, min_future_s=-1.0)


def test_synthetic_scenario(synthetic_xml: Path) -> None:
    s = load_commonroad_scenario(synthetic_xml)
    assert s.scenario_type is ScenarioType.TRAVERSING_INTERSECTION  # straight through connector 2
    assert s.source == "commonroad:ZAM_Synthetic-1.xml"
    assert s.metadata["recorded_obstacle_id"] == EGO_ID and s.metadata["file"] == "ZAM_Synthetic-1.xml"
    assert s.metadata["speed_limit_source"] == f"inferred_p85_{DEFAULT_SPEED_LIMIT_MPS:.2f}mps"  # 10 m/s < 35 mph
    # 81 samples: 20 history + 1 current + 60 future -> 30 iterations + 30 future samples
    assert (s.num_history, s.num_iterations, s.num_future) == (20, 30, 30)
    assert s.num_steps == 81 and len(s.ego) == 81
    np.testing.assert_allclose(s.ego.time_s[[0, 20, 80]], [-2.0, 0.0, 6.0])
    # rear axle = recorded centre - rear_axle_to_center along the heading; recorded 4.5 x 1.8 box
    prm = VehicleParameters.from_box(4.5, 1.8)
    assert s.ego_params == prm
    np.testing.assert_allclose(s.ego.x, 5.0 + np.arange(81) - prm.rear_axle_to_center)
    np.testing.assert_allclose(s.ego.y, 0.0, atol=1e-12)
    np.testing.assert_allclose(s.ego.velocity, 10.0)
    assert s.mission_goal.x == pytest.approx(85.0 - prm.rear_axle_to_center)
    assert s.route.lane_ids == ("1", "2", "4")
    assert s.route.is_on_route("11") and not s.route.is_on_route("3") and not s.route.is_on_route("12")
    # the others are agents; types and validity
    ids = list(s.agents.track_id)
    assert EGO_ID not in ids and set(ids) == {SHORT_CAR_ID, PED_ID, CONE_ID}
    types = dict(zip(ids, s.agents.agent_type, strict=True))
    assert types[PED_ID] == AgentType.PEDESTRIAN and types[CONE_ID] == AgentType.STATIC
    assert types[SHORT_CAR_ID] == AgentType.VEHICLE
    i_short, i_ped, i_cone = (ids.index(x) for x in (SHORT_CAR_ID, PED_ID, CONE_ID))
    assert s.agents.valid[i_short].sum() == 31 and s.agents.valid[i_short, 10] and not s.agents.valid[i_short, 9]
    assert s.agents.valid[i_cone].all() and np.all(s.agents.vx[i_cone] == 0)
    assert s.agents.length[i_ped, 0] == pytest.approx(0.6)
    np.testing.assert_allclose(s.agents.vy[i_ped, :71], 1.0, atol=1e-3)  # smoothed at load (straight: ~exact)
    # light 100 (red 20, green 30, yellow 10 steps) controls connectors 2 and 3
    assert set(s.traffic_lights.lane_ids) == {"2", "3"}
    R, G, Y = TrafficLightStatus.RED, TrafficLightStatus.GREEN, TrafficLightStatus.YELLOW
    expected = np.array([R] * 20 + [G] * 30 + [Y] * 10 + [R] * 20 + [G])
    for row in s.traffic_lights.status:
        np.testing.assert_array_equal(row, expected)


def test_synthetic_scenario_roundtrip(synthetic_xml: Path, tmp_path: Path) -> None:
    s = load_commonroad_scenario(synthetic_xml)
    back = load_scenario(save_scenario(s, tmp_path / "s.npz"))
    assert back.scenario_id == s.scenario_id and back.route == s.route and back.metadata == s.metadata
    np.testing.assert_array_equal(back.traffic_lights.status, s.traffic_lights.status)


def test_synthetic_unusable_egos(synthetic_xml: Path) -> None:
    with pytest.raises(CommonRoadError, match="ZAM_Synthetic-1.xml: obstacle 9 cannot be the ego"):
        load_commonroad_scenario(synthetic_xml, PED_ID)
    with pytest.raises(CommonRoadError, match="obstacle 12345"):
        load_commonroad_scenario(synthetic_xml, 12345)
    with pytest.raises(CommonRoadError, match="ZAM_Synthetic-1.xml: no usable ego"):
        load_commonroad_scenarios(synthetic_xml, min_future_s=7.0)


def test_directory_with_unusable_file_is_counted_not_raised(synthetic_xml: Path) -> None:
    scenarios, report = load_commonroad_scenarios(synthetic_xml.parent, min_future_s=7.0)
    assert scenarios == [] and report.num_candidates == 0 and report.files[0].file == synthetic_xml.name


def test_consistent_roadblocks_drops_unlinked_detours(synthetic_xml: Path) -> None:
    g = load_commonroad_map(synthetic_xml)
    rb = {lid: g.lanes[lid].roadblock_id for lid in g.lanes}
    # clipping connector 3's roadblock between 2 and 4 is a detour: it is replaced / dropped
    kept, dropped = consistent_roadblocks(g, [rb["1"], rb["3"], rb["2"], rb["4"]])
    assert kept == [rb["1"], rb["2"], rb["4"]] and dropped == 1
    kept, dropped = consistent_roadblocks(g, [rb["1"], rb["2"], rb["5"], rb["4"]])
    assert kept == [rb["1"], rb["2"], rb["4"]] and dropped == 1
    assert consistent_roadblocks(g, [rb["1"], rb["2"], rb["4"]]) == ([rb["1"], rb["2"], rb["4"]], 0)


# ------------------------------------------------------------------------------------------- errors
def _one_line_error(exc: pytest.ExceptionInfo[CommonRoadError], name: str) -> None:
    msg = str(exc.value)
    assert "\n" not in msg and name in msg


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CommonRoadError) as exc:
        load_commonroad_map(tmp_path / "nope.xml")
    _one_line_error(exc, "nope.xml")
    with pytest.raises(CommonRoadError) as exc2:
        load_commonroad_scenarios(tmp_path / "nope.xml")
    _one_line_error(exc2, "nope.xml")


@pytest.mark.parametrize(
    "content",
    [
        "<commonRoad timeStepSize='0.1' commonRoadVersion='2020a'><lanelet id='1'>",
        "<foo>bar</foo>",
        "not xml at all",
        "",
    ],
)
def test_malformed_files(tmp_path: Path, content: str) -> None:
    f = tmp_path / "broken.xml"
    f.write_text(content)
    with pytest.raises(CommonRoadError) as exc:
        load_commonroad_map(f)
    _one_line_error(exc, "broken.xml")
    with pytest.raises(CommonRoadError) as exc2:
        load_commonroad_scenarios(tmp_path, strict=True)
    _one_line_error(exc2, "broken.xml")
    # without strict, a directory's unreadable file is skipped and named in the report
    scenarios, report = load_commonroad_scenarios(tmp_path)
    assert scenarios == [] and len(report.failed) == 1
    assert report.failed[0][0].endswith("broken.xml") and "broken.xml" in report.failed[0][1]


def test_empty_directory(tmp_path: Path) -> None:
    with pytest.raises(CommonRoadError, match="no CommonRoad"):
        load_commonroad_scenarios(tmp_path)


# ------------------------------------------------------------------------------------------- shared scenes
@pytest.fixture(scope="module")
def shared_scenarios(shared_data_dir: Path) -> tuple[list, object]:
    return load_commonroad_scenarios(shared_data_dir)


@pytest.mark.shared_data
def test_all_shared_maps_load(shared_data_dir: Path, shared_scenarios: tuple[list, object]) -> None:
    files = sorted(shared_data_dir.glob("*.xml"))
    assert len(files) == 25
    maps = {s.metadata["file"]: s.map for s in shared_scenarios[0]}  # files with scenarios: map already read
    for f in files:
        g = maps[f.name] if f.name in maps else load_commonroad_map(f)
        assert len(g.lanes) >= 79
        assert all(ln.polygon.is_valid and ln.polygon.area > 0 for ln in g.lanes.values()), f.name
        assert all(ln.speed_limit_mps is not None for ln in g.lanes.values())  # every lanelet has a sign
        assert g.intersections and any(ln.is_connector for ln in g.lanes.values())  # inferred junctions


@pytest.mark.shared_data
def test_shared_candidates_match_raw_tracks(shared_data_dir: Path) -> None:
    """Candidates = recorded cars with >= 6 s of track, counted independently from commonroad-io objects."""
    from commonroad.common.file_reader import CommonRoadFileReader

    for name in ("NGSIM_Peachtree_2.xml", "USA_Lanker-2_1_T-1.xml", "USA_Lanker-1_1_T-1.xml"):
        with contextlib.redirect_stdout(io.StringIO()):
            scene, _ = CommonRoadFileReader(str(shared_data_dir / name)).open()
        expected = sorted(
            o.obstacle_id
            for o in scene.dynamic_obstacles
            if o.prediction.trajectory.final_state.time_step - o.initial_state.time_step >= 60
        )
        assert sorted(ego_candidates(shared_data_dir / name)) == expected, name


@pytest.mark.shared_data
def test_shared_route_share_and_invariants(shared_scenarios: tuple[list, object]) -> None:
    scenarios, report = shared_scenarios
    assert len(report.files) == 25  # type: ignore[attr-defined]
    assert report.num_candidates > 400  # type: ignore[attr-defined]
    assert report.route_share >= 0.95  # type: ignore[attr-defined]
    assert len(scenarios) == report.num_routed  # type: ignore[attr-defined]
    assert len({s.scenario_id for s in scenarios}) == len(scenarios)
    for s in scenarios:
        oid = s.metadata["recorded_obstacle_id"]
        assert oid not in set(s.agents.track_id)
        f = s.num_iterations + s.num_future
        assert (s.num_iterations, s.num_future) == split_time_axis(f)
        assert s.route.lane_ids[0] in s.map.lanes
        np.testing.assert_allclose(s.ego.time_s[s.num_history], 0.0)
    # the recorded expert stays on its route almost everywhere
    on = []
    for s in scenarios[::10]:
        c = s.expert_states().center_xy(s.ego_params)
        on += [bool(set(ids) & s.route.on_route_lane_ids) for ids in s.map.lanes_containing_many(c)]
    assert np.mean(on) > 0.95


@pytest.mark.shared_data
def test_max_per_file_is_seeded(shared_data_dir: Path) -> None:
    f = shared_data_dir / "NGSIM_Peachtree_2.xml"
    a, ra = load_commonroad_scenarios(f, max_per_file=3, seed=1)
    b, _ = load_commonroad_scenarios(f, max_per_file=3, seed=1)
    c, _ = load_commonroad_scenarios(f, max_per_file=3, seed=2)
    assert len(a) == 3 and ra.files[0].num_selected == 3 and ra.files[0].num_routed > 3
    assert [s.scenario_id for s in a] == [s.scenario_id for s in b]
    assert [s.scenario_id for s in a] != [s.scenario_id for s in c]
    with pytest.raises(ValueError, match="max_per_file"):
        load_commonroad_scenarios(f, max_per_file=0)
