"""ruckig profile: no negative speed, exact a/jerk limits, stop hold, fallbacks reported, sampler == at_time."""

from __future__ import annotations

import numpy as np
import pytest
import ruckig
from hypothesis import given, settings
from hypothesis import strategies as st

from solvers.ruckig_profile import FallbackLevel, LongitudinalLimits, RuckigProfiler
from solvers.status import SolveStatus

LIM = LongitudinalLimits(v_max=15.0, a_max=2.0, a_min=-4.0, j_max=4.0)
EXACT = 1e-6

v0s = st.one_of(st.floats(0.0, 15.0), st.floats(0.0, 0.05))
a0s = st.floats(-4.0, 2.0)


def _check_profile(r) -> None:
    assert r.status.has_solution
    assert r.t.shape == r.s.shape == r.v.shape == r.a.shape == r.jerk.shape == (81,)
    assert np.all(r.v >= 0.0)
    assert r.limits_ok(tol=EXACT, check_v_max=False), r
    # independent check: a is continuous before the stop, so |Δa| <= j_max·dt between samples
    # (except across the reported inevitable initial stop at t_rest, where a steps to 0)
    end = r.stop_index if r.stop_index >= 0 else 81
    start = int(np.ceil(r.t_rest / 0.1)) if r.t_rest > 0 else 0
    if end - start > 1 and r.fallback is not FallbackLevel.CONSTANT_DECEL:
        assert np.all(np.abs(np.diff(r.a[start:end])) <= r.limits.j_max * 0.1 + EXACT)
    assert np.all(np.diff(r.s) >= -EXACT)  # never reverses
    if r.stop_index >= 0:
        assert np.all(r.v[r.stop_index :] == 0.0) and np.all(r.s[r.stop_index :] == r.s[r.stop_index])


@settings(max_examples=150, deadline=None)
@given(v0s, a0s, st.floats(-5.0, 30.0))
def test_cruise_never_negative_and_within_limits(v0, a0, vt):
    r = RuckigProfiler(LIM).cruise(v0, a0, vt)
    assert r.status is SolveStatus.OPTIMAL
    _check_profile(r)


@settings(max_examples=150, deadline=None)
@given(v0s, a0s, st.floats(0.0, 120.0))
def test_stop_at_never_negative_and_fallback_reported(v0, a0, s_stop):
    prof = RuckigProfiler(LIM)
    r = prof.stop_at(v0, a0, s_stop)
    _check_profile(r)
    if r.status is SolveStatus.OPTIMAL:
        assert r.fallback is FallbackLevel.NONE
        assert r.s.max() <= s_stop + EXACT
    else:
        assert r.status is SolveStatus.FALLBACK and r.fallback is not FallbackLevel.NONE
        assert "failed" in r.message
    # a stop much closer than the plain braking distance can only be met by a fallback
    if v0 > 5.0 and s_stop < 0.5 * v0**2 / (2 * -LIM.a_min):
        assert r.status is SolveStatus.FALLBACK


def test_stop_closer_than_braking_distance_uses_emergency_fallback():
    r = RuckigProfiler(LIM).stop_at(15.0, 0.0, 10.0)
    assert r.status is SolveStatus.FALLBACK and r.fallback is FallbackLevel.EMERGENCY_STOP
    assert r.limits.a_min == -6.0
    _check_profile(r)
    assert r.v[-1] == 0.0


def test_stop_reaches_point_and_holds():
    r = RuckigProfiler(LIM).stop_at(10.0, 0.0, 40.0)
    assert r.status is SolveStatus.OPTIMAL
    assert r.s[-1] == pytest.approx(40.0, abs=1e-6)
    assert r.stop_index > 0 and r.v[-1] == 0.0


def test_velocity_dip_is_held_at_zero():
    # from v0 = 1, a0 = -3 the raw ruckig profile dips to about -1.25 m/s with jerk 2
    r = RuckigProfiler(LongitudinalLimits(15.0, 2.0, -4.0, 2.0)).cruise(1.0, -3.0, 0.0)
    assert r.stop_index > 0
    assert np.all(r.v >= 0.0) and r.v[-1] == 0.0


class _Failing:
    def calculate(self, *_args):
        raise ruckig.RuckigError("injected failure")


def test_constant_decel_fallback_when_ruckig_always_fails():
    prof = RuckigProfiler(LIM)
    prof._otg = _Failing()  # every ruckig call raises
    r = prof.cruise(12.0, 0.0, 12.0)
    assert r.status is SolveStatus.FALLBACK and r.fallback is FallbackLevel.CONSTANT_DECEL
    assert "injected failure" in r.message
    assert np.all(r.v >= 0.0) and r.v[-1] == 0.0
    assert r.s[-1] == pytest.approx(12.0**2 / 12.0)  # v²/(2·6)


def test_track_chains_qp_knots():
    r = RuckigProfiler(LIM).track(
        10.0, 0.0, [1.0, 2.0, 3.0, 4.0], [10.5, 22.0, 34.0, 46.0], [11, 12, 12, 12], [1, 0, 0, 0]
    )
    assert r.status is SolveStatus.OPTIMAL
    _check_profile(r)
    assert r.s[20] == pytest.approx(22.0, abs=0.5)
    assert r.v[-1] == pytest.approx(12.0, abs=1e-6)


def test_sampler_matches_at_time():
    prof = RuckigProfiler(LIM)
    r = prof.cruise(14.0, 1.5, 3.0)  # brake pre-profile + phases
    traj = prof._traj
    ref = np.array([[traj.at_time(t)[k][0] for k in range(3)] for t in r.t])
    end = r.stop_index if r.stop_index >= 0 else 81
    np.testing.assert_allclose(r.s[:end], ref[:end, 0], atol=1e-9)
    np.testing.assert_allclose(r.v[:end], ref[:end, 1], atol=1e-9)
    np.testing.assert_allclose(r.a[:end], ref[:end, 2], atol=1e-9)


def test_invalid_input_and_limits_validation():
    assert RuckigProfiler(LIM).cruise(float("nan"), 0.0, 5.0).status is SolveStatus.INVALID_INPUT
    with pytest.raises(ValueError):
        LongitudinalLimits(v_max=10.0, a_max=2.0, a_min=1.0, j_max=4.0)


def test_failed_duration_synchronisation_is_retried_instead_of_dropping_the_position_chain():
    # a segment (found in closed loop) whose exact 1 s duration ruckig cannot synchronise ("step 2") although
    # the target is reachable: the chain retries it (stretched, then time-optimal) and stays on the position
    # interface instead of falling back to velocity tracking
    lim = LongitudinalLimits(v_max=12.35, a_max=0.976, a_min=-3.3, j_max=3.3)
    prof = RuckigProfiler(limits=lim, emergency_limits=lim, dt=0.1, n_samples=81)
    state, target = (0.0, 7.091518870848174, -0.8527003310277493), (6.251588289694629, 5.554972273497966, -0.76899)
    with pytest.raises(ruckig.RuckigError, match="step 2"):
        prof._calc(lim, state, target, False, 1.0, 0.0)
    r = prof.track(
        state[1], state[2], np.array([1.0]), np.array([target[0]]), np.array([target[1]]), np.array([target[2]])
    )
    assert r.status is SolveStatus.OPTIMAL and r.fallback is FallbackLevel.NONE
    assert r.limits_ok(tol=1e-6)
    t_knot = float(np.interp(target[0], r.s, r.t))
    assert 0.5 < t_knot < 1.2
    assert float(np.interp(t_knot, r.t, r.v)) == pytest.approx(target[1], abs=0.05)


def test_unreachable_knot_still_falls_back_to_velocity_tracking():
    # +0.5 m/s within 4.6 m at a_max 0.33 m/s^2 from 4.3 m/s is unreachable without reversing: step 1 fails
    lim = LongitudinalLimits(v_max=15.0, a_max=0.33, a_min=-3.3, j_max=3.3)
    prof = RuckigProfiler(limits=lim, emergency_limits=lim, dt=0.1, n_samples=81)
    r = prof.track(4.327, 0.269, np.array([1.0]), np.array([4.589]), np.array([4.836]), np.array([0.283]))
    assert r.fallback is FallbackLevel.VELOCITY_TRACK and "step 1" in r.message


def test_unreachable_intermediate_knot_is_skipped_and_the_chain_keeps_the_later_stations():
    # the unreachable 1 s knot above, then a reachable 3 s knot: the position chain goes past the first to the
    # second (KNOTS_SKIPPED, reported) instead of dropping every station target for velocity tracking
    lim = LongitudinalLimits(v_max=15.0, a_max=0.33, a_min=-3.3, j_max=3.3)
    prof = RuckigProfiler(limits=lim, emergency_limits=lim, dt=0.1, n_samples=81)
    kt, ks, kv, ka = np.array([1.0, 3.0]), np.array([4.589, 13.5]), np.array([4.836, 4.6]), np.array([0.283, 0.0])
    r = prof.track(4.327, 0.269, kt, ks, kv, ka)
    assert r.status is SolveStatus.FALLBACK and r.fallback is FallbackLevel.KNOTS_SKIPPED
    assert "skipped unreachable knots at t = 1.0 s" in r.message
    assert r.limits_ok(tol=1e-6) and np.all(r.v >= 0.0)
    t_knot = float(np.interp(13.5, r.s, r.t))  # the later knot's station is passed at its speed, near its time
    assert 2.9 < t_knot < 3.6
    assert float(np.interp(t_knot, r.t, r.v)) == pytest.approx(4.6, abs=0.05)
