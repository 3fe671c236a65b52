"""Route objects of the ego centre and corners against a literal transcription of the devkit's route extractor.

The oracle below transcribes ``nuplan/planning/metrics/utils/route_extractor.py`` (motional/nuplan-devkit
e924167): ``get_current_route_objects``, ``get_route_obj_with_candidates``, ``remove_extra_lane_connectors``,
``get_route``, ``extract_corners_route`` and ``extract_common_or_connecting_route_objs`` (with
``get_common_route_object`` / ``get_connecting_route_object``), statement by statement, on plain ids: a map object
is its id, ``IS_LANE[id]`` stands for ``isinstance(obj, Lane)`` (else ``LaneConnector``), ``OUT[id]`` / ``IN[id]``
for ``outgoing_edges`` / ``incoming_edges``, ``contains[i]`` (the ids whose polygon contains point i, in map
order) for ``contains_point`` and the map queries, ``in_inter[i]`` for ``is_in_layer(INTERSECTION)`` and
``dist(id, i)`` for ``obj.polygon.distance(Point(*pose))``. Randomised inputs (seeded numpy) are compared with
:mod:`gcpgp_opt.metrics.route_objects`; the same inputs are passed to both sides.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest
import shapely
from handbuilt import ego_states, two_lane_map

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.boxes import ego_footprint
from gcpgp_opt.metrics.route_objects import (
    assign_route,
    common_or_connected,
    compute_route_objects,
    extract_corners_route,
    remove_extra_lane_connectors,
)
from gcpgp_opt.types import VehicleParameters

Ids = list[str]


# ---------------------------------------------------------------------------------------------- oracle
class _World:
    """The plain-id view of a map the transcription works on."""

    def __init__(self, graph: LaneGraph) -> None:
        self.IS_LANE = {lid: not ln.is_connector for lid, ln in graph.lanes.items()}
        self.OUT = {lid: list(ln.successors) for lid, ln in graph.lanes.items()}
        self.IN = {lid: list(ln.predecessors) for lid, ln in graph.lanes.items()}
        self.polygon = {lid: ln.polygon for lid, ln in graph.lanes.items()}


def dk_get_current_route_objects(w: _World, contains: Ids) -> Ids:
    # curr_lane = map_api.get_one_map_object(pose, SemanticMapLayer.LANE)
    lanes = [o for o in contains if w.IS_LANE[o]]
    assert len(lanes) <= 1  # get_one_map_object raises on more than one lane
    curr_lane = lanes[0] if lanes else None
    if curr_lane is None:
        curr_lane_connectors = [o for o in contains if not w.IS_LANE[o]]
        route_objects_with_pose = curr_lane_connectors
    else:
        route_objects_with_pose = [curr_lane]
    return route_objects_with_pose


def dk_get_route_obj_with_candidates(w: _World, contains: Ids, candidate_route_objs: Ids) -> Ids:
    if not len(candidate_route_objs):
        raise ValueError("candidate_route_objs list is empty, no candidates to start with")
    route_objects_with_pose = [one_route_obj for one_route_obj in candidate_route_objs if one_route_obj in contains]
    if not route_objects_with_pose and len(candidate_route_objs) == 1:
        route_objects_with_pose = [
            next_route_obj for next_route_obj in w.OUT[candidate_route_objs[0]] if next_route_obj in contains
        ]
    return route_objects_with_pose


def dk_remove_extra_lane_connectors(w: _World, route_objs: list[Ids]) -> list[Ids]:
    last_to_first_route_list = route_objs[::-1]
    enum = enumerate(last_to_first_route_list)
    for ind, curr_last_obj in enum:
        if ind == 0 or len(curr_last_obj) <= 1:
            continue
        if len(curr_last_obj) > len(last_to_first_route_list[ind - 1]):
            curr_route_obj_ids = [obj for obj in curr_last_obj]
            if all([(obj in curr_route_obj_ids) for obj in last_to_first_route_list[ind - 1]]):
                last_to_first_route_list[ind] = last_to_first_route_list[ind - 1]
        if len(curr_last_obj) <= 1:
            continue
        if last_to_first_route_list[ind - 1] and w.IS_LANE[last_to_first_route_list[ind - 1][0]]:
            next_lane_incoming_edge_ids = [obj for obj in w.IN[last_to_first_route_list[ind - 1][0]]]
            objs_to_keep = [obj for obj in curr_last_obj if obj in next_lane_incoming_edge_ids]
            if objs_to_keep:
                last_to_first_route_list[ind] = objs_to_keep
    return last_to_first_route_list[::-1]


def dk_get_route(
    w: _World, contains: Sequence[Ids], in_inter: Sequence[bool], dist: Callable[[str, int], float]
) -> list[Ids]:
    if not len(contains):
        raise ValueError("invalid poses passed to get_route()")
    route_objs: list[Ids] = []
    curr_route_obj: Ids = []
    for ind in range(len(contains)):
        if curr_route_obj:
            curr_route_obj = dk_get_route_obj_with_candidates(w, contains[ind], curr_route_obj)
        if not curr_route_obj:
            curr_route_obj = dk_get_current_route_objects(w, contains[ind])
            if (
                ind > 1
                and route_objs[-1]
                and not w.IS_LANE[route_objs[-1][0]]
                and ((curr_route_obj and not w.IS_LANE[curr_route_obj[0]]) or (not curr_route_obj and in_inter[ind]))
            ):
                previous_proximal_route_obj = [obj for obj in route_objs[-1] if dist(obj, ind) < 5]
                if previous_proximal_route_obj:
                    curr_route_obj = previous_proximal_route_obj
        route_objs.append(curr_route_obj)
    improved_route_obj = dk_remove_extra_lane_connectors(w, route_objs)
    return improved_route_obj


def dk_extract_corners_route(w: _World, corner_contains: Sequence[Sequence[Ids]]) -> list[list[Ids]]:
    """``corner_contains[ind][j]``: ids containing corner j (FL, RL, RR, FR) of footprint ind."""
    if not len(corner_contains):
        return []
    corners_route: list[list[Ids]] = []
    curr_candid_route_obj: Ids = []
    for ind, ego_corners in enumerate(corner_contains):
        corners_route_objs: list[Ids] = [[], [], [], []]
        next_candid_route_obj: Ids = []
        for j, ego_corner in enumerate(ego_corners):
            route_object: Ids = []
            if curr_candid_route_obj:
                route_object = dk_get_route_obj_with_candidates(w, ego_corner, curr_candid_route_obj)
            if not route_object:
                route_object = dk_get_current_route_objects(w, ego_corner)
                if ind == 1:
                    curr_candid_route_obj += [
                        obj for obj in route_object if obj not in [candid for candid in curr_candid_route_obj]
                    ]
            next_candid_route_obj += [
                obj for obj in route_object if obj not in [candid for candid in next_candid_route_obj]
            ]
            corners_route_objs[j] = route_object
        corners_route.append(corners_route_objs)
        curr_candid_route_obj = next_candid_route_obj
    return corners_route


def dk_extract_common_or_connecting_route_objs(w: _World, corners_route_obj_list: list[Ids]) -> set[str] | None:
    not_in_lane_or_laneconn = [True if len(c) == 0 else False for c in corners_route_obj_list]
    if np.all(not_in_lane_or_laneconn):
        return set()
    if np.any(not_in_lane_or_laneconn):
        return None
    corners_route_obj_ids = [{obj for obj in c} for c in corners_route_obj_list]
    # get_common_route_object
    all_corners_common_obj = set.intersection(*corners_route_obj_ids)
    if len(all_corners_common_obj) > 0:
        return all_corners_common_obj
    # get_connecting_route_object
    all_corners_connecting_obj_ids: set[str] = set()
    front_left_route_obj, rear_left_route_obj, rear_right_route_obj, front_right_route_obj = corners_route_obj_list
    fl_ids, rl_ids, rr_ids, fr_ids = corners_route_obj_ids
    rear_right_route_obj_out_edge_keys = {e for obj in rear_right_route_obj for e in w.OUT[obj]}
    rear_left_route_obj_out_edge_keys = {e for obj in rear_left_route_obj for e in w.OUT[obj]}
    rear_right_obj_or_outgoing_edge = rr_ids.union(rear_right_route_obj_out_edge_keys)
    rear_left_in_rear_right_obj_or_outgoing_edge = rl_ids.intersection(rear_right_obj_or_outgoing_edge)
    rear_left_obj_or_outgoing_edge = rl_ids.union(rear_left_route_obj_out_edge_keys)
    rear_right_in_rear_left_obj_or_outgoing_edge = rr_ids.intersection(rear_left_obj_or_outgoing_edge)
    rear_corners_connecting_obj_ids = rear_left_in_rear_right_obj_or_outgoing_edge.union(
        rear_right_in_rear_left_obj_or_outgoing_edge
    )
    if len(rear_corners_connecting_obj_ids) > 0:
        front_left_obj_or_incoming_edge = fl_ids.union({e for obj in front_left_route_obj for e in w.IN[obj]})
        front_left_rear_right_common_obj_ids = front_left_obj_or_incoming_edge.intersection(
            rear_right_obj_or_outgoing_edge
        )
        front_right_obj_or_incoming_edge = fr_ids.union({e for obj in front_right_route_obj for e in w.IN[obj]})
        front_right_rear_left_common_obj_ids = front_right_obj_or_incoming_edge.intersection(
            rear_left_obj_or_outgoing_edge
        )
        all_corners_connecting_obj_ids = set.intersection(
            front_left_rear_right_common_obj_ids, front_right_rear_left_common_obj_ids
        )
    if len(all_corners_connecting_obj_ids) > 0:
        return all_corners_connecting_obj_ids
    return None


# ---------------------------------------------------------------------------------------------- random inputs
def _random_graph(rng: np.random.Generator, n_lanes: int = 5, n_conn: int = 6) -> LaneGraph:
    """Short straight lanes / connectors scattered over 30 m x 30 m with a random topology."""
    ids = [f"L{i}" for i in range(n_lanes)] + [f"C{i}" for i in range(n_conn)]
    lanes = {}
    for lid in ids:
        p0 = rng.uniform(0.0, 30.0, 2)
        ang = rng.uniform(-np.pi, np.pi)
        p1 = p0 + 6.0 * np.array([np.cos(ang), np.sin(ang)])
        others = [o for o in ids if o != lid]
        succ = tuple(str(s) for s in rng.choice(others, size=int(rng.integers(0, 4)), replace=False))
        lanes[lid] = lane_from_centerline(
            lid, straight(p0, p1), 3.0, successors=succ, is_connector=lid.startswith("C"), roadblock_id=f"R{lid}"
        )
    return LaneGraph(link_lanes(lanes))


def _step(rng: np.random.Generator, graph: LaneGraph, cur: Ids) -> Ids:
    ids = list(graph.lane_ids)
    conns = [i for i in ids if graph.lanes[i].is_connector]
    lanes = [i for i in ids if not graph.lanes[i].is_connector]
    r = rng.random()
    nxt = list(cur)
    if r < 0.3:
        pass
    elif r < 0.45:
        nxt.append(str(rng.choice(conns)))
    elif r < 0.55 and nxt:
        nxt.pop(int(rng.integers(len(nxt))))
    elif r < 0.72 and nxt:
        src = nxt[int(rng.integers(len(nxt)))]
        nxt = list(graph.lanes[src].successors) + ([src] if rng.random() < 0.3 else [])
    elif r < 0.82:
        nxt = []
    else:
        nxt = [str(c) for c in rng.choice(conns, size=int(rng.integers(0, 4)), replace=False)]
        if rng.random() < 0.5:
            nxt.insert(int(rng.integers(len(nxt) + 1)), str(rng.choice(lanes)))
    # unique, at most one lane (the devkit's get_one_map_object asserts it), map order shuffled at times
    out: Ids = []
    for o in nxt:
        if o not in out and (graph.lanes[o].is_connector or not any(not graph.lanes[x].is_connector for x in out)):
            out.append(o)
    if rng.random() < 0.2:
        rng.shuffle(out)
    return out


def _walk(rng: np.random.Generator, graph: LaneGraph, n: int) -> list[Ids]:
    cur: Ids = []
    seq = []
    for _ in range(n):
        cur = _step(rng, graph, cur)
        seq.append(cur)
    return seq


def _corner_walk(rng: np.random.Generator, graph: LaneGraph, n: int) -> list[list[Ids]]:
    base = _walk(rng, graph, n)
    own = [_walk(rng, graph, n) for _ in range(4)]
    return [[base[i] if rng.random() < 0.6 else own[j][i] for j in range(4)] for i in range(n)]


def _dist_fn(w: _World, pts: np.ndarray) -> Callable[[str, int], float]:
    return lambda oid, i: float(w.polygon[oid].distance(shapely.Point(*pts[i])))


SEEDS = range(40)


# ---------------------------------------------------------------------------------------------- comparisons
@pytest.mark.parametrize("seed", SEEDS)
def test_remove_extra_lane_connectors_matches_devkit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = _random_graph(rng)
    w = _World(g)
    for _ in range(10):
        route = _walk(rng, g, int(rng.integers(1, 30)))
        expected = dk_remove_extra_lane_connectors(w, [list(e) for e in route])
        got = remove_extra_lane_connectors(g, [tuple(e) for e in route])
        assert [list(e) for e in got] == expected


@pytest.mark.parametrize("seed", SEEDS)
def test_centre_route_matches_devkit_get_route(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    g = _random_graph(rng)
    w = _World(g)
    for _ in range(5):
        n = int(rng.integers(1, 40))
        contains = _walk(rng, g, n)
        pts = rng.uniform(-5.0, 35.0, (n, 2))
        inter = rng.random(n) < 0.5
        expected = dk_get_route(w, contains, inter.tolist(), _dist_fn(w, pts))
        got = assign_route(g, pts, contains, inter)
        assert [list(e) for e in got] == expected


@pytest.mark.parametrize("seed", SEEDS)
def test_corners_route_matches_devkit(seed: int) -> None:
    rng = np.random.default_rng(2000 + seed)
    g = _random_graph(rng)
    w = _World(g)
    for _ in range(5):
        n = int(rng.integers(1, 30))
        corner_contains = _corner_walk(rng, g, n)
        expected = dk_extract_corners_route(w, corner_contains)
        flat = [c for step in corner_contains for c in step]
        got = extract_corners_route(g, rng.uniform(0.0, 30.0, (n, 4, 2)), flat)
        assert [[list(c) for c in step] for step in got] == expected


@pytest.mark.parametrize("seed", SEEDS)
def test_common_or_connected_matches_devkit(seed: int) -> None:
    rng = np.random.default_rng(3000 + seed)
    g = _random_graph(rng)
    w = _World(g)
    for _ in range(5):
        n = int(rng.integers(1, 30))
        steps = dk_extract_corners_route(w, _corner_walk(rng, g, n))
        for step in steps:
            res = common_or_connected(g, (tuple(step[0]), tuple(step[1]), tuple(step[2]), tuple(step[3])))
            assert (None if res is None else set(res)) == dk_extract_common_or_connecting_route_objs(w, step)


def _driven_cases(n_cases: int = 5):  # type: ignore[no-untyped-def]
    """A wavy drive across the two-lane map: (graph, world, route objects, centres, corners) per case."""
    g = two_lane_map()
    w = _World(g)
    p = VehicleParameters()
    rng = np.random.default_rng(7)
    for _ in range(n_cases):
        t = np.arange(80) * 0.1
        x = 80.0 + 8.0 * t
        y = rng.uniform(-1.0, 4.5) + rng.uniform(0.5, 2.5) * np.sin(rng.uniform(0.5, 2.0) * t)
        h = np.arctan2(np.gradient(y, t), np.gradient(x, t))
        ego = ego_states(t, x, y, h, 8.0)
        centers, corners = ego.center_xy(p), ego_footprint(ego, p)
        yield g, w, compute_route_objects(g, centers, corners), centers, corners


def test_route_objects_on_a_driven_map_match_devkit() -> None:
    """The same comparison with the map's own point queries."""
    for g, w, r, centers, corners in _driven_cases():
        c_contains = g.lanes_containing_many(centers)
        exp_center = dk_get_route(w, c_contains, g.in_intersection(centers).tolist(), _dist_fn(w, centers))
        assert [list(e) for e in r.center] == exp_center
        k_contains = g.lanes_containing_many(corners.reshape(-1, 2))
        exp_corners = dk_extract_corners_route(w, [k_contains[4 * i : 4 * i + 4] for i in range(len(centers))])
        assert [[list(c) for c in step] for step in r.corners] == exp_corners
        exp_common = [dk_extract_common_or_connecting_route_objs(w, s) for s in exp_corners]
        assert [None if c is None else set(c) for c in r.common] == exp_common


# ---------------------------------------------------------------------------------------------- hand cases
def test_hand_cases_of_the_devkit_pruning_and_corner_candidates() -> None:
    g = two_lane_map()
    # a multi-connector entry followed by an empty entry is cleared; a non-subset next entry keeps it whole
    assert remove_extra_lane_connectors(g, [("C0", "C1"), ()]) == [(), ()]
    assert remove_extra_lane_connectors(g, [("C0", "C1"), ("C1",)]) == [("C1",), ("C1",)]
    assert remove_extra_lane_connectors(g, [("C0", "C1"), ("C1", "C0")]) == [("C0", "C1"), ("C1", "C0")]
    # corners: a corner still inside the previous step's objects keeps them before the map is asked again
    both = ["A0", "C0"]  # a point in the A0 / C0 overlap: the map query alone returns the lane A0
    flat = [["C0"]] * 4 + [both] * 4
    got = extract_corners_route(g, np.zeros((2, 4, 2)), flat)
    assert got[1] == (("C0",),) * 4
    # connected corners: the result is the intersection (not the union) of the FL-with-RR and FR-with-RL sets;
    # leaving C0 with the front-left corner already in B0: {B0, C0} & {C0} = {C0}
    assert common_or_connected(g, (("C0",), ("A0",), ("A0",), ("C0",))) == frozenset({"A0", "C0"})
    assert common_or_connected(g, (("B0",), ("C0",), ("C0",), ("C0",))) == frozenset({"C0"})
