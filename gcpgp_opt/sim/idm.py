"""The Intelligent Driver Model (shared by the traffic generator, reactive agents and the IDM/PDM planners).

v_dot = a_max * [1 - (v / v0)^delta - (s* / s)^2],  s* = s0 + v T + v (v - v_lead) / (2 sqrt(a_max b)),
s = max(gap, s0 floor). See ``nuplan_benchmark.md`` §3.5 (delta = 4 in the devkit, 10 in PDM).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gcpgp_opt.types import FloatArray


@dataclass(frozen=True)
class IDMParameters:
    """IDM parameters.

    Attributes:
        target_velocity: [m/s] desired speed v0.
        min_gap: [m] standstill gap s0.
        headway: [s] time headway T.
        accel_max: [m/s^2] maximum acceleration a_max.
        decel_max: [m/s^2] comfortable deceleration b (positive).
        exponent: acceleration exponent delta.
    """

    target_velocity: float = 10.0
    min_gap: float = 1.0
    headway: float = 1.5
    accel_max: float = 1.0
    decel_max: float = 2.0
    exponent: float = 4.0

    def __post_init__(self) -> None:
        for name in ("min_gap", "headway", "accel_max", "decel_max", "exponent"):
            if not getattr(self, name) > 0:
                raise ValueError(f"IDMParameters.{name} must be positive")
        if not self.target_velocity >= 0:
            raise ValueError("IDMParameters.target_velocity must be >= 0")


def idm_acceleration(
    v: npt.ArrayLike,
    gap: npt.ArrayLike,
    v_lead: npt.ArrayLike,
    params: IDMParameters,
    target_velocity: npt.ArrayLike | None = None,
) -> FloatArray:
    """IDM acceleration [m/s^2] (vectorised).

    Args:
        v: [m/s] own speed.
        gap: [m] bumper-to-bumper distance to the leader (np.inf for free road).
        v_lead: [m/s] leader speed along the own heading.
        params: IDM parameters.
        target_velocity: [m/s] optional per-element override of ``params.target_velocity``.
    """
    v = np.asarray(v, np.float64)
    v0 = np.asarray(params.target_velocity if target_velocity is None else target_velocity, np.float64)
    v0 = np.maximum(v0, 1e-3)
    s = np.maximum(np.asarray(gap, np.float64), 1e-3)
    dv = v - np.asarray(v_lead, np.float64)
    s_star = params.min_gap + v * params.headway + v * dv / (2.0 * np.sqrt(params.accel_max * params.decel_max))
    s_star = np.maximum(s_star, 0.0)
    free = 1.0 - (np.maximum(v, 0.0) / v0) ** params.exponent
    inter = np.where(np.isfinite(s), (s_star / s) ** 2, 0.0)
    return params.accel_max * (free - inter)
