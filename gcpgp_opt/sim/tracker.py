"""nuPlan's LQR trajectory tracker (``controller/tracker/lqr.py``), batched over B references.

Per call (``nuplan_benchmark.md`` §3.3), for every batch element:

1. **Reference fit** (:meth:`LQRTracker.fit_reference`): resample the reference rear-axle poses every
   ``discretization_time_s`` from its start to its end (the devkit's ``np.arange`` in integer microseconds plus
   the end sample when it lies on the grid: an 8 s reference at 0.1 s gives 81 poses, 80 displacements) and fit

   * initial speed v0 + acceleration sequence a_0..a_{M-2} to the M xy displacements by regularised least
     squares, ``Δx_k ≈ cos θ_k Δt v_k``, ``Δy_k ≈ sin θ_k Δt v_k``, ``v_k = v0 + Σ_{j<k} a_j Δt``, penalty
     ``jerk_penalty · ||D a||²`` on acceleration differences. Because cos² + sin² = 1 the normal matrix does not
     depend on the headings: it is the same for every batch element and cached per M, only the right-hand
     side (the displacements projected on the headings) differs;
   * initial curvature κ0 + curvature-rate sequence to the M heading increments, ``Δθ_k ≈ v_k κ_k Δt``,
     penalties ``curvature_rate_penalty`` on the rates and 1e-10 on κ0 (batched dense solves).

2. **Control** (:meth:`LQRTracker.track_with_profiles`) at time ``now_s``:

   * reference speed = fitted speed at ``now + N Δt``; curvature profile = fitted curvature at
     ``now + {0..N-1} Δt`` (``np.interp`` semantics: clamped at the ends);
   * initial errors w.r.t. the reference pose at ``now``: lateral error ``-Δx sin θr + Δy cos θr``, heading error
     ``wrap(θ - θr)``, steering angle;
   * stopping controller when both reference and current speed are <= ``stopping_velocity``:
     ``a = -k_stop (v - v_ref)``, steering rate 0;
   * otherwise longitudinal one-step LQR ``a = -(B q B + r)^-1 B q (v0 - v_ref)`` with ``B = N Δt``, and lateral
     LTV rollout of ``e_lat' = v e_head``, ``e_head' = v (δ / L - κ)``, ``δ' = u`` over N Euler steps with the
     speed profile ``v0 + k a Δt``, composed into ``x_N = A x0 + B u + g``, then the one-step LQR for the
     constant steering rate u (heading and steering differences wrapped).

No actuator limits are applied (the devkit's LQR path has none).

Audited against nuplan-devkit ``tracker/lqr.py`` + ``tracker_utils.py`` (and tuplan_garage's batched copy): the
commands agree with a literal transcription of the devkit to ~1e-12 per step and along whole closed-loop
log replays. Known devkit behaviour kept on purpose: the lateral controller lags curvature changes (r_lateral
= 1 against the one-step horizon, the LTV model ignores the motion model's steering lag, which passes only
dt / (dt + tau) = 2/3 of each commanded steering change, and uses delta / L for tan(delta) / L), so a
replanned log replay of a 90 deg junction turn deviates 0.3-1.5 m laterally (R 8-20 m, 4-8 m/s); see
``tests/test_sim_tracker.py::test_junction_turn_log_replay_lateral_error_is_devkit_like``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
import numpy.typing as npt

from gcpgp_opt.sim.bicycle import BicycleState
from gcpgp_opt.types import FloatArray, VehicleParameters, wrap_angle

INITIAL_CURVATURE_PENALTY = 1e-10
"""Tiny regulariser on the initial curvature (keeps the normal matrix definite at zero speed)."""


@dataclass(frozen=True)
class LQRTrackerParameters:
    """LQR tracker gains (nuPlan's ``lqr_tracker.yaml`` defaults).

    Attributes:
        q_longitudinal: weight on the speed error at the end of the horizon [1/(m/s)^2].
        r_longitudinal: weight on the acceleration command [1/(m/s^2)^2].
        q_lateral: weights on (lateral error [1/m^2], heading error [1/rad^2], steering angle [1/rad^2]).
        r_lateral: weight on the steering-rate command [1/(rad/s)^2].
        discretization_time_s: [s] reference resampling and rollout step.
        tracking_horizon: number of rollout steps N (N * discretization = 1 s look-ahead).
        jerk_penalty: regularisation of acceleration differences in the speed fit.
        curvature_rate_penalty: regularisation of curvature rates in the curvature fit.
        stopping_proportional_gain: [1/s] gain of the stopping P-controller.
        stopping_velocity: [m/s] below this (reference and current) the stopping controller is used.
    """

    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = 1.0
    discretization_time_s: float = 0.1
    tracking_horizon: int = 10
    jerk_penalty: float = 1e-4
    curvature_rate_penalty: float = 1e-2
    stopping_proportional_gain: float = 0.5
    stopping_velocity: float = 0.2

    def __post_init__(self) -> None:
        if len(self.q_lateral) != 3 or min(self.q_lateral) < 0:
            raise ValueError("q_lateral must be three non-negative weights")
        if not (self.q_longitudinal >= 0 and self.r_longitudinal > 0 and self.r_lateral > 0):
            raise ValueError("LQR weights: q >= 0 and r > 0 required")
        if not self.discretization_time_s > 0:
            raise ValueError("discretization_time_s must be positive")
        # the devkit's constructor asserts: with N = 1 the Euler rollout gives the steering rate no effect on
        # the lateral or heading error; the fits need strictly positive penalties
        if self.tracking_horizon < 2:
            raise ValueError("tracking_horizon must be >= 2 (with 1 step the steering rate has no effect)")
        if not (self.jerk_penalty > 0 and self.curvature_rate_penalty > 0):
            raise ValueError("fit penalties must be > 0")
        if not (self.stopping_proportional_gain > 0 and self.stopping_velocity > 0):
            raise ValueError("stopping gain and velocity must be > 0")


@dataclass(frozen=True)
class ReferenceProfiles:
    """Fitted references of B trajectories on a common time grid.

    Attributes:
        ref_time_s: (K,) [s] time stamps of the original reference samples (absolute, same clock as ``now_s``).
        ref_x, ref_y: (B, K) [m] original reference rear-axle positions.
        ref_heading: (B, K) [rad] original reference headings, unwrapped along K (for interpolation).
        grid_time_s: (M,) [s] times of the fitted profile samples (the resampled poses minus the last).
        velocity: (B, M) [m/s] fitted speed.
        curvature: (B, M) [1/m] fitted curvature.
    """

    ref_time_s: FloatArray
    ref_x: FloatArray
    ref_y: FloatArray
    ref_heading: FloatArray
    grid_time_s: FloatArray
    velocity: FloatArray
    curvature: FloatArray

    def __post_init__(self) -> None:
        b, k = self.ref_x.shape
        for name in ("ref_y", "ref_heading"):
            if getattr(self, name).shape != (b, k):
                raise ValueError(f"ReferenceProfiles.{name}: expected {(b, k)}")
        m = self.grid_time_s.shape[0]
        for name in ("velocity", "curvature"):
            if getattr(self, name).shape != (b, m):
                raise ValueError(f"ReferenceProfiles.{name}: expected {(b, m)}")

    @property
    def batch_size(self) -> int:
        return int(self.ref_x.shape[0])

    @cached_property
    def vel_curv(self) -> FloatArray:
        """(2 B, M) stacked velocity and curvature profiles."""
        return np.concatenate([self.velocity, self.curvature], axis=0)

    @cached_property
    def ref_pose(self) -> FloatArray:
        """(3 B, K) stacked x, y, unwrapped heading (one interpolation for all three)."""
        return np.concatenate([self.ref_x, self.ref_y, self.ref_heading], axis=0)


@dataclass(frozen=True)
class TrackingReference:
    """The fitted references of B trajectories at S control times (:meth:`LQRTracker.reference_at`).

    Attributes:
        pose: (3, B, S) reference rear-axle x [m], y [m] and unwrapped heading [rad] at each time.
        speed: (B, S) [m/s] fitted speed ``tracking_horizon`` steps ahead of each time.
        curvature: (B, S, N) [1/m] fitted curvature at each time + {0..N-1} steps (N = ``tracking_horizon``).
        sin_heading, cos_heading: (B, S) sine and cosine of the reference heading (the lateral error's axes).
    """

    pose: FloatArray
    speed: FloatArray
    curvature: FloatArray
    sin_heading: FloatArray
    cos_heading: FloatArray

    def __post_init__(self) -> None:
        _, b, s = self.pose.shape
        if self.pose.shape[0] != 3 or self.speed.shape != (b, s) or self.curvature.shape[:2] != (b, s):
            raise ValueError("TrackingReference: pose (3, B, S), speed (B, S) and curvature (B, S, N) expected")

    def step(self, i: int) -> tuple[FloatArray, ...]:
        """(x, y, heading, speed, curvature (B, N), sin heading, cos heading), each (B,) unless said, at control
        time i."""
        pose = self.pose[:, :, i]
        return (
            pose[0],
            pose[1],
            pose[2],
            self.speed[:, i],
            self.curvature[:, i, :],
            self.sin_heading[:, i],
            self.cos_heading[:, i],
        )


class TrackerInputError(ValueError):
    """The reference handed to the tracker is malformed (shapes, too short, non-finite)."""


def _interp_rows(tq: FloatArray, grid: FloatArray, values: FloatArray) -> FloatArray:
    """``np.interp`` of every row of (B, M) ``values`` on a common increasing grid at (Q,) times -> (B, Q)."""
    if grid.shape[0] == 1:
        return np.repeat(values[:, :1], tq.shape[0], axis=1)
    tqc = np.clip(tq, grid[0], grid[-1])
    j = np.clip(np.searchsorted(grid, tqc, side="right") - 1, 0, grid.shape[0] - 2)
    w = (tqc - grid[j]) / (grid[j + 1] - grid[j])
    return values[:, j] * (1.0 - w) + values[:, j + 1] * w


@lru_cache(maxsize=64)
def _velocity_fit_operator(m: int, dt: float, jerk_penalty: float) -> FloatArray:
    """(M, M) operator G with [v0, a_0..a_{M-2}] = G @ d, d = displacements projected on the headings."""
    c = np.zeros((m, m))
    c[:, 0] = dt
    if m > 1:
        c[:, 1:] = dt * dt * np.tri(m, m - 1, k=-1)
    if m > 2:
        # (M-2, M-1) first-difference matrix on the accelerations; v0 (column 0) not penalised
        diff = np.zeros((m - 2, m - 1))
        idx = np.arange(m - 2)
        diff[idx, idx] = -1.0
        diff[idx, idx + 1] = 1.0
        r = np.concatenate([np.zeros((m - 2, 1)), diff], axis=1)
        normal = c.T @ c + jerk_penalty * r.T @ r
    else:
        normal = c.T @ c
    op = np.linalg.pinv(normal) @ c.T
    op.setflags(write=False)
    return op


@lru_cache(maxsize=64)
def _max_index(m: int) -> npt.NDArray[np.intp]:
    """(M, M) index max(i, j)."""
    idx = np.arange(m)
    out = np.maximum.outer(idx, idx)
    out.setflags(write=False)
    return out


def _row_sum(a: FloatArray) -> FloatArray:
    """``np.sum(a, axis=1)`` of a (B, N) array (the same ufunc reduction, without the wrapper's overhead)."""
    return np.asarray(np.add.reduce(a, axis=1))


def _row_cumsum(a: FloatArray) -> FloatArray:
    """``np.cumsum(a, axis=1)`` of a (B, N) array (the same accumulation, without the wrapper's overhead)."""
    return np.asarray(np.add.accumulate(a, axis=1))


@lru_cache(maxsize=16)
def _horizon_steps(n: int, dt: float) -> tuple[npt.NDArray[np.intp], FloatArray]:
    """(1, N) step indices 0..N-1 and (1, N) [s] their times ``k dt`` (read-only, cached)."""
    steps = np.arange(n)[None, :]
    times = np.asarray(np.arange(n) * dt, np.float64)[None, :]
    steps.setflags(write=False)
    times.setflags(write=False)
    return steps, times


class LQRTracker:
    """Batched LQR tracker (see the module docstring).

    Args:
        params: gains and horizon.
        vehicle: geometry (wheel base of the lateral model).
    """

    def __init__(self, params: LQRTrackerParameters | None = None, vehicle: VehicleParameters | None = None) -> None:
        self.params = params if params is not None else LQRTrackerParameters()
        self.vehicle = vehicle if vehicle is not None else VehicleParameters()

    # ------------------------------------------------------------------ reference fit
    def fit_reference(
        self,
        ref_time_s: npt.ArrayLike,
        ref_x: npt.ArrayLike,
        ref_y: npt.ArrayLike,
        ref_heading: npt.ArrayLike,
    ) -> ReferenceProfiles:
        """Fit speed and curvature profiles to B references sharing the time stamps ``ref_time_s`` (K,) [s].

        ``ref_x``, ``ref_y``, ``ref_heading``: (B, K) or (K,) [m, m, rad] rear-axle poses.

        Raises:
            TrackerInputError: bad shapes, non-increasing times, non-finite values, or a reference shorter than
                one discretization step.
        """
        p = self.params
        dt = p.discretization_time_s
        t = np.asarray(ref_time_s, np.float64)
        xs, ys, hs = (np.atleast_2d(np.asarray(a, np.float64)) for a in (ref_x, ref_y, ref_heading))
        if t.ndim != 1 or t.shape[0] < 2:
            raise TrackerInputError(f"ref_time_s must be (K >= 2,), got shape {t.shape}")
        k = t.shape[0]
        if not (xs.shape == ys.shape == hs.shape) or xs.ndim != 2 or xs.shape[1] != k:
            raise TrackerInputError(
                f"reference poses must be (B, {k}); got x {xs.shape}, y {ys.shape}, heading {hs.shape}"
            )
        if not np.isfinite(t.sum() + xs.sum() + ys.sum() + hs.sum()):
            raise TrackerInputError("reference has non-finite values")
        if (t[1:] <= t[:-1]).any():
            raise TrackerInputError("reference time stamps must be strictly increasing")
        # grid as the devkit: arange(start, end, dt) in integer microseconds, plus the end itself when it lies
        # on the grid (start + j dt <= end for j = 0 .. floor(span / dt))
        span_us = int(round((t[-1] - t[0]) * 1e6))
        step_us = int(dt * 1e6)  # the devkit truncates: TimePoint(int(discretization_time * 1e6))
        n_poses = span_us // step_us + 1
        if n_poses < 2:
            raise TrackerInputError(
                f"reference spans {t[-1] - t[0]:.3f} s, needs at least one step of {dt} s to fit a profile"
            )
        grid = t[0] + np.arange(n_poses) * (step_us * 1e-6)
        dh = hs[:, 1:] - hs[:, :-1]
        dh -= 2.0 * np.pi * np.round(dh / (2.0 * np.pi))  # unwrap along K
        h_unwrapped = np.concatenate([hs[:, :1], hs[:, :1] + np.cumsum(dh, axis=1)], axis=1)
        b = xs.shape[0]
        if k >= n_poses and np.abs(t[:n_poses] - grid).max() <= 1e-9:
            px, py, ph = xs[:, :n_poses], ys[:, :n_poses], h_unwrapped[:, :n_poses]  # already on the grid
        else:
            stacked = _interp_rows(grid, t, np.concatenate([xs, ys, h_unwrapped], axis=0))
            px, py, ph = stacked[:b], stacked[b : 2 * b], stacked[2 * b :]
        m = n_poses - 1
        dx = px[:, 1:] - px[:, :-1]
        dy = py[:, 1:] - py[:, :-1]
        heading_prof = ph[:, :-1]
        # --- speed fit (heading-independent normal matrix, cached)
        d = np.cos(heading_prof) * dx + np.sin(heading_prof) * dy  # (B, M)
        sol = d @ _velocity_fit_operator(m, dt, p.jerk_penalty).T  # (B, M): v0, a_0..a_{M-2}
        velocity = sol[:, :1] + np.concatenate(
            [np.zeros((sol.shape[0], 1)), np.cumsum(sol[:, 1:] * dt, axis=1)], axis=1
        )
        # --- curvature fit (batched dense solve). The design matrix is A = diag(v dt^2) L S with L the lower
        # triangle of ones and S = diag(1/dt, 1, ..., 1), so A'A = S (L' W L) S with (L' W L)_ij = sum_{k >=
        # max(i, j)} W_k, W = (v dt^2)^2, and A'y = S L' (v dt^2 y): built by reverse cumulative sums.
        dtheta = wrap_angle(ph[:, 1:] - ph[:, :-1])  # (B, M)
        wv = velocity * dt * dt  # (B, M)
        rev_w = np.cumsum((wv * wv)[:, ::-1], axis=1)[:, ::-1]
        normal = rev_w[:, _max_index(m)]  # (B, M, M)
        scale = np.ones(m)
        scale[0] = 1.0 / dt
        normal *= scale[:, None] * scale[None, :]
        diag = np.full(m, p.curvature_rate_penalty)
        diag[0] = INITIAL_CURVATURE_PENALTY
        normal[:, np.arange(m), np.arange(m)] += diag
        rhs = np.cumsum((wv * dtheta)[:, ::-1], axis=1)[:, ::-1] * scale
        try:
            csol = np.linalg.solve(normal, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            csol = np.einsum("bij,bj->bi", np.linalg.pinv(normal), rhs)
        curvature = csol[:, :1] + np.concatenate(
            [np.zeros((csol.shape[0], 1)), np.cumsum(csol[:, 1:] * dt, axis=1)], axis=1
        )
        return ReferenceProfiles(
            ref_time_s=t,
            ref_x=xs,
            ref_y=ys,
            ref_heading=h_unwrapped,
            grid_time_s=grid[:-1],
            velocity=velocity,
            curvature=curvature,
        )

    # ------------------------------------------------------------------ control
    def track_with_profiles(
        self, state: BicycleState, profiles: ReferenceProfiles, now_s: float
    ) -> tuple[FloatArray, FloatArray]:
        """Commands (acceleration [m/s^2] (B,), steering rate [rad/s] (B,)) at time ``now_s`` [s].

        ``state`` has B equal to ``profiles.batch_size`` (or 1, then broadcast).
        """
        ref = self.reference_at(profiles, np.array([float(now_s)]))
        st = state.broadcast_to(profiles.batch_size)
        return self.commands(st.x, st.y, st.heading, st.velocity, st.steering_angle, ref.step(0))

    def reference_at(self, profiles: ReferenceProfiles, now_s: FloatArray) -> TrackingReference:
        """What the controller reads of the fitted references at the S control times ``now_s`` (S,) [s].

        Every time is interpolated on its own (elementwise the same numbers as one call per time), so a
        roll-out can interpolate all its steps at once.
        """
        p = self.params
        n = p.tracking_horizon
        b = profiles.batch_size
        s = now_s.shape[0]
        # reference pose at now
        ref_now = _interp_rows(now_s, profiles.ref_time_s, profiles.ref_pose)  # (3B, S)
        # one interpolation of the stacked (2B, M) profiles at now + {0..N} dt: speed at N, curvature at 0..N-1
        tq = now_s[:, None] + np.arange(n + 1, dtype=np.float64)[None, :] * p.discretization_time_s
        prof = _interp_rows(tq.reshape(-1), profiles.grid_time_s, profiles.vel_curv).reshape(2 * b, s, n + 1)
        pose = ref_now.reshape(3, b, s)
        return TrackingReference(
            pose=pose,
            speed=prof[:b, :, n],
            curvature=prof[b:, :, :n],
            sin_heading=np.sin(pose[2]),
            cos_heading=np.cos(pose[2]),
        )

    def commands(
        self,
        x: FloatArray,
        y: FloatArray,
        heading: FloatArray,
        v0: FloatArray,
        steer: FloatArray,
        ref: tuple[FloatArray, ...],
    ) -> tuple[FloatArray, FloatArray]:
        """Commands (acceleration [m/s^2] (B,), steering rate [rad/s] (B,)) of B rear-axle states (x, y [m],
        heading [rad], speed [m/s], steering angle [rad], each (B,)) against one control time's reference
        (:meth:`TrackingReference.step`)."""
        p = self.params
        dt = p.discretization_time_s
        n = p.tracking_horizon
        rx, ry, rh, v_ref, kappa, sin_h, cos_h = ref
        ex = x - rx
        ey = y - ry
        lat_err = -ex * sin_h + ey * cos_h
        head_err = wrap_angle(heading - rh)
        # longitudinal one-step LQR: v_N = v0 + (N dt) a
        b_lon = n * dt
        dv = v0 - v_ref
        accel = -(b_lon * p.q_longitudinal / (b_lon * p.q_longitudinal * b_lon + p.r_longitudinal)) * dv
        # lateral LTV rollout over N Euler steps, x_N = A x0 + B u + g, in closed form (cumulative sums):
        # z = A x0 + g (response with u = 0) and B (response to u = 1 from x0 = 0, g = 0).
        wheel_base = self.vehicle.wheel_base
        steps, step_times = _horizon_steps(n, dt)
        v_prof = v0[:, None] + accel[:, None] * dt * steps  # (B, N) speed at each step
        v_dt = v_prof * dt  # (B, N) [m] distance per step
        inc_head = v_dt * (steer[:, None] / wheel_base - kappa)  # heading-error increments
        head_before = head_err[:, None] + _row_cumsum(inc_head) - inc_head  # heading error entering step k
        z_lat = lat_err + _row_sum(v_dt * head_before)
        z_head = head_err + _row_sum(inc_head)
        inc_bhead = v_dt / wheel_base * step_times
        bhead_before = _row_cumsum(inc_bhead) - inc_bhead
        b_lat = _row_sum(v_dt * bhead_before)
        b_head = _row_sum(inc_bhead)
        # b_steer = N dt for every element: its terms q3 b_steer z_steer and q3 b_steer^2 as scalars
        b_steer = n * dt
        z_head = wrap_angle(z_head)
        z_steer = wrap_angle(steer)
        q1, q2, q3 = p.q_lateral
        num = q1 * b_lat * z_lat + q2 * b_head * z_head + (q3 * b_steer) * z_steer
        den = q1 * b_lat**2 + q2 * b_head**2 + q3 * (b_steer * b_steer) + p.r_lateral  # (numpy's x**2 is x * x)
        steer_rate = -num / den
        # stopping controller
        stop = (v_ref <= p.stopping_velocity) & (v0 <= p.stopping_velocity)
        accel = np.where(stop, -p.stopping_proportional_gain * dv, accel)
        steer_rate = np.where(stop, 0.0, steer_rate)
        return accel, steer_rate

    def track(
        self,
        state: BicycleState,
        ref_time_s: npt.ArrayLike,
        ref_x: npt.ArrayLike,
        ref_y: npt.ArrayLike,
        ref_heading: npt.ArrayLike,
        now_s: float,
    ) -> tuple[FloatArray, FloatArray]:
        """Fit the references and return (acceleration cmd (B,) [m/s^2], steering-rate cmd (B,) [rad/s]).

        Args:
            state: (B,) or (1,) current states.
            ref_time_s: (K,) [s] reference time stamps (same clock as ``now_s``).
            ref_x, ref_y, ref_heading: (B, K) reference rear-axle poses.
            now_s: [s] current time.
        """
        return self.track_with_profiles(state, self.fit_reference(ref_time_s, ref_x, ref_y, ref_heading), now_s)


__all__ = ["LQRTracker", "LQRTrackerParameters", "ReferenceProfiles", "TrackerInputError", "TrackingReference"]
