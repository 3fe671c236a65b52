"""Core state types: agent tracks, ego states, vehicle geometry, traffic lights, planned trajectories.

Conventions (used by every module of the project):

* Struct-of-arrays frozen dataclasses; one array per field; shapes in the class docstring.
* SI units: positions [m], headings [rad] (counter-clockwise from the map x axis, wrapped to [-pi, pi)),
  speeds [m/s], accelerations [m/s^2], times [s] (``float64``) unless a field name says otherwise.
* Boolean masks mean *valid* (True = the sample exists).
* The ego pose is the **rear-axle** pose, as in nuPlan; metrics use the geometric centre
  (``VehicleParameters.rear_axle_to_center`` ahead of the rear axle).
* Scenario time index ``k`` maps to time ``(k - num_history) * dt``; iteration 0 of a scenario is ``k = num_history``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

DT_S = 0.1
"""Simulation and log step [s] (10 Hz)."""


def wrap_angle(angle: npt.ArrayLike) -> FloatArray:
    """Wrap angles [rad] to [-pi, pi)."""
    a = np.asarray(angle, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


class AgentType(enum.IntEnum):
    """Object classes (nuPlan's TrackedObjectType, reduced)."""

    VEHICLE = 0
    PEDESTRIAN = 1
    BICYCLE = 2
    STATIC = 3  # traffic cones, barriers, generic static objects

    @property
    def is_vru(self) -> bool:
        return self in (AgentType.PEDESTRIAN, AgentType.BICYCLE)


class TrafficLightStatus(enum.IntEnum):
    """Signal state of a lane connector (nuPlan's TrafficLightStatusType codes)."""

    GREEN = 0
    YELLOW = 1
    RED = 2
    UNKNOWN = 3


def _check_shape(name: str, arr: np.ndarray, shape: tuple[int, ...]) -> None:
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")


@dataclass(frozen=True)
class VehicleParameters:
    """Rigid-box vehicle geometry about the rear axle.

    Defaults are nuPlan's Chrysler Pacifica (``vehicle_parameters.py``).

    Attributes:
        width: [m] box width.
        front_length: [m] rear axle to front bumper.
        rear_length: [m] rear axle to rear bumper.
        wheel_base: [m] rear axle to front axle.
        height: [m] box height (reporting only).
    """

    width: float = 2.297
    front_length: float = 4.049
    rear_length: float = 1.127
    wheel_base: float = 3.089
    height: float = 1.777

    def __post_init__(self) -> None:
        for name in ("width", "front_length", "rear_length", "wheel_base"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"VehicleParameters.{name} must be positive and finite, got {v}")

    @property
    def length(self) -> float:
        """[m] total box length."""
        return self.front_length + self.rear_length

    @property
    def rear_axle_to_center(self) -> float:
        """[m] distance from the rear axle forward to the geometric centre (1.461 m for the Pacifica)."""
        return (self.front_length - self.rear_length) / 2.0

    @classmethod
    def from_box(cls, length: float, width: float) -> VehicleParameters:
        """Geometry for a recorded box, with the Pacifica's axle ratios (used for CommonRoad egos)."""
        pac = cls()
        return cls(
            width=float(width),
            front_length=float(length) * pac.front_length / pac.length,
            rear_length=float(length) * pac.rear_length / pac.length,
            wheel_base=float(length) * pac.wheel_base / pac.length,
        )


@dataclass(frozen=True)
class AgentTracks:
    """Tracked objects other than the ego, over the whole scenario time axis.

    Shapes: N agents, T time samples. Poses are box centres.

    Attributes:
        track_id: (N,) int64 unique ids.
        agent_type: (N,) int64 values of :class:`AgentType`.
        x, y: (N, T) [m] box centre.
        heading: (N, T) [rad].
        vx, vy: (N, T) [m/s] velocity in the map frame.
        length, width: (N, T) [m] box size.
        valid: (N, T) bool, True where the object is observed.
    """

    track_id: IntArray
    agent_type: IntArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    vx: FloatArray
    vy: FloatArray
    length: FloatArray
    width: FloatArray
    valid: BoolArray

    def __post_init__(self) -> None:
        n = self.track_id.shape[0]
        t = self.valid.shape[1] if self.valid.ndim == 2 else -1
        _check_shape("track_id", self.track_id, (n,))
        _check_shape("agent_type", self.agent_type, (n,))
        for name in ("x", "y", "heading", "vx", "vy", "length", "width", "valid"):
            _check_shape(name, getattr(self, name), (n, t))
        if self.valid.dtype != np.bool_:
            raise ValueError("valid must be a bool array")
        if len(np.unique(self.track_id)) != n:
            raise ValueError("track_id values must be unique")
        for name in ("x", "y", "heading", "vx", "vy", "length", "width"):
            arr = getattr(self, name)
            if not np.all(np.isfinite(arr[self.valid])):
                raise ValueError(f"AgentTracks.{name} has non-finite values at valid samples")

    @property
    def num_agents(self) -> int:
        return int(self.track_id.shape[0])

    @property
    def num_steps(self) -> int:
        return int(self.valid.shape[1])

    @property
    def speed(self) -> FloatArray:
        """(N, T) [m/s] speed magnitude."""
        return np.hypot(self.vx, self.vy)

    @classmethod
    def empty(cls, num_steps: int) -> AgentTracks:
        z = np.zeros((0, num_steps))
        return cls(
            track_id=np.zeros(0, np.int64),
            agent_type=np.zeros(0, np.int64),
            x=z,
            y=z.copy(),
            heading=z.copy(),
            vx=z.copy(),
            vy=z.copy(),
            length=z.copy(),
            width=z.copy(),
            valid=np.zeros((0, num_steps), bool),
        )

    def select(self, index: npt.ArrayLike) -> AgentTracks:
        """Subset of agents (index along N)."""
        idx = np.asarray(index)
        return AgentTracks(
            **{f: getattr(self, f)[idx] for f in self.__dataclass_fields__}  # type: ignore[arg-type]
        )

    def at(self, k: int) -> AgentTracks:
        """Single time sample k, kept 2-D with T = 1."""
        sl = slice(k, k + 1)
        return AgentTracks(
            track_id=self.track_id,
            agent_type=self.agent_type,
            **{f: getattr(self, f)[:, sl] for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")},
        )


@dataclass(frozen=True)
class EgoStates:
    """Ego states (rear axle) over a time axis of T samples.

    Attributes:
        time_s: (T,) [s] time stamps (relative to scenario iteration 0 for logs).
        x, y: (T,) [m] rear-axle position.
        heading: (T,) [rad].
        velocity: (T,) [m/s] longitudinal rear-axle velocity (ego frame x).
        lateral_velocity: (T,) [m/s] ego frame y (0 for the kinematic bicycle).
        acceleration: (T,) [m/s^2] longitudinal rear-axle acceleration.
        lateral_acceleration: (T,) [m/s^2] ego frame y.
        steering_angle: (T,) [rad] front-wheel angle.
        yaw_rate: (T,) [rad/s].
    """

    time_s: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    velocity: FloatArray
    lateral_velocity: FloatArray
    acceleration: FloatArray
    lateral_acceleration: FloatArray
    steering_angle: FloatArray
    yaw_rate: FloatArray

    def __post_init__(self) -> None:
        t = self.time_s.shape[0]
        for name in self.__dataclass_fields__:
            arr = getattr(self, name)
            _check_shape(name, arr, (t,))
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"EgoStates.{name} has non-finite values")

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    @property
    def speed(self) -> FloatArray:
        """(T,) [m/s] rear-axle speed magnitude."""
        return np.hypot(self.velocity, self.lateral_velocity)

    def center_xy(self, params: VehicleParameters) -> FloatArray:
        """(T, 2) [m] geometric-centre positions."""
        d = params.rear_axle_to_center
        return np.stack([self.x + d * np.cos(self.heading), self.y + d * np.sin(self.heading)], axis=-1)

    def slice(self, sl: slice) -> EgoStates:
        return EgoStates(**{f: getattr(self, f)[sl] for f in self.__dataclass_fields__})

    def index(self, k: int) -> EgoStates:
        return self.slice(slice(k, k + 1 if k != -1 else None))

    @classmethod
    def concatenate(cls, parts: list[EgoStates]) -> EgoStates:
        return cls(**{f: np.concatenate([getattr(p, f) for p in parts]) for f in cls.__dataclass_fields__})

    @classmethod
    def from_kinematics(
        cls,
        time_s: npt.ArrayLike,
        x: npt.ArrayLike,
        y: npt.ArrayLike,
        heading: npt.ArrayLike,
        velocity: npt.ArrayLike,
        acceleration: npt.ArrayLike | None = None,
        wheel_base: float = VehicleParameters.wheel_base,
    ) -> EgoStates:
        """Build states from a pose/speed sequence; yaw rate and steering by finite differences."""
        t = np.asarray(time_s, np.float64)
        h = np.asarray(heading, np.float64)
        v = np.asarray(velocity, np.float64)
        n = t.shape[0]
        if n >= 2:
            yaw_rate = np.gradient(np.unwrap(h), t)
            acc = np.gradient(v, t) if acceleration is None else np.asarray(acceleration, np.float64)
        else:
            yaw_rate = np.zeros(n)
            acc = np.zeros(n) if acceleration is None else np.asarray(acceleration, np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            steer = np.where(np.abs(v) > 0.1, np.arctan(wheel_base * yaw_rate / np.maximum(np.abs(v), 0.1)), 0.0)
        zeros = np.zeros(n)
        return cls(
            time_s=t,
            x=np.asarray(x, np.float64),
            y=np.asarray(y, np.float64),
            heading=wrap_angle(h),
            velocity=v,
            lateral_velocity=zeros,
            acceleration=acc,
            lateral_acceleration=v * yaw_rate,
            steering_angle=steer,
            yaw_rate=yaw_rate,
        )


@dataclass(frozen=True)
class TrafficLights:
    """Per-lane-connector signal states over the scenario time axis.

    Attributes:
        lane_ids: (L,) lane-connector ids (strings) that carry a signal.
        status: (L, T) int8 :class:`TrafficLightStatus` codes.
    """

    lane_ids: tuple[str, ...]
    status: npt.NDArray[np.int8]

    def __post_init__(self) -> None:
        if self.status.ndim != 2 or self.status.shape[0] != len(self.lane_ids):
            raise ValueError(f"status must be (L, T) with L = {len(self.lane_ids)}, got {self.status.shape}")
        if self.status.size and (self.status.min() < 0 or self.status.max() > 3):
            raise ValueError("status codes must be in 0..3")

    @classmethod
    def none(cls, num_steps: int) -> TrafficLights:
        return cls(lane_ids=(), status=np.zeros((0, num_steps), np.int8))

    def at(self, k: int) -> dict[str, TrafficLightStatus]:
        """Status of every signalised connector at time index k."""
        return {lid: TrafficLightStatus(int(s)) for lid, s in zip(self.lane_ids, self.status[:, k], strict=True)}

    def red_at(self, k: int) -> frozenset[str]:
        return frozenset(lid for lid, s in zip(self.lane_ids, self.status[:, k], strict=True) if s == 2)


@dataclass(frozen=True)
class Trajectory:
    """A planned ego trajectory (rear axle, map frame). The first sample is at the current time.

    Attributes:
        time_s: (K,) [s] time relative to the planning time (time_s[0] == 0), strictly increasing.
        x, y: (K,) [m] rear-axle position.
        heading: (K,) [rad].
        velocity: (K,) [m/s] longitudinal speed.
        acceleration: (K,) [m/s^2] longitudinal acceleration.
    """

    time_s: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    velocity: FloatArray
    acceleration: FloatArray

    def __post_init__(self) -> None:
        k = self.time_s.shape[0]
        for name in self.__dataclass_fields__:
            _check_shape(name, getattr(self, name), (k,))
        if k < 2:
            raise ValueError("a trajectory needs at least 2 samples")
        if np.any(np.diff(self.time_s) <= 0):
            raise ValueError("trajectory time stamps must be strictly increasing")

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    def is_finite(self) -> bool:
        return bool(all(np.all(np.isfinite(getattr(self, f))) for f in self.__dataclass_fields__))

    def xy(self) -> FloatArray:
        """(K, 2) [m] rear-axle positions."""
        return np.stack([self.x, self.y], axis=-1)

    def interpolate(self, t: npt.ArrayLike) -> Trajectory:
        """Sample at relative times t [s] (linear; headings unwrapped; clamped to the horizon)."""
        tq = np.clip(np.asarray(t, np.float64), self.time_s[0], self.time_s[-1])
        h = np.interp(tq, self.time_s, np.unwrap(self.heading))
        return Trajectory(
            time_s=np.asarray(t, np.float64),
            x=np.interp(tq, self.time_s, self.x),
            y=np.interp(tq, self.time_s, self.y),
            heading=wrap_angle(h),
            velocity=np.interp(tq, self.time_s, self.velocity),
            acceleration=np.interp(tq, self.time_s, self.acceleration),
        )

    @classmethod
    def from_xy(
        cls,
        time_s: npt.ArrayLike,
        xy: npt.ArrayLike,
        heading0: float,
        velocity0: float | None = None,
    ) -> Trajectory:
        """Build from waypoints: heading and speed from finite differences (heading held when stopped)."""
        t = np.asarray(time_s, np.float64)
        p = np.asarray(xy, np.float64)
        d = np.diff(p, axis=0)
        seg = np.hypot(d[:, 0], d[:, 1])
        h = np.empty(len(t))
        h[0] = heading0
        for i in range(1, len(t)):
            h[i] = np.arctan2(d[i - 1, 1], d[i - 1, 0]) if seg[i - 1] > 1e-3 else h[i - 1]
        v = np.empty(len(t))
        v[1:] = seg / np.diff(t)
        v[0] = v[1] if velocity0 is None else velocity0
        a = np.gradient(v, t)
        return cls(time_s=t, x=p[:, 0], y=p[:, 1], heading=wrap_angle(h), velocity=v, acceleration=a)


@dataclass(frozen=True)
class MissionGoal:
    """Mission goal pose [m, m, rad] (often beyond the scenario end)."""

    x: float
    y: float
    heading: float = 0.0

    def __post_init__(self) -> None:
        if not all(np.isfinite(v) for v in (self.x, self.y, self.heading)):
            raise ValueError("MissionGoal must be finite")


@dataclass(frozen=True)
class StepTimings:
    """Per-stage wall-clock timings of one planner step [ms] (stage name -> ms)."""

    stages: dict[str, float] = field(default_factory=dict)
