"""No at-fault collisions: each collision class, once-only counting, group scoring."""

import numpy as np
import pytest
from handbuilt import ego_states, tracks, two_lane_map

from gcpgp_opt.metrics.boxes import ego_footprint
from gcpgp_opt.metrics.collisions import CollisionGroup, CollisionType, compute_collisions
from gcpgp_opt.metrics.route_objects import compute_route_objects
from gcpgp_opt.types import AgentType, VehicleParameters

P = VehicleParameters()
D = P.rear_axle_to_center
G = two_lane_map()


def _collide(ego_speed, ego_y, tx, ty, tvx, agent_type=AgentType.VEHICLE, n_steps=1, tlen=4.5):
    """Ego rear axle at (50, ego_y) heading east; one track at (tx, ty) relative to the ego centre."""
    t = np.arange(n_steps) * 0.1
    ego = ego_states(t, 50.0, ego_y, 0.0, ego_speed)
    cx = 50.0 + D
    ag = tracks(np.full((1, n_steps), cx + tx), ego_y + ty, 0.0, tvx, 0.0, length=tlen, agent_type=[int(agent_type)])
    corners = ego_footprint(ego, P)
    route = compute_route_objects(G, ego.center_xy(P), corners)
    return compute_collisions(ego, P, ag, route.single_lane, corners)


def test_no_collision() -> None:
    r = _collide(5.0, 0.0, 20.0, 0.0, 5.0)
    assert r.score == 1.0 and r.first_index.tolist() == [-1]


def test_stopped_ego_is_not_at_fault() -> None:
    r = _collide(0.0, 0.0, -4.0, 0.0, 5.0)
    assert r.collision_type.tolist() == [CollisionType.STOPPED_EGO]
    assert r.score == 1.0


def test_stopped_ego_threshold() -> None:
    assert _collide(0.05, 0.0, -4.0, 0.0, 5.0).collision_type[0] == CollisionType.STOPPED_EGO
    assert _collide(0.06, 0.0, -4.0, 0.0, 5.0).collision_type[0] == CollisionType.ACTIVE_REAR


def test_stopped_track_is_at_fault() -> None:
    r = _collide(5.0, 0.0, 4.5, 0.0, 0.0)
    assert r.collision_type.tolist() == [CollisionType.STOPPED_TRACK]
    assert r.at_fault.tolist() == [True] and r.score == 0.0
    assert r.group_counts[CollisionGroup.VEHICLE] == 1


def test_rear_collision_is_not_at_fault() -> None:
    r = _collide(5.0, 0.0, -4.5, 0.0, 8.0)
    assert r.collision_type.tolist() == [CollisionType.ACTIVE_REAR]
    assert r.score == 1.0


def test_front_collision_is_at_fault() -> None:
    r = _collide(10.0, 0.0, 4.5, 0.0, 5.0)
    assert r.collision_type.tolist() == [CollisionType.ACTIVE_FRONT]
    assert r.score == 0.0


def test_lateral_collision_depends_on_single_lane() -> None:
    # track beside the ego (shorter than ego, so the front edge is untouched), 0.15 m lateral overlap
    inside = _collide(5.0, 0.0, 0.0, 2.0, 5.0)
    assert inside.collision_type.tolist() == [CollisionType.ACTIVE_LATERAL]
    assert inside.score == 1.0
    straddling = _collide(5.0, 1.75, 0.0, 2.0, 5.0)
    assert straddling.collision_type.tolist() == [CollisionType.ACTIVE_LATERAL]
    assert straddling.score == 0.0


def test_once_per_track_and_exclusion_mask() -> None:
    r = _collide(5.0, 0.0, 4.5, 0.0, 0.0, n_steps=6)
    assert r.first_index.tolist() == [0]
    assert r.group_counts[CollisionGroup.VEHICLE] == 1
    assert r.collided[:, 0].all() and r.at_fault_frame.tolist() == [True] + [False] * 5


@pytest.mark.parametrize(("n_objects", "score"), [(1, 0.5), (2, 0.0)])
def test_static_object_group_scoring(n_objects: int, score: float) -> None:
    ego = ego_states(np.array([0.0]), 50.0, 0.0, 0.0, 5.0)
    cx = 50.0 + D
    xs = np.array([[cx + 2.8], [cx + 2.8]])[:n_objects]
    ys = np.array([-0.8, 0.8])[:n_objects]
    ag = tracks(xs, ys, 0.0, 0.0, 0.0, length=0.5, width=0.5, agent_type=[int(AgentType.STATIC)] * n_objects)
    corners = ego_footprint(ego, P)
    route = compute_route_objects(G, ego.center_xy(P), corners)
    r = compute_collisions(ego, P, ag, route.single_lane, corners)
    assert r.group_counts[CollisionGroup.OBJECT] == n_objects
    assert r.score == score


def test_pedestrian_collision_scores_zero() -> None:
    r = _collide(5.0, 0.0, 2.8, 0.0, 1.0, agent_type=AgentType.PEDESTRIAN, tlen=0.6)
    assert r.group_counts[CollisionGroup.VRU] == 1 and r.score == 0.0


def test_invalid_track_samples_do_not_collide() -> None:
    ego = ego_states(np.array([0.0]), 50.0, 0.0, 0.0, 5.0)
    ag = tracks(np.array([[50.0 + D + 4.5]]), 0.0, valid=np.array([[False]]))
    corners = ego_footprint(ego, P)
    r = compute_collisions(ego, P, ag, np.array([True]), corners)
    assert r.first_index.tolist() == [-1]
