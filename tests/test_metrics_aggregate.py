"""Scenario aggregation, the metric registry, and end-to-end scoring of hand-built histories."""

import numpy as np
import pytest
from handbuilt import (
    benchmark_history,
    make_history,
    make_scenario,
    straight_ego,
    tracks,
    two_lane_map,
)

from gcpgp_opt.metrics.aggregate import (
    CLOSED_LOOP_KEYS,
    OPEN_LOOP_KEYS,
    DuplicateMetricError,
    MetricOutput,
    MetricRegistry,
    MetricResults,
    MetricSpec,
    closed_loop_registry,
    closed_loop_score,
    score_closed_loop,
    score_open_loop,
)

ONES = dict.fromkeys(CLOSED_LOOP_KEYS, 1.0)


def test_closed_loop_formula() -> None:
    assert closed_loop_score(ONES) == 1.0
    s = dict(ONES, time_to_collision_within_bound=0.0, speed_limit_compliance=0.5)
    assert closed_loop_score(s) == pytest.approx((5 + 0 + 2 + 2) / 16)
    assert closed_loop_score(dict(s, driving_direction_compliance=0.5)) == pytest.approx(0.5 * 9 / 16)
    assert closed_loop_score(dict(ONES, no_at_fault_collisions=0.0)) == 0.0
    assert closed_loop_score(dict(ONES, ego_progress_along_expert_route=0.2)) == pytest.approx((1 + 11) / 16)


def test_registry_roles_and_duplicates() -> None:
    reg = closed_loop_registry()
    assert reg.names == CLOSED_LOOP_KEYS
    assert {s.name: s.weight for s in reg if s.role == "weighted"} == {
        "ego_progress_along_expert_route": 5.0,
        "time_to_collision_within_bound": 5.0,
        "speed_limit_compliance": 4.0,
        "ego_is_comfortable": 2.0,
    }
    with pytest.raises(DuplicateMetricError):
        reg.register(MetricSpec("ego_is_comfortable", lambda x: MetricOutput(1.0), "weighted", 2.0))
    with pytest.raises(ValueError):
        MetricSpec("x", lambda x: MetricOutput(1.0), "weighted", 0.0)
    fresh = MetricRegistry()
    fresh.register(MetricSpec("a", lambda x: MetricOutput(1.0), "multiplier"))
    assert len(fresh) == 1


def test_metric_results_validation() -> None:
    with pytest.raises(ValueError):
        MetricResults(score=1.0, metrics={"ols": 1.0})
    with pytest.raises(ValueError):
        MetricResults(score=0.5, metrics=dict.fromkeys(OPEN_LOOP_KEYS, 1.0), failed=True)


def _clean_scenario(agents=None):
    t = np.arange(60 + 80 + 1) * 0.1
    return make_scenario(two_lane_map(), straight_ego(t, 60.0, 0.0, 10.0), agents, num_history=0, num_future=80)


# an exact replay of a moving expert: the devkit's expert holds the state after the last simulated iteration,
# so the replay (60 samples, 59 m) is compared with 60 m of expert progress
REPLAY = dict(ONES, ego_progress_along_expert_route=59.0 / 60.0)


def test_expert_replay_scores_the_devkit_ratio() -> None:
    sc = _clean_scenario()
    res = score_closed_loop(make_history(sc, sc.expert_states()))
    assert set(res.metrics) == set(CLOSED_LOOP_KEYS)
    assert res.metrics == pytest.approx(REPLAY)
    assert res.score == pytest.approx((5 * 59 / 60 + 11) / 16) and not res.failed
    assert res.extras["ego_progress_m"] == pytest.approx(59.0)
    assert res.extras["expert_progress_m"] == pytest.approx(60.0)
    assert res.extras["tpi_m"] == pytest.approx(0.0, abs=1e-9)


def test_stopping_ego_fails_making_progress() -> None:
    sc = _clean_scenario()
    ego = straight_ego(np.arange(60) * 0.1, 60.0, 0.0, 0.0)
    res = score_closed_loop(make_history(sc, ego))
    assert res.metrics["ego_is_making_progress"] == 0.0
    assert res.score == 0.0


def test_rear_ending_a_stopped_car_scores_zero() -> None:
    t = np.arange(141) * 0.1
    ag = tracks(np.full((1, 141), 100.0), 0.0)
    sc = _clean_scenario(ag)
    ego = straight_ego(t[:60], 60.0, 0.0, 10.0)
    res = score_closed_loop(make_history(sc, ego))
    assert res.metrics["no_at_fault_collisions"] == 0.0
    assert res.metrics["time_to_collision_within_bound"] == 0.0
    assert res.extras["at_fault_collisions_vehicle"] == 1.0
    assert res.score == 0.0


def test_failed_history_scores_zero_but_reports_metrics() -> None:
    sc = _clean_scenario()
    hist = make_history(sc, sc.expert_states(), failures=[(3, "planner raised RuntimeError")])
    res = score_closed_loop(hist)
    assert res.failed and res.score == 0.0 and "iteration 3" in (res.failure or "")
    assert res.metrics == pytest.approx(REPLAY)
    ol = score_open_loop(hist)
    assert ol.failed and ol.score == 0.0 and set(ol.metrics) == set(OPEN_LOOP_KEYS)


def test_history_that_could_not_be_simulated_scores_zero() -> None:
    sc = _clean_scenario()
    empty = sc.expert_states().slice(slice(0, 0))
    hist = make_history(sc, empty, trajectories=[], error="scenario could not be initialised: no lane")
    res = score_closed_loop(hist)
    assert res.failed and res.score == 0.0 and res.failure == "scenario could not be initialised: no lane"
    assert set(res.metrics) == set(CLOSED_LOOP_KEYS)
    ol = score_open_loop(hist)
    assert ol.failed and ol.score == 0.0 and np.isnan(ol.metrics["ols"])


def test_benchmark_history_has_exact_keys() -> None:
    hist = benchmark_history(num_iterations=40, num_agents=8)
    res = score_closed_loop(hist)
    assert tuple(res.metrics) == CLOSED_LOOP_KEYS
    assert all(np.isfinite(v) and 0.0 <= v <= 1.0 for v in res.metrics.values())
    ol = score_open_loop(hist)
    assert tuple(ol.metrics) == OPEN_LOOP_KEYS
