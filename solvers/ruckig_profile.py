"""Executed jerk-limited longitudinal profile along the path with ruckig (Community, offline ``calculate``).

Modes (all start from the current along-path state s0 [m], v0 [m/s], a0 [m/s²]):

* :meth:`RuckigProfiler.cruise` -- velocity interface to a target speed (clamped to [0, v_max] here,
  because ruckig's velocity interface ignores velocity limits);
* :meth:`RuckigProfiler.stop_at` -- position interface to (s_stop, 0, 0) with ``min_velocity = [0]``;
* :meth:`RuckigProfiler.track` -- chained state-to-state position-interface segments through speed-QP knots
  (full target state + ``minimum_duration``; ``intermediate_positions`` is never set: in the pip wheel it
  calls ruckig's cloud API).

Every ruckig call is wrapped in ``try/except ruckig.RuckigError``; the fallback chain is
(tracking only) chained velocity-interface segments -> velocity interface to 0 with emergency limits ->
closed-form constant-deceleration stop, and the level that fired is reported in ``ProfileResult.fallback``
(with ``status = FALLBACK``). Sampling does not call ``Trajectory.at_time`` per sample: the piecewise-
constant-jerk phases of each profile (brake pre-profile + 7 phases) are read once and all samples are
evaluated in closed form with numpy. After the first sample where v crosses to ≤ 0 the vehicle is held:
s constant, v = a = jerk = 0. Profiles reach that rest with a → 0 inside the jerk limit: knot targets are
clamped to stoppable states (a ≥ -sqrt(2 j_max v)), and a chained segment that would dip below 0 m/s is
replaced by a jerk-limited stop. An acceleration step to 0 remains only where the stop is inevitable from the
given initial state (``ProfileResult.t_rest``) and in the closed-form CONSTANT_DECEL fallback.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solvers.status import SolveStatus

_V_STOP_EPS = 1e-9  # [m/s] a sample at or below this speed after moving counts as stopped
_SYNC_RETRY = (1.02, 1.05)  # [-] stretch factors of a segment duration after a failed ruckig synchronisation


def _err_text(err: Exception) -> str:
    """First non-empty line of a RuckigError (the rest is a dump of the input)."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    return lines[0] if lines else type(err).__name__


class FallbackLevel(enum.Enum):
    """Which method produced a :class:`ProfileResult` (NONE = the requested one)."""

    NONE = "none"
    KNOTS_SKIPPED = "knots_skipped"  # position chain past the intermediate knots ruckig cannot reach
    VELOCITY_TRACK = "velocity_track"  # tracking chain re-done with the velocity interface
    EMERGENCY_STOP = "emergency_stop"  # velocity interface to 0 with emergency limits
    CONSTANT_DECEL = "constant_decel"  # closed form, constant emergency deceleration (no jerk limit)


@dataclass(frozen=True)
class LongitudinalLimits:
    """Kinematic limits of the longitudinal profile.

    Attributes:
        v_max: Speed limit [m/s] (> 0).
        a_max: Acceleration limit [m/s²] (> 0).
        a_min: Deceleration limit [m/s²] (< 0).
        j_max: Symmetric jerk limit [m/s³] (> 0).
    """

    v_max: float = 15.0
    a_max: float = 2.0
    a_min: float = -4.0
    j_max: float = 4.0

    def __post_init__(self) -> None:
        vals = (self.v_max, self.a_max, -self.a_min, self.j_max)
        if not all(math.isfinite(x) and x > 0 for x in vals):
            raise ValueError(f"need v_max, a_max, j_max > 0 and a_min < 0 (finite), got {self}")


@dataclass(frozen=True)
class ProfileResult:
    """Sampled executed profile (K samples, default 81 at 0.1 s).

    Attributes:
        status: OPTIMAL (requested mode succeeded), FALLBACK (see ``fallback``) or INVALID_INPUT (NaN arrays).
        fallback: Which fallback produced the profile.
        t: Sample times, (K,) [s].
        s: Station along the path, (K,) [m].
        v: Speed, (K,) [m/s], ≥ 0.
        a: Acceleration, (K,) [m/s²].
        jerk: Instantaneous jerk at the sample (right limit), (K,) [m/s³].
        limits: Limits the profile was planned with (emergency limits for EMERGENCY_STOP/CONSTANT_DECEL).
        duration: Duration of the planned ruckig motion [s] (after it the final state is extrapolated).
        stop_index: First held sample (v crossed to ≤ 0), or -1 when the vehicle never stops.
        message: Details (the RuckigError text of the failed attempts).
        t_rest: End of an inevitable initial stop [s] (v0 ≤ a0²/(2·j_max) with a0 < 0: the vehicle comes to
            rest at t_rest, a steps to 0, then the requested mode starts from rest); 0 when there is none.
    """

    status: SolveStatus
    fallback: FallbackLevel
    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    jerk: np.ndarray
    limits: LongitudinalLimits
    duration: float
    stop_index: int
    message: str = ""
    t_rest: float = 0.0

    def limits_ok(self, tol: float = 1e-6, check_v_max: bool = True) -> bool:
        """True when v ≥ 0 (and ≤ v_max), a ∈ [a_min, a_max] and |jerk| ≤ j_max at every sample (± tol).

        Sample 0 holds the given initial state, so a caller-provided v0/a0 outside the limits fails the check.
        """
        lim = self.limits
        if not np.all(np.isfinite(self.v)):
            return False
        ok = bool(
            np.all(self.v >= -tol)
            and np.all(self.a <= lim.a_max + tol)
            and np.all(self.a >= lim.a_min - tol)
            and np.all(np.abs(self.jerk) <= lim.j_max + tol)
        )
        if check_v_max:
            ok = ok and bool(np.all(self.v <= lim.v_max + tol))
        return ok


@dataclass(frozen=True)
class _Pieces:
    """Piecewise-constant-jerk motion: piece k starts at t0[k] with state (p0, v0, a0) and jerk j[k]."""

    t0: np.ndarray
    p0: np.ndarray
    v0: np.ndarray
    a0: np.ndarray
    j: np.ndarray

    def end_state(self, t_end: float) -> tuple[float, float, float]:
        p, v, a, _ = self.evaluate(np.array([t_end]))
        return float(p[0]), float(v[0]), float(a[0])

    def first_stop_time(self, t_from: float, t_to: float) -> float:
        """Earliest t in [t_from, t_to] with v(t) = 0 (closed form per piece); t_to if none is found."""
        ends = np.append(self.t0[1:], np.inf)
        for k in range(self.t0.size):
            lo, hi = max(self.t0[k], t_from), min(ends[k], t_to)
            if hi < lo:
                continue
            v, a, j = self.v0[k], self.a0[k], self.j[k]
            # v(h) = v + a h + j h²/2 on h = t - t0[k]
            roots = np.roots([0.5 * j, a, v]) if j != 0 else (np.array([-v / a]) if a != 0 else np.array([]))
            h = np.real(roots[np.isreal(roots)]) if len(roots) else np.array([])
            tt = np.sort(self.t0[k] + h)
            tt = tt[(tt >= lo - 1e-12) & (tt <= hi + 1e-12)]
            if tt.size:
                return float(tt[0])
        return t_to

    def min_velocity(self, t_from: float, t_to: float) -> tuple[float, float]:
        """(lowest speed [m/s], its time [s]) on [t_from, t_to], closed form per piece (ends and vertex)."""
        ends = np.append(self.t0[1:], np.inf)
        best, t_best = math.inf, t_from
        for k in range(self.t0.size):
            lo, hi = max(self.t0[k], t_from), min(ends[k], t_to)
            if hi < lo:
                continue
            v, a, j = self.v0[k], self.a0[k], self.j[k]
            hs = [lo - self.t0[k], hi - self.t0[k]]
            if j > 1e-12 and lo - self.t0[k] < -a / j < hi - self.t0[k]:  # vertex of a convex piece
                hs.append(-a / j)  # v'(h) = a + j h = 0
            for h in hs:
                vh = v + a * h + 0.5 * j * h * h
                if vh < best:
                    best, t_best = float(vh), float(self.t0[k] + h)
        return best, t_best

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        k = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, self.t0.size - 1)
        h = t - self.t0[k]
        j, a, v = self.j[k], self.a0[k], self.v0[k]
        p = self.p0[k] + v * h + 0.5 * a * h**2 + j * h**3 / 6.0
        return p, v + a * h + 0.5 * j * h**2, a + j * h, j.copy()


def _pieces_from_trajectory(traj: Any, t_offset: float) -> tuple[list[tuple[float, ...]], float]:
    """Read the phases of a 1-DoF, 1-section ruckig trajectory; returns pieces and the duration [s]."""
    prof = traj.profiles[0][0]
    out: list[tuple[float, ...]] = []
    t = t_offset
    brake = prof.brake
    if brake.duration > 0:
        for k in range(2):
            if brake.t[k] > 0:
                out.append((t, brake.p[k], brake.v[k], brake.a[k], brake.j[k]))
                t += brake.t[k]
    for k in range(7):
        if prof.t[k] > 0:
            out.append((t, prof.p[k], prof.v[k], prof.a[k], prof.j[k]))
            t += prof.t[k]
    duration = float(traj.duration)
    # final state, extrapolated with constant acceleration (jerk 0) like Trajectory.at_time
    out.append((t_offset + duration, prof.p[7], prof.v[7], prof.a[7], 0.0))
    return out, duration


def _to_pieces(rows: list[tuple[float, ...]]) -> _Pieces:
    arr = np.asarray(rows, dtype=float)
    return _Pieces(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4])


@dataclass
class RuckigProfiler:
    """Jerk-limited longitudinal profiler; one ``ruckig.Ruckig(1)`` per instance (offline mode).

    Args:
        limits: Nominal limits.
        emergency_limits: Limits of the EMERGENCY_STOP / CONSTANT_DECEL fallbacks (harder braking).
        dt: Sample spacing [s].
        n_samples: Number of samples K (default 81 -> 0..8 s).
    """

    limits: LongitudinalLimits = field(default_factory=LongitudinalLimits)
    emergency_limits: LongitudinalLimits = field(
        default_factory=lambda: LongitudinalLimits(v_max=40.0, a_max=2.0, a_min=-6.0, j_max=8.0)
    )
    dt: float = 0.1
    n_samples: int = 81
    _otg: Any = field(init=False, repr=False)
    _inp: Any = field(init=False, repr=False)
    _traj: Any = field(init=False, repr=False)

    def __post_init__(self) -> None:
        import ruckig

        if not (self.dt > 0 and self.n_samples >= 2):
            raise ValueError("dt must be > 0 and n_samples >= 2")
        self._otg = ruckig.Ruckig(1)
        self._inp = ruckig.InputParameter(1)
        self._traj = ruckig.Trajectory(1)

    @property
    def t(self) -> np.ndarray:
        """Sample times, (K,) [s]."""
        return self.dt * np.arange(self.n_samples)

    # ------------------------------------------------------------------ single ruckig call
    def _calc(
        self,
        lim: LongitudinalLimits,
        state: tuple[float, float, float],
        target: tuple[float, float, float],
        velocity_interface: bool,
        min_duration: float | None,
        t_offset: float,
    ) -> tuple[list[tuple[float, ...]], float]:
        """One state-to-state ``calculate``; raises ruckig.RuckigError on failure."""
        import ruckig

        inp = self._inp
        inp.control_interface = (
            ruckig.ControlInterface.Velocity if velocity_interface else ruckig.ControlInterface.Position
        )
        inp.current_position = [state[0]]
        inp.current_velocity = [state[1]]
        inp.current_acceleration = [state[2]]
        v_t = min(max(target[1], 0.0), lim.v_max)
        a_t = min(max(target[2], lim.a_min), lim.a_max)
        # a target decelerating faster than sqrt(2 j v) cannot be followed without reaching v = 0 at a < 0
        # (an acceleration step, or reversing): clamp it to the stoppable boundary
        a_t = max(a_t, -math.sqrt(2.0 * lim.j_max * v_t))
        inp.target_position = [target[0]]
        inp.target_velocity = [v_t]
        inp.target_acceleration = [a_t]
        inp.max_velocity = [lim.v_max]
        inp.min_velocity = [0.0]
        inp.max_acceleration = [lim.a_max]
        inp.min_acceleration = [lim.a_min]
        inp.max_jerk = [lim.j_max]
        inp.minimum_duration = min_duration
        self._otg.calculate(inp, self._traj)  # Result.Working on success; errors raise
        return _pieces_from_trajectory(self._traj, t_offset)

    # ------------------------------------------------------------------ sampling
    def _sample(
        self,
        rows: list[tuple[float, ...]],
        duration: float,
        status: SolveStatus,
        fallback: FallbackLevel,
        lim: LongitudinalLimits,
        msg: str,
        t_hold_from: float = 0.0,
    ) -> ProfileResult:
        # 1. closed-form evaluation of all samples; 2. hold after the first crossing to v <= 0
        t = self.t
        pieces = _to_pieces(rows)
        s, v, a, j = pieces.evaluate(t)
        stopped = v <= _V_STOP_EPS
        moving_before = np.concatenate([[False], np.maximum.accumulate(v > _V_STOP_EPS)[:-1]])
        cand = np.flatnonzero(((stopped & moving_before) | (v < -_V_STOP_EPS)) & (t > t_hold_from))
        stop_index = int(cand[0]) if cand.size else -1
        if stop_index >= 0:
            s_hold = s[stop_index]
            if stop_index > 0 and v[stop_index - 1] > 0:
                # hold where v first reaches 0 (the raw profile may already be reversing at the sample)
                t_star = pieces.first_stop_time(t[stop_index - 1], t[stop_index])
                s_hold = float(pieces.evaluate(np.array([t_star]))[0][0])
            s[stop_index:] = s_hold
            v[stop_index:] = 0.0
            a[stop_index:] = 0.0
            j[stop_index:] = 0.0
        v[(v < 0.0) & (v >= -_V_STOP_EPS)] = 0.0  # round-off around a standstill that never moved
        return ProfileResult(status, fallback, t, s, v, a, j, lim, duration, stop_index, msg, max(t_hold_from, 0.0))

    def _invalid(self, msg: str) -> ProfileResult:
        nan = np.full(self.n_samples, np.nan)
        return ProfileResult(
            SolveStatus.INVALID_INPUT,
            FallbackLevel.NONE,
            self.t,
            nan,
            nan.copy(),
            nan.copy(),
            nan.copy(),
            self.limits,
            0.0,
            -1,
            msg,
        )

    @staticmethod
    def _initial(s0: float, v0: float, a0: float) -> tuple[float, float, float]:
        """Sanitise the initial state: a vehicle at rest (v0 ≤ 0) cannot decelerate further."""
        if v0 <= 0.0:
            return s0, 0.0, max(a0, 0.0)
        return s0, v0, a0

    def _pre_stop(
        self, st: tuple[float, float, float], lim: LongitudinalLimits
    ) -> tuple[list[tuple[float, ...]], float, tuple[float, float, float]]:
        """Inevitable stop: with a0 < 0 and v0 ≤ a0²/(2·j_max) the vehicle reaches v = 0 before it can unwind
        the deceleration. Returns the closed-form unwinding rows up to the stop time t*, t*, and the rest state
        (s*, 0, 0) from which the requested mode is planned (the vehicle stands still in between)."""
        s0, v0, a0 = st
        j = lim.j_max
        if not (a0 < 0.0 and v0 <= a0 * a0 / (2.0 * j)):
            return [], 0.0, st
        t_star = float((-a0 - math.sqrt(max(a0 * a0 - 2.0 * j * v0, 0.0))) / j)  # v0 + a0 t + j t²/2 = 0
        s_star = s0 + v0 * t_star + 0.5 * a0 * t_star**2 + j * t_star**3 / 6.0
        return [(0.0, s0, v0, a0, j)] if t_star > 0 else [], t_star, (s_star, 0.0, 0.0)

    # ------------------------------------------------------------------ fallbacks
    def _emergency(self, state: tuple[float, float, float], msg: str) -> ProfileResult:
        import ruckig

        lim = self.emergency_limits
        a0 = min(max(state[2], lim.a_min), lim.a_max)
        st = (state[0], state[1], a0)
        pre, t_star, st_go = self._pre_stop(st, lim)  # an inevitable stop under the emergency jerk limit too
        try:
            rows, dur = self._calc(lim, st_go, (0.0, 0.0, 0.0), True, None, t_star)
            return self._sample(
                pre + rows, t_star + dur, SolveStatus.FALLBACK, FallbackLevel.EMERGENCY_STOP, lim, msg, t_star
            )
        except ruckig.RuckigError as err:
            msg = f"{msg}; emergency velocity stop failed: {_err_text(err)}"
        # closed-form constant deceleration stop (ignores the jerk limit: a steps to a_min at t = 0)
        s0, v0 = st[0], max(st[1], 0.0)
        t_stop = v0 / -lim.a_min
        rows = [(0.0, s0, v0, lim.a_min, 0.0), (t_stop, s0 + 0.5 * v0 * t_stop, 0.0, 0.0, 0.0)]
        return self._sample(rows, t_stop, SolveStatus.FALLBACK, FallbackLevel.CONSTANT_DECEL, lim, msg)

    # ------------------------------------------------------------------ public modes
    def cruise(self, v0: float, a0: float, v_target: float, s0: float = 0.0) -> ProfileResult:
        """Velocity interface from (s0, v0, a0) to ``v_target`` (clamped to [0, v_max]) with a = 0."""
        import ruckig

        if not all(math.isfinite(x) for x in (v0, a0, v_target, s0)):
            return self._invalid("non-finite initial state or target")
        st = self._initial(s0, v0, a0)
        pre, t_star, st_go = self._pre_stop(st, self.limits)
        try:
            rows, dur = self._calc(self.limits, st_go, (0.0, v_target, 0.0), True, None, t_star)
        except ruckig.RuckigError as err:
            return self._emergency(st, f"cruise failed: {_err_text(err)}")
        return self._sample(pre + rows, t_star + dur, SolveStatus.OPTIMAL, FallbackLevel.NONE, self.limits, "", t_star)

    def stop_at(self, v0: float, a0: float, s_stop: float, s0: float = 0.0) -> ProfileResult:
        """Position interface to (s_stop, 0, 0) with min_velocity 0; too-close stops fall back to braking."""
        import ruckig

        if not all(math.isfinite(x) for x in (v0, a0, s_stop, s0)):
            return self._invalid("non-finite initial state or stop point")
        st = self._initial(s0, v0, a0)
        pre, t_star, st_go = self._pre_stop(st, self.limits)
        try:
            rows, dur = self._calc(self.limits, st_go, (s_stop, 0.0, 0.0), False, None, t_star)
        except ruckig.RuckigError as err:
            return self._emergency(st, f"stop_at({s_stop:.2f}) failed: {_err_text(err)}")
        return self._sample(pre + rows, t_star + dur, SolveStatus.OPTIMAL, FallbackLevel.NONE, self.limits, "", t_star)

    def track(
        self,
        v0: float,
        a0: float,
        knot_t: np.ndarray,
        knot_s: np.ndarray,
        knot_v: np.ndarray,
        knot_a: np.ndarray,
        s0: float = 0.0,
    ) -> ProfileResult:
        """Chain state-to-state segments through QP knots (e.g. the speed-QP state at 2, 4, 8 s).

        Args:
            knot_t: Knot times, (M,) increasing, > 0 [s].
            knot_s, knot_v, knot_a: Target station [m], speed [m/s] and acceleration [m/s²] at the knots, (M,).
                Targets are clamped to the limits; each segment gets ``minimum_duration`` = time to its knot.

        Recipe: 1. position-interface chain; 2. on an unreachable knot (ruckig's "step 1") the same chain
        past it to the next knot (KNOTS_SKIPPED: stations stay tied to the later knots); 3. on RuckigError the
        chain with the velocity interface (VELOCITY_TRACK: speeds only, the stations drift); 4. on RuckigError
        the emergency stop chain (EMERGENCY_STOP, CONSTANT_DECEL). After the last knot a velocity-interface
        segment settles at the last knot's speed with a = 0.
        """
        import ruckig

        arrs = [np.asarray(x, float) for x in (knot_t, knot_s, knot_v, knot_a)]
        if any(x.ndim != 1 or x.shape != arrs[0].shape for x in arrs) or arrs[0].size == 0:
            raise ValueError("knot arrays must be 1-D with equal, non-zero length")
        if not (all(np.all(np.isfinite(x)) for x in arrs) and all(math.isfinite(x) for x in (v0, a0, s0))):
            return self._invalid("non-finite knots or initial state")
        st0 = self._initial(s0, v0, a0)
        msgs: list[str] = []
        attempts = (
            (False, False, FallbackLevel.NONE),
            (False, True, FallbackLevel.KNOTS_SKIPPED),
            (True, False, FallbackLevel.VELOCITY_TRACK),
        )
        for velocity_interface, skip, level in attempts:
            pre, t_star, st_go = self._pre_stop(st0, self.limits)
            try:
                rows, t_end, skipped, t_stopped = self._chain(st_go, arrs, velocity_interface, t_star, skip)
                rows = pre + rows
            except ruckig.RuckigError as err:
                name = "velocity chain" if velocity_interface else "position chain" + (" (skipping)" if skip else "")
                msgs.append(f"{name} failed: {_err_text(err)}")
                continue
            if skipped:
                msgs.append(f"skipped unreachable knots at t = {', '.join(f'{t:.1f}' for t in skipped)} s")
            if t_stopped is not None:
                msgs.append(f"a knot needed v < 0: stopped (jerk-limited) at t = {t_stopped:.2f} s")
            status = SolveStatus.OPTIMAL if level is FallbackLevel.NONE else SolveStatus.FALLBACK
            return self._sample(rows, t_end, status, level, self.limits, "; ".join(msgs), t_star)
        return self._emergency(st0, "; ".join(msgs))

    def _segment(
        self,
        state: tuple[float, float, float],
        target: tuple[float, float, float],
        velocity_interface: bool,
        min_duration: float,
        t_offset: float,
    ) -> tuple[list[tuple[float, ...]], float]:
        """One chain segment; ruckig's duration synchronisation ("step 2") can fail numerically for a feasible
        target, so the segment is retried with the duration stretched by ``_SYNC_RETRY`` and then time-optimal
        (the chain then reaches the knot early and the next segment gets the extra time). Raises RuckigError
        when the target itself is unreachable (step 1)."""
        import ruckig

        err: ruckig.RuckigError | None = None
        for duration in (min_duration, *(min_duration * f for f in _SYNC_RETRY), None):
            try:
                return self._calc(self.limits, state, target, velocity_interface, duration, t_offset)
            except ruckig.RuckigError as e:
                if "step 1" in str(e):
                    raise
                err = e
        assert err is not None
        raise err

    def _chain(
        self,
        st0: tuple[float, float, float],
        knots: list[np.ndarray],
        velocity_interface: bool,
        t0: float,
        skip_unreachable: bool = False,
    ) -> tuple[list[tuple[float, ...]], float, list[float], float | None]:
        """(rows, end time, times of the knots skipped as unreachable, time of a forced stop or None); raises
        RuckigError. A segment that would dip below v = 0 (a synchronised velocity-interface segment to a slow
        knot; ruckig's velocity interface ignores ``min_velocity``) is replaced by a jerk-limited stop to
        (v, a) = (0, 0) and the chain ends there: the vehicle is then held, as after any stop."""
        import ruckig

        kt, ks, kv, ka = knots
        horizon = self.dt * (self.n_samples - 1)
        rows: list[tuple[float, ...]] = []
        skipped: list[float] = []
        t_now, state = t0, st0
        for k in range(kt.size):
            if kt[k] <= t_now + 1e-6 or t_now >= horizon:
                continue  # running late: skip knots already passed
            target = (ks[k], kv[k], ka[k])
            try:
                seg, dur = self._segment(state, target, velocity_interface, float(kt[k] - t_now), t_now)
            except ruckig.RuckigError as err:
                if not (skip_unreachable and k < kt.size - 1 and "step 1" in str(err)):
                    raise
                skipped.append(float(kt[k]))  # the next knot gets this one's time as well
                continue
            stop = self._stop_instead_of_dip(state, seg, dur, t_now)
            if stop is not None:
                return [*rows, *stop[0]], stop[1], skipped, stop[1]
            rows.extend(seg[:-1])
            state = _to_pieces(seg).end_state(t_now + dur)
            t_now += dur
        seg, dur = self._calc(self.limits, state, (0.0, float(kv[-1]), 0.0), True, None, t_now)
        stop = self._stop_instead_of_dip(state, seg, dur, t_now)
        if stop is not None:
            return [*rows, *stop[0]], stop[1], skipped, stop[1]
        rows.extend(seg)
        return rows, t_now + dur, skipped, None

    def _stop_instead_of_dip(
        self, state: tuple[float, float, float], seg: list[tuple[float, ...]], dur: float, t_now: float
    ) -> tuple[list[tuple[float, ...]], float] | None:
        """None when ``seg`` keeps v ≥ 0; else (rows of a jerk-limited stop from ``state``, its end time [s]):
        velocity interface to (0, 0), synchronised to the time the segment first reached v = 0 when that
        profile stays ≥ 0, else time-optimal. ``state`` is stoppable (targets are clamped to a ≥ -sqrt(2 j v))."""
        import ruckig

        pieces = _to_pieces(seg)
        v_min, _ = pieces.min_velocity(t_now, t_now + dur)
        if v_min >= -_V_STOP_EPS:
            return None
        t_cross = pieces.first_stop_time(t_now, t_now + dur)
        stop = (0.0, 0.0, 0.0)
        for min_duration in (t_cross - t_now, None):
            if min_duration is not None and min_duration <= 1e-6:
                continue
            try:
                rows, d = self._calc(self.limits, state, stop, True, min_duration, t_now)
            except ruckig.RuckigError:
                continue
            if _to_pieces(rows).min_velocity(t_now, t_now + d)[0] >= -_V_STOP_EPS:
                return rows, t_now + d
        return None  # no clean stop either: the sampler's hold at the crossing remains the last resort
