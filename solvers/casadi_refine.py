"""Kinematic-bicycle trajectory refinement with CasADi (IPOPT), built once and warm-started.

Problem (multiple shooting, RK4, ``horizon`` steps of ``dt``):

    state  z_k = (x, y, psi, v, a, delta)      [m, m, rad, m/s, m/s^2, rad]
    input  u_k = (jerk, steering_rate)          [m/s^3, rad/s]
    dynamics: x' = v cos psi, y' = v sin psi, psi' = v tan(delta) / L, v' = a, a' = jerk, delta' = steering_rate

    min  sum_k w_pos |p_k - p_ref,k|^2 + w_heading (psi_k - psi_ref,k)^2 + w_v (v_k - v_ref,k)^2
              + w_a a_k^2 + w_lat (v_k^2 tan(delta_k) / L)^2 + w_jerk jerk_k^2 + w_steer_rate steering_rate_k^2
    s.t. z_0 = initial state, box bounds on v, a, delta, jerk, steering rate, |v^2 tan(delta) / L| <= a_lat_max.

The NLP is built once in the constructor (symbolic parameters for the initial state and the reference; SX with
``expand``), so a cycle only sets numbers. The previous solution, shifted by one step, warm-starts the next
solve. IPOPT is silenced and time-capped (``max_cpu_time``). Any non-success is reported in
:class:`RefineResult.status` — the caller keeps its QP result then.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.status import SolveStatus

FloatArray = npt.NDArray[np.float64]

_NX, _NU = 6, 2


@dataclass(frozen=True)
class RefineLimits:
    """Bounds of the refinement.

    Attributes:
        v_max: [m/s] speed upper bound (lower bound is 0).
        a_min, a_max: [m/s^2] longitudinal acceleration bounds.
        jerk_max: [m/s^3] |jerk| bound.
        steer_max: [rad] |front-wheel angle| bound.
        steer_rate_max: [rad/s] |steering rate| bound.
        a_lat_max: [m/s^2] |lateral acceleration| bound (v^2 tan(delta) / L).
    """

    v_max: float = 30.0
    a_min: float = -4.0
    a_max: float = 2.0
    jerk_max: float = 4.0
    steer_max: float = 0.6
    steer_rate_max: float = 0.5
    a_lat_max: float = 4.0

    def __post_init__(self) -> None:
        if not (self.a_min < 0 < self.a_max):
            raise ValueError("RefineLimits: need a_min < 0 < a_max")
        for name in ("v_max", "jerk_max", "steer_max", "steer_rate_max", "a_lat_max"):
            if not getattr(self, name) > 0:
                raise ValueError(f"RefineLimits.{name} must be positive")


@dataclass(frozen=True)
class RefineWeights:
    """Cost weights (dimensionless multipliers of squared SI quantities)."""

    w_pos: float = 1.0
    w_heading: float = 1.0
    w_v: float = 0.5
    w_a: float = 0.05
    w_lat: float = 0.05
    w_jerk: float = 0.05
    w_steer_rate: float = 5.0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if getattr(self, name) < 0:
                raise ValueError(f"RefineWeights.{name} must be >= 0")


@dataclass(frozen=True)
class RefineResult:
    """Result of one refinement (N = horizon; arrays are NaN unless ``status.has_solution``).

    Attributes:
        status: explicit outcome (OPTIMAL, INACCURATE = IPOPT's acceptable level, MAX_ITER incl. the CPU-time
            cap, INFEASIBLE, INVALID_INPUT, FAILED).
        t: (N+1,) [s] times from 0.
        x, y: (N+1,) [m] rear-axle positions.
        heading: (N+1,) [rad].
        v: (N+1,) [m/s]; a: (N+1,) [m/s^2]; steer: (N+1,) [rad].
        jerk: (N,) [m/s^3]; steer_rate: (N,) [rad/s].
        iterations: IPOPT iterations; solve_time_ms: wall time [ms].
        message: solver return status text.
    """

    status: SolveStatus
    t: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    v: FloatArray
    a: FloatArray
    steer: FloatArray
    jerk: FloatArray
    steer_rate: FloatArray
    iterations: int = 0
    solve_time_ms: float = 0.0
    message: str = ""


_IPOPT_STATUS = {
    "Solve_Succeeded": SolveStatus.OPTIMAL,
    "Solved_To_Acceptable_Level": SolveStatus.INACCURATE,
    "Maximum_Iterations_Exceeded": SolveStatus.MAX_ITER,
    "Maximum_CpuTime_Exceeded": SolveStatus.MAX_ITER,
    "Maximum_WallTime_Exceeded": SolveStatus.MAX_ITER,
    "Infeasible_Problem_Detected": SolveStatus.INFEASIBLE,
}


@dataclass
class _WarmStart:
    w: FloatArray | None = None
    lam_g: FloatArray | None = None
    lam_x: FloatArray | None = None


@dataclass
class BicycleRefiner:
    """Build-once, warm-started kinematic-bicycle NLP (see module docstring).

    Args:
        horizon: number of steps N.
        dt: [s] step.
        wheel_base: [m] L.
        limits / weights: bounds and cost weights.
        max_cpu_time_s: [s] IPOPT CPU-time cap per solve.
        max_iter: IPOPT iteration cap.
    """

    horizon: int = 40
    dt: float = 0.1
    wheel_base: float = 3.089
    limits: RefineLimits = field(default_factory=RefineLimits)
    weights: RefineWeights = field(default_factory=RefineWeights)
    max_cpu_time_s: float = 0.05
    max_iter: int = 100

    def __post_init__(self) -> None:
        if self.horizon < 2 or self.dt <= 0 or self.wheel_base <= 0 or self.max_cpu_time_s <= 0 or self.max_iter < 1:
            raise ValueError("BicycleRefiner: horizon >= 2, dt > 0, wheel_base > 0, max_cpu_time_s > 0, max_iter >= 1")
        self._warm = _WarmStart()
        self._build()

    # ------------------------------------------------------------------ construction (once)
    def _build(self) -> None:
        import casadi as ca

        n, dt, L = self.horizon, self.dt, self.wheel_base
        lim, w = self.limits, self.weights
        z = ca.SX.sym("z", _NX)
        u = ca.SX.sym("u", _NU)
        zdot = ca.vertcat(z[3] * ca.cos(z[2]), z[3] * ca.sin(z[2]), z[3] * ca.tan(z[5]) / L, z[4], u[0], u[1])
        f = ca.Function("f", [z, u], [zdot])
        k1 = f(z, u)
        k2 = f(z + dt / 2 * k1, u)
        k3 = f(z + dt / 2 * k2, u)
        k4 = f(z + dt * k3, u)
        step = ca.Function("step", [z, u], [z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

        Z = ca.SX.sym("Z", _NX, n + 1)
        U = ca.SX.sym("U", _NU, n)
        # parameters: initial state (6), reference x, y, heading, v over N+1 knots
        P = ca.SX.sym("P", _NX + 4 * (n + 1))
        z0 = P[:_NX]
        ref = ca.reshape(P[_NX:], n + 1, 4)
        cost: Any = 0
        g = [Z[:, 0] - z0]
        lbg = [np.zeros(_NX)]
        ubg = [np.zeros(_NX)]
        for k in range(n + 1):
            zk = Z[:, k]
            cost += w.w_pos * ((zk[0] - ref[k, 0]) ** 2 + (zk[1] - ref[k, 1]) ** 2)
            cost += w.w_heading * (zk[2] - ref[k, 2]) ** 2 + w.w_v * (zk[3] - ref[k, 3]) ** 2 + w.w_a * zk[4] ** 2
            a_lat = zk[3] ** 2 * ca.tan(zk[5]) / L
            cost += w.w_lat * a_lat**2
            if k < n:
                uk = U[:, k]
                cost += w.w_jerk * uk[0] ** 2 + w.w_steer_rate * uk[1] ** 2
                g.append(Z[:, k + 1] - step(zk, uk))
                lbg.append(np.zeros(_NX))
                ubg.append(np.zeros(_NX))
            if k > 0:
                g.append(a_lat)
                lbg.append(np.array([-lim.a_lat_max]))
                ubg.append(np.array([lim.a_lat_max]))
        wvec = ca.vertcat(ca.reshape(Z, -1, 1), ca.reshape(U, -1, 1))
        nlp: dict[str, Any] = {"x": wvec, "f": cost, "g": ca.vertcat(*g), "p": P}
        opts: dict[str, Any] = {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "max_cpu_time": float(self.max_cpu_time_s),
                "max_iter": int(self.max_iter),
                "tol": 1e-6,
                "acceptable_tol": 1e-3,
            },
        }
        self._solver = ca.nlpsol("bicycle_refine", "ipopt", nlp, opts)
        self._lbg = np.concatenate(lbg)
        self._ubg = np.concatenate(ubg)
        # variable bounds: states (x, y, psi free; v, a, delta boxed), then inputs
        zlo = np.array([-np.inf, -np.inf, -np.inf, 0.0, lim.a_min, -lim.steer_max])
        zhi = np.array([np.inf, np.inf, np.inf, lim.v_max, lim.a_max, lim.steer_max])
        ulo = np.array([-lim.jerk_max, -lim.steer_rate_max])
        uhi = -ulo
        self._lbx = np.concatenate([np.tile(zlo, n + 1), np.tile(ulo, n)])
        self._ubx = np.concatenate([np.tile(zhi, n + 1), np.tile(uhi, n)])
        self._n_z = _NX * (n + 1)

    # ------------------------------------------------------------------ per cycle
    def reset_warm_start(self) -> None:
        self._warm = _WarmStart()

    def _nan_result(self, status: SolveStatus, message: str, elapsed_ms: float = 0.0) -> RefineResult:
        n = self.horizon
        nan1, nan0 = np.full(n + 1, np.nan), np.full(n, np.nan)
        return RefineResult(
            status=status,
            t=np.asarray(np.arange(n + 1) * self.dt, dtype=np.float64),
            x=nan1,
            y=nan1.copy(),
            heading=nan1.copy(),
            v=nan1.copy(),
            a=nan1.copy(),
            steer=nan1.copy(),
            jerk=nan0,
            steer_rate=nan0.copy(),
            solve_time_ms=elapsed_ms,
            message=message,
        )

    def solve(
        self,
        initial_state: npt.ArrayLike,
        ref_x: npt.ArrayLike,
        ref_y: npt.ArrayLike,
        ref_heading: npt.ArrayLike,
        ref_v: npt.ArrayLike,
    ) -> RefineResult:
        """Refine towards a reference sampled at the N+1 knots (t = k dt).

        Args:
            initial_state: (6,) (x [m], y [m], psi [rad], v [m/s], a [m/s^2], delta [rad]).
            ref_x, ref_y, ref_heading, ref_v: (N+1,) reference (heading is unwrapped around psi_0 here).
        """
        n = self.horizon
        z0 = np.asarray(initial_state, np.float64).reshape(-1)
        refs = [np.asarray(r, np.float64).reshape(-1) for r in (ref_x, ref_y, ref_heading, ref_v)]
        if z0.shape != (_NX,) or any(r.shape != (n + 1,) for r in refs):
            raise ValueError(f"BicycleRefiner.solve: initial_state must be (6,), references ({n + 1},)")
        if not (np.all(np.isfinite(z0)) and all(np.all(np.isfinite(r)) for r in refs)):
            return self._nan_result(SolveStatus.INVALID_INPUT, "non-finite initial state or reference")
        lim = self.limits
        z0 = z0.copy()
        # clip the measured state into the box so the initial equality is consistent with the bounds
        z0[3] = np.clip(z0[3], 0.0, lim.v_max)
        z0[4] = np.clip(z0[4], lim.a_min, lim.a_max)
        z0[5] = np.clip(z0[5], -lim.steer_max, lim.steer_max)
        heading = np.unwrap(np.concatenate([[z0[2]], refs[2]]))[1:]
        p = np.concatenate([z0, refs[0], refs[1], heading, refs[3]])
        if self._warm.w is not None:
            w0 = self._warm.w
        else:
            zg = np.zeros((n + 1, _NX))
            zg[:, 0], zg[:, 1], zg[:, 2], zg[:, 3] = refs[0], refs[1], heading, np.clip(refs[3], 0, lim.v_max)
            zg[0] = z0
            w0 = np.concatenate([zg.reshape(-1), np.zeros(_NU * n)])
        args: dict[str, Any] = {
            "x0": w0,
            "p": p,
            "lbx": self._lbx,
            "ubx": self._ubx,
            "lbg": self._lbg,
            "ubg": self._ubg,
        }
        if self._warm.lam_g is not None:
            args["lam_g0"] = self._warm.lam_g
            args["lam_x0"] = self._warm.lam_x
        t0 = time.perf_counter()
        try:
            sol = self._solver(**args)
        except RuntimeError as exc:  # CasADi evaluation errors
            self.reset_warm_start()
            return self._nan_result(SolveStatus.FAILED, f"casadi error: {exc}", (time.perf_counter() - t0) * 1e3)
        elapsed = (time.perf_counter() - t0) * 1e3
        stats = self._solver.stats()
        ret = str(stats.get("return_status", "unknown"))
        status = _IPOPT_STATUS.get(ret, SolveStatus.OPTIMAL if stats.get("success") else SolveStatus.FAILED)
        wsol = np.asarray(sol["x"]).reshape(-1)
        if not status.has_solution or not np.all(np.isfinite(wsol)):
            self.reset_warm_start()
            return self._nan_result(status if status != SolveStatus.OPTIMAL else SolveStatus.FAILED, ret, elapsed)
        zs = wsol[: self._n_z].reshape(n + 1, _NX)
        us = wsol[self._n_z :].reshape(n, _NU)
        # warm start for the next cycle: shift by one step, repeat the last knot
        zw = np.concatenate([zs[1:], zs[-1:]])
        uw = np.concatenate([us[1:], us[-1:]])
        self._warm = _WarmStart(
            w=np.concatenate([zw.reshape(-1), uw.reshape(-1)]),
            lam_g=np.asarray(sol["lam_g"]).reshape(-1),
            lam_x=np.asarray(sol["lam_x"]).reshape(-1),
        )
        return RefineResult(
            status=status,
            t=np.asarray(np.arange(n + 1) * self.dt, dtype=np.float64),
            x=zs[:, 0].copy(),
            y=zs[:, 1].copy(),
            heading=zs[:, 2].copy(),
            v=zs[:, 3].copy(),
            a=zs[:, 4].copy(),
            steer=zs[:, 5].copy(),
            jerk=us[:, 0].copy(),
            steer_rate=us[:, 1].copy(),
            iterations=int(stats.get("iter_count", 0)),
            solve_time_ms=elapsed,
            message=ret,
        )
