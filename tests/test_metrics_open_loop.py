"""OLS (ADE / FDE / AHE / FHE, miss rate), the paper's 8 s ADE / FDE / MR, and the TPI."""

import numpy as np
import pytest
from handbuilt import hold_trajectory, make_history, make_scenario, straight_ego, two_lane_map

from gcpgp_opt.metrics.aggregate import score_open_loop
from gcpgp_opt.metrics.open_loop import compute_open_loop, plan_expert_errors
from gcpgp_opt.metrics.planning import MISS_THRESHOLD_M, displacement_metrics_8s, temporal_plan_instability
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.types import Trajectory, VehicleParameters

I = 100  # iterations -> evaluated frames 0, 10, ..., 90
D = VehicleParameters().rear_axle_to_center


def _scenario():
    t = np.arange(I + 80 + 1) * 0.1
    return make_scenario(two_lane_map(), straight_ego(t, 5.0, 0.0, 10.0), num_history=0, num_future=80)


def _expert_plan(sc, i, dy=0.0, dh=0.0, steps=80):
    e = sc.ego
    sl = slice(i, i + steps + 1)
    return Trajectory(
        time_s=e.time_s[sl] - e.time_s[i],
        x=e.x[sl].copy(),
        y=e.y[sl] + dy,
        heading=e.heading[sl] + dh,
        velocity=e.velocity[sl].copy(),
        acceleration=e.acceleration[sl].copy(),
    )


def _history(sc, plans):
    return make_history(sc, sc.expert_states(), trajectories=plans, mode=SimulationMode.OPEN_LOOP)


def test_plan_identical_to_expert_scores_one() -> None:
    sc = _scenario()
    res = score_open_loop(_history(sc, [_expert_plan(sc, i) for i in range(I)]))
    assert res.score == pytest.approx(1.0)
    assert res.metrics["ade_8s"] == pytest.approx(0.0, abs=1e-9) and res.metrics["mr_8s"] == 0.0
    assert res.metrics["tpi_m"] == pytest.approx(0.0, abs=1e-9)
    assert res.extras["evaluated_frames"] == 10


def test_lateral_shift_gives_analytic_ade_fde() -> None:
    sc = _scenario()
    res = score_open_loop(_history(sc, [_expert_plan(sc, i, dy=1.0) for i in range(I)]))
    assert res.extras["ade_m"] == pytest.approx(1.0) and res.extras["fde_m"] == pytest.approx(1.0)
    assert res.metrics["ade"] == pytest.approx(1 - 1 / 8) and res.metrics["ahe"] == pytest.approx(1.0)
    assert res.score == pytest.approx((2 * (1 - 1 / 8) + 4) / 6)
    assert res.metrics["ade_8s"] == pytest.approx(1.0) and res.metrics["fde_8s"] == pytest.approx(1.0)


def test_heading_offset_gives_analytic_ahe_and_centre_displacement() -> None:
    sc = _scenario()
    dh = 0.2
    res = score_open_loop(_history(sc, [_expert_plan(sc, i, dh=dh) for i in range(I)]))
    assert res.extras["ahe_rad"] == pytest.approx(dh) and res.extras["fhe_rad"] == pytest.approx(dh)
    e = 2 * D * np.sin(dh / 2)  # the centre swings about the rear axle
    assert res.extras["ade_m"] == pytest.approx(e)
    expected = (2 * (1 - e / 8) + 4 * (1 - dh / 0.8)) / 6
    assert res.score == pytest.approx(expected)


@pytest.mark.parametrize(("n_missed", "mr"), [(3, 1.0), (4, 0.0)])
def test_miss_rate_switch_at_0_3(n_missed: int, mr: float) -> None:
    sc = _scenario()
    shifted = set(range(0, 10 * n_missed, 10))
    plans = [_expert_plan(sc, i, dy=7.0 if i in shifted else 0.0) for i in range(I)]
    res = score_open_loop(_history(sc, plans))
    assert res.extras["miss_rate_3s"] == pytest.approx(n_missed / 10)
    assert res.extras["miss_rate_5s"] == 0.0  # 7 m < 8 m
    assert res.metrics["miss_rate"] == mr
    sub = 1 - 0.7 * n_missed / 8
    assert res.score == pytest.approx(mr * (2 * sub + 4) / 6)


@pytest.mark.parametrize(("dy", "mr"), [(1.9, 0.0), (2.1, 1.0)])
def test_paper_miss_rate_threshold(dy: float, mr: float) -> None:
    assert MISS_THRESHOLD_M == 2.0
    sc = _scenario()
    err = plan_expert_errors(_history(sc, [_expert_plan(sc, i, dy=dy) for i in range(I)]))
    assert displacement_metrics_8s(err).miss_rate == mr


def test_short_plan_compares_its_end_with_the_expert_at_that_time() -> None:
    sc = _scenario()
    err = plan_expert_errors(_history(sc, [_expert_plan(sc, i, steps=50) for i in range(I)]))
    np.testing.assert_allclose(err.displacement_m, 0.0, atol=1e-9)
    assert compute_open_loop(err).score == pytest.approx(1.0)


def test_tpi_identical_and_shifting_plans() -> None:
    sc = _scenario()
    ego = sc.expert_states()
    plans = [hold_trajectory(ego, i) for i in range(20)]
    assert temporal_plan_instability(plans, 0.1) == pytest.approx(0.0, abs=1e-9)
    shifted = [_shift(p, 0.0, 0.3 * k) for k, p in enumerate(plans)]
    assert temporal_plan_instability(shifted, 0.1) == pytest.approx(0.3)
    diag = [_shift(p, 0.3 * k, 0.4 * k) for k, p in enumerate(plans)]
    assert temporal_plan_instability(diag, 0.1) == pytest.approx(0.5)


def test_tpi_uses_end_of_a_shorter_next_plan() -> None:
    sc = _scenario()
    ego = sc.expert_states()
    a = hold_trajectory(ego, 0, horizon_s=8.0)
    b = hold_trajectory(ego, 1, horizon_s=5.0)
    # plan a ends at x0 + 80; plan b ends at x0 + 1 + 50
    assert temporal_plan_instability([a, b], 0.1) == pytest.approx(29.0)
    assert np.isnan(temporal_plan_instability([a], 0.1))


def _shift(p: Trajectory, dx: float, dy: float) -> Trajectory:
    return Trajectory(p.time_s, p.x + dx, p.y + dy, p.heading, p.velocity, p.acceleration)


def test_off_route_plan_share_threshold() -> None:
    """8 s point 4.9 m from the route centreline is on route, 5.1 m is off route."""
    import numpy as np

    from gcpgp_opt.metrics.planning import off_route_plan_share
    from gcpgp_opt.types import Trajectory

    t = np.arange(81) * 0.1
    line = np.array([[0.0, 0.0], [200.0, 0.0]])

    def plan(y_end: float) -> Trajectory:
        y = np.linspace(0.0, y_end, 81)
        return Trajectory(t, 10 * t, y, np.zeros(81), np.full(81, 10.0), np.zeros(81))

    assert off_route_plan_share([plan(4.9)], [line]) == 0.0
    assert off_route_plan_share([plan(5.1)], [line]) == 1.0
    assert off_route_plan_share([plan(5.1), plan(0.0), plan(-6.0), plan(1.0)], [line]) == 0.5
    assert np.isnan(off_route_plan_share([], [line]))


def _short_scenario(num_future: int):
    """The expert drives 10 m/s along x; its recording ends ``num_future`` samples after the last iteration."""
    t = np.arange(I + num_future + 1) * 0.1
    return make_scenario(two_lane_map(), straight_ego(t, 5.0, 0.0, 10.0), num_history=0, num_future=num_future)


def _cruise_plan(sc, i, v=10.0, dy=0.0):
    """8 s at ``v`` from the expert pose at iteration ``i`` (continues past the end of the recording)."""
    e = sc.ego
    t = np.arange(81) * 0.1
    return Trajectory(t, e.x[i] + v * t, np.full(81, e.y[i] + dy), np.zeros(81), np.full(81, v), np.zeros(81))


def test_pairs_past_the_end_of_the_recording_are_not_compared() -> None:
    """A plan that keeps the expert's motion beyond the end of a short recording is not charged for the expert
    'standing still' there; deviating inside the covered part still is."""
    sc = _short_scenario(30)  # recorded until 13.0 s: frame 90 (9 s) covers 4 s; 8 s: frames 0 .. 50
    err = plan_expert_errors(_history(sc, [_cruise_plan(sc, i) for i in range(I)]))
    assert err.covered[-1].tolist() == [True] * 4 + [False] * 4
    assert np.isnan(err.displacement_m[-1, 4:]).all() and np.isfinite(err.displacement_m[-1, :4]).all()
    res = score_open_loop(_history(sc, [_cruise_plan(sc, i) for i in range(I)]))
    assert res.score == pytest.approx(1.0) and res.extras["covered_horizons"] == 3
    assert res.extras["frames_8s"] == 6 and res.metrics["fde_8s"] == pytest.approx(0.0, abs=1e-9)
    shifted = score_open_loop(_history(sc, [_cruise_plan(sc, i, dy=1.0) for i in range(I)]))
    assert shifted.extras["ade_m"] == pytest.approx(1.0) and shifted.score < 1.0


def test_horizons_no_frame_covers_are_left_out_and_none_is_an_error() -> None:
    sc = _short_scenario(0)  # frame 90 has 0.9 s of expert left; frame 0 covers 9.9 s -> all horizons covered
    res = score_open_loop(_history(sc, [_cruise_plan(sc, i) for i in range(I)]))
    assert res.extras["covered_horizons"] == 3 and res.extras["evaluated_frames"] == 10
    t = np.arange(50) * 0.1  # 4.9 s recorded after iteration 0: covers 3 s only
    sc4 = make_scenario(two_lane_map(), straight_ego(t, 5.0, 0.0, 10.0), num_history=0, num_future=20)
    r4 = score_open_loop(_history(sc4, [_cruise_plan(sc4, i) for i in range(sc4.num_iterations)]))
    assert r4.extras["covered_horizons"] == 1 and np.isnan(r4.extras["miss_rate_5s"])
    assert np.isnan(r4.metrics["ade_8s"]) and r4.score == pytest.approx(1.0)
    t2 = np.arange(25) * 0.1  # 2.4 s recorded: no 3 s horizon anywhere
    sc2 = make_scenario(two_lane_map(), straight_ego(t2, 5.0, 0.0, 10.0), num_history=0, num_future=4)
    r2 = score_open_loop(_history(sc2, [_cruise_plan(sc2, i) for i in range(sc2.num_iterations)]))
    assert r2.failed and "covers no frame's 3 s horizon" in (r2.failure or "")
