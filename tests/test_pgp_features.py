"""PGP / GC-PGP lane-graph features: node split, edges, masks, init node, GT traversal, collate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import Lane, LaneGraph, StopLine, StopLineKind
from gcpgp_opt.maps.route import Route
from gcpgp_opt.predict.batch import (
    EDGE_NONE,
    EDGE_PROXIMAL,
    EDGE_SUCCESSOR,
    EDGE_TERMINAL,
    FUTURE_STEPS,
    HISTORY_STEPS,
    PGPBatch,
    PGPSample,
)
from gcpgp_opt.predict.features import (
    FeatureConfig,
    FeatureError,
    MapNodeCache,
    _split_sizes,
    build_map_nodes,
    build_sample,
    collate,
    flip_sample,
    to_ego_frame,
)
from gcpgp_opt.types import AgentTracks, AgentType, EgoStates

CFG = FeatureConfig()
W = 3.5


# ------------------------------------------------------------------ helpers
def lane(lid: str, p0, p1, rb: str | None = None, **kw) -> Lane:
    return lane_from_centerline(lid, straight(p0, p1), W, roadblock_id=rb or f"rb_{lid}", **kw)


def line_through(lid: str, center, heading: float, half_len: float, rb: str | None = None) -> Lane:
    c = np.asarray(center, float)
    d = np.array([np.cos(heading), np.sin(heading)])
    return lane(lid, c - half_len * d, c + half_len * d, rb)


def graph(*lanes: Lane, **kw) -> LaneGraph:
    return LaneGraph(lanes=link_lanes({ln.id: ln for ln in lanes}), **kw)


def route_of(g: LaneGraph, lane_ids) -> Route:
    lanes = tuple(lane_ids)
    return Route(
        roadblock_ids=tuple(g.lanes[x].roadblock_id for x in lanes),
        lane_ids=lanes[:1],
        on_route_lane_ids=frozenset(lanes),
    )


def ego_track(p=(0.0, 0.0), heading=0.0, v=5.0, t_hist=2.0, t_fut=8.0) -> tuple[EgoStates, EgoStates]:
    """Straight constant-speed ego: (history ending at p at t=0, future after t=0)."""
    n_h = int(round(t_hist / 0.1))
    t = np.arange(-n_h, int(round(t_fut / 0.1)) + 1) * 0.1
    x = p[0] + v * t * np.cos(heading)
    y = p[1] + v * t * np.sin(heading)
    e = EgoStates.from_kinematics(t, x, y, np.full(len(t), heading), np.full(len(t), v))
    return e.slice(slice(0, n_h + 1)), e.slice(slice(n_h + 1, None))


def ego_along(points: np.ndarray, v: float, s0: float) -> tuple[EgoStates, EgoStates]:
    """Ego driving along a polyline at speed v, at arc length s0 at t = 0."""
    d = np.diff(points, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))])
    t = np.arange(-20, 81) * 0.1
    s = np.clip(s0 + v * t, 0, cum[-1])
    x, y = np.interp(s, cum, points[:, 0]), np.interp(s, cum, points[:, 1])
    hseg = np.arctan2(d[:, 1], d[:, 0])
    h = hseg[np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(hseg) - 1)]
    e = EgoStates.from_kinematics(t, x, y, h, np.full(len(t), v))
    return e.slice(slice(0, 21)), e.slice(slice(21, None))


def agents_at(positions, types=None, num_steps: int = 21, heading=0.0, speed=0.0) -> AgentTracks:
    p = np.asarray(positions, float).reshape(-1, 2)
    n = len(p)
    types = np.full(n, int(AgentType.VEHICLE)) if types is None else np.asarray(types)
    ones = np.ones((n, num_steps))
    return AgentTracks(
        track_id=np.arange(n, dtype=np.int64),
        agent_type=types.astype(np.int64),
        x=p[:, :1] * ones,
        y=p[:, 1:] * ones,
        heading=heading * ones,
        vx=speed * np.cos(heading) * ones,
        vy=speed * np.sin(heading) * ones,
        length=4.0 * ones,
        width=2.0 * ones,
        valid=np.ones((n, num_steps), bool),
    )


def build(g, route, hist, agents=None, red=frozenset(), cfg=CFG, fut=None, cache=None) -> PGPSample:
    agents = agents if agents is not None else AgentTracks.empty(len(hist))
    return build_sample(g, route, hist, agents, red, cfg, node_cache=cache, future=fut)


def nodes_of(s: PGPSample, lane_id: str) -> np.ndarray:
    return np.flatnonzero(np.asarray(s.node_lane_ids) == lane_id)


def edges(s: PGPSample, typ: int) -> set[tuple[int, int]]:
    r, c = np.nonzero(s.edge_type == typ)
    return {(int(a), int(s.s_next[a, b])) for a, b in zip(r, c, strict=True)}


def straight_scene(**cfg_kw):
    g = graph(lane("a", (-10, 0), (35, 0), successors=("b",)), lane("b", (35, 0), (80, 0)))
    hist, fut = ego_track()
    return g, route_of(g, ["a", "b"]), hist, fut


# ------------------------------------------------------------------ config
def test_config_validation_and_version():
    assert CFG.num_node_features == 8
    assert FeatureConfig(use_red_light=False).num_node_features == 7
    assert FeatureConfig(use_route_feature=True).num_node_features == 9
    assert FeatureConfig().feature_version == CFG.feature_version
    assert FeatureConfig(proximal_distance_m=5.0).feature_version != CFG.feature_version
    for bad in (
        dict(extent=(10.0, 80.0, -50.0, 50.0)),
        dict(polyline_length=10),
        dict(history_step_s=0.1),
        dict(future_horizon_s=6.0),
        dict(proximal_yaw_rad=0.0),
        dict(agent_node_radius_m=-1.0),
        dict(max_vehicles=-1),
    ):
        with pytest.raises(ValueError):
            FeatureConfig(**bad)


# ------------------------------------------------------------------ shapes / node split
@pytest.mark.parametrize("red,route_feat", [(True, False), (False, False), (True, True)])
def test_sample_shapes_and_dtypes(red, route_feat):
    cfg = FeatureConfig(use_red_light=red, use_route_feature=route_feat)
    g, route, hist, fut = straight_scene()
    s = build(g, route, hist, agents_at([(10, 3), (20, -3)], [0, 1]), cfg=cfg, fut=fut)
    n, e1 = s.s_next.shape
    assert s.node_feats.shape == (n, 20, cfg.num_node_features) and s.node_feats.dtype == np.float32
    assert s.target_history.shape == (HISTORY_STEPS, 5) and s.target_history.dtype == np.float32
    assert s.agent_feats.shape == (2, HISTORY_STEPS, 6) and s.agent_feats.dtype == np.float32
    assert s.s_next.dtype == np.int64 and s.edge_type.dtype == np.int64
    for name in (
        "node_pose_valid",
        "agent_valid",
        "agent_node_valid",
        "edge_on_route",
        "node_on_route",
        "future_valid",
        "evf_gt",
        "target_history_valid",
    ):
        assert getattr(s, name).dtype == np.bool_, name
    assert s.node_seq_gt.dtype == np.int64 and s.node_seq_gt.shape == (FUTURE_STEPS,)
    assert s.init_node.dtype == np.float32 and s.init_node_on_route.dtype == np.float32
    assert np.all(s.future_valid) and np.all(s.target_history_valid)
    assert np.all(np.isfinite(s.node_feats))
    # invalid poses are zero
    assert np.all(s.node_feats[~s.node_pose_valid] == 0)


def test_45m_lane_splits_into_three_nodes():
    g = graph(lane("a", (0, 0), (45, 0)))
    nodes = build_map_nodes(g, CFG)
    assert nodes.num_nodes == 3
    assert nodes.pose_valid.sum(axis=1).tolist() == [16, 16, 14]
    # 1 m spacing, consecutive nodes continue along the lane
    xs = nodes.xy[..., 0][nodes.pose_valid]
    np.testing.assert_allclose(xs, np.arange(46.0))
    assert {tuple(e) for e in nodes.succ.tolist()} == {(0, 1), (1, 2)}


@given(st.integers(1, 400))
def test_split_rule_property(k):
    sizes = _split_sizes(k, 20)
    assert sum(sizes) == k and max(sizes) <= 20 and len(sizes) == int(np.ceil(k / 20))


# ------------------------------------------------------------------ edges
def test_successor_edges_across_lanes_and_branches():
    g = graph(
        lane("a", (-10, 0), (30, 0), successors=("b", "c")),
        lane("b", (30, 0), (60, 0)),
        lane_from_centerline("c", np.array([[30, 0], [40, -2], [50, -12]]), W, roadblock_id="rc"),
    )
    hist, _ = ego_track()
    s = build(g, route_of(g, ["a", "b"]), hist)
    a, b, c = nodes_of(s, "a"), nodes_of(s, "b"), nodes_of(s, "c")
    succ = edges(s, EDGE_SUCCESSOR)
    assert (a[0], a[1]) in succ and (a[-1], b[0]) in succ and (a[-1], c[0]) in succ
    assert (a[0], b[0]) not in succ
    # successor columns come first in each row
    for n in range(len(s.node_lane_ids)):
        t = s.edge_type[n, :-1]
        nz = t[t != EDGE_NONE]
        assert np.all(np.diff(nz) >= 0), "successors first, then proximal"
        assert np.all(t[len(nz) :] == EDGE_NONE)
    # boundary flag = no successor among the selected nodes
    boundary = s.node_feats[:, 0, 6] == 1
    assert boundary[b[-1]] and boundary[c[-1]] and not boundary[a[-1]]


@pytest.mark.parametrize("offset,expected", [(3.9, True), (4.1, False)])
def test_proximal_distance_threshold(offset, expected):
    g = graph(lane("a", (-5, 0), (10, 0)), lane("b", (-5, offset), (10, offset)))
    hist, _ = ego_track()
    s = build(g, route_of(g, ["a"]), hist)
    a, b = nodes_of(s, "a")[0], nodes_of(s, "b")[0]
    prox = edges(s, EDGE_PROXIMAL)
    assert ((a, b) in prox) is expected and ((b, a) in prox) is expected


@pytest.mark.parametrize("angle,expected", [(np.pi / 4 - 0.01, True), (np.pi / 4 + 0.01, False)])
def test_proximal_yaw_threshold(angle, expected):
    g = graph(line_through("a", (2, 0), 0.0, 6), line_through("b", (2, 0), angle, 6))
    hist, _ = ego_track()
    s = build(g, route_of(g, ["a"]), hist)
    a, b = nodes_of(s, "a")[0], nodes_of(s, "b")[0]
    assert ((a, b) in edges(s, EDGE_PROXIMAL)) is expected


@pytest.mark.parametrize("b_start,expected", [(19.0, True), (21.0, False)])
def test_proximal_centroid_prefilter(b_start, expected):
    # min pose distance ~3.2 m in both cases; centroids 18.7 m vs 20.7 m apart
    g = graph(lane("a", (0, 0), (19, 0)), lane("b", (b_start, 3), (b_start + 19, 3)))
    hist, _ = ego_track(p=(5.0, 0.0))
    s = build(g, route_of(g, ["a"]), hist)
    a, b = nodes_of(s, "a")[0], nodes_of(s, "b")[0]
    assert ((a, b) in edges(s, EDGE_PROXIMAL)) is expected


def test_successor_pairs_are_not_proximal():
    g, route, hist, _ = straight_scene()
    s = build(g, route, hist)
    assert not (edges(s, EDGE_SUCCESSOR) & edges(s, EDGE_PROXIMAL))
    assert not any((d, a) in edges(s, EDGE_SUCCESSOR) for a, d in edges(s, EDGE_PROXIMAL))


def test_terminal_edge_is_last_column():
    g = graph(lane("a", (-10, 0), (60, 0)), lane("b", (-10, 3.5), (60, 3.5)))
    hist, _ = ego_track()
    s = build(g, route_of(g, ["a"]), hist)
    n = s.s_next.shape[0]
    assert np.all(s.edge_type[:, -1] == EDGE_TERMINAL)
    np.testing.assert_array_equal(s.s_next[:, -1], np.arange(n) + n)
    assert not np.any(s.edge_type[:, :-1] == EDGE_TERMINAL)
    assert np.all(s.s_next[:, :-1] < n)
    # empty slots point at their own row (Q2)
    r, c = np.nonzero(s.edge_type[:, :-1] == EDGE_NONE)
    np.testing.assert_array_equal(s.s_next[r, c], r)


# ------------------------------------------------------------------ agents
def test_agent_node_validity_threshold():
    g = graph(lane("a", (-10, 0), (70, 0)))
    hist, _ = ego_track()
    s = build(g, route_of(g, ["a"]), hist, agents_at([(30, 9.9), (30, -10.1)]))
    # agents sorted nearest first: (30, 9.9) is agent 0
    np.testing.assert_allclose(s.agent_feats[0, -1, :2], [30, 9.9], atol=1e-4)
    node30 = [i for i in range(len(s.node_lane_ids)) if np.any(np.abs(s.node_feats[i, :, 0] - 30) < 0.5)]
    assert len(node30) == 1
    assert s.agent_node_valid[node30[0], 0]
    assert not np.any(s.agent_node_valid[:, 1])


def test_agent_selection_types_extent_and_order():
    g = graph(lane("a", (-10, 0), (70, 0)))
    hist, _ = ego_track()
    pos = [(30, 0), (5, 0), (100, 0), (10, 2), (20, 1)]
    types = [AgentType.VEHICLE, AgentType.VEHICLE, AgentType.VEHICLE, AgentType.STATIC, AgentType.BICYCLE]
    cfg = FeatureConfig(max_vehicles=1)
    s = build(g, route_of(g, ["a"]), hist, agents_at(pos, np.array(types, np.int64)), cfg=cfg)
    # (100, 0) outside extent, static dropped, only the nearest vehicle kept; bicycle is a VRU
    np.testing.assert_allclose(s.agent_feats[:, -1, :2], [[5, 0], [20, 1]], atol=1e-4)
    np.testing.assert_array_equal(s.agent_feats[:, -1, 5], [0, 1])


def test_agent_dynamics_features():
    g = graph(lane("a", (-10, 0), (70, 0)))
    hist, _ = ego_track(v=0.0)
    t = hist.time_s
    n = len(t)
    v = 2.0 + 1.0 * (t - t[0])  # accelerating at 1 m/s^2 heading north, turning at 0.2 rad/s
    heading = 0.5 + 0.2 * (t - t[0])
    ag = AgentTracks(
        track_id=np.array([7]),
        agent_type=np.array([0]),
        x=np.full((1, n), 20.0),
        y=np.full((1, n), 3.0),
        heading=heading[None],
        vx=(v * np.cos(heading))[None],
        vy=(v * np.sin(heading))[None],
        length=np.full((1, n), 4.0),
        width=np.full((1, n), 2.0),
        valid=np.ones((1, n), bool),
    )
    s = build(g, route_of(g, ["a"]), hist, ag)
    np.testing.assert_allclose(s.agent_feats[0, :, 2], v[[10, 12, 14, 16, 18, 20]], atol=1e-5)
    np.testing.assert_allclose(s.agent_feats[0, :, 3], 1.0, atol=1e-4)
    np.testing.assert_allclose(s.agent_feats[0, :, 4], 0.2, atol=1e-4)
    assert np.all(s.agent_valid)


# ------------------------------------------------------------------ init node
def _init_scene(lanes: list[Lane], route_lanes: list[str]):
    g = graph(*lanes)
    hist, _ = ego_track(p=(0.0, 0.0))
    return build(g, route_of(g, route_lanes), hist)


def _init_lanes(s: PGPSample, dist: np.ndarray) -> set[str]:
    return {s.node_lane_ids[i] for i in np.flatnonzero(dist > 0)}


@pytest.mark.parametrize("offset,expected", [(2.9, {"a", "b"}), (3.1, {"b"})])
def test_init_node_distance_threshold(offset, expected):
    s = _init_scene([line_through("a", (0, offset), 0.0, 8), line_through("b", (0, -2.5), 0.0, 8)], ["a", "b"])
    assert _init_lanes(s, s.init_node) == expected
    assert _init_lanes(s, s.init_node_on_route) == expected
    np.testing.assert_allclose(s.init_node[s.init_node > 0], 1.0 / len(expected))


@pytest.mark.parametrize("angle,expected", [(np.pi / 4 - 0.02, {"a", "b"}), (np.pi / 4 + 0.02, {"b"})])
def test_init_node_yaw_threshold(angle, expected):
    s = _init_scene([line_through("a", (0, 1.0), angle, 8), line_through("b", (0, -2.5), 0.0, 8)], ["a", "b"])
    assert _init_lanes(s, s.init_node) == expected


def test_init_node_route_restriction_and_fallbacks():
    a_off = line_through("a", (0, 1.0), 0.0, 8)
    b_on = line_through("b", (0, -2.5), 0.0, 8)
    s = _init_scene([a_off, b_on], ["b"])
    assert _init_lanes(s, s.init_node) == {"a", "b"}
    assert _init_lanes(s, s.init_node_on_route) == {"b"}
    # fallback 1: no on-route candidate within 3 m -> closest on-route node with a matching heading
    c_far = line_through("c", (0, -6.0), 0.0, 8)
    d_far = line_through("d", (0, -9.0), 0.0, 8)
    s = _init_scene([a_off, c_far, d_far], ["c", "d"])
    assert _init_lanes(s, s.init_node) == {"a"}
    assert _init_lanes(s, s.init_node_on_route) == {"c"}
    # fallback 2: no node passes the yaw test -> the closest node overall (route ignored)
    a_rev = line_through("a", (0, 2.0), np.pi, 8)
    c_rev = line_through("c", (0, -4.0), np.pi, 8)
    s = _init_scene([a_rev, c_rev], ["c"])
    assert _init_lanes(s, s.init_node_on_route) == {"a"}
    assert _init_lanes(s, s.init_node) == {"a"}


# ------------------------------------------------------------------ route
def test_edge_on_route_semantics():
    g = graph(
        lane("a", (-10, 0), (30, 0), successors=("b", "c")),
        lane("b", (30, 0), (70, 0)),
        lane_from_centerline("c", np.array([[30, 0], [40, -2], [50, -12]]), W, roadblock_id="rc"),
        lane("p", (-10, 3.5), (70, 3.5)),
    )
    hist, _ = ego_track()
    s = build(g, route_of(g, ["a", "b"]), hist)
    on = {s.node_lane_ids[i] for i in np.flatnonzero(s.node_on_route)}
    assert on == {"a", "b"}
    real = (s.edge_type == EDGE_SUCCESSOR) | (s.edge_type == EDGE_PROXIMAL)
    n = s.s_next.shape[0]
    expect = real & s.node_on_route[np.minimum(s.s_next, n - 1)]
    expect[:, -1] = True
    np.testing.assert_array_equal(s.edge_on_route, expect)
    a_last, b0, c0 = nodes_of(s, "a")[-1], nodes_of(s, "b")[0], nodes_of(s, "c")[0]
    cols = {
        int(s.s_next[a_last, k]): bool(s.edge_on_route[a_last, k])
        for k in range(s.s_next.shape[1] - 1)
        if s.edge_type[a_last, k] != EDGE_NONE
    }
    assert cols[b0] is True and cols[c0] is False


def test_route_and_red_light_node_features():
    g = graph(
        lane("a", (-10, 0), (30, 0), successors=("x",)),
        lane("x", (30, 0), (45, 0), successors=("b",), is_connector=True, has_traffic_light=True),
        lane("b", (45, 0), (80, 0)),
    )
    hist, _ = ego_track()
    cfg = FeatureConfig(use_red_light=True, use_route_feature=True)
    s = build(g, route_of(g, ["a", "x"]), hist, red=frozenset({"x", "unknown"}), cfg=cfg)
    red = s.node_feats[:, 0, 7] == 1
    assert {s.node_lane_ids[i] for i in np.flatnonzero(red)} == {"x"}
    route_f = s.node_feats[:, 0, 8] == 1
    np.testing.assert_array_equal(route_f, s.node_on_route)
    assert {s.node_lane_ids[i] for i in np.flatnonzero(route_f)} == {"a", "x"}


def test_stop_line_and_crosswalk_flags():
    from gcpgp_opt.maps.lane_graph import Crosswalk

    sl = StopLine("s", Polygon([(9.5, -2), (10.5, -2), (10.5, 2), (9.5, 2)]), StopLineKind.STOP_SIGN, ("a",))
    cw = Crosswalk("c", Polygon([(19.5, -5), (22.5, -5), (22.5, 5), (19.5, 5)]))
    g = graph(lane("a", (-10, 0), (60, 0)), stop_lines=(sl,), crosswalks=(cw,))
    hist, _ = ego_track()
    s = build(g, route_of(g, ["a"]), hist)
    x = s.node_feats[..., 0][s.node_pose_valid]
    np.testing.assert_array_equal(np.sort(x[s.node_feats[..., 3][s.node_pose_valid] == 1]), [10.0])
    np.testing.assert_array_equal(np.sort(x[s.node_feats[..., 4][s.node_pose_valid] == 1]), [20.0, 21.0, 22.0])


# ------------------------------------------------------------------ GT traversal
def test_gt_traversal_straight():
    g, route, hist, fut = straight_scene()
    s = build(g, route, hist, fut=fut)  # ego at x=0, 5 m/s -> future x = 2.5 .. 40
    n = s.s_next.shape[0]
    a, b = nodes_of(s, "a"), nodes_of(s, "b")
    # lane a: x -10..35 (46 poses: 16/16/14 -> x -10..5, 6..21, 22..35); b: 35..80
    expected = [a[0], a[1], a[2], b[0]]
    np.testing.assert_array_equal(s.node_seq_gt[:4], expected)
    np.testing.assert_array_equal(s.node_seq_gt[4:], b[0] + n)
    visited = {(int(r), int(s.s_next[r, c])) for r, c in zip(*np.nonzero(s.evf_gt[:, :-1]), strict=True)}
    assert visited == {(a[0], a[1]), (a[1], a[2]), (a[2], b[0])}
    assert np.flatnonzero(s.evf_gt[:, -1]).tolist() == [b[0]]
    np.testing.assert_allclose(s.future_xy[:, 0], 2.5 * np.arange(1, 17), atol=1e-4)
    np.testing.assert_allclose(s.future_xy[:, 1], 0.0, atol=1e-6)


def _turn_graph():
    r = 10.0
    th = np.linspace(-np.pi / 2, 0, 30)
    arc = np.stack([20 + r * np.cos(th), r + r * np.sin(th)], -1)  # (20,0) -> (30,10), left turn
    a = lane("a", (-20, 0), (20, 0), successors=("t", "s"))
    t = lane_from_centerline("t", arc, W, successors=("n",), roadblock_id="rt", is_connector=True)
    s = lane("s", (20, 0), (60, 0), rb="rs")
    n = lane("n", (30, 10), (30, 60))
    return graph(a, t, s, n), np.concatenate([straight((-20, 0), (20, 0))[:-1], arc, straight((30, 10), (30, 60))[1:]])


def test_gt_traversal_turn_restricted_to_route():
    g, path = _turn_graph()
    hist, fut = ego_along(path, v=6.0, s0=20.0)  # at (0, 0), 48 m of future: a -> t -> n
    s = build(g, route_of(g, ["a", "t", "n"]), hist, fut=fut)
    n = s.s_next.shape[0]
    a, t, nn = nodes_of(s, "a"), nodes_of(s, "t"), nodes_of(s, "n")
    assert len(a) == 3 and len(t) == 1
    expected = [a[1], a[2], t[0], nn[0]]
    np.testing.assert_array_equal(s.node_seq_gt[:4], expected)
    assert np.all(s.node_seq_gt[4:] == nn[0] + n)
    visited = {(int(r), int(s.s_next[r, c])) for r, c in zip(*np.nonzero(s.evf_gt[:, :-1]), strict=True)}
    assert visited == {(a[1], a[2]), (a[2], t[0]), (t[0], nn[0])}
    assert s.evf_gt[nn[0], -1] and s.evf_gt[:, -1].sum() == 1
    # every visited edge is a real edge
    assert np.all(s.edge_type[:, :-1][s.evf_gt[:, :-1]] != EDGE_NONE)


def test_gt_traversal_without_future_is_empty():
    g, route, hist, _ = straight_scene()
    s = build(g, route, hist)
    assert not s.future_valid.any() and not s.evf_gt.any()
    n = s.s_next.shape[0]
    assert np.all((s.node_seq_gt >= n) & (s.node_seq_gt < 2 * n))


def test_gt_traversal_skips_poses_beyond_extent():
    g = graph(lane("a", (-10, 0), (250, 0)))
    hist, fut = ego_track(v=15.0)  # 120 m in 8 s, past the 80 m (+10 m) extent
    s = build(g, route_of(g, ["a"]), hist, fut=fut)
    n = s.s_next.shape[0]
    seq = s.node_seq_gt
    last_real = seq[seq < n][-1]
    assert np.max(s.node_feats[last_real, :, 0][s.node_pose_valid[last_real]]) >= 80.0
    assert np.all(np.diff(seq[seq < n]) == 1)


# ------------------------------------------------------------------ frames
def test_ego_frame_transform_of_rotated_ego():
    h = 1.1
    p = np.array([5.0, -3.0])
    ahead = p + 10 * np.array([np.cos(h), np.sin(h)])
    np.testing.assert_allclose(to_ego_frame(ahead, p, h), [10.0, 0.0], atol=1e-12)
    g = graph(line_through("a", p, h, 60))
    hist, fut = ego_track(p=tuple(p), heading=h, v=4.0)
    s = build(g, route_of(g, ["a"]), hist, agents_at([ahead], heading=h), fut=fut)
    np.testing.assert_allclose(s.agent_feats[0, -1, :2], [10.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(s.node_feats[..., 1][s.node_pose_valid], 0.0, atol=1e-4)
    np.testing.assert_allclose(s.node_feats[..., 2][s.node_pose_valid], 0.0, atol=1e-4)
    # history 1 s at 0.2 s, oldest first, present at the origin
    np.testing.assert_allclose(s.target_history[:, 0], -4.0 * np.array([1.0, 0.8, 0.6, 0.4, 0.2, 0.0]), atol=1e-4)
    np.testing.assert_allclose(s.target_history[:, 1:2], 0.0, atol=1e-4)
    np.testing.assert_allclose(s.target_history[:, 2], 4.0, atol=1e-5)
    np.testing.assert_allclose(s.future_xy[:, 0], 2.0 * np.arange(1, 17), atol=1e-4)


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-1e3, 1e3),
    st.floats(-1e3, 1e3),
    st.floats(-np.pi, np.pi),
    st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=2, max_size=5),
)
def test_ego_frame_preserves_distances(x0, y0, h, pts):
    p = np.asarray(pts)
    q = to_ego_frame(p, (x0, y0), h)
    np.testing.assert_allclose(np.linalg.norm(q[0] - q[1]), np.linalg.norm(p[0] - p[1]), rtol=1e-9, atol=1e-9)
    back = np.stack(
        [x0 + np.cos(h) * q[:, 0] - np.sin(h) * q[:, 1], y0 + np.sin(h) * q[:, 0] + np.cos(h) * q[:, 1]], -1
    )
    np.testing.assert_allclose(back, p, atol=1e-8)


def test_short_history_marks_missing_rows_invalid():
    g, route, hist, _ = straight_scene()
    s = build(g, route, hist.slice(slice(16, None)), AgentTracks.empty(5))  # 0.4 s of history
    np.testing.assert_array_equal(s.target_history_valid, [False, False, False, True, True, True])
    assert np.all(s.target_history[:3] == 0)


# ------------------------------------------------------------------ errors
def test_feature_error_far_from_lanes():
    g, route, _, _ = straight_scene()
    hist, _ = ego_track(p=(1000.0, 1000.0))
    with pytest.raises(FeatureError, match="no lane"):
        build(g, route, hist)
    hist, _ = ego_track(p=(0.0, 15.0))  # nodes in the extent but > max_lane_distance_m away
    with pytest.raises(FeatureError, match="no lane within 10"):
        build(g, route, hist)


def test_feature_error_on_nan_history():
    g, route, hist, _ = straight_scene()
    hist.x[-3] = np.nan  # arrays stay mutable behind the frozen dataclass
    with pytest.raises(FeatureError, match="non-finite"):
        build(g, route, hist)


# ------------------------------------------------------------------ determinism / cache
def test_determinism_and_cache_equivalence():
    g, path = _turn_graph()
    hist, fut = ego_along(path, v=6.0, s0=20.0)
    route = route_of(g, ["a", "t", "n"])
    ag = agents_at([(10, 3), (25, 5), (5, -3)], [0, 1, 0], speed=2.0)
    cache = MapNodeCache()
    s1 = build(g, route, hist, ag, fut=fut, cache=cache)
    s2 = build(g, route, hist, ag, fut=fut, cache=cache)
    s3 = build(g, route, hist, ag, fut=fut, cache=None)
    assert cache.builds == 1 and len(cache) == 1
    for f in dataclasses.fields(PGPSample):
        a, b, c = (getattr(x, f.name) for x in (s1, s2, s3))
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(a, c)
        else:
            assert a == b == c


def test_cache_is_per_map_object():
    g1, route, hist, _ = straight_scene()
    g2 = graph(lane("a", (-10, 2), (80, 2)))
    cache = MapNodeCache(max_maps=1)
    s1 = build(g1, route, hist, cache=cache)
    s2 = build(g2, route_of(g2, ["a"]), hist, cache=cache)
    assert cache.builds == 2 and len(cache) == 1
    assert set(s1.node_lane_ids) == {"a", "b"} and set(s2.node_lane_ids) == {"a"}
    np.testing.assert_allclose(s2.node_feats[..., 1][s2.node_pose_valid], 2.0, atol=1e-5)


# ------------------------------------------------------------------ flip
def test_flip_mirrors_y_and_headings():
    g, path = _turn_graph()
    hist, fut = ego_along(path, v=6.0, s0=20.0)
    s = build(g, route_of(g, ["a", "t", "n"]), hist, agents_at([(10, 3)], heading=0.3, speed=1.0), fut=fut)
    f = flip_sample(s)
    np.testing.assert_array_equal(f.node_feats[..., 1], -s.node_feats[..., 1])
    np.testing.assert_array_equal(f.node_feats[..., 2], -s.node_feats[..., 2])
    np.testing.assert_array_equal(f.node_feats[..., 0], s.node_feats[..., 0])
    np.testing.assert_array_equal(f.future_xy[:, 1], -s.future_xy[:, 1])
    np.testing.assert_array_equal(f.agent_feats[..., 1], -s.agent_feats[..., 1])
    np.testing.assert_array_equal(f.s_next, s.s_next)
    g2 = flip_sample(f)
    for name in ("node_feats", "agent_feats", "target_history", "future_xy"):
        np.testing.assert_array_equal(getattr(g2, name), getattr(s, name))


# ------------------------------------------------------------------ collate
def _small_and_big():
    g_small = graph(lane("a", (-10, 0), (30, 0)))
    hist, fut = ego_track()
    small = build(g_small, route_of(g_small, ["a"]), hist, fut=fut)
    g_big, path = _turn_graph()
    hist_b, fut_b = ego_along(path, v=6.0, s0=20.0)
    big = build(g_big, route_of(g_big, ["a", "t", "n"]), hist_b, agents_at([(5, 2), (8, -2)]), fut=fut_b)
    return small, big


def test_collate_remaps_terminal_and_goal_indices():
    small, big = _small_and_big()
    ns, nb = small.s_next.shape[0], big.s_next.shape[0]
    assert ns < nb and small.s_next.shape[1] < big.s_next.shape[1]
    batch = collate([small, big])
    assert isinstance(batch, PGPBatch)
    n, e1 = batch.num_nodes, batch.s_next.shape[2]
    assert n == nb and e1 == big.s_next.shape[1] and batch.batch_size == 2
    sn, et = batch.s_next[0].numpy(), batch.edge_type[0].numpy()
    np.testing.assert_array_equal(sn[:, -1], np.arange(n) + n)  # terminal n + N_batch (also padded rows)
    assert np.all(et[:, -1] == EDGE_TERMINAL)
    k = small.s_next.shape[1] - 1
    np.testing.assert_array_equal(sn[:ns, :k], small.s_next[:, :k])
    np.testing.assert_array_equal(et[:ns, :k], small.edge_type[:, :k])
    assert np.all(et[:, k:-1] == EDGE_NONE) and np.all(et[ns:, :-1] == EDGE_NONE)
    seq = small.node_seq_gt
    expect = np.where(seq >= ns, seq - ns + n, seq)
    np.testing.assert_array_equal(batch.node_seq_gt[0].numpy(), expect)
    assert np.any(seq >= ns) and np.all(batch.node_seq_gt[0].numpy()[seq >= ns] >= n)
    np.testing.assert_array_equal(batch.node_seq_gt[1].numpy(), big.node_seq_gt)
    # evf terminal column moved with the terminal edge
    np.testing.assert_array_equal(batch.evf_gt[0, :ns, -1].numpy(), small.evf_gt[:, -1])
    np.testing.assert_array_equal(batch.evf_gt[0, :ns, :k].numpy(), small.evf_gt[:, :k])
    # masks, on-route terminal column for every element (not Q10), padded agents invalid
    assert batch.node_valid[0, :ns].all() and not batch.node_valid[0, ns:].any()
    assert batch.edge_on_route[:, :, -1].all()
    assert batch.init_node[0, ns:].sum() == 0 and torch.allclose(batch.init_node.sum(1), torch.ones(2))
    assert batch.agent_feats.shape[1] == 2 and not batch.agent_valid[0].any()
    assert batch.s_next.dtype == torch.int64 and batch.node_feats.dtype == torch.float32
    assert batch.evf_gt.dtype == torch.bool and batch.node_valid.dtype == torch.bool
    assert int(batch.s_next.max()) < 2 * n and int(batch.node_seq_gt.max()) < 2 * n


def test_collate_padded_rows_finite_after_masked_softmax():
    small, big = _small_and_big()
    batch = collate([small, big])
    logits = torch.randn(batch.s_next.shape, generator=torch.Generator().manual_seed(0))
    masked = logits.masked_fill(batch.edge_type == EDGE_NONE, float("-inf"))
    p = torch.softmax(masked, dim=-1)
    assert torch.isfinite(p).all()
    torch.testing.assert_close(p.sum(-1), torch.ones(p.shape[:2]))
    # GC-PGP hard route mask keeps every row alive too
    masked2 = logits.masked_fill((batch.edge_type == EDGE_NONE) | ~batch.edge_on_route, float("-inf"))
    assert torch.isfinite(torch.softmax(masked2, dim=-1)).all()


def test_collate_single_and_empty():
    small, _ = _small_and_big()
    b = collate([small])
    np.testing.assert_array_equal(b.s_next[0].numpy(), small.s_next)
    np.testing.assert_array_equal(b.node_seq_gt[0].numpy(), small.node_seq_gt)
    with pytest.raises(ValueError):
        collate([])


def test_gt_traversal_prefers_route_nodes_over_closer_off_route_lane():
    g = graph(lane("a", (-10, 0), (80, 0)), lane("o", (-10, -1.0), (80, -1.0)))
    hist, fut = ego_track(p=(0.0, -1.0))  # the expert drives exactly on the off-route lane
    s = build(g, route_of(g, ["a"]), hist, fut=fut)
    n = s.s_next.shape[0]
    seq = s.node_seq_gt[s.node_seq_gt < n]
    assert {s.node_lane_ids[i] for i in seq} == {"a"}
    # PGP init ignores the route, GC-PGP init keeps only the route lane
    assert {s.node_lane_ids[i] for i in np.flatnonzero(s.init_node)} == {"a", "o"}
    assert {s.node_lane_ids[i] for i in np.flatnonzero(s.init_node_on_route)} == {"a"}


@settings(max_examples=15, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-30, 30), st.floats(-30, 30), st.floats(-np.pi, np.pi), st.floats(3.0, 45.0)),
        min_size=2,
        max_size=6,
    )
)
def test_proximal_edges_match_brute_force(specs):
    lanes = []
    for i, (x, y, h, length) in enumerate(specs):
        lanes.append(line_through(f"l{i}", (x, y), h, length / 2))
    nodes = build_map_nodes(graph(*lanes), CFG)
    m = nodes.num_nodes
    succ = {tuple(e) for e in nodes.succ.tolist()}
    prox = {tuple(e) for e in nodes.prox.tolist()}
    pts = [nodes.xy[i][nodes.pose_valid[i]] for i in range(m)]
    hd = [nodes.heading[i][nodes.pose_valid[i]] for i in range(m)]
    for i in range(m):
        for j in range(m):
            if i == j:
                continue
            dmin = np.min(np.linalg.norm(pts[i][:, None] - pts[j][None], axis=-1))
            yi = np.arctan2(np.sin(hd[i]).mean(), np.cos(hd[i]).mean())
            yj = np.arctan2(np.sin(hd[j]).mean(), np.cos(hd[j]).mean())
            dyaw = abs((yi - yj + np.pi) % (2 * np.pi) - np.pi)
            dc = np.linalg.norm(pts[i].mean(0) - pts[j].mean(0))
            related = (i, j) in succ or (j, i) in succ
            # skip pairs within float noise of a threshold
            if min(abs(dmin - 4.0), abs(dyaw - np.pi / 4), abs(dc - 20.0)) < 1e-6:
                continue
            expected = (not related) and dmin <= 4.0 and dyaw <= np.pi / 4 and dc <= 20.0
            assert ((i, j) in prox) == expected, (i, j, dmin, dyaw, dc)


def test_sample_from_planner_input_matches_build_sample():
    from gcpgp_opt.planners.base import PlannerInitialization, PlannerInput
    from gcpgp_opt.predict.features import sample_from_planner_input
    from gcpgp_opt.types import MissionGoal, TrafficLightStatus

    g = graph(
        lane("a", (-10, 0), (30, 0), successors=("x",)),
        lane("x", (30, 0), (45, 0), is_connector=True, has_traffic_light=True),
    )
    hist, _ = ego_track()
    route = route_of(g, ["a", "x"])
    ag = agents_at([(12, 3)])
    init = PlannerInitialization(map=g, route=route, mission_goal=MissionGoal(40.0, 0.0))
    inp = PlannerInput(
        iteration=0, time_s=0.0, ego_history=hist, agent_history=ag, traffic_lights={"x": TrafficLightStatus.RED}
    )
    cache = MapNodeCache()
    s = sample_from_planner_input(init, inp, CFG, cache)
    ref = build(g, route, hist, ag, red=frozenset({"x"}))
    np.testing.assert_array_equal(s.node_feats, ref.node_feats)
    assert s.node_feats[nodes_of(s, "x"), 0, 7].tolist() == [1.0]
    assert not s.future_valid.any()
