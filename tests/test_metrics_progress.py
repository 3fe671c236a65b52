"""Ego progress along the expert route (tau = 2 m) and ego is making progress (0.2)."""

import numpy as np
import pytest
from handbuilt import two_lane_map

from gcpgp_opt.metrics.progress import (
    compute_progress,
    expert_roadblocks,
    progress_along_roadblocks,
    progress_ratio,
)
from gcpgp_opt.metrics.route_objects import assign_route

G = two_lane_map()


def _xy(xs, y=0.0):
    xs = np.asarray(xs, float)
    return np.stack([xs, np.full_like(xs, y)], axis=-1)


def _progress(ego_x, expert_x, ego_y=0.0):
    exp = _xy(expert_x)
    return compute_progress(G, _xy(ego_x, ego_y), exp, assign_route(G, exp))


def test_expert_roadblock_list() -> None:
    exp = _xy(np.linspace(90, 130, 41))
    rbs = expert_roadblocks(G, assign_route(G, exp))
    assert [r.roadblock_id for r in rbs] == ["RA", "RC", "RB"]
    assert [r.lane_id for r in rbs] == ["A0", "C0", "B0"]


def test_progress_across_roadblocks_is_the_travelled_distance() -> None:
    exp = _xy(np.linspace(90, 130, 41))
    rbs = expert_roadblocks(G, assign_route(G, exp))
    p = progress_along_roadblocks(G, rbs, exp)
    assert p.sum() == pytest.approx(40.0, abs=1e-9)
    # sparse poses that jump over the connector roadblock: skipped roadblock counts in full
    sparse = progress_along_roadblocks(G, rbs, _xy([90.0, 95.0, 130.0, 135.0]))
    np.testing.assert_allclose(sparse, [0.0, 5.0, 35.0, 5.0], atol=1e-9)
    # lane changes inside a roadblock keep the progress
    lc = progress_along_roadblocks(G, rbs, np.array([[90.0, 0.0], [95.0, 1.75], [99.0, 3.5]]))
    np.testing.assert_allclose(lc, [0.0, 5.0, 4.0], atol=1e-9)


def test_pose_outside_every_route_roadblock_adds_nothing() -> None:
    exp = _xy(np.linspace(10, 60, 51))
    rbs = expert_roadblocks(G, assign_route(G, exp))
    p = progress_along_roadblocks(G, rbs, np.array([[20.0, 0.0], [25.0, -30.0], [30.0, 0.0]]))
    np.testing.assert_allclose(p, [0.0, 0.0, 10.0], atol=1e-9)


@pytest.mark.parametrize(
    ("ego_m", "expert_m", "ratio"),
    [(20.0, 40.0, 0.5), (1.0, 10.0, 0.2), (-1.9, 10.0, 0.2), (-2.1, 10.0, 0.0), (0.5, 1.0, 1.0), (50.0, 40.0, 1.0)],
)
def test_ratio_with_tau(ego_m: float, expert_m: float, ratio: float) -> None:
    assert progress_ratio(ego_m, expert_m, False) == pytest.approx(ratio)


def test_ratio_is_one_without_expert_route() -> None:
    assert progress_ratio(0.0, 0.0, True) == 1.0
    off_map = compute_progress(G, _xy([0.0, 1.0], -50.0), _xy([0.0, 10.0], -50.0), [(), ()])
    assert off_map.expert_route_empty and off_map.ratio == 1.0 and off_map.making_progress == 1.0


@pytest.mark.parametrize(("ego_m", "making"), [(7.6, 0.0), (8.4, 1.0)])
def test_making_progress_threshold(ego_m: float, making: float) -> None:
    r = _progress(np.linspace(10, 10 + ego_m, 30), np.linspace(10, 50, 30))
    assert r.expert_progress_m == pytest.approx(40.0)
    assert r.ratio == pytest.approx(ego_m / 40.0)
    assert r.making_progress == making


# ------------------------------------------------------------------ expert trajectory as the devkit takes it
# nuPlan: ``scenario.get_expert_ego_trajectory()`` yields all N scenario states, while the simulation history
# holds N - 1 samples (``StepSimulationTimeController.reached_end`` stops at N - 1), so the expert is compared
# over one step more than the ego. Here a scenario of I iterations records I samples (the devkit's N - 1) and
# its log holds the state after the last iteration: the expert is iterations 0 .. I (I + 1 states).
def _replay_setup(speed: float = 10.0, iterations: int = 60):
    from handbuilt import make_scenario, straight_ego

    t = np.arange(iterations + 80 + 1) * 0.1
    sc = make_scenario(G, straight_ego(t, 20.0, 0.0, speed), num_history=0, num_future=80)
    return sc


def test_devkit_expert_states_hold_one_state_more_than_the_history() -> None:
    from gcpgp_opt.metrics.progress import devkit_expert_states

    sc = _replay_setup()
    exp = devkit_expert_states(sc, 60)
    assert len(exp) == 61
    np.testing.assert_allclose(exp.x, sc.ego.x[:61])
    assert len(devkit_expert_states(sc, 30)) == 31
    with pytest.raises(ValueError):
        devkit_expert_states(sc, 61)


@pytest.mark.parametrize(("ego_speed", "ego_m"), [(10.0, 59.0), (5.0, 29.5)])
def test_replay_and_slower_ego_against_the_devkit_expert(ego_speed: float, ego_m: float) -> None:
    from handbuilt import make_history, straight_ego

    from gcpgp_opt.metrics.aggregate import score_closed_loop

    sc = _replay_setup()
    ego = sc.expert_states() if ego_speed == 10.0 else straight_ego(np.arange(60) * 0.1, 20.0, 0.0, ego_speed)
    res = score_closed_loop(make_history(sc, ego))
    # ego: 60 samples, 59 steps; expert: 61 states, 60 steps of 1 m -> the devkit ratio
    assert res.extras["ego_progress_m"] == pytest.approx(ego_m, abs=1e-9)
    assert res.extras["expert_progress_m"] == pytest.approx(60.0, abs=1e-9)
    assert res.metrics["ego_progress_along_expert_route"] == pytest.approx(ego_m / 60.0)


def test_replay_of_a_stopped_expert_scores_one_and_truncated_history_uses_its_own_end() -> None:
    from handbuilt import ego_states, make_history, make_scenario

    from gcpgp_opt.metrics.aggregate import score_closed_loop

    t = np.arange(60 + 80 + 1) * 0.1
    v = np.maximum(10.0 - 2.0 * t, 0.0)  # stops at t = 5 s, long before the last iteration
    x = 20.0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    sc = make_scenario(G, ego_states(t, x, 0.0, 0.0, v, np.gradient(v, t)), num_history=0, num_future=80)
    res = score_closed_loop(make_history(sc, sc.expert_states()))
    assert res.metrics["ego_progress_along_expert_route"] == pytest.approx(1.0)
    # a history cut after 30 iterations is compared with the expert over iterations 0 .. 30
    sc2 = _replay_setup()
    res2 = score_closed_loop(make_history(sc2, sc2.expert_states().slice(slice(0, 30))))
    assert res2.extras["expert_progress_m"] == pytest.approx(30.0, abs=1e-9)
    assert res2.metrics["ego_progress_along_expert_route"] == pytest.approx(29.0 / 30.0)
