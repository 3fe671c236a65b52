"""Kinematic bicycle model about the rear axle (nuPlan's ``KinematicBicycleModel``), batched over B states.

One step of ``dt`` (``nuplan_benchmark.md`` §3.3), for every batch element:

1. First-order lag on the commands ("actuation delay"):
   ``a = a + dt / (dt + tau_a) * (a_cmd - a)``;
   ``delta_ideal = delta + dt * delta_rate_cmd``, ``delta_f = delta + dt / (dt + tau_d) * (delta_ideal - delta)``,
   filtered steering rate ``(delta_f - delta) / dt``.
2. Forward Euler with the *current* speed, heading and steering angle:
   ``x += v cos(theta) dt``, ``y += v sin(theta) dt``, ``theta = wrap(theta + v tan(delta) / L dt)``,
   ``v += a dt`` (lateral velocity forced to 0), ``delta = clip(delta_f, +-max_steering_angle)``.
3. Stored derived values: yaw rate ``v tan(delta) / L`` of the *new* state, acceleration ``(a, 0)`` at the rear
   axle.

Devkit quirk kept on purpose: the stored lateral acceleration is 0 for every simulated state (the devkit writes
``rear_axle_acceleration_2d = (a, 0)``), so the lateral-acceleration comfort bound is effectively never
violated in closed loop (``nuplan_benchmark.md`` §1.10 and checklist item 8). :class:`BicycleState` therefore
has no lateral fields; :meth:`BicycleState.to_ego_states` writes zeros.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gcpgp_opt.types import EgoStates, FloatArray, VehicleParameters, wrap_angle

_FIELDS = ("x", "y", "heading", "velocity", "acceleration", "steering_angle", "yaw_rate")


@dataclass(frozen=True)
class BicycleState:
    """B rear-axle bicycle states (struct of arrays).

    Attributes:
        x, y: (B,) [m] rear-axle position (map frame).
        heading: (B,) [rad] wrapped to [-pi, pi).
        velocity: (B,) [m/s] longitudinal rear-axle speed.
        acceleration: (B,) [m/s^2] longitudinal rear-axle acceleration (after the actuation lag).
        steering_angle: (B,) [rad] front-wheel angle.
        yaw_rate: (B,) [rad/s].
    """

    x: FloatArray
    y: FloatArray
    heading: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    steering_angle: FloatArray
    yaw_rate: FloatArray

    def __post_init__(self) -> None:
        shape = self.x.shape
        if len(shape) != 1:
            raise ValueError(f"BicycleState.x must be 1-D (B,), got shape {shape}")
        for name in _FIELDS:
            arr = getattr(self, name)
            if arr.shape != shape:
                raise ValueError(f"BicycleState.{name}: expected shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"BicycleState.{name} has non-finite values")

    @property
    def batch_size(self) -> int:
        return int(self.x.shape[0])

    def __len__(self) -> int:
        return self.batch_size

    @classmethod
    def from_arrays(cls, **values: npt.ArrayLike) -> BicycleState:
        """Build from array-likes (broadcast against each other, converted to float64 (B,) arrays).

        Missing fields among acceleration / steering_angle / yaw_rate default to 0.
        """
        for name in ("acceleration", "steering_angle", "yaw_rate"):
            values.setdefault(name, 0.0)
        unknown = set(values) - set(_FIELDS)
        if unknown:
            raise ValueError(f"BicycleState: unknown fields {sorted(unknown)}")
        arrs = np.broadcast_arrays(*[np.atleast_1d(np.asarray(values[f], np.float64)) for f in _FIELDS])
        return cls(**{f: np.array(a, np.float64) for f, a in zip(_FIELDS, arrs, strict=True)})

    @classmethod
    def from_ego_states(cls, ego: EgoStates) -> BicycleState:
        """One bicycle state per ego sample (B = len(ego)); lateral velocity/acceleration are dropped."""
        return cls(
            x=np.array(ego.x, np.float64),
            y=np.array(ego.y, np.float64),
            heading=wrap_angle(ego.heading),
            velocity=np.array(ego.velocity, np.float64),
            acceleration=np.array(ego.acceleration, np.float64),
            steering_angle=np.array(ego.steering_angle, np.float64),
            yaw_rate=np.array(ego.yaw_rate, np.float64),
        )

    def to_ego_states(self, time_s: npt.ArrayLike) -> EgoStates:
        """As :class:`EgoStates` (T = B samples) at ``time_s`` [s] (scalar or (B,)); lateral fields are 0."""
        t = np.broadcast_to(np.asarray(time_s, np.float64), self.x.shape).copy()
        zeros = np.zeros(self.batch_size)
        return EgoStates(
            time_s=t,
            x=self.x.copy(),
            y=self.y.copy(),
            heading=self.heading.copy(),
            velocity=self.velocity.copy(),
            lateral_velocity=zeros,
            acceleration=self.acceleration.copy(),
            lateral_acceleration=zeros.copy(),
            steering_angle=self.steering_angle.copy(),
            yaw_rate=self.yaw_rate.copy(),
        )

    def broadcast_to(self, batch_size: int) -> BicycleState:
        """Repeat a B = 1 state to ``batch_size`` (a state already of that size is returned as is)."""
        if self.batch_size == batch_size:
            return self
        if self.batch_size != 1:
            raise ValueError(f"cannot broadcast a batch of {self.batch_size} states to {batch_size}")
        return BicycleState(**{f: np.repeat(getattr(self, f), batch_size) for f in _FIELDS})

    def index(self, i: int | npt.ArrayLike) -> BicycleState:
        """Sub-batch (an int keeps B = 1)."""
        sl = np.atleast_1d(np.asarray(i))
        return BicycleState(**{f: getattr(self, f)[sl] for f in _FIELDS})

    @classmethod
    def concatenate(cls, parts: list[BicycleState]) -> BicycleState:
        return cls(**{f: np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS})


class KinematicBicycle:
    """nuPlan's kinematic bicycle with first-order actuation lags (see the module docstring).

    Args:
        params: vehicle geometry (the wheel base is used).
        accel_time_constant: [s] acceleration lag tau_a (0.2 in nuPlan).
        steering_time_constant: [s] steering-angle lag tau_d (0.05 in nuPlan).
        max_steering_angle: [rad] steering clip (pi / 3 in nuPlan).
    """

    def __init__(
        self,
        params: VehicleParameters | None = None,
        accel_time_constant: float = 0.2,
        steering_time_constant: float = 0.05,
        max_steering_angle: float = np.pi / 3,
    ) -> None:
        if not (accel_time_constant >= 0 and steering_time_constant >= 0):
            raise ValueError("time constants must be >= 0")
        if not (0 < max_steering_angle < np.pi / 2):
            raise ValueError(f"max_steering_angle must be in (0, pi/2), got {max_steering_angle}")
        self.params = params if params is not None else VehicleParameters()
        self.accel_time_constant = float(accel_time_constant)
        self.steering_time_constant = float(steering_time_constant)
        self.max_steering_angle = float(max_steering_angle)

    def propagate(
        self, state: BicycleState, accel_cmd: npt.ArrayLike, steering_rate_cmd: npt.ArrayLike, dt: float
    ) -> BicycleState:
        """One Euler step of ``dt`` [s] under commanded acceleration [m/s^2] and steering rate [rad/s] ((B,) or
        scalars)."""
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        fields = (state.x, state.y, state.heading, state.velocity, state.acceleration, state.steering_angle)
        out = dict(zip(_FIELDS, self.step_arrays(fields, accel_cmd, steering_rate_cmd, dt), strict=True))
        shape = state.x.shape
        for name, arr in out.items():
            if arr.shape != shape:  # commands broadcast against the state
                out[name] = np.broadcast_to(arr, shape).astype(np.float64)
        return BicycleState(**out)

    def step_arrays(
        self,
        state: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
        accel_cmd: npt.ArrayLike,
        steering_rate_cmd: npt.ArrayLike,
        dt: float,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`propagate` on bare arrays, without the state's checks (for roll-outs that check their output).

        Args:
            state: (x [m], y [m], heading [rad], velocity [m/s], acceleration [m/s^2], steering angle [rad]),
                each (B,).
            accel_cmd, steering_rate_cmd: [m/s^2], [rad/s] (B,) or scalars.
            dt: [s] step (> 0, not checked here).

        Returns:
            the next (x, y, heading, velocity, acceleration, steering angle, yaw rate [rad/s]), in
            :class:`BicycleState` field order (arrays broadcast against the commands).
        """
        x0, y0, heading, v, acc0, delta = state
        a_cmd = np.asarray(accel_cmd, np.float64)
        d_rate_cmd = np.asarray(steering_rate_cmd, np.float64)
        wheel_base = self.params.wheel_base
        # 1. actuation lags
        accel = acc0 + dt / (dt + self.accel_time_constant) * (a_cmd - acc0)
        delta_ideal = delta + dt * d_rate_cmd
        delta_filtered = delta + dt / (dt + self.steering_time_constant) * (delta_ideal - delta)
        # 2. Euler integration with the current speed / heading / steering angle
        x = x0 + v * np.cos(heading) * dt
        y = y0 + v * np.sin(heading) * dt
        new_heading = wrap_angle(heading + v * np.tan(delta) / wheel_base * dt)
        new_v = v + accel * dt
        # delta + ((delta_f - delta) / dt) * dt == delta_f, clipped
        new_delta = np.minimum(np.maximum(delta_filtered, -self.max_steering_angle), self.max_steering_angle)
        yaw_rate = new_v * np.tan(new_delta) / wheel_base
        return x, y, new_heading, new_v, accel, new_delta, yaw_rate


__all__ = ["BicycleState", "KinematicBicycle"]
