"""Generic Apollo-style piecewise-jerk QP core shared by :mod:`solvers.path_qp` and :mod:`solvers.speed_qp`.

A curve x(τ) on ``n`` knots spaced by a constant ``delta`` (Δs [m] for the path, Δt [s] for speed) is
represented by the per-knot values (x_i, x'_i, x''_i); the third derivative is constant on each segment,
j_i = (x''_{i+1} − x''_i)/Δ, so x is piecewise cubic with continuous x, x', x''.

Decision vector (solver space) ``z = [S0·x (n,), S1·x' (n,), S2·x'' (n,), σ (n_slack,)]`` with Apollo's
group scaling ``S = (1, 10, 100)`` by default and optional L1 slack variables σ ≥ 0 that soften a per-knot
upper bound on x (``x_i − σ_i ≤ x_hi,i``, linear cost ``ρ·σ_i``).

Constraint rows (physical units, ``A_z = A_x · S⁻¹``):

1. ``3n`` box rows ``lo ≤ (x, x', x'') ≤ hi`` (knot-0 rows carry the initial state, lo = hi);
2. ``n_slack`` rows ``σ ≥ 0``;
3. ``n − 1`` jerk rows ``j_lo ≤ (x''_{i+1} − x''_i)/Δ ≤ j_hi`` (in jerk units, so the tolerance is too);
4. ``n − 1`` rows ``x'_{i+1} − x'_i − (Δ/2)(x''_i + x''_{i+1}) = 0``;
5. ``n − 1`` rows ``x_{i+1} − x_i − Δ·x'_i − (Δ²/3)·x''_i − (Δ²/6)·x''_{i+1} = 0``;
6. ``n_slack`` soft rows ``x_i − σ_i ≤ x_hi,i``.

Cost ``Σ w0_i x_i² + w1_i x'_i² + w2_i x''_i² + w3·Σ((x''_{i+1} − x''_i)/Δ)² + q_xᵀx + ρ·Σσ`` (the caller
passes the linear term ``q_x`` for reference tracking, ``−2·w·r`` for a term ``w·(x − r)²``).

:class:`PiecewiseJerkQP` keeps one persistent ``osqp.OSQP`` object (set up on the first solve, then
``update(q, l, u)`` + warm start); :meth:`PiecewiseJerkQP.solve_qpsolvers` solves the same data through
``qpsolvers.solve_problem`` (a fresh OSQP each call; for tests and prototyping).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from solvers.status import SolveStatus, from_osqp_status

DEFAULT_OSQP_SETTINGS: dict[str, Any] = {
    "eps_abs": 1e-4,
    # Relative tolerance is taken against the largest row value (stations reach ~100 m), so keep it small
    # enough that a SOLVED result violates no row by more than ~1e-3 in physical units.
    "eps_rel": 1e-5,
    # Infeasibility certificates: OSQP's default tightness. At 1e-5 most infeasible speed QPs (a command
    # window against a hard station bound) ran to the iteration cap; the solutions of feasible ones are the same.
    "eps_prim_inf": 1e-3,
    "eps_dual_inf": 1e-5,
    "max_iter": 4000,
    "polishing": False,
    "warm_starting": True,
    "verbose": False,
}


@dataclass(frozen=True)
class PiecewiseJerkSolution:
    """Raw solution of one piecewise-jerk QP solve (physical units of the caller's curve).

    Attributes:
        status: Outcome; arrays are NaN unless ``status.has_solution``.
        x: Values x_i, (n,).
        dx: First derivatives x'_i, (n,).
        ddx: Second derivatives x''_i, (n,).
        dddx: Segment third derivatives (x''_{i+1} − x''_i)/Δ, (n − 1,).
        slack: L1 slack σ_i on the soft upper bound, (n_slack,) (empty when not softened).
        iterations: ADMM iterations (0 when nothing was solved).
        solve_time_ms: Wall time of update + solve [ms].
        max_violation: Largest violation of any constraint row by the returned solution, physical units of
            that row (NaN when nothing was solved).
        message: Human-readable detail (solver status string or the validation failure).
    """

    status: SolveStatus
    x: np.ndarray
    dx: np.ndarray
    ddx: np.ndarray
    dddx: np.ndarray
    slack: np.ndarray
    iterations: int
    solve_time_ms: float
    max_violation: float
    message: str = ""


def evaluate_piecewise_jerk(
    x: np.ndarray, dx: np.ndarray, ddx: np.ndarray, delta: float, tau: np.ndarray, tau0: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate the piecewise-cubic curve defined by knot states at arbitrary abscissae.

    Args:
        x, dx, ddx: Knot values, first and second derivatives, each (n,).
        delta: Knot spacing Δ (same unit as ``tau``).
        tau: Query abscissae (M,); values outside [tau0, tau0 + (n−1)Δ] are extrapolated from the first/last
            segment's cubic.
        tau0: Abscissa of knot 0.

    Returns:
        (x(τ), x'(τ), x''(τ)), each (M,).
    """
    n = x.shape[0]
    tau = np.asarray(tau, dtype=float)
    rel = tau - tau0
    seg = np.clip(np.floor(rel / delta).astype(int), 0, max(n - 2, 0))
    h = rel - seg * delta
    j = (ddx[np.minimum(seg + 1, n - 1)] - ddx[seg]) / delta
    val = x[seg] + dx[seg] * h + 0.5 * ddx[seg] * h**2 + j * h**3 / 6.0
    d1 = dx[seg] + ddx[seg] * h + 0.5 * j * h**2
    d2 = ddx[seg] + j * h
    return val, d1, d2


def _general_rows(
    a: sp.spmatrix, lo: np.ndarray, hi: np.ndarray
) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray]:
    """Rows ``lo <= a z <= hi`` as ``G z <= h`` (every finite side; a lower side negated) and ``A z = b`` (rows
    with lo = hi), the form of :func:`scipy.optimize.linprog` and ``qpsolvers.Problem``."""
    eq = lo == hi
    up = np.flatnonzero(~eq & np.isfinite(hi))
    dn = np.flatnonzero(~eq & np.isfinite(lo))
    a = sp.csc_matrix(a)
    g = sp.vstack([a[up], -a[dn]], format="csc")
    return g, np.concatenate([hi[up], -lo[dn]]), sp.csc_matrix(a[np.flatnonzero(eq)]), lo[eq]


def _nan_solution(status: SolveStatus, n: int, n_slack: int, message: str) -> PiecewiseJerkSolution:
    nan = np.full(n, np.nan)
    return PiecewiseJerkSolution(
        status=status,
        x=nan,
        dx=nan.copy(),
        ddx=nan.copy(),
        dddx=np.full(max(n - 1, 0), np.nan),
        slack=np.full(n_slack, np.nan),
        iterations=0,
        solve_time_ms=0.0,
        max_violation=float("nan"),
        message=message,
    )


@dataclass
class PiecewiseJerkQP:
    """Persistent piecewise-jerk QP of fixed shape (one ``osqp.OSQP`` object, set up on first solve).

    Args:
        n: Number of knots (≥ 3).
        delta: Knot spacing Δ (> 0).
        w_x, w_dx, w_ddx: Per-knot quadratic weights on x, x', x'', each (n,) (≥ 0).
        w_dddx: Weight on the squared segment third derivative (≥ 0).
        soft_upper: Whether the x upper bound is softened with L1 slacks (adds n variables and 2n rows).
        scale: Group scaling (S0, S1, S2) of the solver variables (Apollo: 1, 10, 100).
        osqp_settings: Overrides of :data:`DEFAULT_OSQP_SETTINGS`.
        accept_violation: A SOLVED result whose ``max_violation`` exceeds this is downgraded to INACCURATE.
    """

    n: int
    delta: float
    w_x: np.ndarray
    w_dx: np.ndarray
    w_ddx: np.ndarray
    w_dddx: float
    soft_upper: bool = False
    scale: tuple[float, float, float] = (1.0, 10.0, 100.0)
    osqp_settings: dict[str, Any] = field(default_factory=dict)
    accept_violation: float = 1e-3
    _P: sp.csc_matrix = field(init=False, repr=False)
    _A: sp.csc_matrix = field(init=False, repr=False)
    _A_x: sp.csc_matrix = field(init=False, repr=False)
    _z_scale: np.ndarray = field(init=False, repr=False)
    _solver: Any = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        n = int(self.n)
        if n < 3:
            raise ValueError(f"need at least 3 knots, got {n}")
        if not (np.isfinite(self.delta) and self.delta > 0):
            raise ValueError(f"knot spacing must be positive and finite, got {self.delta}")
        for name in ("w_x", "w_dx", "w_ddx"):
            w = np.asarray(getattr(self, name), dtype=float)
            if w.shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {w.shape}")
            if not np.all(np.isfinite(w)) or np.any(w < 0):
                raise ValueError(f"{name} must be finite and non-negative")
            setattr(self, name, w)
        if not (np.isfinite(self.w_dddx) and self.w_dddx >= 0):
            raise ValueError("w_dddx must be finite and non-negative")
        if any(s <= 0 for s in self.scale):
            raise ValueError("scale factors must be positive")
        self._build_matrices()

    # ------------------------------------------------------------------ sizes
    @property
    def n_slack(self) -> int:
        """Number of slack variables (n when ``soft_upper`` else 0)."""
        return self.n if self.soft_upper else 0

    @property
    def n_vars(self) -> int:
        """Number of solver variables 3n + n_slack."""
        return 3 * self.n + self.n_slack

    @property
    def n_rows(self) -> int:
        """Number of constraint rows."""
        return 3 * self.n + self.n_slack + 3 * (self.n - 1) + self.n_slack

    def _build_matrices(self) -> None:
        n, d, ns = self.n, float(self.delta), self.n_slack
        # 1. Hessian in physical variables x_phys = [x, x', x'', σ]; cost ½ xᵀ P x -> diag entries 2w.
        diff = sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))
        jerk_h = 2.0 * self.w_dddx / d**2 * (diff.T @ diff)
        p_blocks = [
            sp.diags(2.0 * self.w_x),
            sp.diags(2.0 * self.w_dx),
            sp.diags(2.0 * self.w_ddx) + jerk_h,
        ]
        if ns:
            p_blocks.append(sp.csc_matrix((ns, ns)))
        p_phys = sp.block_diag(p_blocks, format="csc")
        # 2. Constraint rows in physical variables.
        eye_n = sp.identity(n, format="csc")
        zero = sp.csc_matrix((n - 1, n))
        d0 = sp.diags([np.ones(n - 1)], [0], shape=(n - 1, n))  # picks knot i
        d1 = sp.diags([np.ones(n - 1)], [1], shape=(n - 1, n))  # picks knot i+1
        rows = [
            sp.hstack([sp.identity(3 * n), sp.csc_matrix((3 * n, ns))]),
        ]
        if ns:
            rows.append(sp.hstack([sp.csc_matrix((ns, 3 * n)), sp.identity(ns)]))
        slack_zero = sp.csc_matrix((n - 1, ns))
        rows.append(sp.hstack([zero, zero, (d1 - d0) / d, slack_zero]))
        rows.append(sp.hstack([zero, d1 - d0, -0.5 * d * (d0 + d1), slack_zero]))
        rows.append(sp.hstack([d1 - d0, -d * d0, -(d**2) / 3.0 * d0 - (d**2) / 6.0 * d1, slack_zero]))
        if ns:
            rows.append(sp.hstack([eye_n, sp.csc_matrix((n, 2 * n)), -sp.identity(ns)]))
        a_phys = sp.vstack(rows, format="csc")
        # 3. Scale to solver variables z = S x_phys  (x_phys = S⁻¹ z).
        z_scale = np.concatenate(
            [np.full(n, self.scale[0]), np.full(n, self.scale[1]), np.full(n, self.scale[2]), np.ones(ns)]
        )
        s_inv = sp.diags(1.0 / z_scale)
        self._z_scale = z_scale
        self._A_x = a_phys
        self._A = sp.csc_matrix(a_phys @ s_inv)
        self._P = sp.csc_matrix(sp.triu(s_inv @ p_phys @ s_inv, format="csc"))

    # ------------------------------------------------------------------ vectors
    def build_vectors(
        self,
        q_x: np.ndarray,
        box_lo: np.ndarray,
        box_hi: np.ndarray,
        jerk_lo: np.ndarray,
        jerk_hi: np.ndarray,
        soft_hi: np.ndarray | None = None,
        slack_weight: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Assemble solver-space (q, l, u) from physical data.

        Args:
            q_x: Linear cost on [x, x', x''] (3n,).
            box_lo, box_hi: Bounds on [x, x', x''] (3n,) (±inf allowed).
            jerk_lo, jerk_hi: Bounds on the segment third derivative (n − 1,).
            soft_hi: Soft upper bound on x (n,), required iff ``soft_upper``.
            slack_weight: Linear cost ρ per unit slack.
        """
        n = self.n
        q_phys = np.concatenate([q_x, np.full(self.n_slack, slack_weight)])
        q = q_phys / self._z_scale
        zeros = np.zeros(n - 1)
        lo = [box_lo]
        hi = [box_hi]
        if self.n_slack:
            lo.append(np.zeros(self.n_slack))
            hi.append(np.full(self.n_slack, np.inf))
        lo += [jerk_lo, zeros, zeros]
        hi += [jerk_hi, zeros, zeros]
        if self.n_slack:
            if soft_hi is None:
                raise ValueError("soft_hi is required when soft_upper=True")
            lo.append(np.full(n, -np.inf))
            hi.append(soft_hi)
        return q, np.concatenate(lo), np.concatenate(hi)

    # ------------------------------------------------------------------ checks
    def _check(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[SolveStatus, str] | None:
        if q.shape != (self.n_vars,) or lo.shape != (self.n_rows,) or hi.shape != (self.n_rows,):
            raise ValueError(
                f"expected q ({self.n_vars},), l/u ({self.n_rows},); got {q.shape}, {lo.shape}, {hi.shape}"
            )
        if not np.all(np.isfinite(q)) or np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            return SolveStatus.INVALID_INPUT, "non-finite cost or NaN bound"
        crossed = np.flatnonzero(lo > hi)
        if crossed.size:
            return SolveStatus.INFEASIBLE, f"crossed bounds (l > u) at rows {crossed[:10].tolist()}"
        return None

    def _unpack(
        self,
        status: SolveStatus,
        z: np.ndarray,
        iters: int,
        t_ms: float,
        lo: np.ndarray,
        hi: np.ndarray,
        msg: str,
    ) -> PiecewiseJerkSolution:
        n = self.n
        xp = z / self._z_scale
        ax = self._A_x @ xp
        viol = float(max(np.max(lo - ax, initial=0.0), np.max(ax - hi, initial=0.0)))
        if status is SolveStatus.OPTIMAL and viol > self.accept_violation:
            status = SolveStatus.INACCURATE
            msg = f"{msg}; max constraint violation {viol:.2e} > {self.accept_violation:.1e}"
        x, dx, ddx = xp[:n], xp[n : 2 * n], xp[2 * n : 3 * n]
        return PiecewiseJerkSolution(
            status=status,
            x=x,
            dx=dx,
            ddx=ddx,
            dddx=np.diff(ddx) / self.delta,
            slack=xp[3 * n :],
            iterations=iters,
            solve_time_ms=t_ms,
            max_violation=viol,
            message=msg,
        )

    # ------------------------------------------------------------------ solve
    def solve(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, tolerance_scale: float = 1.0
    ) -> PiecewiseJerkSolution:
        """Solve with the persistent OSQP object (setup on first call, then update + warm start).

        ``tolerance_scale`` multiplies ``eps_abs`` / ``eps_rel`` for this solve only (a retry of a solve that
        stalled at the iteration cap; the returned ``max_violation`` is measured either way).

        Recipe: 1. validate (NaN -> INVALID_INPUT, l > u -> INFEASIBLE, *before* any OSQP update, because
        OSQP silently keeps the old data on l > u); 2. setup or update(q, l, u); 3. solve(raise_error=False);
        4. map the status; on anything but SOLVED reset the warm start to zeros (no poisoning);
        5. unscale and measure the constraint violation.
        """
        import osqp

        if not (math.isfinite(tolerance_scale) and tolerance_scale > 0):
            raise ValueError(f"tolerance_scale must be positive, got {tolerance_scale}")
        bad = self._check(q, lo, hi)
        if bad is not None:
            return _nan_solution(bad[0], self.n, self.n_slack, bad[1])
        t0 = time.perf_counter()
        if self._solver is None:
            settings = {**DEFAULT_OSQP_SETTINGS, **self.osqp_settings, "verbose": False}
            solver = osqp.OSQP()
            solver.setup(self._P, q, self._A, lo, hi, **settings)
            self._solver = solver
        else:
            self._solver.update(q=q, l=lo, u=hi)
        relaxed = tolerance_scale != 1.0
        if relaxed:
            eps = {k: float({**DEFAULT_OSQP_SETTINGS, **self.osqp_settings}[k]) for k in ("eps_abs", "eps_rel")}
            self._solver.update_settings(**{k: v * tolerance_scale for k, v in eps.items()})
        try:
            res = self._solver.solve(raise_error=False)
        finally:
            if relaxed:
                self._solver.update_settings(**eps)
        t_ms = 1e3 * (time.perf_counter() - t0)
        status = from_osqp_status(res.info.status_val)
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            self.reset_warm_start()
        if not status.has_solution or res.x is None or not np.all(np.isfinite(res.x)):
            sol = _nan_solution(
                status if not status.has_solution else SolveStatus.FAILED,
                self.n,
                self.n_slack,
                res.info.status,
            )
            return PiecewiseJerkSolution(**{**sol.__dict__, "iterations": int(res.info.iter), "solve_time_ms": t_ms})
        return self._unpack(status, np.asarray(res.x), int(res.info.iter), t_ms, lo, hi, res.info.status)

    def is_feasible(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Whether any point satisfies ``lo <= A z <= hi`` (the cost plays no part): an exact LP (HiGHS through
        :func:`scipy.optimize.linprog`) for a solve that stopped at the iteration cap, where OSQP certifies
        neither a solution nor infeasibility. ``lo`` / ``hi`` as for :meth:`solve`, (n_rows,)."""
        from scipy.optimize import linprog

        bad = self._check(np.zeros(self.n_vars), lo, hi)
        if bad is not None:
            return False
        nv = self.n_vars  # rows [0, nv) are the identity on the physical variables: their bounds
        g, h, a_eq, b_eq = _general_rows(self._A_x[nv:], lo[nv:], hi[nv:])
        res = linprog(
            np.zeros(nv),
            A_ub=g,
            b_ub=h,
            A_eq=a_eq,
            b_eq=b_eq,
            bounds=[
                (a if np.isfinite(a) else None, b if np.isfinite(b) else None)
                for a, b in zip(lo[:nv], hi[:nv], strict=True)
            ],
            method="highs",
        )
        return bool(res.status == 0)

    def reset_warm_start(self) -> None:
        """Reset the persistent solver's primal/dual iterate to zeros (no-op before the first setup)."""
        if self._solver is not None:
            self._solver.warm_start(x=np.zeros(self.n_vars), y=np.zeros(self.n_rows))

    def solve_qpsolvers(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, **osqp_kw: Any) -> PiecewiseJerkSolution:
        """Solve the same data with ``qpsolvers.solve_problem(..., solver="osqp")`` (fresh solver per call).

        Box rows become ``lb/ub`` (in solver scaling), rows with l = u become ``A z = b``, the remaining
        finite sides become ``G z ≤ h``. For tests/prototyping, not for the 10 Hz loop.
        """
        import qpsolvers

        bad = self._check(q, lo, hi)
        if bad is not None:
            return _nan_solution(bad[0], self.n, self.n_slack, bad[1])
        nb = 3 * self.n + self.n_slack
        g, h, a_eq, b_eq = _general_rows(self._A[nb:], lo[nb:], hi[nb:])
        p_full = sp.csc_matrix(self._P + sp.triu(self._P, k=1).T)
        problem = qpsolvers.Problem(
            p_full,
            q,
            G=g,
            h=h,
            A=a_eq,
            b=b_eq,
            lb=lo[:nb] * self._z_scale,
            ub=hi[:nb] * self._z_scale,
        )
        settings = {**DEFAULT_OSQP_SETTINGS, **osqp_kw}
        settings.pop("verbose", None)
        settings.pop("warm_starting", None)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(problem, solver="osqp", verbose=False, raise_error=False, **settings)
        t_ms = 1e3 * (time.perf_counter() - t0)
        info = sol.extras["info"]
        status = from_osqp_status(info.status_val)
        if not status.has_solution or sol.x is None or not np.all(np.isfinite(sol.x)):
            return _nan_solution(
                status if not status.has_solution else SolveStatus.FAILED, self.n, self.n_slack, info.status
            )
        return self._unpack(status, np.asarray(sol.x), int(info.iter), t_ms, lo, hi, info.status)
