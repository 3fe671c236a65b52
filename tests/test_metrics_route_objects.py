"""Route-object assignment: centre route, corner assignment and the common-or-connected test."""

import numpy as np
from handbuilt import ego_states, two_lane_map

from gcpgp_opt.metrics.boxes import ego_footprint
from gcpgp_opt.metrics.route_objects import assign_route, common_or_connected, compute_route_objects
from gcpgp_opt.types import VehicleParameters

P = VehicleParameters()
D = P.rear_axle_to_center


def _route(x, y, heading=0.0):
    g = two_lane_map()
    x = np.atleast_1d(np.asarray(x, float))
    ego = ego_states(np.arange(len(x)) * 0.1, x, y, heading, 5.0)
    return g, compute_route_objects(g, ego.center_xy(P), ego_footprint(ego, P))


def test_single_lane_in_the_middle_of_a_lane() -> None:
    _, r = _route([50.0], 0.0)
    assert r.center == (("A0",),)
    assert r.common == (frozenset({"A0"}),)
    assert r.single_lane.tolist() == [True]


def test_straddling_two_parallel_lanes_is_multiple_lanes() -> None:
    _, r = _route([50.0], 1.75)
    assert r.common == (None,)
    assert r.single_lane.tolist() == [False]


def test_lane_to_connector_is_connected() -> None:
    # rear corners in A0, front corners in connector C0
    _, r = _route([100.0 - D], 0.0)
    assert r.common[0] is not None and {"A0", "C0"} <= set(r.common[0])
    assert r.single_lane.tolist() == [True]


def test_off_road_and_partly_off_road() -> None:
    _, r = _route([50.0, 50.0], [-10.0, -1.5])
    assert r.common[0] == frozenset()
    assert r.common[1] is None  # right corners off every lane
    assert r.single_lane.tolist() == [False, False]
    assert r.corner_off_lane[1].tolist() == [False, False, True, True]


def test_centre_route_follows_successors_and_keeps_lane_over_connector_overlap() -> None:
    g = two_lane_map()
    xs = np.array([95.0, 99.9, 100.5, 110.0, 119.5, 121.0])
    route = assign_route(g, np.stack([xs, np.zeros_like(xs)], axis=-1))
    assert route == [("A0",), ("A0",), ("C0",), ("C0",), ("C0",), ("B0",)]


def test_common_or_connected_unconnected_objects() -> None:
    g = two_lane_map()
    # rear in A0, front in B1: not connected
    assert common_or_connected(g, (("B1",), ("A0",), ("A0",), ("B1",))) is None
