"""Route search, on-route lane sets and PDM-style route repair on hand-built graphs (conftest.small_lane_graph)."""

from __future__ import annotations

import pytest

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.maps.route import (
    Route,
    RouteError,
    dijkstra_lanes,
    find_route,
    on_route_lanes,
    repair_route,
    route_from_lane_path,
    start_lanes,
)


def chain_graph(n: int = 3, length: float = 30.0) -> LaneGraph:
    lanes = {
        f"L{i}": lane_from_centerline(
            f"L{i}",
            straight((i * length, 0), ((i + 1) * length, 0)),
            3.5,
            successors=(f"L{i + 1}",) if i + 1 < n else (),
            roadblock_id=f"rb{i}",
        )
        for i in range(n)
    }
    return LaneGraph(lanes=link_lanes(lanes))


# ------------------------------------------------------------------------------------------- find_route
def test_straight_chain_route() -> None:
    g = chain_graph(4)
    r = find_route(g, (5.0, 0.0), 0.0, (110.0, 0.0), 0.0)
    assert r.lane_ids == ("L0", "L1", "L2", "L3")
    assert r.roadblock_ids == ("rb0", "rb1", "rb2", "rb3")
    assert r.on_route_lane_ids == frozenset(r.lane_ids)


def test_route_starting_in_goal_lane_is_one_lane() -> None:
    g = chain_graph(2)
    r = find_route(g, (5.0, 0.0), 0.0, (25.0, 0.0), 0.0)
    assert r.lane_ids == ("L0",) and r.roadblock_ids == ("rb0",)


def test_straight_through_junction(small_lane_graph: LaneGraph) -> None:
    r = find_route(small_lane_graph, (10.0, 0.0), 0.0, (110.0, 0.0), 0.0)
    assert r.lane_ids == ("A0", "A1", "A2")
    assert r.roadblock_ids == ("in", "cs", "out")


def test_fork_at_junction_picks_the_turn(small_lane_graph: LaneGraph) -> None:
    r = find_route(small_lane_graph, (10.0, 0.0), 0.0, (60.0, -50.0), -1.5707963)
    assert r.lane_ids == ("A0", "R", "S")
    assert r.roadblock_ids == ("in", "cr", "south")


def test_lane_change_needed_before_the_turn(small_lane_graph: LaneGraph) -> None:
    # starting in the left lane B0: only A0 leads into the right turn R
    r = find_route(small_lane_graph, (10.0, 3.5), 0.0, (60.0, -50.0), -1.5707963)
    assert r.lane_ids == ("B0", "A0", "R", "S")
    assert r.roadblock_ids == ("in", "cr", "south")  # the lane change stays inside roadblock "in"


def test_parallel_lanes_need_no_lane_change(small_lane_graph: LaneGraph) -> None:
    r = find_route(small_lane_graph, (10.0, 3.5), 0.0, (110.0, 0.0), 0.0)
    # the goal roadblock "out" holds A2 and B2: staying in B is cheapest
    assert r.lane_ids == ("B0", "B1", "B2")


def test_unreachable_goal_raises(small_lane_graph: LaneGraph) -> None:
    with pytest.raises(RouteError, match="unreachable"):
        find_route(small_lane_graph, (10.0, 0.0), 0.0, (25.0, 200.0), 0.0)  # isolated lane Z
    with pytest.raises(RouteError, match="unreachable"):
        find_route(small_lane_graph, (100.0, 0.0), 0.0, (10.0, 0.0), 0.0)  # behind the start


def test_no_lane_near_start_or_goal_raises(small_lane_graph: LaneGraph) -> None:
    with pytest.raises(RouteError, match="start"):
        find_route(small_lane_graph, (10.0, 100.0), 0.0, (110.0, 0.0), 0.0)
    with pytest.raises(RouteError, match="goal"):
        find_route(small_lane_graph, (10.0, 0.0), 0.0, (300.0, 300.0), 0.0)


def test_start_lanes_filters_heading(small_lane_graph: LaneGraph) -> None:
    assert start_lanes(small_lane_graph, (10.0, 0.0), 0.0) == ["A0"]
    assert start_lanes(small_lane_graph, (10.0, 0.0), 3.14159) == []  # wrong way: nothing within pi/4
    # 2.9 m off the centre line (outside every polygon) but within 3 m of A0's centreline and aligned
    assert start_lanes(small_lane_graph, (10.0, -2.9), 0.0) == ["A0"]
    assert start_lanes(small_lane_graph, (10.0, -3.1), 0.0) == []


def test_dijkstra_lane_change_and_allowed_set(small_lane_graph: LaneGraph) -> None:
    # A0 is reachable from B0 only by a lane change; restricting the search to B0 makes it unreachable
    assert dijkstra_lanes(small_lane_graph, ["B0"], {"A0"}) == ["B0", "A0"]
    assert dijkstra_lanes(small_lane_graph, ["B0"], {"A0"}, allowed={"B0"}) is None


def test_dijkstra_lane_change_penalty_trades_off_against_distance() -> None:
    # X0 -> X1 (long, 200 m) -> T, or X0 lane change to Y0 then Y1 (short, 20 m) -> T.
    # Costs: via X: 200 + 10 = 210; via Y: penalty + 0.5 * 30 + 20 + 10 = penalty + 45.
    # So the lane change wins for penalty < 165 m and loses above.
    lanes = {
        "X0": lane_from_centerline(
            "X0", straight((0, 0), (30, 0)), 3.5, successors=("X1",), left_neighbor="Y0", roadblock_id="a"
        ),
        "Y0": lane_from_centerline(
            "Y0", straight((0, 3.5), (30, 3.5)), 3.5, successors=("Y1",), right_neighbor="X0", roadblock_id="a"
        ),
        "X1": lane_from_centerline("X1", straight((30, 0), (230, 0)), 3.5, successors=("T",), roadblock_id="x"),
        "Y1": lane_from_centerline("Y1", straight((30, 3.5), (50, 3.5)), 3.5, successors=("T",), roadblock_id="y"),
        "T": lane_from_centerline("T", straight((230, 0), (240, 0)), 3.5, roadblock_id="t"),
    }
    g = LaneGraph(lanes=link_lanes(lanes))
    assert dijkstra_lanes(g, ["X0"], {"T"}, lane_change_penalty=160.0) == ["X0", "Y0", "Y1", "T"]
    assert dijkstra_lanes(g, ["X0"], {"T"}, lane_change_penalty=170.0) == ["X0", "X1", "T"]


# ------------------------------------------------------------------------------------------- on-route set
def test_connector_leaving_the_route_is_not_on_route(small_lane_graph: LaneGraph) -> None:
    r = find_route(small_lane_graph, (10.0, 0.0), 0.0, (60.0, -50.0), -1.5707963)
    assert not r.is_on_route("A1") and not r.is_on_route("B1")  # straight connectors leave the route
    assert r.is_on_route("B0")  # the parallel lane can lane-change back into A0 before the turn
    assert {"A0", "R", "S"} <= r.on_route_lane_ids
    assert r.on_route_lane_ids == frozenset({"A0", "B0", "R", "S"})


def test_parallel_lanes_are_on_route(small_lane_graph: LaneGraph) -> None:
    r = find_route(small_lane_graph, (10.0, 0.0), 0.0, (110.0, 0.0), 0.0)
    assert r.on_route_lane_ids == frozenset({"A0", "B0", "A1", "B1", "A2", "B2"})


def test_connector_in_a_route_roadblock_that_cannot_reach_the_goal_is_not_on_route() -> None:
    # roadblock "c" groups C1 (-> goal G) and C2 (-> dead end D, another roadblock): C2 is in a route roadblock
    # but leaves the route; lane P1 (parallel to P0, reaches only C2) is not on route either.
    lanes = {
        "P0": lane_from_centerline(
            "P0", straight((0, 0), (20, 0)), 3.5, successors=("C1",), left_neighbor=None, roadblock_id="p"
        ),
        "Q0": lane_from_centerline("Q0", straight((0, 10), (20, 10)), 3.5, successors=("C2",), roadblock_id="q"),
        "C1": lane_from_centerline(
            "C1", straight((20, 0), (30, 0)), 3.5, successors=("G",), roadblock_id="c", is_connector=True
        ),
        "C2": lane_from_centerline(
            "C2", straight((20, 10), (30, 10)), 3.5, successors=("D",), roadblock_id="c", is_connector=True
        ),
        "G": lane_from_centerline("G", straight((30, 0), (60, 0)), 3.5, roadblock_id="g"),
        "D": lane_from_centerline("D", straight((30, 10), (60, 10)), 3.5, roadblock_id="d"),
    }
    g = LaneGraph(lanes=link_lanes(lanes))
    on = on_route_lanes(g, ["p", "c", "g"])
    assert on == frozenset({"P0", "C1", "G"})
    assert "C2" not in on


def test_route_validation() -> None:
    with pytest.raises(RouteError):
        Route((), (), frozenset())
    with pytest.raises(RouteError, match="part of the on-route"):
        Route(("a",), ("x",), frozenset({"y"}))
    with pytest.raises(RouteError):
        route_from_lane_path(chain_graph(), [])


# ------------------------------------------------------------------------------------------- repair
def test_repair_fills_a_missing_link(small_lane_graph: LaneGraph) -> None:
    r = repair_route(small_lane_graph, ["in", "out"], (10.0, 0.0), 0.0)
    assert r.roadblock_ids == ("in", "cs", "out")
    assert r.lane_ids[0] == "A0" and r.lane_ids[-1] in ("A2", "B2")


def test_repair_prepends_when_start_is_outside_the_route(small_lane_graph: LaneGraph) -> None:
    r = repair_route(small_lane_graph, ["cs", "out"], (10.0, 0.0), 0.0)
    assert r.roadblock_ids == ("in", "cs", "out")
    assert r.lane_ids[0] == "A0"
    r2 = repair_route(small_lane_graph, ["south"], (10.0, 3.5), 0.0)  # backward BFS south <- cr <- in
    assert r2.roadblock_ids == ("in", "cr", "south")
    assert r2.lane_ids == ("B0", "A0", "R", "S")


def test_repair_cuts_roadblocks_behind_the_start(small_lane_graph: LaneGraph) -> None:
    r = repair_route(small_lane_graph, ["in", "cs", "out"], (100.0, 0.0), 0.0)
    assert r.roadblock_ids == ("out",)
    assert r.lane_ids == ("A2",)


def test_repair_drops_unknown_and_repeated_ids(small_lane_graph: LaneGraph) -> None:
    r = repair_route(small_lane_graph, ["in", "nope", "in", "cs", "cs", "out"], (10.0, 0.0), 0.0)
    assert r.roadblock_ids == ("in", "cs", "out")


def test_repair_without_start_pose(small_lane_graph: LaneGraph) -> None:
    r = repair_route(small_lane_graph, ["in", "cr", "south"])
    assert r.roadblock_ids == ("in", "cr", "south") and r.lane_ids[-1] == "S"


def test_repair_errors(small_lane_graph: LaneGraph) -> None:
    with pytest.raises(RouteError, match="no roadblock"):
        repair_route(small_lane_graph, ["nope"])
    with pytest.raises(RouteError, match="cannot be bridged"):
        repair_route(small_lane_graph, ["out", "in"])
    with pytest.raises(RouteError, match="cannot be bridged"):
        repair_route(small_lane_graph, ["in", "iso"], (10.0, 0.0), 0.0)
