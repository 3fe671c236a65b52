"""Apollo piecewise-jerk lateral path QP l(s) in the Frenet frame of a reference path.

Variables per knot i (s_i = s0 + i·Δs): lateral offset l [m], l' = dl/ds [-], l'' = d²l/ds² [1/m]; the
segment third derivative l''' [1/m²] is constant. Cost

    Σ w_l·l_i² + w_ref·(l_i − l_ref,i)² + w_dl·l'_i² + w_ddl·l''_i² + w_dddl·Σ l'''_i²
      + w_end_l·(l_n−1 − l_end)² + w_end_dl·(l'_n−1 − dl_end)² + w_end_ddl·(l''_n−1 − ddl_end)²

subject to the corridor ``l_lo ≤ l ≤ l_hi`` (the caller shrinks it by half-width + clearance),
``|l'| ≤ dl_max``, curvature ``−κ_max − κ_ref ≤ l'' ≤ κ_max − κ_ref`` and ``|l'''| ≤ dddl_max`` (steering
rate), with the initial state (l0, dl0, ddl0) pinned at knot 0. Errors follow :mod:`solvers.status`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solvers.piecewise_jerk import PiecewiseJerkQP, PiecewiseJerkSolution, evaluate_piecewise_jerk
from solvers.status import SolveStatus


def max_path_curvature(max_steer_angle: float, wheelbase: float) -> float:
    """Largest path curvature κ_max = tan(δ_max)/L [1/m] for road-wheel angle δ_max [rad], wheelbase L [m]."""
    return math.tan(max_steer_angle) / wheelbase


def lateral_jerk_limit(max_steer_rate: float, wheelbase: float, speed: float, min_speed: float = 1.0) -> float:
    """Bound on |l'''| [1/m²] from a road-wheel steering-rate limit [rad/s] (Apollo): δ̇_max / (L · max(v, v_min))."""
    return max_steer_rate / (wheelbase * max(speed, min_speed))


@dataclass(frozen=True)
class PathQPWeights:
    """Cost weights of the path QP (Apollo lane-follow defaults for l, dl, ddl, dddl; reference weight 100)."""

    w_l: float = 1.0
    w_dl: float = 20.0
    w_ddl: float = 1000.0
    w_dddl: float = 50000.0
    w_ref: float = 100.0
    w_end_l: float = 10.0
    w_end_dl: float = 10.0
    w_end_ddl: float = 10.0

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"weight {k} must be finite and >= 0, got {v}")


@dataclass(frozen=True)
class PathQPProblem:
    """Per-cycle data of the path QP on n knots.

    Attributes:
        ds: Knot spacing [m].
        l_lo: Lower corridor bound on l, already shrunk by half-width + clearance, (n,) [m].
        l_hi: Upper corridor bound on l, (n,) [m].
        kappa_ref: Reference-path curvature at the knots, (n,) [1/m].
        l_ref: Reference lateral offset (e.g. the selected candidate), (n,) [m].
        init: Initial state (l0 [m], dl0 [-], ddl0 [1/m]).
        kappa_max: Path curvature limit [1/m] (see :func:`max_path_curvature`), scalar or per knot (n,).
        dddl_max: Bound on |l'''| [1/m²] (see :func:`lateral_jerk_limit`).
        dl_max: Bound on |l'| [-].
        end_state: Targets (l, l', l'') of the end-state terms; ``None`` -> (l_ref[-1], 0, 0).
        s0: Arc length of knot 0 [m] (only used for the output abscissae).

    Shapes are validated in ``__post_init__`` (ValueError); non-finite values are reported by the solver as
    INVALID_INPUT and crossed bounds as INFEASIBLE (see :mod:`solvers.status`).
    """

    ds: float
    l_lo: np.ndarray
    l_hi: np.ndarray
    kappa_ref: np.ndarray
    l_ref: np.ndarray
    init: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kappa_max: float | np.ndarray = 0.2
    dddl_max: float = 0.1
    dl_max: float = 2.0
    end_state: tuple[float, float, float] | None = None
    s0: float = 0.0

    def __post_init__(self) -> None:
        n = np.asarray(self.l_lo).shape
        if len(n) != 1 or n[0] < 3:
            raise ValueError(f"l_lo must be 1-D with >= 3 knots, got shape {n}")
        for name in ("l_lo", "l_hi", "kappa_ref", "l_ref"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != n:
                raise ValueError(f"{name} must have shape {n}, got {arr.shape}")
            object.__setattr__(self, name, arr)
        km = np.asarray(self.kappa_max, dtype=float)
        if km.ndim > 1 or (km.ndim == 1 and km.shape != n):
            raise ValueError(f"kappa_max must be a scalar or have shape {n}, got {km.shape}")
        if len(self.init) != 3 or (self.end_state is not None and len(self.end_state) != 3):
            raise ValueError("init and end_state must be 3-tuples (l, dl, ddl)")
        if not self.ds > 0:
            raise ValueError(f"ds must be positive, got {self.ds}")

    @property
    def n(self) -> int:
        """Number of knots."""
        return int(self.l_lo.shape[0])


@dataclass(frozen=True)
class PathQPResult:
    """Solution of the path QP.

    Attributes:
        status: Outcome; arrays are NaN unless ``status.has_solution``.
        s: Knot arc lengths, (n,) [m].
        l: Lateral offset, (n,) [m].
        dl: dl/ds, (n,) [-].
        ddl: d²l/ds², (n,) [1/m].
        dddl: Segment d³l/ds³, (n − 1,) [1/m²].
        iterations: OSQP iterations.
        solve_time_ms: update + solve wall time [ms].
        max_violation: Largest constraint violation of the returned solution (row units).
        message: Solver status string or validation failure.
    """

    status: SolveStatus
    s: np.ndarray
    l: np.ndarray
    dl: np.ndarray
    ddl: np.ndarray
    dddl: np.ndarray
    iterations: int
    solve_time_ms: float
    max_violation: float
    message: str = ""

    def sample(self, s_query: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate the piecewise-cubic l(s) at ``s_query`` (M,) [m] -> (l, dl, ddl), each (M,)."""
        ds = float(self.s[1] - self.s[0])
        return evaluate_piecewise_jerk(self.l, self.dl, self.ddl, ds, np.asarray(s_query, float), float(self.s[0]))


def _result(sol: PiecewiseJerkSolution, s: np.ndarray) -> PathQPResult:
    return PathQPResult(
        status=sol.status,
        s=s,
        l=sol.x,
        dl=sol.dx,
        ddl=sol.ddx,
        dddl=sol.dddx,
        iterations=sol.iterations,
        solve_time_ms=sol.solve_time_ms,
        max_violation=sol.max_violation,
        message=sol.message,
    )


@dataclass
class PathQP:
    """Persistent path QP for a fixed knot count and spacing (one OSQP object, warm-started each cycle).

    Args:
        n_knots: Number of knots n.
        ds: Knot spacing [m].
        weights: Cost weights (fixed per instance; the Hessian is set up once).
        scale: Solver-variable scaling of (l, l', l'') (Apollo: 1, 10, 100).
        osqp_settings: Overrides of :data:`solvers.piecewise_jerk.DEFAULT_OSQP_SETTINGS`.
    """

    n_knots: int
    ds: float
    weights: PathQPWeights = field(default_factory=PathQPWeights)
    scale: tuple[float, float, float] = (1.0, 10.0, 100.0)
    osqp_settings: dict[str, Any] = field(default_factory=dict)
    _core: PiecewiseJerkQP = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n, w = int(self.n_knots), self.weights
        w_x = np.full(n, w.w_l + w.w_ref)
        w_dx = np.full(n, w.w_dl)
        w_ddx = np.full(n, w.w_ddl)
        w_x[-1] += w.w_end_l
        w_dx[-1] += w.w_end_dl
        w_ddx[-1] += w.w_end_ddl
        self._core = PiecewiseJerkQP(
            n=n,
            delta=float(self.ds),
            w_x=w_x,
            w_dx=w_dx,
            w_ddx=w_ddx,
            w_dddx=w.w_dddl,
            scale=self.scale,
            osqp_settings=dict(self.osqp_settings),
        )

    @property
    def core(self) -> PiecewiseJerkQP:
        """The underlying generic piecewise-jerk QP."""
        return self._core

    def vectors(self, prob: PathQPProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Solver-space (q, l, u) for ``prob`` (exposed for tests and the qpsolvers cross-check)."""
        n, w = self.n_knots, self.weights
        if prob.n != n or not math.isclose(prob.ds, self.ds):
            raise ValueError(f"problem has n={prob.n}, ds={prob.ds}; solver built for n={n}, ds={self.ds}")
        end = prob.end_state if prob.end_state is not None else (float(prob.l_ref[-1]), 0.0, 0.0)
        q_x = np.zeros(3 * n)
        q_x[:n] = -2.0 * w.w_ref * prob.l_ref
        q_x[n - 1] += -2.0 * w.w_end_l * end[0]
        q_x[2 * n - 1] += -2.0 * w.w_end_dl * end[1]
        q_x[3 * n - 1] += -2.0 * w.w_end_ddl * end[2]
        km = np.broadcast_to(np.asarray(prob.kappa_max, dtype=float), (n,))
        lo = np.concatenate([prob.l_lo, np.full(n, -prob.dl_max), -km - prob.kappa_ref])
        hi = np.concatenate([prob.l_hi, np.full(n, prob.dl_max), km - prob.kappa_ref])
        for k in range(3):  # pin the initial state at knot 0
            lo[k * n] = hi[k * n] = prob.init[k]
        jl = np.full(n - 1, -prob.dddl_max)
        return self._core.build_vectors(q_x, lo, hi, jl, -jl)

    def solve(self, prob: PathQPProblem) -> PathQPResult:
        """Solve one cycle with the persistent OSQP object (update + warm start)."""
        q, lo, hi = self.vectors(prob)
        return _result(self._core.solve(q, lo, hi), prob.s0 + self.ds * np.arange(self.n_knots))

    def solve_qpsolvers(self, prob: PathQPProblem, **osqp_kw: Any) -> PathQPResult:
        """Solve the same problem through ``qpsolvers.solve_problem(solver="osqp")`` (fresh solver)."""
        q, lo, hi = self.vectors(prob)
        return _result(self._core.solve_qpsolvers(q, lo, hi, **osqp_kw), prob.s0 + self.ds * np.arange(self.n_knots))


def solve_path_qp(prob: PathQPProblem, weights: PathQPWeights | None = None, **osqp_kw: Any) -> PathQPResult:
    """Function form: solve ``prob`` once via qpsolvers ``solve_problem(..., solver="osqp")``."""
    qp = PathQP(prob.n, prob.ds, weights or PathQPWeights())
    return qp.solve_qpsolvers(prob, **osqp_kw)
