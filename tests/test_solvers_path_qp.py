"""Path QP: constraint satisfaction on random feasible problems, guards, warm-start hygiene, qpsolvers agreement."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from solvers.path_qp import PathQP, PathQPProblem, lateral_jerk_limit, max_path_curvature, solve_path_qp
from solvers.status import SolveStatus

N, DS = 41, 1.0
TOL = 1e-3


def _check_constraints(prob: PathQPProblem, r) -> float:
    """Independent violation check (bounds, jerk, continuity) from the result arrays alone."""
    v = [
        np.max(prob.l_lo - r.l),
        np.max(r.l - prob.l_hi),
        np.max(np.abs(r.dl)) - prob.dl_max,
        np.max(-prob.kappa_max - prob.kappa_ref - r.ddl),
        np.max(r.ddl - (prob.kappa_max - prob.kappa_ref)),
        np.max(np.abs(np.diff(r.ddl) / DS)) - prob.dddl_max,
        np.max(np.abs(np.diff(r.dl) - 0.5 * DS * (r.ddl[1:] + r.ddl[:-1]))),
        np.max(np.abs(np.diff(r.l) - DS * r.dl[:-1] - DS**2 / 3 * r.ddl[:-1] - DS**2 / 6 * r.ddl[1:])),
        abs(r.l[0] - prob.init[0]),
        abs(r.dl[0] - prob.init[1]),
        abs(r.ddl[0] - prob.init[2]),
    ]
    return float(max(v))


@st.composite
def feasible_problems(draw):
    """Corridors that always contain the band |l| <= 0.3 and |kappa_ref| < kappa_max: l = l0 is feasible."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    lo = -0.3 - rng.uniform(0, 2.0, N)
    hi = 0.3 + rng.uniform(0, 2.0, N)
    kmax = max_path_curvature(0.5, 3.089)
    return PathQPProblem(
        ds=DS,
        l_lo=lo,
        l_hi=hi,
        kappa_ref=rng.uniform(-0.8, 0.8, N) * kmax,
        l_ref=rng.uniform(-2.0, 2.0, N),
        init=(float(rng.uniform(-0.3, 0.3)), 0.0, 0.0),
        kappa_max=kmax,
        dddl_max=lateral_jerk_limit(0.4, 3.089, float(rng.uniform(0, 20))),
    )


def _simple(l_hi_val: float = 1.5) -> PathQPProblem:
    s = DS * np.arange(N)
    return PathQPProblem(
        ds=DS,
        l_lo=np.full(N, -1.5),
        l_hi=np.where((s > 10) & (s < 20), -0.5, l_hi_val),
        kappa_ref=np.full(N, 0.01),
        l_ref=np.zeros(N),
        init=(0.3, 0.0, 0.0),
    )


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(feasible_problems())
def test_random_feasible_problems_satisfy_constraints(prob):
    r = PathQP(N, DS).solve(prob)
    assert r.status is SolveStatus.OPTIMAL, r.message
    assert _check_constraints(prob, r) <= TOL


def test_persistent_warm_solver_satisfies_constraints_over_sequence():
    qp = PathQP(N, DS)
    rng = np.random.default_rng(1)
    for _ in range(20):
        prob = _simple(float(rng.uniform(0.5, 2.0)))
        r = qp.solve(prob)
        assert r.status is SolveStatus.OPTIMAL
        assert _check_constraints(prob, r) <= TOL


def test_obstacle_pushes_path_right():
    r = PathQP(N, DS).solve(_simple())
    assert r.status is SolveStatus.OPTIMAL
    assert np.all(r.l[11:20] <= -0.5 + TOL)
    assert r.l[0] == np.float64(0.3) or abs(r.l[0] - 0.3) < 1e-6


def test_crossed_bounds_guard_never_returns_stale_solution():
    qp = PathQP(N, DS)
    good = qp.solve(_simple())
    assert good.status is SolveStatus.OPTIMAL
    bad_lo = _simple().l_lo.copy()
    bad_lo[25] = 2.0  # l_lo > l_hi at knot 25
    bad = PathQPProblem(ds=DS, l_lo=bad_lo, l_hi=_simple().l_hi, kappa_ref=np.zeros(N), l_ref=np.zeros(N))
    r = qp.solve(bad)
    assert r.status is SolveStatus.INFEASIBLE
    assert "crossed" in r.message
    assert np.all(np.isnan(r.l))  # not the previous problem's answer
    again = qp.solve(_simple())
    np.testing.assert_allclose(again.l, good.l, atol=1e-3)


def test_nan_input_is_invalid():
    p = _simple()
    ref = p.l_ref.copy()
    ref[3] = np.nan
    r = PathQP(N, DS).solve(PathQPProblem(ds=DS, l_lo=p.l_lo, l_hi=p.l_hi, kappa_ref=p.kappa_ref, l_ref=ref))
    assert r.status is SolveStatus.INVALID_INPUT


def test_shape_errors_raise():
    import pytest

    with pytest.raises(ValueError):
        PathQPProblem(ds=DS, l_lo=np.zeros(N), l_hi=np.zeros(N - 1), kappa_ref=np.zeros(N), l_ref=np.zeros(N))
    with pytest.raises(ValueError):
        PathQP(N, DS).solve(
            PathQPProblem(ds=DS, l_lo=-np.ones(5), l_hi=np.ones(5), kappa_ref=np.zeros(5), l_ref=np.zeros(5))
        )


def test_infeasible_solver_certificate_then_warm_start_not_poisoned():
    qp = PathQP(N, DS)
    ok1 = qp.solve(_simple())
    # corridor jumps by 3 m within one knot: unreachable with the l' / l''' limits -> solver certificate
    lo = np.full(N, -1.5)
    hi = np.full(N, 1.5)
    lo[5:] = 1.2
    hi[5:] = 1.5
    r = qp.solve(PathQPProblem(ds=DS, l_lo=lo, l_hi=hi, kappa_ref=np.zeros(N), l_ref=np.zeros(N), init=(-1.5, 0, 0)))
    assert r.status in (SolveStatus.INFEASIBLE, SolveStatus.MAX_ITER)
    ok2 = qp.solve(_simple())
    assert ok2.status is SolveStatus.OPTIMAL
    np.testing.assert_allclose(ok2.l, ok1.l, atol=1e-3)


@settings(max_examples=10, deadline=None)
@given(feasible_problems())
def test_persistent_and_qpsolvers_paths_agree(prob):
    tight = {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000}
    a = PathQP(N, DS, osqp_settings=tight).solve(prob)
    b = solve_path_qp(prob, **tight)
    assert a.status is SolveStatus.OPTIMAL and b.status is SolveStatus.OPTIMAL
    np.testing.assert_allclose(a.l, b.l, atol=1e-3)
    np.testing.assert_allclose(a.ddl, b.ddl, atol=1e-3)


def test_sample_matches_knots_and_is_continuous():
    r = PathQP(N, DS).solve(_simple())
    l, dl, ddl = r.sample(r.s)
    np.testing.assert_allclose(l, r.l, atol=1e-6)
    np.testing.assert_allclose(dl, r.dl, atol=1e-6)
    np.testing.assert_allclose(ddl, r.ddl, atol=1e-6)
    mid = r.sample(r.s[:-1] + 0.5 * DS)[0]
    assert np.all(np.abs(mid - 0.5 * (r.l[:-1] + r.l[1:])) < 0.1)


def test_per_knot_curvature_bound_is_honoured_and_validated():
    import pytest

    # a 2 m step in the reference offset; the curvature bound is 0.01 1/m on the first half, 0.2 on the rest
    n = 41
    ref = np.where(np.arange(n) >= 10, 2.0, 0.0)
    km = np.where(np.arange(n) < 20, 0.01, 0.2)
    p = PathQPProblem(
        ds=1.0, l_lo=np.full(n, -5.0), l_hi=np.full(n, 5.0), kappa_ref=np.zeros(n), l_ref=ref, kappa_max=km
    )
    r = PathQP(n, 1.0).solve(p)
    assert r.status.has_solution
    assert np.all(np.abs(r.ddl) <= km + TOL)
    loose = PathQP(n, 1.0).solve(PathQPProblem(ds=1.0, l_lo=p.l_lo, l_hi=p.l_hi, kappa_ref=p.kappa_ref, l_ref=ref))
    assert np.max(np.abs(loose.ddl[:20])) > 0.01 + TOL  # the scalar default (0.2) would allow more
    with pytest.raises(ValueError):
        PathQPProblem(ds=1.0, l_lo=p.l_lo, l_hi=p.l_hi, kappa_ref=p.kappa_ref, l_ref=ref, kappa_max=km[:-1])
