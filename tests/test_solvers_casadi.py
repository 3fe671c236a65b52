"""CasADi kinematic-bicycle refinement: convergence, bounds, explicit failure statuses."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.casadi_refine import BicycleRefiner, RefineLimits
from solvers.status import SolveStatus

N = 40
T = np.arange(N + 1) * 0.1


@pytest.fixture(scope="module")
def refiner() -> BicycleRefiner:
    return BicycleRefiner(horizon=N, max_cpu_time_s=1.0)


def test_straight_reference_is_tracked(refiner: BicycleRefiner) -> None:
    refiner.reset_warm_start()
    res = refiner.solve([0, 0, 0, 8, 0, 0], 8 * T, 0 * T, 0 * T, 8 + 0 * T)
    assert res.status == SolveStatus.OPTIMAL
    np.testing.assert_allclose(res.x, 8 * T, atol=1e-3)
    np.testing.assert_allclose(res.y, 0, atol=1e-6)


def test_circle_with_offset_start_converges_and_respects_bounds(refiner: BicycleRefiner) -> None:
    refiner.reset_warm_start()
    radius, v = 30.0, 8.0
    ang = v * T / radius
    ref = (radius * np.sin(ang), radius * (1 - np.cos(ang)), ang, v + 0 * T)
    for _ in range(3):  # warm-started repeats give the same answer
        res = refiner.solve([0, 0.5, 0, v, 0, 0], *ref)
        assert res.status == SolveStatus.OPTIMAL
    lim = refiner.limits
    err = np.abs(res.y - ref[1])
    assert err[-1] < 0.6 * err[0]  # the 0.5 m offset shrinks over the 4 s horizon
    assert res.v.min() >= -1e-6
    assert np.abs(res.steer_rate).max() <= lim.steer_rate_max + 1e-6
    assert np.abs(res.jerk).max() <= lim.jerk_max + 1e-6
    a_lat = res.v**2 * np.tan(res.steer) / refiner.wheel_base
    assert np.abs(a_lat[1:]).max() <= lim.a_lat_max + 1e-4
    # the dynamics hold: heading change ~ v tan(delta) / L
    dpsi = np.diff(res.heading) / 0.1
    np.testing.assert_allclose(dpsi, (res.v * np.tan(res.steer) / refiner.wheel_base)[:-1], atol=0.05)


def test_stop_reference_never_reverses(refiner: BicycleRefiner) -> None:
    refiner.reset_warm_start()
    v_ref = np.maximum(5 - 2 * T, 0)
    s_ref = np.concatenate([[0], np.cumsum(v_ref[:-1] * 0.1)])
    res = refiner.solve([0, 0, 0, 5, 0, 0], s_ref, 0 * T, 0 * T, v_ref)
    assert res.status.has_solution
    assert res.v.min() >= -1e-6
    assert res.a.min() >= refiner.limits.a_min - 1e-6


def test_time_cap_reports_max_iter_without_raising() -> None:
    r = BicycleRefiner(horizon=N, max_cpu_time_s=1e-5)
    radius, v = 20.0, 10.0
    ang = v * T / radius
    res = r.solve([0, 2.0, 0.3, v, 0, 0], radius * np.sin(ang), radius * (1 - np.cos(ang)), ang, v + 0 * T)
    assert res.status == SolveStatus.MAX_ITER
    assert np.all(np.isnan(res.x))


def test_invalid_input_is_reported(refiner: BicycleRefiner) -> None:
    res = refiner.solve([0, 0, np.nan, 5, 0, 0], T, 0 * T, 0 * T, 0 * T)
    assert res.status == SolveStatus.INVALID_INPUT
    with pytest.raises(ValueError):
        refiner.solve([0, 0, 0, 5, 0], T, 0 * T, 0 * T, 0 * T)


def test_limits_validation() -> None:
    with pytest.raises(ValueError):
        RefineLimits(a_min=1.0)
