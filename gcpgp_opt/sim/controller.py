"""nuPlan's ``TwoStageController``: LQR tracker (:mod:`gcpgp_opt.sim.tracker`) + kinematic bicycle
(:mod:`gcpgp_opt.sim.bicycle`).

* :meth:`TwoStageController.step` advances the single simulated ego by one step along the planner's
  trajectory (what the closed-loop simulator does every 0.1 s).
* :meth:`TwoStageController.simulate_batch` rolls B states out along B references for ``num_steps`` steps with
  the same tracker and motion model (what PDM-Closed does to score its proposals). The reference is fitted
  once: the tracker's fit depends only on the reference, so refitting every step (as the devkit does) would
  give the same profiles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gcpgp_opt.sim.bicycle import BicycleState, KinematicBicycle
from gcpgp_opt.sim.tracker import LQRTracker
from gcpgp_opt.types import DT_S, FloatArray, Trajectory

_FIELDS = ("x", "y", "heading", "velocity", "acceleration", "steering_angle", "yaw_rate")


@dataclass(frozen=True)
class BicycleRollout:
    """B simulated state sequences of S + 1 samples (index 0 = the initial state).

    Attributes:
        time_s: (S + 1,) [s] sample times (``ref_time_s[0] + i dt``).
        x, y: (B, S + 1) [m] rear-axle positions.
        heading: (B, S + 1) [rad].
        velocity: (B, S + 1) [m/s].
        acceleration: (B, S + 1) [m/s^2] longitudinal (lateral is 0 by the motion model).
        steering_angle: (B, S + 1) [rad].
        yaw_rate: (B, S + 1) [rad/s].
    """

    time_s: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    steering_angle: FloatArray
    yaw_rate: FloatArray

    def __post_init__(self) -> None:
        s1 = self.time_s.shape[0]
        b = self.x.shape[0] if self.x.ndim == 2 else -1
        for name in _FIELDS:
            if getattr(self, name).shape != (b, s1):
                raise ValueError(f"BicycleRollout.{name}: expected shape {(b, s1)}, got {getattr(self, name).shape}")

    @property
    def batch_size(self) -> int:
        return int(self.x.shape[0])

    @property
    def num_samples(self) -> int:
        return int(self.time_s.shape[0])

    def state_at(self, i: int) -> BicycleState:
        """(B,) states at sample i."""
        return BicycleState(**{f: getattr(self, f)[:, i].copy() for f in _FIELDS})


class TwoStageController:
    """Tracker + motion model.

    Args:
        tracker: LQR tracker (nuPlan defaults when None).
        bicycle: kinematic bicycle (nuPlan defaults when None).
    """

    def __init__(self, tracker: LQRTracker | None = None, bicycle: KinematicBicycle | None = None) -> None:
        self.bicycle = bicycle if bicycle is not None else KinematicBicycle()
        self.tracker = tracker if tracker is not None else LQRTracker(vehicle=self.bicycle.params)

    def step(self, state: BicycleState, trajectory: Trajectory, now_s: float = 0.0, dt: float = DT_S) -> BicycleState:
        """Advance one ego state (B = 1) by ``dt`` [s] along ``trajectory``.

        ``now_s`` [s] is the current time on the trajectory's own time axis (0 for a plan made now).
        """
        if state.batch_size != 1:
            raise ValueError(f"step() drives a single ego state, got a batch of {state.batch_size}")
        accel, steer_rate = self.tracker.track(
            state,
            trajectory.time_s,
            trajectory.x[None],
            trajectory.y[None],
            trajectory.heading[None],
            now_s,
        )
        return self.bicycle.propagate(state, accel, steer_rate, dt)

    def simulate_batch(
        self,
        initial: BicycleState,
        ref_time_s: npt.ArrayLike,
        ref_x: npt.ArrayLike,
        ref_y: npt.ArrayLike,
        ref_heading: npt.ArrayLike,
        num_steps: int,
        dt: float = DT_S,
    ) -> BicycleRollout:
        """Roll B states along B references for ``num_steps`` steps of ``dt`` [s].

        Args:
            initial: (B,) or (1,) initial states (a single state is shared by all references).
            ref_time_s: (K,) [s] reference time stamps; the rollout starts at ``ref_time_s[0]``.
            ref_x, ref_y, ref_heading: (B, K) reference rear-axle poses [m, m, rad].
            num_steps: number of steps S.
            dt: [s] step.

        Returns:
            :class:`BicycleRollout` with (B, S + 1) arrays (sample 0 = the initial state).
        """
        if num_steps < 0:
            raise ValueError(f"num_steps must be >= 0, got {num_steps}")
        if num_steps and not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        profiles = self.tracker.fit_reference(ref_time_s, ref_x, ref_y, ref_heading)
        b = profiles.batch_size
        state = initial.broadcast_to(b)
        out = np.empty((len(_FIELDS), b, num_steps + 1))
        for j, f in enumerate(_FIELDS):
            out[j, :, 0] = getattr(state, f)
        t0 = float(profiles.ref_time_s[0])
        # the reference at every control time in one interpolation (the same numbers as one call per step)
        ref = self.tracker.reference_at(profiles, np.array([t0 + i * dt for i in range(num_steps)], np.float64))
        x, y, heading, velocity, acc, steer = (out[j, :, 0].copy() for j in range(6))
        for i in range(num_steps):
            accel, steer_rate = self.tracker.commands(x, y, heading, velocity, steer, ref.step(i))
            nxt = self.bicycle.step_arrays((x, y, heading, velocity, acc, steer), accel, steer_rate, dt)
            for j, arr in enumerate(nxt):
                out[j, :, i + 1] = arr
            x, y, heading, velocity, acc, steer, _ = nxt
            _check_finite(out[:, :, i + 1])
        return BicycleRollout(
            time_s=t0 + np.arange(num_steps + 1, dtype=np.float64) * dt, **{f: out[j] for j, f in enumerate(_FIELDS)}
        )


def _check_finite(sample: FloatArray) -> None:
    """Raise as :class:`BicycleState` does for a non-finite simulated state ((7, B) fields of one sample)."""
    if not np.isfinite(sample).all():
        name = _FIELDS[int(np.flatnonzero(~np.isfinite(sample).all(axis=1))[0])]
        raise ValueError(f"BicycleState.{name} has non-finite values")


__all__ = ["BicycleRollout", "TwoStageController"]
