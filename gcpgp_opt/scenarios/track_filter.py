"""Smoothing of recorded object tracks (NGSIM-style position noise) into consistent kinematics.

Recorded positions of camera-tracked datasets (NGSIM above all) jitter by decimetres from one 0.1 s sample to
the next; differentiated twice, that noise is metres per second cubed of jerk, so the recorded driver fails
nuPlan's comfort metric and replayed agents wobble into TTC cones. Each track is smoothed once, at load:

1. positions x(t), y(t): a cubic smoothing spline per coordinate
   (:func:`scipy.interpolate.make_smoothing_spline`, penalty ``lam`` on the integrated squared second
   derivative; at sampling step h the filter passes a sinusoid of angular frequency w with gain
   1 / (1 + lam h w^4), so ``lam`` = :data:`DEFAULT_LAM` = 0.1 s^3 puts the half-gain point at w = pi rad/s,
   0.5 Hz, at 10 Hz sampling: on the shared NGSIM scenes it moves positions by 6 cm RMS, 27 cm at the 99th
   percentile);
2. velocity (vx, vy) = the spline's first derivative, speed = its norm;
3. heading = the direction of the velocity where the speed is at least ``min_speed_mps``; below it (a
   stopped or creeping vehicle, whose velocity direction is noise) the heading of the nearest moving sample is
   held, and a track that never moves keeps the circular mean of its recorded heading;
4. longitudinal acceleration = the second derivative projected on the heading.

The track is padded by 1 s at each end along a quadratic fitted to its first / last second before smoothing,
so the spline's natural end conditions do not bend a curving or braking track's real ends. Heading, speed and
acceleration are derived from one smooth path, as a tracker of nuPlan's kind would report them. Tracks shorter
than :data:`MIN_SAMPLES` are returned unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_smoothing_spline

from gcpgp_opt.types import FloatArray

DEFAULT_LAM = 0.1
"""Smoothing-spline penalty [s^3] on the squared second derivative (per-sample weights 1): 0.5 Hz cut-off."""
PAD_S = 1.0
"""[s] extrapolated padding at each end of a track before smoothing (:func:`_padded`)."""
PAD_FIT_S = 1.0
"""[s] length of the track ends the padding quadratic is fitted to."""
MIN_SAMPLES = 5
"""Tracks with fewer samples are not smoothed (a spline needs at least 5 points)."""


@dataclass(frozen=True)
class TrackSmoothing:
    """Settings of :func:`smooth_track`.

    Attributes:
        lam: [s^3] smoothing-spline penalty (0 = interpolate: no smoothing).
        min_speed_mps: [m/s] below this speed the heading is held rather than taken from the velocity.
    """

    lam: float = DEFAULT_LAM
    min_speed_mps: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.lam) and self.lam >= 0):
            raise ValueError(f"TrackSmoothing.lam must be a finite number >= 0, got {self.lam}")
        if not (np.isfinite(self.min_speed_mps) and self.min_speed_mps > 0):
            raise ValueError(f"TrackSmoothing.min_speed_mps must be > 0, got {self.min_speed_mps}")


@dataclass(frozen=True)
class SmoothedTrack:
    """One smoothed track, all arrays (M,) on the input times.

    Attributes:
        x, y: [m] smoothed positions.
        heading: [rad] in (-pi, pi].
        speed: [m/s] >= 0.
        acceleration: [m/s^2] longitudinal.
    """

    x: FloatArray
    y: FloatArray
    heading: FloatArray
    speed: FloatArray
    acceleration: FloatArray


def _held_heading(heading: FloatArray, moving: np.ndarray, recorded: FloatArray) -> FloatArray:
    """Heading where ``moving``; elsewhere the heading of the nearest moving sample (circular mean of the
    recorded heading when no sample moves)."""
    if not moving.any():
        mean = float(np.arctan2(np.sin(recorded).mean(), np.cos(recorded).mean()))
        return np.full_like(heading, mean)
    idx = np.arange(len(heading))
    src = idx[moving]
    nearest = src[np.clip(np.searchsorted(src, idx), 0, len(src) - 1)]
    before = src[np.clip(np.searchsorted(src, idx) - 1, 0, len(src) - 1)]
    take = np.where(np.abs(before - idx) <= np.abs(nearest - idx), before, nearest)
    return np.where(moving, heading, heading[take])


def _padded(t: FloatArray, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Times and positions extended by :data:`PAD_S` at both ends along a quadratic fitted to the first / last
    :data:`PAD_FIT_S` of the track, so that the spline's natural end conditions (zero second derivative) act
    on the padding instead of bending a curving or braking track's real ends."""
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(PAD_S / dt)))
    n_fit = min(len(t), max(3, int(round(PAD_FIT_S / dt)) + 1))
    before = t[0] - dt * np.arange(k, 0, -1)
    after = t[-1] + dt * np.arange(1, k + 1)
    parts_x, parts_y = [], []
    for sl, tq in ((slice(0, n_fit), before), (slice(len(t) - n_fit, len(t)), after)):
        t0 = t[sl][0]
        parts_x.append(np.polyval(np.polyfit(t[sl] - t0, x[sl], 2), tq - t0))
        parts_y.append(np.polyval(np.polyfit(t[sl] - t0, y[sl], 2), tq - t0))
    return (
        np.concatenate([before, t, after]),
        np.concatenate([parts_x[0], x, parts_x[1]]),
        np.concatenate([parts_y[0], y, parts_y[1]]),
    )


def smooth_track(
    time_s: FloatArray, x: FloatArray, y: FloatArray, heading: FloatArray, settings: TrackSmoothing
) -> SmoothedTrack | None:
    """Smoothed kinematics of one (M,) track sampled at strictly increasing ``time_s`` [s] (module docstring).

    ``heading`` [rad] is the recorded one, used only for tracks that never move. Returns None for tracks too
    short to smooth (fewer than :data:`MIN_SAMPLES` samples) or when ``settings.lam`` is 0.
    """
    t = np.asarray(time_s, np.float64)
    if len(t) < MIN_SAMPLES or settings.lam == 0.0:
        return None
    if not np.all(np.diff(t) > 0):
        raise ValueError("smooth_track needs strictly increasing times")
    tp, xp, yp = _padded(t, np.asarray(x, np.float64), np.asarray(y, np.float64))
    sx = make_smoothing_spline(tp, xp, lam=settings.lam)
    sy = make_smoothing_spline(tp, yp, lam=settings.lam)
    vx, vy = sx.derivative(1)(t), sy.derivative(1)(t)
    ax, ay = sx.derivative(2)(t), sy.derivative(2)(t)
    speed = np.hypot(vx, vy)
    moving = speed >= settings.min_speed_mps
    head = _held_heading(np.arctan2(vy, vx), moving, np.asarray(heading, np.float64))
    acc = ax * np.cos(head) + ay * np.sin(head)
    return SmoothedTrack(x=sx(t), y=sy(t), heading=head, speed=speed, acceleration=acc)
