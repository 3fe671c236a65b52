"""Time to collision: threshold 0.95 s, cones, stopped ego, exclusion of collided tracks."""

import numpy as np
import pytest
from handbuilt import ego_states, tracks, two_lane_map

from gcpgp_opt.metrics.boxes import ego_footprint
from gcpgp_opt.metrics.collisions import compute_collisions
from gcpgp_opt.metrics.route_objects import compute_route_objects
from gcpgp_opt.metrics.ttc import compute_ttc, ttc_times
from gcpgp_opt.types import AgentType, VehicleParameters

P = VehicleParameters()
G = two_lane_map()


def _ttc(ego_x, ego_y, speed, tx, ty, tvx=0.0, theading=0.0, n_steps=1, agent_type=AgentType.VEHICLE, tlen=4.5):
    t = np.arange(n_steps) * 0.1
    ego = ego_states(t, np.asarray(ego_x, float) + speed * t, ego_y, 0.0, speed)
    ag = tracks(
        np.asarray(tx, float) + tvx * t[None, :], ty, theading, tvx, 0.0, length=tlen, agent_type=[int(agent_type)]
    )
    corners = ego_footprint(ego, P)
    route = compute_route_objects(G, ego.center_xy(P), corners)
    coll = compute_collisions(ego, P, ag, route.single_lane, corners)
    inter = G.in_intersection(np.stack([ego.x, ego.y], axis=-1))
    return compute_ttc(ego, P, ag, route.single_lane, inter, coll)


def _gap_ahead(gap: float, tlen: float = 4.5) -> float:
    """Track centre x for a bumper gap [m] ahead of an ego whose rear axle is at x = 50."""
    return 50.0 + P.front_length + gap + tlen / 2


def test_time_grid_is_the_devkit_arange() -> None:
    t = ttc_times()
    assert len(t) == 29 and t[0] == pytest.approx(0.1) and t[-1] == pytest.approx(2.9)


@pytest.mark.parametrize(("gap", "ttc", "score"), [(8.5, 0.9, 0.0), (9.5, 1.0, 1.0), (35.0, np.inf, 1.0)])
def test_threshold_across_0_95_s(gap: float, ttc: float, score: float) -> None:
    r = _ttc(50.0, 0.0, 10.0, _gap_ahead(gap), 0.0)
    assert r.ttc_s[0] == pytest.approx(ttc)
    assert r.score == score


def test_moving_lead_vehicle_uses_relative_motion() -> None:
    # closing speed 5 m/s, 4.75 m gap -> collision between 0.9 and 1.0 s
    r = _ttc(50.0, 0.0, 10.0, _gap_ahead(4.75), 0.0, tvx=5.0)
    assert r.ttc_s[0] == pytest.approx(1.0)


def test_stopped_ego_and_track_behind_give_infinite_ttc() -> None:
    assert np.isinf(_ttc(50.0, 0.0, 0.004, _gap_ahead(0.5), 0.0).ttc_s[0])
    # a faster vehicle approaching from behind is not a candidate
    r = _ttc(50.0, 0.0, 5.0, 50.0 - P.rear_length - 3.0, 0.0, tvx=15.0)
    assert np.isinf(r.ttc_s[0])


def test_lateral_track_only_counts_when_not_in_a_single_lane() -> None:
    # a vehicle crossing from the left, 60 deg off the heading: outside the 30 deg cone
    cross = dict(tx=56.0, ty=8.0, tvx=0.0, theading=-np.pi / 2)
    single = _ttc(50.0, 0.0, 3.0, **cross)
    assert np.isinf(single.ttc_s[0])
    # same geometry with a crossing speed, ego straddling lanes: candidate -> finite TTC
    t = np.array([0.0])
    ego = ego_states(t, 50.0, 1.75, 0.0, 3.0)
    ag = tracks(np.array([[56.0]]), 1.75 + 8.0, -np.pi / 2, 0.0, -8.0)
    corners = ego_footprint(ego, P)
    route = compute_route_objects(G, ego.center_xy(P), corners)
    assert not route.single_lane[0]
    coll = compute_collisions(ego, P, ag, route.single_lane, corners)
    r = compute_ttc(ego, P, ag, route.single_lane, np.array([False]), coll)
    assert np.isfinite(r.ttc_s[0]) and r.score == 0.0
    r_single = compute_ttc(ego, P, ag, np.array([True]), np.array([False]), coll)
    assert np.isinf(r_single.ttc_s[0])
    r_inter = compute_ttc(ego, P, ag, np.array([True]), np.array([True]), coll)
    assert np.isfinite(r_inter.ttc_s[0])


def test_at_fault_collision_forces_zero_then_track_is_excluded() -> None:
    # ego drives into a stopped car: at-fault collision at iteration 0, excluded afterwards
    r = _ttc(50.0, 0.0, 5.0, _gap_ahead(-0.5), 0.0, n_steps=3)
    assert r.ttc_s[0] == 0.0
    assert np.isinf(r.ttc_s[1:]).all()
    assert r.score == 0.0


def test_static_objects_do_not_move() -> None:
    # a static object with a (spurious) velocity in the log: projected at speed 0
    r = _ttc(50.0, 0.0, 10.0, _gap_ahead(9.5, 0.5), 0.0, tvx=-20.0, agent_type=AgentType.STATIC, tlen=0.5)
    assert r.ttc_s[0] == pytest.approx(1.0)
