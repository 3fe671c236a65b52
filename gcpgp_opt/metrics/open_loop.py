"""Open-loop score (OLS; ``nuplan_benchmark.md`` §2): plan vs expert at 1 Hz, horizons 3 / 5 / 8 s.

* Every 10th iteration (comparison frequency 1 Hz at dt = 0.1 s) is evaluated.
* At an evaluated iteration, the plan (rear axle -> geometric centre) and the expert centre poses (full scenario
  time axis, so the last iterations use the expert future) are compared at +1 .. +8 s; where the plan is shorter,
  the query time is clamped to the plan's end for both (its last state vs the expert at that time).
* e_j = ||p_plan - p_exp||, h_j = |wrap(theta_plan - theta_exp)|; per horizon H: ADE_H = mean(e_1..e_H),
  FDE_H = e_H, MaxDE_H = max(e_1..e_H), AHE_H = mean(h_1..h_H), FHE_H = h_H.
* Each value is averaged over the evaluated frames per horizon, then over the horizons; sub-scores are
  continuous, max(0, 1 - value / threshold) with 8 m, 8 m, 0.8 rad, 0.8 rad.
* Miss rate per horizon = share of frames with MaxDE_H > 6 / 8 / 16 m; the miss-rate multiplier is 1 iff all
  three are <= 0.3.
* OLS = MR * (ADE + FDE + 2 AHE + 2 FHE) / 6.
* Expert coverage: the devkit compares against ``get_ego_future_trajectory`` and every nuPlan scenario records
  8 s of expert future beyond its last iteration. A recorded ego that ends sooner (most CommonRoad egos record
  4-9 s after iteration 0) has no expert pose at the later offsets: a (frame, horizon) pair whose horizon passes
  the end of the recording is left out (``PlanExpertErrors.covered``) instead of comparing the plan with an
  expert frozen at its last pose. A horizon no frame covers is left out of the averages and of the miss-rate
  multiplier; a history where no frame covers even the 3 s horizon cannot be scored (:class:`OpenLoopInputError`).
  With nuPlan's layout every pair is covered and nothing changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcpgp_opt.sim.history import SimulationHistory
from gcpgp_opt.types import BoolArray, FloatArray, IntArray, wrap_angle

COMPARISON_FREQUENCY_HZ = 1.0
"""[Hz] rate of evaluated iterations and of the compared poses."""
COMPARISON_TIMES_S = tuple(float(j) for j in range(1, 9))
"""[s] compared offsets after the planning time."""
HORIZONS_S = (3, 5, 8)
"""[s] OLS horizons."""
ADE_THRESHOLD_M = 8.0
FDE_THRESHOLD_M = 8.0
AHE_THRESHOLD_RAD = 0.8
FHE_THRESHOLD_RAD = 0.8
MISS_THRESHOLDS_M = {3: 6.0, 5: 8.0, 8: 16.0}
"""[m] MaxDE above which a frame is a miss, per horizon [s]."""
MAX_MISS_RATE = 0.3
"""The miss-rate multiplier is 1 iff every horizon's miss rate is at most this."""


class OpenLoopInputError(ValueError):
    """Raised when a history cannot be scored open loop (no trajectories, time axis mismatch)."""


@dataclass(frozen=True)
class PlanExpertErrors:
    """Plan-vs-expert errors of F evaluated frames at the :data:`COMPARISON_TIMES_S` offsets.

    Attributes:
        iterations: (F,) int64 evaluated iterations.
        displacement_m: (F, 8) [m] centre displacement e_j (nan where not covered).
        heading_error_rad: (F, 8) [rad] absolute heading error h_j (nan where not covered).
        covered: (F, 8) bool, True where the expert's recording reaches the compared time (a prefix of each row).
    """

    iterations: IntArray
    displacement_m: FloatArray
    heading_error_rad: FloatArray
    covered: BoolArray

    def __post_init__(self) -> None:
        f = self.iterations.shape[0]
        k = len(COMPARISON_TIMES_S)
        for name in ("displacement_m", "heading_error_rad", "covered"):
            if getattr(self, name).shape != (f, k):
                raise ValueError(f"PlanExpertErrors.{name} must be ({f}, {k})")
        if np.any(np.diff(self.covered.astype(np.int8), axis=1) > 0):
            raise ValueError("PlanExpertErrors.covered must be a prefix of each row")

    def frames_covering(self, horizon_s: int) -> BoolArray:
        """(F,) True for the frames whose expert recording covers ``horizon_s`` [s]."""
        return self.covered[:, horizon_s - 1]

    @property
    def num_frames(self) -> int:
        return int(self.iterations.shape[0])


def evaluation_step(dt: float) -> int:
    """Iterations between evaluated frames: int(round(1 / dt / 1 Hz)) = 10 at 10 Hz."""
    return max(1, int(round(1.0 / dt / COMPARISON_FREQUENCY_HZ)))


def plan_expert_errors(history: SimulationHistory) -> PlanExpertErrors:
    """Errors of every evaluated plan of a history against the expert (module docstring)."""
    sc = history.scenario
    if not history.trajectories:
        raise OpenLoopInputError("open loop: the history has no trajectories")
    d = sc.ego_params.rear_axle_to_center
    exp = sc.ego
    et = exp.time_s
    ex = exp.x + d * np.cos(exp.heading)
    ey = exp.y + d * np.sin(exp.heading)
    eh = np.unwrap(exp.heading)
    offsets = np.asarray(COMPARISON_TIMES_S)
    step = evaluation_step(sc.dt)
    frames = np.arange(0, len(history.trajectories), step, dtype=np.int64)
    disp = np.zeros((len(frames), len(offsets)))
    herr = np.zeros_like(disp)
    covered = np.zeros(disp.shape, dtype=bool)
    for f, i in enumerate(frames):
        traj = history.trajectories[int(i)]
        t0 = float(et[sc.num_history + int(i)])
        tq = np.minimum(offsets, traj.time_s[-1])
        ph = np.interp(tq, traj.time_s, np.unwrap(traj.heading))
        px = np.interp(tq, traj.time_s, traj.x) + d * np.cos(ph)
        py = np.interp(tq, traj.time_s, traj.y) + d * np.sin(ph)
        qx = np.interp(t0 + tq, et, ex)
        qy = np.interp(t0 + tq, et, ey)
        qh = np.interp(t0 + tq, et, eh)
        covered[f] = t0 + offsets <= et[-1] + 1e-6
        disp[f] = np.where(covered[f], np.hypot(px - qx, py - qy), np.nan)
        herr[f] = np.where(covered[f], np.abs(wrap_angle(ph - qh)), np.nan)
    return PlanExpertErrors(iterations=frames, displacement_m=disp, heading_error_rad=herr, covered=covered)


@dataclass(frozen=True)
class OpenLoopResult:
    """OLS and its parts.

    Attributes:
        score: OLS in [0, 1].
        ade, fde, ahe, fhe: sub-scores in [0, 1].
        miss_rate_score: the miss-rate multiplier (0 or 1).
        ade_m, fde_m, ahe_rad, fhe_rad: raw values averaged over frames and horizons.
        miss_rates: per horizon [s], share of frames missed (nan for a horizon no frame covers).
        horizons_s: the horizons [s] some frame covers (module docstring).
    """

    score: float
    ade: float
    fde: float
    ahe: float
    fhe: float
    miss_rate_score: float
    ade_m: float
    fde_m: float
    ahe_rad: float
    fhe_rad: float
    miss_rates: dict[int, float]
    horizons_s: tuple[int, ...]


def _sub_score(value: float, threshold: float) -> float:
    return max(0.0, 1.0 - value / threshold)


def compute_open_loop(errors: PlanExpertErrors) -> OpenLoopResult:
    """OLS of plan-vs-expert errors (module docstring)."""
    if errors.num_frames == 0:
        raise OpenLoopInputError("open loop: no evaluated frame")
    ade, fde, ahe, fhe = [], [], [], []
    miss: dict[int, float] = {hz: float("nan") for hz in HORIZONS_S}
    horizons: list[int] = []
    for hz in HORIZONS_S:
        rows = errors.frames_covering(hz)
        if not rows.any():
            continue
        horizons.append(hz)
        e, h = errors.displacement_m[rows, :hz], errors.heading_error_rad[rows, :hz]
        ade.append(e.mean(axis=1).mean())
        fde.append(e[:, -1].mean())
        ahe.append(h.mean(axis=1).mean())
        fhe.append(h[:, -1].mean())
        miss[hz] = float(np.mean(e.max(axis=1) > MISS_THRESHOLDS_M[hz]))
    if not ade:
        raise OpenLoopInputError(f"open loop: the expert recording covers no frame's {HORIZONS_S[0]} s horizon")
    ade_m, fde_m = float(np.mean(ade)), float(np.mean(fde))
    ahe_r, fhe_r = float(np.mean(ahe)), float(np.mean(fhe))
    mr = 1.0 if all(miss[hz] <= MAX_MISS_RATE for hz in horizons) else 0.0
    s_ade, s_fde = _sub_score(ade_m, ADE_THRESHOLD_M), _sub_score(fde_m, FDE_THRESHOLD_M)
    s_ahe, s_fhe = _sub_score(ahe_r, AHE_THRESHOLD_RAD), _sub_score(fhe_r, FHE_THRESHOLD_RAD)
    ols = mr * (s_ade + s_fde + 2.0 * s_ahe + 2.0 * s_fhe) / 6.0
    return OpenLoopResult(
        score=float(ols),
        ade=s_ade,
        fde=s_fde,
        ahe=s_ahe,
        fhe=s_fhe,
        miss_rate_score=mr,
        ade_m=ade_m,
        fde_m=fde_m,
        ahe_rad=ahe_r,
        fhe_rad=fhe_r,
        miss_rates=miss,
        horizons_s=tuple(horizons),
    )
