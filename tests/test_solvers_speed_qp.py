"""Speed QP: random feasible problems satisfy constraints, infeasible stops are detected, no warm-start poisoning."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from solvers.speed_qp import (
    SpeedQP,
    SpeedQPProblem,
    SpeedQPWeights,
    crossing_bounds,
    curvature_speed_limit,
    reference_within_upper_bound,
    solve_speed_qp,
    st_upper_bound,
    stop_line_upper_bound,
)
from solvers.status import SolveStatus

N, DT = 81, 0.1
T = DT * np.arange(N)
TOL = 1e-3


def _violation(prob: SpeedQPProblem, r) -> float:
    """Independent check from the result arrays: bounds, jerk, continuity, initial state."""
    v = [
        np.max(r.s - prob.s_hi),
        np.max(prob.s_lo - r.s),
        np.max(-r.v),
        np.max(r.v - prob.v_max) if r.v[0] <= prob.v_max[0] else np.max(r.v[1:] - prob.v_max[1:]),
        np.max(r.a - prob.a_max),
        np.max(prob.a_min - r.a),
        np.max(np.diff(r.a) / DT - prob.j_max),
        np.max(prob.j_min - np.diff(r.a) / DT),
        np.max(np.abs(np.diff(r.v) - 0.5 * DT * (r.a[1:] + r.a[:-1]))),
        np.max(np.abs(np.diff(r.s) - DT * r.v[:-1] - DT**2 / 3 * r.a[:-1] - DT**2 / 6 * r.a[1:])),
        abs(r.s[0] - prob.init[0]),
        abs(r.v[0] - prob.init[1]),
        abs(r.a[0] - prob.init[2]),
    ]
    return float(max(v))


@st.composite
def feasible_problems(draw):
    """Constant speed v0 is always feasible: v_max >= v0 and a lead that is never closer than v0·t."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    v0 = float(rng.uniform(0, 20))
    v_max = v0 + float(rng.uniform(0, 10)) + np.where(T > rng.uniform(0, 8), float(rng.uniform(0, 5)), 0.0)
    lead_v = v0 + float(rng.uniform(0, 5))
    lead_s0 = 3.0 + 1.5 * lead_v + float(rng.uniform(0, 60))
    s_hi = st_upper_bound(T, lead_s0, lead_v, 3.0, 1.5) if draw(st.booleans()) else np.full(N, np.inf)
    v_ref = np.full(N, float(rng.uniform(0, 25)))
    return SpeedQPProblem(
        v_max=v_max,
        s_hi=s_hi,
        s_lo=np.full(N, -np.inf),
        s_ref=np.cumsum(v_ref) * DT,
        v_ref=v_ref,
        init=(0.0, v0, 0.0),
    )


def _cruise() -> SpeedQPProblem:
    return SpeedQPProblem(
        v_max=np.full(N, 15.0),
        s_hi=st_upper_bound(T, 40.0, 5.0),
        s_lo=np.full(N, -np.inf),
        s_ref=12.0 * T,
        v_ref=np.full(N, 12.0),
        init=(0.0, 10.0, 0.0),
    )


def _hard_stop() -> SpeedQPProblem:
    return SpeedQPProblem(
        v_max=np.full(N, 20.0),
        s_hi=stop_line_upper_bound(T, 10.0, 0.0),
        s_lo=np.full(N, -np.inf),
        s_ref=15.0 * T,
        v_ref=np.full(N, 15.0),
        init=(0.0, 15.0, 0.0),
    )


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(feasible_problems())
def test_random_feasible_problems_satisfy_constraints(prob):
    r = SpeedQP().solve(prob)
    # Cold solves of hard random instances may stop at "solved inaccurate" (reported, never silent);
    # an OPTIMAL result must satisfy every constraint within 1e-3, an INACCURATE one within 1e-2.
    assert r.status in (SolveStatus.OPTIMAL, SolveStatus.INACCURATE), r.message
    assert _violation(prob, r) <= (TOL if r.status is SolveStatus.OPTIMAL else 10 * TOL)


def test_hard_stop_10m_from_15mps_is_infeasible():
    r = SpeedQP().solve(_hard_stop())
    assert r.status is SolveStatus.INFEASIBLE
    assert np.all(np.isnan(r.s))


def test_warm_start_after_infeasible_is_not_poisoned():
    qp = SpeedQP()
    ref = SpeedQP().solve(_cruise())
    assert qp.solve(_cruise()).status is SolveStatus.OPTIMAL
    assert qp.solve(_hard_stop()).status is SolveStatus.INFEASIBLE
    r = qp.solve(_cruise())
    assert r.status is SolveStatus.OPTIMAL
    np.testing.assert_allclose(r.s, ref.s, atol=5e-3)
    np.testing.assert_allclose(r.v, ref.v, atol=5e-3)


def test_crossed_bounds_guard():
    qp = SpeedQP()
    assert qp.solve(_cruise()).status is SolveStatus.OPTIMAL
    p = _cruise()
    lo = np.full(N, -np.inf)
    lo[30] = p.s_hi[30] + 1.0  # s_lo > s_hi
    r = qp.solve(SpeedQPProblem(v_max=p.v_max, s_hi=p.s_hi, s_lo=lo, s_ref=p.s_ref, v_ref=p.v_ref, init=p.init))
    assert r.status is SolveStatus.INFEASIBLE and "crossed" in r.message
    assert np.all(np.isnan(r.v))


def test_nan_is_invalid_input_and_shapes_raise():
    p = _cruise()
    vr = p.v_ref.copy()
    vr[5] = np.nan
    bad = SpeedQPProblem(v_max=p.v_max, s_hi=p.s_hi, s_lo=p.s_lo, s_ref=p.s_ref, v_ref=vr, init=p.init)
    assert SpeedQP().solve(bad).status is SolveStatus.INVALID_INPUT
    with pytest.raises(ValueError):
        SpeedQPProblem(v_max=p.v_max, s_hi=p.s_hi[:-1], s_lo=p.s_lo, s_ref=p.s_ref, v_ref=p.v_ref)


def test_lead_vehicle_bound_respected_and_vehicle_slows():
    r = SpeedQP().solve(_cruise())
    assert r.status is SolveStatus.OPTIMAL
    assert np.all(r.s <= _cruise().s_hi + TOL)
    assert r.v[-1] < 10.0  # slows below v0 despite v_ref = 12 (lead at 5 m/s)


def test_soft_stop_reports_violation_instead_of_infeasible():
    r = SpeedQP(soft_stop_weight=1e2).solve(_hard_stop())
    assert r.status.has_solution
    assert r.s_hi_violation > 1.0  # the stop line is overrun and that is reported, not hidden
    assert r.slack.max() == pytest.approx(r.s_hi_violation, abs=1e-2)


def test_persistent_and_qpsolvers_agree():
    tight = {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 40000}
    a = SpeedQP(osqp_settings=tight).solve(_cruise())
    b = solve_speed_qp(_cruise(), **tight)
    assert a.status is SolveStatus.OPTIMAL and b.status is SolveStatus.OPTIMAL
    np.testing.assert_allclose(a.s, b.s, atol=1e-3)
    np.testing.assert_allclose(a.v, b.v, atol=1e-3)


def test_st_helpers():
    hi = st_upper_bound(T, 50.0, 10.0, standstill_gap=2.0, time_gap=1.0)
    np.testing.assert_allclose(hi, 50.0 + 10.0 * T - 2.0 - 10.0)
    braking = st_upper_bound(T, 50.0, 10.0, 2.0, 1.0, lead_a=-5.0)
    assert braking[-1] == pytest.approx(50.0 + 10.0 - 2.0)  # lead stopped after 2 s, 10 m later
    lo, hi2 = crossing_bounds(T, 30.0, 35.0, 3.0, 4.0, margin=2.0, time_buffer=0.5)
    assert np.all(np.isinf(lo))
    assert hi2[int(3.0 / DT)] == 28.0 and np.isinf(hi2[0]) and np.isinf(hi2[-1])
    lo3, _ = crossing_bounds(T, 30.0, 35.0, 3.0, 4.0, yield_=False)
    assert lo3[int(3.5 / DT)] == 37.0


def test_curvature_speed_limit():
    path_s = np.linspace(0, 200, 201)
    kappa = np.where(path_s > 50, 0.05, 0.0)
    vm = curvature_speed_limit(DT, np.full(N, 10.0), path_s, kappa, 20.0, a_lat_max=2.0)
    assert vm[0] == 20.0  # straight: the speed limit
    assert vm[-1] == pytest.approx(np.sqrt(2.0 / 0.05))  # at s = 80 m, on the curve


def test_relaxed_tolerance_solve_is_for_that_solve_only():
    qp = SpeedQP()
    strict = qp.solve(_cruise())
    relaxed = qp.solve(_cruise(), tolerance_scale=10.0)
    assert strict.status is SolveStatus.OPTIMAL and relaxed.status.has_solution
    assert relaxed.max_violation <= 1e-2  # measured, not assumed
    assert qp.core._solver.settings.eps_rel == pytest.approx(1e-5)  # restored afterwards
    with pytest.raises(ValueError, match="tolerance_scale"):
        qp.solve(_cruise(), tolerance_scale=0.0)


def test_station_weights_pull_the_late_knots_to_their_reference():
    # speed reference 5 m/s, the station reference 10 m ahead of it in the second half: a large late station
    # weight makes the end meet the stations, the uniform small weight keeps following the speed
    n = N
    late = np.arange(n) >= n // 2
    s_ref = 5.0 * T + np.where(late, 10.0, 0.0)
    prob = SpeedQPProblem(
        v_max=np.full(n, 15.0),
        s_hi=np.full(n, np.inf),
        s_lo=np.full(n, -np.inf),
        s_ref=s_ref,
        v_ref=np.full(n, 5.0),
        init=(0.0, 5.0, 0.0),
    )
    uniform = SpeedQP().solve(prob)
    weights = np.where(late, 20.0, 0.1)
    weighted = SpeedQP(station_weights=weights).solve(prob)
    assert uniform.status.has_solution and weighted.status.has_solution
    assert abs(weighted.s[-1] - s_ref[-1]) < 0.5 * abs(uniform.s[-1] - s_ref[-1])
    assert abs(weighted.s[5] - s_ref[5]) < 0.5  # the first half second still follows its reference
    with pytest.raises(ValueError, match="station_weights"):
        SpeedQP(station_weights=np.ones(3))


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31))
def test_reference_within_upper_bound_is_a_monotone_reference_below_every_later_bound(seed):
    rng = np.random.default_rng(seed)
    v_ref = rng.uniform(0, 20, N)
    s_ref = np.concatenate([[0.0], np.cumsum(0.5 * (v_ref[1:] + v_ref[:-1]) * DT)])
    lead = st_upper_bound(T, rng.uniform(0, 40), rng.uniform(0, 10), 1.0, 1.0)
    s_hi = lead if rng.random() < 0.7 else np.full(N, np.inf)
    _, hi = crossing_bounds(T, rng.uniform(5, 60), rng.uniform(60, 70), rng.uniform(0, 6), rng.uniform(6, 8))
    s_hi = np.maximum(np.minimum(s_hi, hi), 0.0)
    s2, v2 = reference_within_upper_bound(T, s_ref, v_ref, s_hi)
    later_min = np.array([s_hi[i:].min() for i in range(N)])
    assert np.all(s2 <= later_min + 1e-12) and np.all(s2 <= s_ref)
    assert np.all(np.diff(s2) >= -1e-12)  # still a station profile
    assert np.all(v2 >= 0.0) and np.all(v2 <= v_ref)
    keep = s_ref <= later_min
    np.testing.assert_array_equal(s2[keep], s_ref[keep])
    np.testing.assert_array_equal(v2[keep], v_ref[keep])


def _behind_a_slow_lead() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ego at 0.2 m/s, a lead whose bound moves at 1.5 m/s, a candidate that speeds up to 6 m/s through it."""
    s_hi = st_upper_bound(T, 3.5, 1.5, 1.0, 1.0)
    v_ref = np.minimum(0.5 + 1.0 * T, 6.0)
    s_ref = np.concatenate([[0.0], np.cumsum(0.5 * (v_ref[1:] + v_ref[:-1]) * DT)])
    return s_hi, s_ref, v_ref


def _solve_behind_lead(s_ref: np.ndarray, v_ref: np.ndarray, s_hi: np.ndarray):
    prob = SpeedQPProblem(
        v_max=np.full(N, 15.0), s_hi=s_hi, s_lo=np.full(N, -np.inf), s_ref=s_ref, v_ref=v_ref, init=(0.0, 0.2, 0.0),
        a_min=-3.0, a_max=1.2, j_min=-3.0, j_max=3.0,
    )  # fmt: skip
    r = SpeedQP(weights=SpeedQPWeights(w_s=0.5, w_v=10.0, w_a=1.0, w_j=3.0)).solve(prob)
    assert r.status is SolveStatus.OPTIMAL
    return r


def test_a_reference_past_a_slow_lead_holds_the_qp_back_and_the_clipped_one_follows_the_lead():
    s_hi, s_ref, v_ref = _behind_a_slow_lead()
    raw = _solve_behind_lead(s_ref, v_ref, s_hi)
    clipped = _solve_behind_lead(*reference_within_upper_bound(T, s_ref, v_ref, s_hi), s_hi)
    one_s = int(1.0 / DT)
    # the raw reference: the optimum stays back (to drive faster towards the bound later); clipped: it closes up
    assert raw.v[one_s] < 0.2  # slower than it started after 1 s, 2.3 m behind the bound
    assert raw.s[4 * one_s] < 0.5 * s_hi[4 * one_s]
    assert clipped.v[one_s] > 1.0 and clipped.s[4 * one_s] > 0.85 * s_hi[4 * one_s]
    assert np.all(clipped.s <= s_hi + TOL)


def test_speed_lower_bound_holds_where_given_and_defaults_to_zero():
    base = _cruise()
    assert np.array_equal(base.v_min, np.zeros(N))
    low = SpeedQPProblem(  # a reference that wants to slow to 4 m/s
        v_max=np.full(N, 15.0),
        s_hi=np.full(N, np.inf),
        s_lo=np.full(N, -np.inf),
        s_ref=4.0 * T,
        v_ref=np.full(N, 4.0),
        init=(0.0, 10.0, 0.0),
    )
    free = SpeedQP().solve(low)
    assert free.v[10] < 9.0  # without a lower bound it slows down at once
    v_min = np.zeros(N)
    v_min[10] = 9.5
    held = SpeedQP().solve(SpeedQPProblem(**{**low.__dict__, "v_min": v_min}))
    assert held.status is SolveStatus.OPTIMAL
    assert held.v[10] >= 9.5 - TOL
    assert held.v[-1] < 5.0  # the bound holds at its knot only
    explicit = SpeedQP().solve(SpeedQPProblem(**{**low.__dict__, "v_min": np.zeros(N)}))
    assert np.allclose(explicit.v, free.v)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(feasible_problems())
def test_feasibility_lp_accepts_every_feasible_problem(prob):
    assert SpeedQP().is_feasible(prob)


@pytest.mark.parametrize(("stop_m", "feasible"), [(10.0, False), (200.0, True)])
def test_feasibility_lp_on_both_sides_of_the_braking_distance(stop_m, feasible):
    p = _hard_stop()
    prob = SpeedQPProblem(
        v_max=p.v_max,
        s_hi=stop_line_upper_bound(T, stop_m, 0.0),
        s_lo=p.s_lo,
        s_ref=p.s_ref,
        v_ref=p.v_ref,
        init=p.init,
    )
    qp = SpeedQP()
    assert qp.is_feasible(prob) is feasible
    assert qp.solve(prob).status.has_solution is feasible
