"""200-scenario sweeps of both suites: every expert invariant, checked by an independent implementation.

Checks (shapely / scipy, not the generator's own code): no ego-agent box overlap, the four ego corners in
``LaneGraph.drivable_area``, no stop-line crossing on red, speed <= limit + 1 m/s, nuPlan comfort bounds
(``nuplan_benchmark.md`` §1.10), route / goal consistency, type shares and route-choice variety per map
family. Marked slow (~1-2 min on 2 cores); CI runs it.
"""

from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np
import pytest
import shapely
from scipy.signal import savgol_filter

from gcpgp_opt.scenarios.scenario import INTERSECTION_TYPES
from gcpgp_opt.scenarios.suite import SUITES, generate_suite, type_counts

pytestmark = pytest.mark.slow

NUM = 200
BOUNDS = {
    "lon_acc": (-4.05, 2.40),
    "lat_acc": (-4.89, 4.89),
    "jerk": (-8.37, 8.37),
    "lon_jerk": (-4.13, 4.13),
    "yaw_rate": (-0.95, 0.95),
    "yaw_acc": (-1.93, 1.93),
}


@pytest.fixture(scope="module", params=["synthetic-intersections", "synthetic-diverse"])
def sweep(request):
    suite = request.param
    return suite, generate_suite(suite, NUM, 100, workers=2, progress=False)


def _comfort(ego, d_center):
    """nuPlan comfort signals, written independently of gcpgp_opt.scenarios.synthetic."""
    t = ego.time_s
    dt = float(np.mean(np.diff(t)))
    n = len(t)
    head = np.unwrap(ego.heading)
    yaw_acc_state = np.gradient(ego.yaw_rate, t)
    ax_c = ego.acceleration + d_center * (ego.yaw_rate**2 + yaw_acc_state)
    lon = np.round(savgol_filter(ax_c, min(8, n), 2), 8)
    lat = np.round(savgol_filter(ego.lateral_acceleration, min(8, n), 2), 8)
    mag = np.round(savgol_filter(np.hypot(ego.acceleration, ego.lateral_acceleration), min(8, n), 2), 8)
    return {
        "lon_acc": lon,
        "lat_acc": lat,
        "jerk": savgol_filter(mag, min(15, n), 2, deriv=1, delta=dt),
        "lon_jerk": savgol_filter(lon, min(15, n), 2, deriv=1, delta=dt),
        "yaw_rate": savgol_filter(head, min(5, n), 2, deriv=1, delta=dt),
        "yaw_acc": savgol_filter(head, min(5, n), 3, deriv=2, delta=dt),
    }


def _box(cx, cy, h, length, width):
    c, s = np.cos(h), np.sin(h)
    hl, hw = length / 2, width / 2
    corners = np.stack(
        [
            np.stack([cx + c * hl - s * hw, cy + s * hl + c * hw], -1),
            np.stack([cx - c * hl - s * hw, cy - s * hl + c * hw], -1),
            np.stack([cx - c * hl + s * hw, cy - s * hl - c * hw], -1),
            np.stack([cx + c * hl + s * hw, cy + s * hl - c * hw], -1),
        ],
        axis=-2,
    )
    return shapely.polygons(corners)


def _violations(scen) -> list[str]:
    out = []
    ego, p, ag, g = scen.ego, scen.ego_params, scen.agents, scen.map
    d = p.rear_axle_to_center
    cx, cy = ego.x + d * np.cos(ego.heading), ego.y + d * np.sin(ego.heading)
    ego_boxes = _box(cx, cy, ego.heading, p.length, p.width)  # (T,)
    # 1. collisions (exact polygon test on candidate pairs)
    if ag.num_agents:
        near = ag.valid & (np.hypot(ag.x - cx[None], ag.y - cy[None]) < 12.0)
        ii, kk = np.nonzero(near)
        if len(ii):
            boxes = _box(ag.x[ii, kk], ag.y[ii, kk], ag.heading[ii, kk], ag.length[ii, kk], ag.width[ii, kk])
            if np.any(shapely.intersects(boxes, ego_boxes[kk])):
                out.append("collision")
    # 2. drivable area: all four corners
    corners = shapely.get_coordinates(ego_boxes)
    if not np.all(g.in_drivable_area(corners)):
        out.append("drivable_area")
    # 3. lights: front bumper must not enter a red route connector
    tl = {lid: i for i, lid in enumerate(scen.traffic_lights.lane_ids)}
    fx = ego.x + p.front_length * np.cos(ego.heading)
    fy = ego.y + p.front_length * np.sin(ego.heading)
    for lid in scen.route.lane_ids:
        if lid not in tl:
            continue
        inside = shapely.contains_xy(g.lanes[lid].polygon, fx, fy)
        if not np.any(inside):
            continue
        k = int(np.argmax(inside))
        if k > 0 and scen.traffic_lights.status[tl[lid], k] == 2:
            out.append("red_light")
    # 4. speed limit of the route lane under the centre
    route = set(scen.route.lane_ids)
    for k, lids in enumerate(g.lanes_containing_many(np.stack([cx, cy], -1))):
        on = [x for x in lids if x in route] or lids
        lims = [g.lanes[x].speed_limit_mps for x in on if g.lanes[x].speed_limit_mps is not None]
        if lims and ego.speed[k] > min(lims) + 1.0:
            out.append("speed_limit")
            break
    # 5. comfort over the scenario iterations and over the whole axis
    k0 = scen.num_history
    for part in (ego.slice(slice(k0, k0 + scen.num_iterations)), ego):
        for name, sig in _comfort(part, d).items():
            lo, hi = BOUNDS[name]
            if not (np.all(sig > lo) and np.all(sig < hi)):
                out.append(f"comfort:{name}")
    return out


def test_every_expert_invariant_holds(sweep):
    suite, scens = sweep
    assert len(scens) == NUM
    bad = {s.scenario_id: v for s in scens if (v := _violations(s))}
    assert not bad, bad


def test_expert_turns_within_its_lateral_limit(sweep):
    """Curve speeds: |v * yaw rate| (finite differences, independent of the generator) <= the style's limit."""
    _, scens = sweep
    over = {}
    for s in scens:
        e = s.ego
        w = np.gradient(np.unwrap(e.heading), e.time_s)
        lim = float(s.metadata["driver_style"]["lat_acc_max"])  # type: ignore[index]
        assert 1.5 <= lim <= 2.5
        peak = float(np.max(np.abs(e.speed * w)))
        if peak > lim + 0.1:
            over[s.scenario_id] = (round(peak, 2), lim)
    assert not over, over


def test_benchmark_scores_the_expert_ttc_safe(sweep):
    """End to end: the benchmark's own closed-loop scoring of an open-loop log replay (first 40 scenarios)."""
    from gcpgp_opt.metrics.aggregate import score_closed_loop
    from gcpgp_opt.planners.log_replay import LogReplayPlanner
    from gcpgp_opt.sim.history import SimulationMode
    from gcpgp_opt.sim.simulator import simulate

    _, scens = sweep
    bad = {}
    for s in scens[:40]:
        r = score_closed_loop(simulate(s, LogReplayPlanner(scenario=s), SimulationMode.OPEN_LOOP))
        # every metric but progress at its best (the devkit's expert holds one state more than the history, so
        # an expert that pulls away at the end makes less than its own progress; metrics/progress.py)
        m = {k: v for k, v in r.metrics.items() if k != "ego_progress_along_expert_route"}
        if min(m.values()) < 0.99 or r.metrics["ego_progress_along_expert_route"] < 0.85:  # sd-s100-00033: 0.895
            bad[s.scenario_id] = {k: round(v, 3) for k, v in r.metrics.items() if v < 0.99}
    assert not bad, bad


def test_time_axis_route_and_goal(sweep):
    _, scens = sweep
    for s in scens:
        assert len(s.ego) == 251 and s.ego.time_s[20] == 0.0 and s.dt == 0.1
        g = s.map
        lanes = s.route.lane_ids
        for a, b in zip(lanes[:-1], lanes[1:], strict=True):
            la = g.lanes[a]
            assert b in la.successors or b in (la.left_neighbor, la.right_neighbor), (s.scenario_id, a, b)
        # the ego starts on the route and the goal lies on it, ahead of the expert's last pose
        start = g.lanes_containing((s.ego.x[0], s.ego.y[0]))
        assert set(start) & set(lanes), s.scenario_id
        goal = (s.mission_goal.x, s.mission_goal.y)
        assert set(g.lanes_containing(goal)) & set(lanes), s.scenario_id
        h = s.ego.heading[-1]
        ahead = (goal[0] - s.ego.x[-1]) * np.cos(h) + (goal[1] - s.ego.y[-1]) * np.sin(h)
        assert ahead > 5.0, s.scenario_id
        for key in ("generator_version", "seed", "driver_style", "map_family"):
            assert key in s.metadata


def test_type_shares_and_route_choice_variety(sweep):
    suite, scens = sweep
    types = SUITES[suite]
    counts = type_counts(scens)
    assert set(counts) == {t.value for t in types}
    assert max(counts.values()) - min(counts.values()) <= 1
    turns: dict[str, set[str]] = defaultdict(set)
    for s in scens:
        if s.scenario_type in INTERSECTION_TYPES:
            turns[str(s.metadata["map_family"])].add(str(s.metadata["ego_turn"]))
    assert turns and all(len(v) >= 2 for v in turns.values()), dict(turns)


def test_driver_styles_vary_and_regenerations_are_rare(sweep):
    _, scens = sweep
    speeds = {round(float(s.metadata["driver_style"]["speed_factor"]), 3) for s in scens}  # type: ignore[index]
    assert len(speeds) > NUM // 2
    attempts = Counter(int(s.metadata["attempts"]) for s in scens)  # type: ignore[call-overload]
    mean = sum(k * v for k, v in attempts.items()) / NUM
    assert mean < 2.0, attempts
