"""Ego is comfortable (weight 2; ``nuplan_benchmark.md`` §1.10), with the devkit's exact signal extraction.

Signals (all over the driven trajectory, SciPy ``savgol_filter`` in its default ``'interp'`` mode - applied as its
cached linear operator, :func:`savgol_operator` - windows clipped to the series length, derivatives with ``delta`` =
mean time step, every signal rounded to 8 decimals):

| key | computation | bound (open) |
|---|---|---|
| ``lon_acceleration`` | centre acceleration x, SG smoothed (window 8, order 2) | (-4.05, 2.40) m/s^2 |
| ``lat_acceleration`` | centre acceleration y (= rear-axle lateral), same smoothing | abs < 4.89 m/s^2 |
| ``jerk`` | SG derivative (15, 2) of the smoothed magnitude of the rear-axle acceleration | abs < 8.37 m/s^3 |
| ``lon_jerk`` | SG derivative (15, 2) of ``lon_acceleration`` | abs < 4.13 m/s^3 |
| ``yaw_rate`` | SG 1st derivative (5, 2) of the phase-unwrapped heading | abs < 0.95 rad/s |
| ``yaw_acceleration`` | SG 2nd derivative (5, 3) of the phase-unwrapped heading | abs < 1.93 rad/s^2 |

Centre acceleration (devkit ``DynamicCarState``): x = a_x + d (omega^2 + alpha), y = a_y, d = rear axle -> centre
(1.461 m for the Pacifica). The angular acceleration alpha is not stored in :class:`EgoStates`; by default it is
the backward difference of the yaw rate (alpha_0 = 0), which is what the devkit's kinematic bicycle model writes
for simulated states. The lateral acceleration is taken as recorded: a simulator that writes 0 there (as the
devkit's bicycle model does) reproduces the devkit's neutralised lateral bound.

Everything is vectorised over a leading batch dimension: arrays (..., T) in, signals (..., T) out.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache

import numpy as np
import numpy.typing as npt
from scipy.signal import savgol_filter

from gcpgp_opt.types import BoolArray, EgoStates, FloatArray, VehicleParameters

ACCELERATION_WINDOW = 8
ACCELERATION_POLY_ORDER = 2
JERK_WINDOW = 15
JERK_POLY_ORDER = 2
YAW_RATE_WINDOW = 5
YAW_RATE_POLY_ORDER = 2
YAW_ACCELERATION_WINDOW = 5
YAW_ACCELERATION_POLY_ORDER = 3
DECIMALS = 8

COMFORT_BOUNDS: Mapping[str, tuple[float, float]] = {
    "lon_acceleration": (-4.05, 2.40),  # [m/s^2]
    "lat_acceleration": (-4.89, 4.89),  # [m/s^2]
    "jerk": (-8.37, 8.37),  # [m/s^3]
    "lon_jerk": (-4.13, 4.13),  # [m/s^3]
    "yaw_rate": (-0.95, 0.95),  # [rad/s]
    "yaw_acceleration": (-1.93, 1.93),  # [rad/s^2]
}
"""Open intervals every comfort signal must stay strictly inside."""

MIN_SAMPLES = YAW_ACCELERATION_POLY_ORDER + 1
"""Shortest series the filters accept (polynomial order < clipped window)."""


class ComfortInputError(ValueError):
    """Raised for series too short for the Savitzky–Golay filters or with non-increasing time stamps."""


def phase_unwrap(headings: npt.ArrayLike) -> FloatArray:
    """Unwrap headings (..., T) [rad] along the last axis (devkit ``phase_unwrap``)."""
    h = np.asarray(headings, np.float64)
    adj = np.zeros_like(h)
    adj[..., 1:] = np.cumsum(np.round(np.diff(h, axis=-1) / (2.0 * np.pi)), axis=-1)
    return h - 2.0 * np.pi * adj


def _mean_dt(time_s: FloatArray) -> FloatArray:
    """(...,) [s] mean step of (..., T) time stamps (checked strictly increasing)."""
    dt = np.diff(time_s, axis=-1)
    if not np.all(dt > 0):
        raise ComfortInputError("comfort: time stamps must be strictly increasing")
    return dt.mean(axis=-1)


@lru_cache(maxsize=256)
def savgol_operator(n: int, window: int, order: int, deriv: int = 0, delta: float = 1.0) -> FloatArray:
    """(T, T) matrix M with ``savgol_filter(y, window, order, deriv, delta, axis=-1) == y @ M`` for (..., T) y,
    T = n ('interp' mode); read-only, cached.

    The filter, edges included, is linear in y, so M's rows are the filter of the unit vectors: one matrix
    product replaces the per-call convolution and the two least-squares edge fits (equal to SciPy's result
    up to floating-point rounding, ~1e-15 relative).
    """
    op = np.asarray(savgol_filter(np.eye(n), window, order, deriv=deriv, delta=delta, axis=-1), np.float64)
    op.setflags(write=False)
    return op


def _savgol(y: FloatArray, window: int, order: int, deriv: int = 0, dt: FloatArray | None = None) -> FloatArray:
    n = y.shape[-1]
    w = min(window, n)
    if order >= w:
        raise ComfortInputError(f"comfort: {n} samples are too few for a polynomial of order {order}")
    if deriv == 0:
        return np.asarray(y @ savgol_operator(n, w, order), np.float64)
    assert dt is not None
    d = np.asarray(dt, np.float64)
    if d.ndim == 0 or np.all(d == d.reshape(-1)[0]):
        delta = float(d.reshape(-1)[0])
        return np.asarray(y @ savgol_operator(n, w, order, deriv, delta), np.float64)
    out = y @ savgol_operator(n, w, order, deriv, 1.0)
    return np.asarray(out / d[..., None] ** deriv, np.float64)


def backward_angular_acceleration(time_s: npt.ArrayLike, yaw_rate: npt.ArrayLike) -> FloatArray:
    """(..., T) [rad/s^2] backward difference of the yaw rate (first sample 0), as the bicycle model writes it."""
    t = np.asarray(time_s, np.float64)
    w = np.asarray(yaw_rate, np.float64)
    t = np.broadcast_to(t, w.shape)
    out = np.zeros_like(w)
    out[..., 1:] = np.diff(w, axis=-1) / np.diff(t, axis=-1)
    return out


def comfort_signals_from_arrays(
    time_s: npt.ArrayLike,
    heading: npt.ArrayLike,
    acceleration: npt.ArrayLike,
    lateral_acceleration: npt.ArrayLike,
    yaw_rate: npt.ArrayLike,
    rear_axle_to_center: float,
    angular_acceleration: npt.ArrayLike | None = None,
) -> dict[str, FloatArray]:
    """The six comfort signals (..., T) of rear-axle state arrays (..., T) (module docstring).

    Args:
        time_s: (T,) or (..., T) [s] strictly increasing.
        heading: [rad]; acceleration / lateral_acceleration: [m/s^2] rear-axle, ego frame; yaw_rate: [rad/s].
        rear_axle_to_center: [m] d of the centre-acceleration shift.
        angular_acceleration: optional [rad/s^2]; default :func:`backward_angular_acceleration`.

    Raises:
        ComfortInputError: fewer than :data:`MIN_SAMPLES` samples or non-increasing time stamps.
    """
    h = np.asarray(heading, np.float64)
    ax = np.asarray(acceleration, np.float64)
    ay = np.asarray(lateral_acceleration, np.float64)
    w = np.asarray(yaw_rate, np.float64)
    t = np.asarray(time_s, np.float64)
    if h.shape[-1] < MIN_SAMPLES:
        raise ComfortInputError(f"comfort needs at least {MIN_SAMPLES} samples, got {h.shape[-1]}")
    dt = _mean_dt(t)
    alpha = backward_angular_acceleration(t, w) if angular_acceleration is None else np.asarray(angular_acceleration)
    d = float(rear_axle_to_center)
    center_ax = ax + d * (w**2 + alpha)
    lon_acc = np.round(_savgol(center_ax, ACCELERATION_WINDOW, ACCELERATION_POLY_ORDER), DECIMALS)
    lat_acc = np.round(_savgol(np.broadcast_to(ay, h.shape), ACCELERATION_WINDOW, ACCELERATION_POLY_ORDER), DECIMALS)
    mag = np.round(_savgol(np.hypot(ax, ay), ACCELERATION_WINDOW, ACCELERATION_POLY_ORDER), DECIMALS)
    jerk = np.round(_savgol(mag, JERK_WINDOW, JERK_POLY_ORDER, 1, dt), DECIMALS)
    lon_jerk = np.round(_savgol(lon_acc, JERK_WINDOW, JERK_POLY_ORDER, 1, dt), DECIMALS)
    hu = phase_unwrap(h)
    yaw_rate_s = np.round(_savgol(hu, YAW_RATE_WINDOW, YAW_RATE_POLY_ORDER, 1, dt), DECIMALS)
    yaw_acc = np.round(_savgol(hu, YAW_ACCELERATION_WINDOW, YAW_ACCELERATION_POLY_ORDER, 2, dt), DECIMALS)
    return {
        "lon_acceleration": lon_acc,
        "lat_acceleration": lat_acc,
        "jerk": jerk,
        "lon_jerk": lon_jerk,
        "yaw_rate": yaw_rate_s,
        "yaw_acceleration": yaw_acc,
    }


def comfort_signals(ego: EgoStates, params: VehicleParameters) -> dict[str, FloatArray]:
    """The six comfort signals (T,) of driven rear-axle ego states (module docstring)."""
    return comfort_signals_from_arrays(
        ego.time_s, ego.heading, ego.acceleration, ego.lateral_acceleration, ego.yaw_rate, params.rear_axle_to_center
    )


def comfort_within_bounds(signals: Mapping[str, FloatArray]) -> dict[str, BoolArray]:
    """Per signal, (...) bool: every sample strictly inside its :data:`COMFORT_BOUNDS` interval."""
    out = {}
    for key, (lo, hi) in COMFORT_BOUNDS.items():
        v = np.asarray(signals[key])
        out[key] = np.asarray(np.all((v > lo) & (v < hi), axis=-1), bool)
    return out


def is_comfortable(signals: Mapping[str, FloatArray]) -> BoolArray:
    """(...) bool: all six signals strictly inside their bounds over the whole series."""
    flags = comfort_within_bounds(signals)
    return np.asarray(np.logical_and.reduce([flags[k] for k in COMFORT_BOUNDS]), bool)


def comfort_maxima(signals: Mapping[str, FloatArray]) -> dict[str, float]:
    """Largest absolute value of each signal (1-D signals), for reporting."""
    return {k: float(np.max(np.abs(v))) if np.size(v) else 0.0 for k, v in signals.items()}
