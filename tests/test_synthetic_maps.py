"""Procedural map families: geometry, topology, signal plans, conflict zones."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcpgp_opt.maps.lane_graph import StopLineKind
from gcpgp_opt.maps.route import find_route
from gcpgp_opt.scenarios.synthetic_maps import (
    Control,
    MapFamily,
    Turn,
    build_map,
    conflict_table,
    smooth_connector,
)
from gcpgp_opt.types import wrap_angle

JUNCTIONS = [f for f in MapFamily if f.is_junction]


def _curvature(pts: np.ndarray) -> np.ndarray:
    d = np.gradient(pts, axis=0)
    dd = np.gradient(d, axis=0)
    return (d[:, 0] * dd[:, 1] - d[:, 1] * dd[:, 0]) / np.hypot(d[:, 0], d[:, 1]) ** 3


@pytest.fixture(scope="module", params=list(MapFamily), ids=lambda f: f.value)
def smap(request):
    return build_map(np.random.default_rng(3), request.param)


def test_lane_widths_and_speed_limits(smap):
    for lane in smap.graph.lanes.values():
        gap = np.hypot(*(lane.left_boundary - lane.right_boundary).T)
        assert np.all((gap > 3.0 - 1e-6) & (gap < 3.8 + 1e-6)), lane.id
        assert lane.speed_limit_mps is not None and 8.0 <= lane.speed_limit_mps <= 17.0


def test_topology_is_consistent(smap):
    g = smap.graph
    for lid, lane in g.lanes.items():
        for s in lane.successors:
            assert lid in g.lanes[s].predecessors
            # successors start where the lane ends, with the same heading
            assert np.hypot(*(g.lanes[s].centerline[0] - lane.centerline[-1])) < 1e-6
            assert abs(float(wrap_angle(g.lanes[s].headings[0] - lane.headings[-1]))) < 0.02
        if lane.left_neighbor is not None:
            nb = g.lanes[lane.left_neighbor]
            assert nb.right_neighbor == lid and nb.roadblock_id == lane.roadblock_id
            assert not lane.is_connector


def test_junction_roadblocks_and_signals():
    for fam in JUNCTIONS:
        for seed in range(4):
            m = build_map(np.random.default_rng(seed), fam)
            g = m.graph
            assert len(g.intersections) == 1
            for c in m.connectors:
                lane = g.lanes[c.lane_id]
                assert lane.is_connector and lane.roadblock_id == f"rbc-a{c.from_arm}-a{c.to_arm}"
                assert lane.has_traffic_light == (m.control is Control.SIGNAL)
                assert g.lanes[c.src_lane].roadblock_id.startswith(f"rb-a{c.from_arm}i")
                assert g.in_intersection(lane.centerline[len(lane.centerline) // 2][None])[0]
                if c.stop_kind is not None:
                    assert any(c.lane_id in sl.lane_ids and sl.kind == c.stop_kind for sl in g.stop_lines)
            turns = {c.turn for c in m.connectors}
            assert {Turn.LEFT, Turn.RIGHT} <= turns
            if fam in (MapFamily.FOUR_WAY_SIGNAL, MapFamily.FOUR_WAY_STOP):
                assert Turn.STRAIGHT in turns and len(g.crosswalks) == 4
            if fam is MapFamily.FOUR_WAY_STOP:
                assert {c.stop_kind for c in m.connectors} == {StopLineKind.STOP_SIGN}
            if fam is MapFamily.T_YIELD:  # only the stem is controlled
                assert {c.stop_kind is None for c in m.connectors if c.from_arm != 1} == {True}
                assert all(c.stop_kind is not None for c in m.connectors if c.from_arm == 1)


def test_connectors_have_zero_end_curvature_and_realistic_radii():
    for fam in JUNCTIONS:
        m = build_map(np.random.default_rng(11), fam)
        for c in m.connectors:
            cl = m.graph.lanes[c.lane_id].centerline
            k = _curvature(cl)
            assert abs(k[1]) < 0.02 and abs(k[-2]) < 0.02, c.lane_id
            if c.turn is not Turn.STRAIGHT:
                assert 0.04 < np.max(np.abs(k)) < 0.25, (c.lane_id, np.max(np.abs(k)))
                sign = np.sign(np.sum(k))
                assert sign == (1.0 if c.turn is Turn.LEFT else -1.0)


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi / 2 * 1.1, np.pi / 2 * 1.1),
    st.floats(10.0, 40.0),
    st.floats(-8.0, 8.0),
)
def test_smooth_connector_properties(h0, turn, dist, lateral):
    p0 = np.array([1.0, -2.0])
    t0 = np.array([np.cos(h0), np.sin(h0)])
    n0 = np.array([-t0[1], t0[0]])
    p1 = p0 + dist * t0 + lateral * n0 + 0.3 * dist * np.sign(turn) * n0 * abs(np.sin(turn))
    h1 = h0 + turn
    pts = smooth_connector(p0, h0, p1, h1)
    assert np.allclose(pts[0], p0) and np.allclose(pts[-1], p1, atol=1e-6)
    d0 = pts[1] - pts[0]
    d1 = pts[-1] - pts[-2]
    assert abs(float(wrap_angle(np.arctan2(d0[1], d0[0]) - h0))) < 0.03
    assert abs(float(wrap_angle(np.arctan2(d1[1], d1[0]) - h1))) < 0.03
    k = _curvature(pts)
    # curvature ramps from ~0 at both ends (continuous with straight lanes)
    assert abs(k[1]) <= 0.25 * np.max(np.abs(k)) + 0.01
    assert abs(k[-2]) <= 0.25 * np.max(np.abs(k)) + 0.01


def test_signal_plan_has_protected_lefts_without_conflicting_greens():
    for fam in (MapFamily.FOUR_WAY_SIGNAL, MapFamily.T_SIGNAL):
        for seed in range(6):
            m = build_map(
                np.random.default_rng(seed), fam, require_left_pocket_on=2 if fam is MapFamily.T_SIGNAL else 0
            )
            sig = m.signal
            assert sig is not None
            ct = conflict_table(m)
            times = np.arange(0.0, sig.cycle_s, 0.1)
            status = sig.status(len(m.connectors), times, 0.0)
            assert set(np.unique(status)) == {0, 1, 2}
            prot = [i for i, c in enumerate(m.connectors) if c.protected]
            assert prot, "a left pocket gives a protected-left phase"
            for i in prot:
                green = status[i] == 0
                others = [j for j in range(len(m.connectors)) if j != i and ct.kind[i, j] == 0]
                # no crossing movement is green while a protected left is green
                assert not np.any(green & np.any(status[others] == 0, axis=0))
            # every green is followed by yellow (never green -> red directly)
            for row in status:
                trans = np.nonzero(np.diff(row.astype(int)) != 0)[0]
                for t in trans:
                    if row[t] == 0:
                        assert row[t + 1] == 1


def test_conflict_table_crossings():
    m = build_map(np.random.default_rng(5), MapFamily.FOUR_WAY_STOP)
    ct = conflict_table(m)
    assert np.array_equal(ct.kind, ct.kind.T)
    straights = [i for i, c in enumerate(m.connectors) if c.turn is Turn.STRAIGHT]
    # straight movements of perpendicular arms cross each other
    for i in straights:
        for j in straights:
            ai, aj = m.connectors[i].from_arm, m.connectors[j].from_arm
            if (ai - aj) % 2 == 1:
                assert ct.kind[i, j] == 0 and ct.c_in[i, j] < ct.c_out[i, j]
    # connectors leaving the same lane diverge
    for i, c in enumerate(m.connectors):
        for j, d in enumerate(m.connectors):
            if i != j and c.src_lane == d.src_lane:
                assert ct.kind[i, j] == 2
    # each connector crosses at least one crosswalk strip (its own arm's and the exit's)
    assert np.all(np.sum(np.isfinite(ct.w_in), axis=1) >= 2)


def test_routes_exist_through_every_connector():
    m = build_map(np.random.default_rng(2), MapFamily.T_SIGNAL)
    g = m.graph
    for c in m.connectors:
        src = g.lanes[c.src_lane]
        dst = g.lanes[c.dst_lane]
        p0, h0 = src.centerline[0], src.headings[0]
        p1 = dst.centerline[-1]
        route = find_route(g, p0, h0, p1, dst.headings[-1], lane_change_penalty=1e4)
        assert c.lane_id in route.lane_ids


def test_roads_straight_and_curved():
    for curved in (False, True):
        fam = MapFamily.CURVED_ROAD if curved else MapFamily.STRAIGHT_ROAD
        m = build_map(np.random.default_rng(4), fam, min_lanes=2)
        fwd = [ch for ch in m.entry_chains if ch[0].startswith("rf")]
        assert len(fwd) >= 2 and not m.connectors
        k = np.concatenate([_curvature(m.graph.lanes[lid].centerline) for lid in fwd[0]])
        if curved:
            assert np.max(np.abs(k)) > 1 / 500.0
        assert np.max(np.abs(k)) < 1 / 100.0
        # parallel lanes of a roadblock are neighbours
        first = m.graph.lanes[fwd[0][0]]
        assert first.right_neighbor == fwd[1][0]


def test_shoulders_widen_the_drivable_area_but_not_the_lanes() -> None:
    """A 1 m shoulder ring is drivable (0.9 m outside a lane edge) but belongs to no lane; 1.1 m is off-road."""
    import numpy as np

    from gcpgp_opt.maps.builders import SHOULDER_WIDTH_M
    from gcpgp_opt.scenarios.synthetic_maps import MapFamily, build_map

    smap = build_map(np.random.default_rng(3), MapFamily.STRAIGHT_ROAD)
    g = smap.graph
    assert g.extra_drivable, "straight roads carry shoulders"
    # the outermost forward lane: step outwards (to its right) from its right boundary
    lane = max((ln for ln in g.lanes.values() if ln.right_neighbor is None), key=lambda ln: ln.length)
    i = len(lane.centerline) // 2
    p, h = lane.right_boundary[i], lane.headings[i]
    right = np.array([np.sin(h), -np.cos(h)])
    inside = p + (SHOULDER_WIDTH_M - 0.1) * right
    outside = p + (SHOULDER_WIDTH_M + 0.1) * right
    assert g.in_drivable_area(inside)[0] and not g.in_drivable_area(outside)[0]
    assert g.lanes_containing(inside) == []
