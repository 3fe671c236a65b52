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
    # independent check: a is continuous, also into the stop hold, so |Δa| <= j_max·dt between samples
    # (except across the reported inevitable initial stop at t_rest, where a steps to 0)
    start = int(np.ceil(r.t_rest / 0.1)) if r.t_rest > 0 else 0
    if r.fallback is not FallbackLevel.CONSTANT_DECEL:
        assert np.all(np.abs(np.diff(r.a[start:])) <= r.limits.j_max * 0.1 + EXACT)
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


def test_slow_velocity_chain_knot_ends_in_a_jerk_limited_stop_not_an_acceleration_step():
    # closed loop (si-s12-00045 step 49, reactive): the position chain cannot reach the 1 s knot, and the velocity
    # chain's synchronised segment to the slow 2 s knot (0.086 m/s, +0.6 m/s^2) dipped below 0 m/s, so the sampler
    # held the vehicle at a = -0.6 m/s^2: a 6 m/s^3 step. The dip is now replaced by a stop to (0, 0).
    lim = LongitudinalLimits(v_max=10.484, a_max=1.825, a_min=-3.3, j_max=3.3)
    prof = RuckigProfiler(limits=lim, emergency_limits=lim)
    kt = np.arange(1.0, 9.0)
    ks = np.array([1.323, 1.417, 1.929, 3.324, 5.56, 8.561, 12.226, 16.968])
    kv = np.array([0.451, 0.086, 0.958, 1.824, 2.637, 3.341, 4.049, 5.517])
    ka = np.array([-1.603, 0.6, 0.899, 0.883, 0.86, 0.822, 0.799, 0.699])
    r = prof.track(1.884, -0.158, kt, ks, kv, ka)
    assert r.fallback is FallbackLevel.VELOCITY_TRACK and "stopped (jerk-limited)" in r.message
    _check_profile(r)
    assert r.stop_index > 0 and r.a[r.stop_index - 1] > -lim.j_max * 0.1


def test_track_target_deceleration_is_clamped_to_a_stoppable_state():
    # a knot at 0.2 m/s decelerating at 2 m/s^2 cannot be left without v < 0 (0.2 < 2^2 / (2 * 4)); unclamped,
    # the velocity chain reached 0 m/s at a = -1.6 m/s^2 and the hold stepped a to 0 (16 m/s^3). Clamped to
    # a = -sqrt(2 j v) = -1.26 m/s^2, the profile passes the knot and settles at 0.2 m/s within the jerk limit.
    r = RuckigProfiler(LIM).track(3.0, 0.0, np.array([2.0]), np.array([2.5]), np.array([0.2]), np.array([-2.0]))
    _check_profile(r)
    assert r.stop_index == -1 and r.v[-1] == pytest.approx(0.2, abs=1e-6)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 5.0), st.floats(-4.0, 2.0), st.floats(-4.0, 4.0), st.floats(0.0, 3.0), st.floats(0.0, 3.0))
def test_min_velocity_matches_dense_sampling(v0, a0, j, t_from, span):
    from solvers.ruckig_profile import _to_pieces

    pieces = _to_pieces([(0.0, 0.0, v0, a0, j), (1.5, 0.0, v0 + 1.5 * a0 + 1.125 * j, a0 + 1.5 * j, -j)])
    v_min, t_min = pieces.min_velocity(t_from, t_from + span)
    tt = np.linspace(t_from, t_from + span, 2001)
    v_dense = pieces.evaluate(tt)[1]
    assert v_min <= v_dense.min() + 1e-9
    assert v_min >= v_dense.min() - 1e-3 * (1 + abs(j))
    assert t_from - 1e-9 <= t_min <= t_from + span + 1e-9
