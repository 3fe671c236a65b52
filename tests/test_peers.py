"""CommonRoad peer planners (``cr-reactive``, ``cr-idm``): the one-line error without the ``[peers]`` extra (any
venv) and the adapters on tiny scenarios (skipped unless the peer package is installed: ``docs/peers.md``)."""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np
import pytest

from gcpgp_opt.planners.peers import PEERS_EXTRA, PeerMissing
from gcpgp_opt.planners.registry import available_planners, build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from tests.conftest import build_small_lane_graph, build_small_scenario

HAS_RP = importlib.util.find_spec("commonroad_rp") is not None
needs_rp = pytest.mark.skipif(
    not HAS_RP, reason="commonroad-reactive-planner not installed (the [peers] extra: scripts/setup_peers.sh)"
)
HAS_IDM = importlib.util.find_spec("commonroad_idm_planner") is not None
needs_idm = pytest.mark.skipif(
    not HAS_IDM, reason="commonroad-idm-planner not installed (the [peers] extra: scripts/setup_peers.sh)"
)


@pytest.mark.parametrize("name", ["cr-reactive", "cr-idm"])
def test_cr_peers_are_registered(name: str) -> None:
    assert name in available_planners()


@pytest.mark.parametrize(
    ("name", "module", "package"),
    [
        ("cr-reactive", "commonroad_rp", "commonroad-reactive-planner"),
        ("cr-idm", "commonroad_idm_planner", "commonroad-idm-planner"),
    ],
)
def test_missing_peer_is_one_line_naming_the_extra(
    monkeypatch: pytest.MonkeyPatch, name: str, module: str, package: str
) -> None:
    real = importlib.util.find_spec

    def find_spec(mod: str, *args: Any, **kwargs: Any) -> Any:
        return None if mod == module else real(mod, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    with pytest.raises(PeerMissing) as err:
        build_planner(name)
    msg = str(err.value)
    assert "\n" not in msg and PEERS_EXTRA in msg and package in msg
    assert isinstance(err.value, ValueError)  # a UserError: the CLI prints it as one line, exit 2


@needs_rp
def test_cr_reactive_tiny_scenario() -> None:
    sc = build_small_scenario(build_small_lane_graph())
    planner = build_planner("cr-reactive")
    hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=4)
    assert hist.error is None and hist.failures == []
    assert len(hist.step_reports) == 4
    for rep in hist.step_reports:
        assert {"fallback.no_solution", "fallback.peer_error", "time_ms.peer", "time_ms.scene"} <= set(rep)
    assert sum(r["fallback.no_solution"] + r["fallback.peer_error"] for r in hist.step_reports) == 0
    ego = hist.ego
    assert float(ego.x[-1]) > float(ego.x[0]) + 1.0  # it drives along the route (8 m/s at the start)


@needs_rp
def test_cr_reactive_no_solution_falls_back_and_counts() -> None:
    from gcpgp_opt.planners.cr_reactive import CRReactivePlanner

    sc = build_small_scenario(build_small_lane_graph())
    planner = CRReactivePlanner()
    planner._plan = lambda *a, **k: (None, "no_solution")  # type: ignore[method-assign]
    hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=3)
    assert hist.failures == []
    reps = hist.step_reports
    assert [r["fallback.no_solution"] for r in reps] == [1.0, 1.0, 1.0]
    assert [r["fallback.stop"] for r in reps] == [1.0, 0.0, 0.0]  # no plan yet: a stop; then the shifted plan
    assert [r["fallback.shifted_plan"] for r in reps] == [0.0, 1.0, 1.0]
    assert float(hist.ego.velocity[-1]) < float(hist.ego.velocity[0])  # braking


def _seam_graph(gap_m: float, merge: bool = False) -> Any:
    """A -> (B, C) fork (or A, D -> B merge) whose successor starts are ``gap_m`` [m] past A's end."""
    from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
    from gcpgp_opt.maps.lane_graph import LaneGraph

    w = 3.5
    spec: dict[str, tuple[Any, dict[str, Any]]] = {
        "A": (straight((0, 0), (50, 0)), {"successors": ("B",) if merge else ("B", "C")}),
        "B": (straight((50 + gap_m, 0), (90, 0)), {}),
    }
    if merge:
        d = [(30.0, -4.0), (40.0, -1.0), (44.0, -0.2), (46.0, 0.0), (48.0, 0.0), (50.0, 0.0)]
        spec["D"] = (np.array(d), {"successors": ("B",)})  # joins B from the right, heading east at its end
    else:
        c = [(50.0 + gap_m, 0.0), (52.0, 0.0), (54.0, 0.0), (56.0, 0.2), (60.0, 1.0), (70.0, 4.0)]
        spec["C"] = (np.array(c), {})  # leaves A heading east, then bears left
    lanes = {k: lane_from_centerline(k, np.asarray(c, float), w, **kw) for k, (c, kw) in spec.items()}
    return LaneGraph(lanes=link_lanes(lanes), map_id="seam")


@pytest.mark.parametrize("merge", [False, True])
@pytest.mark.parametrize("gap_m", [0.01, 0.09, 0.11])
def test_lanelet_seams_within_the_snap_distance_are_closed(gap_m: float, merge: bool) -> None:
    from gcpgp_opt.planners.cr_scene import SEAM_SNAP_M, _lane_vertices, close_seams

    graph = _seam_graph(gap_m, merge)
    verts = _lane_vertices(graph)
    before = {k: v.copy() for k, v in verts.items()}
    changed = close_seams(graph, verts)
    closes = gap_m <= SEAM_SNAP_M
    ends = ("A", "D") if merge else ("A",)
    starts = ("B",) if merge else ("B", "C")
    assert changed == (len(ends) * len(starts) if closes else 0)
    for e in ends:
        for s in starts:
            assert np.array_equal(verts[e][:, -1], verts[s][:, 0]) == closes
    moved = [k for k in verts if not np.array_equal(verts[k], before[k])]
    assert sorted(moved) == (sorted(ends if merge else starts) if closes else [])  # the other side is kept
    for k in moved:  # only the seam vertices move, by at most the gap
        assert np.array_equal(verts[k][:, 1:-1], before[k][:, 1:-1])
        assert float(np.max(np.abs(verts[k] - before[k]))) <= gap_m + 1e-9


def test_lanelet_union_of_a_fork_with_a_centimetre_seam_gap_covers_the_seam() -> None:
    """The union of the lanelets is what the peer's road boundary is built from: a hole is a boundary on the road."""
    from shapely.geometry import LineString
    from shapely.ops import unary_union

    from gcpgp_opt.planners.cr_scene import lanelet_network

    graph = _seam_graph(0.01)
    seam = LineString([(50.005, -1.7), (50.005, 1.7)])  # across the lane, inside the 1 cm gap
    union = unary_union([lt.polygon.shapely_object for lt in lanelet_network(graph).network.lanelets])
    assert union.geom_type == "Polygon" and len(union.interiors) == 0 and union.covers(seam)
    raw = unary_union([graph.lanes[k].polygon for k in graph.lanes])  # the lane graph itself has the gap
    assert not raw.covers(seam)


def test_slice_memo_computes_each_time_slice_once_until_an_object_is_added() -> None:
    from gcpgp_opt.planners.cr_reactive import SliceMemo

    class Checker:
        def __init__(self) -> None:
            self.calls: list[int] = []
            self.objects: list[str] = []

        def time_slice(self, t: int) -> tuple[int, int]:
            self.calls.append(t)
            return (t, len(self.objects))

        def add_collision_object(self, obj: str) -> None:
            self.objects.append(obj)

        def number_of_obstacles(self) -> int:
            return len(self.objects)

    cc = Checker()
    memo = SliceMemo(cc)
    assert [memo.time_slice(t) for t in (0, 1, 0, 1, 2)] == [(0, 0), (1, 0), (0, 0), (1, 0), (2, 0)]
    assert cc.calls == [0, 1, 2]
    memo.add_collision_object("car")  # a new object: the slices are computed again and see it
    assert memo.time_slice(0) == (0, 1) and cc.calls == [0, 1, 2, 0]
    assert memo.number_of_obstacles() == 1  # everything else is the wrapped checker's


@needs_rp
def test_cr_reactive_plans_are_the_same_without_the_slice_memo(monkeypatch: pytest.MonkeyPatch) -> None:
    import gcpgp_opt.planners.cr_reactive as cr

    sc = build_small_scenario(build_small_lane_graph())
    memo = simulate(sc, build_planner("cr-reactive"), SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=4)
    monkeypatch.setattr(cr, "SliceMemo", lambda checker: checker)
    plain = simulate(sc, build_planner("cr-reactive"), SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=4)
    assert np.array_equal(memo.ego.x, plain.ego.x) and np.array_equal(memo.ego.y, plain.ego.y)
    assert np.array_equal(memo.ego.velocity, plain.ego.velocity)


@pytest.mark.parametrize("step_m", [0.5, 0.7])
def test_extended_path_keeps_the_path_and_adds_straight_ends(step_m: float) -> None:
    from gcpgp_opt.planners.cr_peer import extended_path

    a = np.radians(np.linspace(-90.0, 0.0, 50))
    pts = np.stack([20.0 * np.cos(a), 20.0 + 20.0 * np.sin(a)], axis=-1)  # a quarter circle
    out = extended_path(pts, 100.0, 10.0, step_m)
    k = int(np.flatnonzero(np.all(out == pts[0], axis=1))[0])
    assert np.array_equal(out[k : k + len(pts)], pts)  # the path itself, unchanged
    ahead, behind = out[k + len(pts) - 1 :], out[: k + 1]
    for piece in (ahead, behind):
        seg = np.hypot(*np.diff(piece, axis=0).T)
        assert float(seg.max()) <= step_m + 1e-9 and float(seg.min()) > 0.0
    for piece, (p, q), length in ((ahead, pts[-2:], 100.0), (behind[::-1], pts[1::-1], 10.0)):
        u = (q - p) / np.hypot(*(q - p))  # the end segment's direction, outwards
        rel = piece - q
        assert np.allclose(rel[:, 0] * u[1] - rel[:, 1] * u[0], 0.0, atol=1e-9)  # on the end segment's line
        assert np.all(rel @ u >= -1e-12) and np.isclose(float(rel[-1] @ u), length)  # outwards, the length


@needs_rp
def test_peer_frame_of_the_extended_path_reaches_past_the_route_end() -> None:
    """commonroad-clcs 2025.2 raises for a point past the frame's end; the peer's plan() then fails the step."""
    from commonroad_rp.utility.utils_coordinate_system import create_coordinate_system

    from gcpgp_opt.planners.cr_peer import extended_path
    from gcpgp_opt.planners.cr_reactive import CRReactiveConfig

    pts = np.stack([np.arange(0.0, 60.5, 0.5), np.zeros(121)], axis=-1)  # a route ending 60 m on
    with np.errstate(divide="ignore", invalid="ignore"):
        plain = create_coordinate_system(pts)
        cfg = CRReactiveConfig()
        ext = create_coordinate_system(extended_path(pts, cfg.path_extension_m, 0.1 * cfg.path_extension_m, 0.5))
    s_end = float(ext.convert_to_curvilinear_coords(60.0, 0.0)[0])
    with pytest.raises(Exception, match="outside of curvilinear projection domain"):
        plain.convert_to_cartesian_coords(float(plain.convert_to_curvilinear_coords(60.0, 0.0)[0]) + 100.0, 0.0)
    xy = ext.convert_to_cartesian_coords(s_end + 100.0, 0.0)  # 8 s at 12.5 m/s past the route's end
    assert abs(float(xy[0]) - 160.0) < 0.5 and abs(float(xy[1])) < 0.1


@needs_rp
@pytest.mark.parametrize(
    ("obstacle_y", "speed", "expected"),
    [(0.0, 5.0, True), (3.0, 5.0, False), (0.0, 0.05, False), (0.0, 0.06, True)],
)
def test_starts_in_collision_only_for_a_moving_ego_whose_box_collides(
    obstacle_y: float, speed: float, expected: bool
) -> None:
    """At or below the peer's standstill speed it plans a standstill itself, so the shortcut must not answer."""
    from types import SimpleNamespace

    import commonroad_dc.pycrcc as pycrcc

    from gcpgp_opt.planners.cr_reactive import starts_in_collision

    cc = pycrcc.CollisionChecker()
    cc.add_collision_object(pycrcc.RectOBB(0.5, 0.5, 0.0, 2.0, obstacle_y))  # 1 m square around (2, y)
    x0 = SimpleNamespace(position=np.array([0.0, 0.0]), orientation=0.0, velocity=speed, time_step=0)
    veh = SimpleNamespace(length=4.0, width=1.8, wb_rear_axle=1.5)  # box centre 1.5 m ahead of the rear axle
    planner = SimpleNamespace(x_0=x0, vehicle_params=veh, collision_checker=cc)
    assert starts_in_collision(planner) is expected


# ------------------------------------------------------------------------------------------------------- cr-idm
def _standing_car_scenario(x_m: float) -> Any:
    """The small scenario with a vehicle standing still in the ego's lane at ``x_m`` [m] (and nothing else)."""
    from dataclasses import replace

    from gcpgp_opt.types import AgentTracks, AgentType

    sc = build_small_scenario(build_small_lane_graph())
    t = sc.agents.num_steps
    one = (1, t)
    car = AgentTracks(
        track_id=np.array([7], np.int64),
        agent_type=np.array([int(AgentType.VEHICLE)], np.int64),
        x=np.full(one, x_m),
        y=np.zeros(one),
        heading=np.zeros(one),
        vx=np.zeros(one),
        vy=np.zeros(one),
        length=np.full(one, 4.5),
        width=np.full(one, 1.9),
        valid=np.ones(one, bool),
    )
    return replace(sc, agents=car)


@needs_idm
def test_cr_idm_tiny_scenario() -> None:
    sc = build_small_scenario(build_small_lane_graph())
    hist = simulate(sc, build_planner("cr-idm"), SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=6)
    assert hist.error is None and hist.failures == []
    assert all(t.duration_s >= 8.0 - 1e-6 for t in hist.trajectories)  # the peer's 1 s, continued to 8 s
    for rep in hist.step_reports:
        assert rep["fallback.no_solution"] + rep["fallback.peer_error"] + rep["fallback.no_reference"] == 0
    assert float(hist.ego.x[-1]) > float(hist.ego.x[0]) + 3.0  # it drives along the route (8 m/s at the start)
    assert np.allclose(hist.ego.y, 0.0, atol=0.05)  # on the lane centre


@needs_idm
@pytest.mark.parametrize(("static_speed", "brakes"), [(0.0, True), (0.1, False)])
def test_cr_idm_stops_for_a_standing_car_given_as_a_dynamic_obstacle(static_speed: float, brakes: bool) -> None:
    """The adapter gives stopped agents as dynamic obstacles: the peer ignores static ones (its default)."""
    from gcpgp_opt.planners.cr_idm import CRIDMPlanner

    planner = CRIDMPlanner()
    planner.static_speed_mps = static_speed  # 0.1 m/s: the car becomes a static obstacle, as for cr-reactive
    hist = simulate(_standing_car_scenario(60.0), planner, SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=25)
    assert hist.failures == []
    slowed = float(hist.ego.velocity[-1]) < float(hist.ego.velocity[0]) - 2.0
    assert slowed is brakes


@needs_idm
def test_cr_idm_replanned_peer_plans_as_a_new_one() -> None:
    """Re-planning one peer planner (same scenario object, obstacles replaced) gives a new planner's plans."""
    import gcpgp_opt.planners.cr_idm as cr_idm

    sc = build_small_scenario(build_small_lane_graph())
    kept = simulate(sc, cr_idm.CRIDMPlanner(), SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=5)

    class Fresh(cr_idm.CRIDMPlanner):
        def _peer_plan(self, scenario: Any, pp: Any, cfg: Any, path: Any) -> Any:
            self._planner = None  # a new peer planner every step
            return super()._peer_plan(scenario, pp, cfg, path)

    fresh = simulate(sc, Fresh(), SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=5)
    for a, b in zip(kept.trajectories, fresh.trajectories, strict=True):
        assert np.array_equal(a.x, b.x) and np.array_equal(a.y, b.y) and np.array_equal(a.velocity, b.velocity)


@needs_idm
def test_cr_idm_keeps_the_root_logger() -> None:
    import logging

    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    sc = build_small_scenario(build_small_lane_graph())
    simulate(sc, build_planner("cr-idm"), SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=2)
    assert root.handlers == handlers and root.level == level  # the peer calls logging.basicConfig


@pytest.mark.parametrize("speed", [0.0, 3.0, 12.0])
def test_continued_along_follows_the_polyline_at_the_speed_and_stops_at_its_end(speed: float) -> None:
    from gcpgp_opt.planners.cr_idm import continued_along

    a = np.radians(np.linspace(0.0, 90.0, 200))
    pts = np.stack([30.0 * np.sin(a), 30.0 - 30.0 * np.cos(a)], axis=-1)  # a quarter circle, 47.1 m
    start = pts[[10, 20]]  # a trajectory ending on vertex 20
    xy, heading = continued_along(pts, start, speed, 0.1, 70)
    r = np.hypot(xy[:, 0], xy[:, 1] - 30.0)
    assert np.allclose(r, 30.0, atol=0.01)  # on the arc (chords of 0.24 m)
    arc = 30.0 * (np.arctan2(xy[:, 0], 30.0 - xy[:, 1]))
    s0 = 30.0 * float(a[20])
    expected = np.minimum(s0 + speed * 0.1 * np.arange(1, 71), 30.0 * np.pi / 2)
    assert np.allclose(arc, expected, atol=0.01)  # at the speed, clamped at the end
    assert np.allclose(heading, np.clip(arc / 30.0, 0.0, np.pi / 2), atol=0.02)  # the tangent


def _corner_path(angle_deg: float) -> Any:
    """(P, 2) [m] 30 m east, then 40 m turning right by ``angle_deg`` at one vertex; vertices 0.5 m apart."""
    from gcpgp_opt.maps.builders import straight

    a = np.radians(angle_deg)
    end = (30.0 + 40.0 * np.cos(a), -40.0 * np.sin(a))
    return np.concatenate([straight((0.0, 0.0), (30.0, 0.0), 0.5), straight((30.0, 0.0), end, 0.5)[1:]])


@needs_rp
def test_route_planner_smoothing_keeps_the_ends_and_spacing_and_rounds_the_corner() -> None:
    from gcpgp_opt.planners.cr_peer import route_planner_smoothing

    raw = _corner_path(75.0)
    out = route_planner_smoothing(raw, 0.5)
    assert np.allclose(out[0], raw[0]) and np.allclose(out[-1], raw[-1])
    seg = np.hypot(*np.diff(out, axis=0).T)
    assert float(seg.max()) <= 0.5 + 1e-9 and float(seg.min()) > 0.4
    turn = np.abs(np.diff(np.unwrap(np.arctan2(*np.diff(out, axis=0).T[::-1]))))
    assert float(turn.max()) < 0.5 * np.radians(75.0)  # the corner spread over several vertices


@needs_rp
@pytest.mark.parametrize(("angle_deg", "smoothed_ok"), [(74.0, True), (80.0, False)])
def test_peer_frame_of_a_sharp_corner_fits_the_3_m_samples_only_when_smoothed(
    angle_deg: float, smoothed_ok: bool
) -> None:
    """The frame's lateral domain inside a turn shrinks with the path's largest curvature, along all of it: a
    74 deg corner left no 3 m right-hand sample anywhere before smoothing; beyond about 78 deg not even after."""
    from commonroad_rp.utility.utils_coordinate_system import create_coordinate_system

    from gcpgp_opt.planners.cr_peer import extended_path, route_planner_smoothing

    def right_samples_ok(points: Any) -> bool:
        with np.errstate(divide="ignore", invalid="ignore"):
            co = create_coordinate_system(extended_path(points, 250.0, 25.0, 0.5))
        try:
            for s in np.arange(10.0, 150.0, 10.0):
                co.convert_to_cartesian_coords(float(s), -3.0)
        except Exception:
            return False
        return True

    raw = _corner_path(angle_deg)
    assert not right_samples_ok(raw)
    assert right_samples_ok(route_planner_smoothing(raw, 0.5)) is smoothed_ok
