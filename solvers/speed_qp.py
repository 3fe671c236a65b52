"""Apollo piecewise-jerk speed QP s(t) plus helpers for per-knot speed limits and ST bounds.

Variables per knot i (t_i = i·Δt, default 81 knots × 0.1 s = 8 s): station s [m], speed v [m/s],
acceleration a [m/s²]; the segment jerk [m/s³] is constant. Cost

    Σ w_s·(s_i − s_ref,i)² + w_v·(v_i − v_ref,i)² + w_a·a_i² + w_j·Σ jerk_i²  (+ ρ·Σ σ_i when softened)

subject to ``s_lo ≤ s ≤ s_hi`` (stop lines, leads, crossing agents; optionally softened with an L1 slack
σ ≥ 0, ``s − σ ≤ s_hi``), ``v_min ≤ v ≤ v_max`` (``v_min`` 0 unless given), ``a_min ≤ a ≤ a_max``,
``j_min ≤ jerk ≤ j_max`` and the initial state (s0, v0, a0) pinned at knot 0 (it overrides the knot-0
bounds). Errors follow :mod:`solvers.status`; a hard stop that cannot be reached is reported as INFEASIBLE.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solvers.piecewise_jerk import PiecewiseJerkQP, PiecewiseJerkSolution, evaluate_piecewise_jerk
from solvers.status import SolveStatus


# ---------------------------------------------------------------------------------------------- helpers
def curvature_speed_limit(
    dt: float,
    v_ref: np.ndarray,
    path_s: np.ndarray,
    path_kappa: np.ndarray,
    speed_limit: np.ndarray | float,
    a_lat_max: float = 3.0,
    v_curve_min: float = 2.0,
    s0: float = 0.0,
) -> np.ndarray:
    """Per-knot v_max(t_i) = min(speed limit, √(a_lat_max/|κ|)) evaluated along the reference speed.

    The knots' stations are predicted by integrating ``v_ref`` (s_i = s0 + Σ v_ref·Δt, trapezoid), then the
    speed limit and curvature profile are interpolated there.

    Args:
        dt: Knot spacing [s].
        v_ref: Reference speed per knot, (n,) [m/s].
        path_s: Stations of the path profile, (M,) increasing [m].
        path_kappa: Path curvature at ``path_s``, (M,) [1/m].
        speed_limit: Legal speed limit at ``path_s`` (M,) or a scalar [m/s].
        a_lat_max: Lateral acceleration limit [m/s²].
        v_curve_min: Floor of the curvature limit [m/s] (Autoware ``min_curve_velocity``).
        s0: Station of knot 0 [m].

    Returns:
        v_max per knot, (n,) [m/s].
    """
    v_ref = np.asarray(v_ref, float)
    s_knots = s0 + np.concatenate([[0.0], np.cumsum(0.5 * (v_ref[1:] + v_ref[:-1]) * dt)])
    kappa = np.abs(np.interp(s_knots, path_s, path_kappa))
    v_curve = np.maximum(np.sqrt(a_lat_max / np.maximum(kappa, 1e-9)), v_curve_min)
    limit = np.interp(s_knots, path_s, np.broadcast_to(np.asarray(speed_limit, float), np.shape(path_s)))
    return np.asarray(np.minimum(limit, v_curve))


def st_upper_bound(
    t: np.ndarray,
    lead_s0: float,
    lead_v: float,
    standstill_gap: float = 3.0,
    time_gap: float = 1.5,
    lead_a: float = 0.0,
) -> np.ndarray:
    """Upper station bound from a lead vehicle on the path: s_hi(t) = s_lead(t) − standstill_gap − time_gap·v_lead(t).

    The lead (rear bumper at ``lead_s0`` [m], speed ``lead_v`` [m/s], constant acceleration ``lead_a``
    [m/s²]) is predicted with its speed clipped at 0 (it stops, never reverses).

    Args:
        t: Knot times, (n,) [s].

    Returns:
        s_hi, (n,) [m] (may be negative: then the problem is infeasible from s0 = 0).
    """
    t = np.asarray(t, float)
    if lead_a < 0 and lead_v > 0:
        t_stop = -lead_v / lead_a
        tc = np.minimum(t, t_stop)
    else:
        tc = t
    v_lead = np.maximum(lead_v + lead_a * tc, 0.0)
    s_lead = lead_s0 + lead_v * tc + 0.5 * lead_a * tc**2
    return np.asarray(s_lead - standstill_gap - time_gap * v_lead)


def stop_line_upper_bound(t: np.ndarray, s_stop: float, margin: float = 0.5) -> np.ndarray:
    """Constant upper bound s_hi(t) = s_stop − margin [m] for a stop line / red light, (n,)."""
    return np.full(np.shape(t), s_stop - margin)


def crossing_bounds(
    t: np.ndarray,
    s_enter: float,
    s_exit: float,
    t_enter: float,
    t_exit: float,
    margin: float = 2.0,
    time_buffer: float = 0.5,
    yield_: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Interval-based ST bounds for an agent occupying path stations [s_enter, s_exit] during [t_enter, t_exit].

    Yield (``yield_=True``): s ≤ s_enter − margin while t ∈ [t_enter − buffer, t_exit + buffer] (earlier knots
    follow because v ≥ 0). Pass first (``yield_=False``): s ≥ s_exit + margin over the same window.

    Returns:
        (s_lo, s_hi), each (n,) [m], ±inf outside the window.
    """
    t = np.asarray(t, float)
    window = (t >= t_enter - time_buffer) & (t <= t_exit + time_buffer)
    s_lo = np.full(t.shape, -np.inf)
    s_hi = np.full(t.shape, np.inf)
    if yield_:
        s_hi[window] = s_enter - margin
    else:
        s_lo[window] = s_exit + margin
    return s_lo, s_hi


def reference_within_upper_bound(
    t: np.ndarray, s_ref: np.ndarray, v_ref: np.ndarray, s_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The reference (s_ref, v_ref) lowered to what the upper station bound leaves: s_ref ≤ min_{τ ≥ t} s_hi(τ).

    A reference beyond the bound (a candidate that ignores a slow lead or a stop) makes the QP trade early
    progress for speed later: with ``w_v`` pulling towards a speed the bound forbids, the optimum falls back
    from the bound first so that it can drive faster towards it. With the reference at the lowest bound still
    ahead of each knot (non-decreasing, so a reachable target) and its speed the slope of that envelope where
    it is clipped, the QP tracks what it can follow.

    Args:
        t: Knot times, (n,) [s].
        s_ref: Reference stations, (n,) non-decreasing [m].
        v_ref: Reference speeds, (n,) [m/s].
        s_hi: Upper station bound, (n,) [m] (inf = none).

    Returns:
        (s_ref, v_ref), each (n,); unchanged where the reference stays below the envelope.
    """
    env = np.minimum.accumulate(np.asarray(s_hi, float)[::-1])[::-1]
    over = s_ref > env
    if not over.any():
        return s_ref, v_ref
    s_new = np.minimum(s_ref, env)
    v_env = np.maximum(np.gradient(s_new, t), 0.0)
    return s_new, np.where(over, np.minimum(v_ref, v_env), v_ref)


# ---------------------------------------------------------------------------------------------- problem
@dataclass(frozen=True)
class SpeedQPWeights:
    """Cost weights (Apollo defaults: ref_s 1, ref_v 100, acc 1, jerk 3; here w_s 0.1 and w_v 10, which
    roughly halved OSQP iterations on random 81-knot problems with a conflicting lead bound)."""

    w_s: float = 0.1
    w_v: float = 10.0
    w_a: float = 1.0
    w_j: float = 3.0

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"weight {k} must be finite and >= 0, got {v}")


@dataclass(frozen=True)
class SpeedQPProblem:
    """Per-cycle data of the speed QP on n knots spaced ``dt``.

    Attributes:
        v_max: Speed upper bound per knot, (n,) [m/s] (see :func:`curvature_speed_limit`).
        s_hi: Station upper bound per knot, (n,) [m] (+inf for none; see :func:`st_upper_bound`).
        s_lo: Station lower bound per knot, (n,) [m] (-inf for none).
        s_ref: Station reference, (n,) [m].
        v_ref: Speed reference, (n,) [m/s].
        init: Initial state (s0 [m], v0 [m/s], a0 [m/s²]).
        a_min, a_max: Acceleration bounds [m/s²] (a_min < 0).
        j_min, j_max: Jerk bounds [m/s³].
        v_min: Speed lower bound per knot, (n,) [m/s] (None: 0 everywhere; values below 0 count as 0).
    """

    v_max: np.ndarray
    s_hi: np.ndarray
    s_lo: np.ndarray
    s_ref: np.ndarray
    v_ref: np.ndarray
    init: tuple[float, float, float] = (0.0, 0.0, 0.0)
    a_min: float = -4.0
    a_max: float = 2.0
    j_min: float = -4.0
    j_max: float = 4.0
    v_min: np.ndarray | None = None

    def __post_init__(self) -> None:
        shape = np.asarray(self.v_max).shape
        if len(shape) != 1 or shape[0] < 3:
            raise ValueError(f"v_max must be 1-D with >= 3 knots, got shape {shape}")
        if self.v_min is None:
            object.__setattr__(self, "v_min", np.zeros(shape))
        for name in ("v_max", "s_hi", "s_lo", "s_ref", "v_ref", "v_min"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)
        if len(self.init) != 3:
            raise ValueError("init must be (s0, v0, a0)")

    @property
    def n(self) -> int:
        """Number of knots."""
        return int(self.v_max.shape[0])


@dataclass(frozen=True)
class SpeedQPResult:
    """Solution of the speed QP.

    Attributes:
        status: Outcome; arrays are NaN unless ``status.has_solution``.
        t: Knot times, (n,) [s].
        s: Station, (n,) [m].
        v: Speed, (n,) [m/s].
        a: Acceleration, (n,) [m/s²].
        jerk: Segment jerk, (n − 1,) [m/s³].
        slack: L1 slack on s_hi, (n,) [m] (zeros when the bound is hard).
        s_hi_violation: max(s − s_hi) over knots [m] (≤ 0 when respected; > 0 only with a soft bound).
        iterations: OSQP iterations.
        solve_time_ms: update + solve wall time [ms].
        max_violation: Largest violation of the QP's own constraint rows (row units).
        message: Solver status string or validation failure.
    """

    status: SolveStatus
    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    jerk: np.ndarray
    slack: np.ndarray
    s_hi_violation: float
    iterations: int
    solve_time_ms: float
    max_violation: float
    message: str = ""

    def sample(self, t_query: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate the piecewise-cubic s(t) at ``t_query`` (M,) [s] -> (s, v, a), each (M,)."""
        dt = float(self.t[1] - self.t[0])
        return evaluate_piecewise_jerk(self.s, self.v, self.a, dt, np.asarray(t_query, float), float(self.t[0]))


@dataclass
class SpeedQP:
    """Persistent speed QP (one OSQP object per instance, update + warm start each cycle).

    Args:
        n_knots: Number of knots (default 81).
        dt: Knot spacing [s] (default 0.1).
        weights: Cost weights (fixed per instance).
        soft_stop_weight: ``None`` -> hard s_hi; otherwise L1 slack on s_hi with this linear weight per metre
            (moderate, e.g. 1e3; large quadratic slack weights make OSQP crawl).
        scale: Solver-variable scaling of (s, v, a) (Apollo uses 1, 10, 100; (1, 1, 1) measured slightly
            better here at Δt = 0.1 s). Cold solves of random 81-knot problems
            need ~500 median / up to 4000 ADMM iterations with either (1, 10, 100) or (1, 1, 1); warm-started
            cycles need far fewer (see ``benchmarks/solver_timing.py``). Non-converged solves are reported as
            INACCURATE / MAX_ITER, never silently.
        osqp_settings: Overrides of :data:`solvers.piecewise_jerk.DEFAULT_OSQP_SETTINGS`.
        station_weights: (n,) [1/m^2] per-knot weights of the station tracking, replacing ``weights.w_s``
            (e.g. a reference that must be met closely late in the horizon only); None = ``w_s`` everywhere.
    """

    n_knots: int = 81
    dt: float = 0.1
    weights: SpeedQPWeights = field(default_factory=SpeedQPWeights)
    soft_stop_weight: float | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    osqp_settings: dict[str, Any] = field(default_factory=dict)
    station_weights: np.ndarray | None = None
    _core: PiecewiseJerkQP = field(init=False, repr=False)
    _w_s: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n, w = int(self.n_knots), self.weights
        if self.soft_stop_weight is not None and not self.soft_stop_weight > 0:
            raise ValueError("soft_stop_weight must be positive (or None for a hard bound)")
        if self.station_weights is None:
            self._w_s = np.full(n, w.w_s)
        else:
            self._w_s = np.asarray(self.station_weights, np.float64).copy()
            if self._w_s.shape != (n,) or not np.all(np.isfinite(self._w_s) & (self._w_s >= 0)):
                raise ValueError(f"station_weights must be ({n},) finite and >= 0")
        self._core = PiecewiseJerkQP(
            n=n,
            delta=float(self.dt),
            w_x=self._w_s,
            w_dx=np.full(n, w.w_v),
            w_ddx=np.full(n, w.w_a),
            w_dddx=w.w_j,
            soft_upper=self.soft_stop_weight is not None,
            scale=self.scale,
            osqp_settings=dict(self.osqp_settings),
        )

    @property
    def core(self) -> PiecewiseJerkQP:
        """The underlying generic piecewise-jerk QP."""
        return self._core

    @property
    def t(self) -> np.ndarray:
        """Knot times, (n,) [s]."""
        return self.dt * np.arange(self.n_knots)

    def vectors(self, prob: SpeedQPProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Solver-space (q, l, u) for ``prob``."""
        n, w = self.n_knots, self.weights
        if prob.n != n:
            raise ValueError(f"problem has {prob.n} knots; solver built for {n}")
        q_x = np.concatenate([-2.0 * self._w_s * prob.s_ref, -2.0 * w.w_v * prob.v_ref, np.zeros(n)])
        soft = self.soft_stop_weight is not None
        s_hi_box = np.full(n, np.inf) if soft else prob.s_hi
        assert prob.v_min is not None  # set in __post_init__
        lo = np.concatenate([prob.s_lo, np.maximum(prob.v_min, 0.0), np.full(n, prob.a_min)])
        hi = np.concatenate([s_hi_box, prob.v_max, np.full(n, prob.a_max)])
        for k in range(3):  # pin the initial state at knot 0 (overrides the knot-0 bounds)
            lo[k * n] = hi[k * n] = prob.init[k]
        soft_hi = prob.s_hi.copy() if soft else None
        if soft_hi is not None:
            soft_hi[0] = max(soft_hi[0], prob.init[0])
        return self._core.build_vectors(
            q_x,
            lo,
            hi,
            np.full(n - 1, prob.j_min),
            np.full(n - 1, prob.j_max),
            soft_hi=soft_hi,
            slack_weight=self.soft_stop_weight or 0.0,
        )

    def _result(self, sol: PiecewiseJerkSolution, prob: SpeedQPProblem) -> SpeedQPResult:
        slack = sol.slack if sol.slack.size else np.zeros(self.n_knots)
        viol = float(np.max(sol.x - prob.s_hi))
        return SpeedQPResult(
            status=sol.status,
            t=self.t,
            s=sol.x,
            v=sol.dx,
            a=sol.ddx,
            jerk=sol.dddx,
            slack=slack,
            s_hi_violation=viol,
            iterations=sol.iterations,
            solve_time_ms=sol.solve_time_ms,
            max_violation=sol.max_violation,
            message=sol.message,
        )

    def solve(self, prob: SpeedQPProblem, tolerance_scale: float = 1.0) -> SpeedQPResult:
        """Solve one cycle with the persistent OSQP object (update + warm start); ``tolerance_scale``
        multiplies the OSQP tolerances for this solve (see :meth:`PiecewiseJerkQP.solve`)."""
        q, lo, hi = self.vectors(prob)
        return self._result(self._core.solve(q, lo, hi, tolerance_scale), prob)

    def is_feasible(self, prob: SpeedQPProblem) -> bool:
        """Whether ``prob``'s constraints admit any solution (an exact LP, :meth:`PiecewiseJerkQP.is_feasible`)."""
        _, lo, hi = self.vectors(prob)
        return self._core.is_feasible(lo, hi)

    def solve_qpsolvers(self, prob: SpeedQPProblem, **osqp_kw: Any) -> SpeedQPResult:
        """Solve the same problem via ``qpsolvers.solve_problem(solver="osqp")`` (fresh solver)."""
        q, lo, hi = self.vectors(prob)
        return self._result(self._core.solve_qpsolvers(q, lo, hi, **osqp_kw), prob)


def solve_speed_qp(
    prob: SpeedQPProblem,
    dt: float = 0.1,
    weights: SpeedQPWeights | None = None,
    soft_stop_weight: float | None = None,
    **osqp_kw: Any,
) -> SpeedQPResult:
    """Function form: solve ``prob`` once via qpsolvers ``solve_problem(..., solver="osqp")``."""
    qp = SpeedQP(prob.n, dt, weights or SpeedQPWeights(), soft_stop_weight)
    return qp.solve_qpsolvers(prob, **osqp_kw)
