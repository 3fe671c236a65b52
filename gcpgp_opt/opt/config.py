"""Validated configuration of the gcpgp-opt planner (``configs/gcpgp_opt.yaml``).

Every section is a frozen (pydantic) dataclass: its field types declare what is valid (``Literal`` choices,
ranges such as :data:`~gcpgp_opt.config.Positive`, no unknown keys, no ``.inf`` / NaN), and ``__post_init__``
keeps only the checks across fields. Constructing a section validates it (``pydantic.ValidationError``, a
``ValueError``); the YAML is loaded with :func:`gcpgp_opt.config.load_config`, which validates strictly and turns
the first failure into a one-line :class:`~gcpgp_opt.config.ConfigError` naming the file and the dotted key.
Units are in the field comments (and in the YAML). Limits come in three nested layers, checked against each
other:

* ``limits`` — the executed-plan limits that the per-step ``violations.*`` counters check (the contract);
* ``ruckig`` — the jerk-limited profile is planned with these (must lie inside ``limits``);
* ``speed_qp`` — the speed QP plans with tighter bounds (``ruckig`` = QP × (1 + slack), so that a segment
  through the QP's knots always exists).
"""

from __future__ import annotations

import math
from dataclasses import field, fields
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import Field
from pydantic.dataclasses import dataclass

from gcpgp_opt.config import (
    CONFIG_DIR,
    VALIDATION,
    AtLeastOne,
    Count,
    Fraction,
    Negative,
    NonNegative,
    OpenFraction,
    Positive,
    config_from_dict,
    load_config,
)
from gcpgp_opt.planners.forecast import ForecastMode

DEFAULT_CONFIG_PATH = CONFIG_DIR / "gcpgp_opt.yaml"

Steps = Annotated[int, Field(ge=5, le=80)]
"""[-] 0.1 s steps of a rollout / refinement (0.5 s to 8 s)."""
MaxIter = Annotated[int, Field(ge=50)]
"""[-] an OSQP iteration cap."""
ProgressReference = Literal["best", "predictor"]
"""Progress normalisers of :class:`CostConfig` (see :func:`gcpgp_opt.opt.cost.progress_cost`)."""


@dataclass(frozen=True, config=VALIDATION)
class PredictorConfig:
    """GC-PGP proposals.

    Attributes:
        enabled: use the learned predictor's modes as candidates (a predictor that cannot be built is an
            error unless the planner allows the fallback; a run-time failure -> rule-based proposals that step).
        variant: registry name of the predictor planner (``gcpgp`` = hard route mask).
        checkpoint: a shipped checkpoint's name (``checkpoints/<name>/model.pt``) or a path to weights; empty =
            the predictor's default (``checkpoints/<variant>/model.pt``).
        probability_floor: [-] floor of mode probabilities in the log-probability cost.
        rule_based_probability: [-] probability assigned to candidates that are not predictor modes.
        max_modes: the most probable modes kept as candidates (fewer candidates = cheaper rollout / scoring).
        common_random_numbers: the predictor samples with the same generator seed every step (its
            ``resample_per_step`` off): consecutive steps' modes share their random draws, so the tail and
            the candidates change only where the scene does.
    """

    enabled: bool = True
    variant: str = "gcpgp"
    checkpoint: str = "pgp-real"
    probability_floor: Annotated[float, Field(gt=0, lt=1)] = 1e-3
    rule_based_probability: OpenFraction = 0.1
    max_modes: AtLeastOne = 6
    common_random_numbers: bool = True


@dataclass(frozen=True, config=VALIDATION)
class ForecastConfig:
    """Object forecasts and red-light pseudo-objects (:func:`gcpgp_opt.planners.forecast.step_forecast`).

    ``mode``: ``lane_following`` (constant speed along the matched lane and its successors, see
    :func:`~gcpgp_opt.planners.forecast.lane_following_forecast`) or ``constant_velocity`` (PDM-Closed's).
    """

    mode: ForecastMode = "lane_following"  # constant_velocity | lane_following
    radius_m: Positive = 60.0  # [m] objects within this distance of the ego centre
    max_vehicles: Count = 50  # [-]
    max_pedestrians: Count = 25  # [-]
    max_bicycles: Count = 10  # [-]
    max_static: Count = 50  # [-]
    red_light_depth_m: Positive = 2.0  # [m] length of the red-light box at a connector entry
    lane_max_lateral_m: Positive = 1.5  # [m] lane match: distance from the centreline
    lane_max_heading_rad: Positive = 0.6  # [rad] lane match: heading error
    lane_min_speed_mps: NonNegative = 1.0  # [m/s] slower tracks keep the constant-velocity path
    lane_yaw_window_s: Positive = 0.5  # [s] yaw-rate history that picks the successor at a split
    lane_offset_decay_s: Positive = 2.0  # [s] lateral offset from the centreline decays over this
    lane_junctions_only: bool = False  # move only objects in junctions / on connectors / turning along their lane
    lane_turning_yaw_rate_radps: Positive = 0.1  # [rad/s] yaw rate that counts as turning
    accel_decay_s: NonNegative = 0.0  # [s] moving vehicles' current acceleration decays over this (0 = constant speed)
    accel_window_s: Positive = 2.0  # [s] speed history whose least-squares slope is that acceleration

    def step_settings(self) -> Any:
        """The :class:`~gcpgp_opt.planners.forecast.ForecastSettings` of
        :func:`~gcpgp_opt.planners.forecast.step_forecast_tracked` these settings set (radius, per-class caps,
        red-light depth, mode and lane following)."""
        from gcpgp_opt.planners.forecast import ForecastSettings

        return ForecastSettings(
            radius=self.radius_m,
            max_vehicles=self.max_vehicles,
            max_pedestrians=self.max_pedestrians,
            max_bicycles=self.max_bicycles,
            max_static=self.max_static,
            red_light_depth=self.red_light_depth_m,
            mode=self.mode,
            lane_following=self.lane_following(),
        )

    def lane_following(self) -> Any:
        """The :class:`~gcpgp_opt.planners.forecast.LaneFollowingConfig` of these settings."""
        from gcpgp_opt.planners.forecast import LaneFollowingConfig

        return LaneFollowingConfig(
            max_lateral_m=self.lane_max_lateral_m,
            max_heading_rad=self.lane_max_heading_rad,
            min_speed_mps=self.lane_min_speed_mps,
            yaw_window_s=self.lane_yaw_window_s,
            offset_decay_s=self.lane_offset_decay_s,
            junctions_only=self.lane_junctions_only,
            turning_yaw_rate_radps=self.lane_turning_yaw_rate_radps,
            accel_decay_s=self.accel_decay_s,
            accel_window_s=self.accel_window_s,
        )


@dataclass(frozen=True, config=VALIDATION)
class CandidateConfig:
    """Candidate set: predictor modes, previous plan, PDM proposals (offsets x IDM speeds), emergency stop."""

    # [m] centreline offsets (left +), within +-3 m
    lateral_offsets_m: Annotated[tuple[Annotated[float, Field(ge=-3.0, le=3.0)], ...], Field(min_length=1)] = (
        -1.0,
        0.0,
        1.0,
    )
    # [-] IDM target speed / speed limit, in (0, 1.5]
    speed_fractions: Annotated[tuple[Annotated[float, Field(gt=0, le=1.5)], ...], Field(min_length=1)] = (
        0.2,
        0.4,
        0.6,
        0.8,
        1.0,
    )
    default_speed_limit_mps: Positive = 15.0  # [m/s] when the lane has none
    idm_min_gap_m: Positive = 1.0  # [m] s0
    idm_headway_s: Positive = 1.5  # [s] T
    idm_accel_max_mps2: Positive = 1.5  # [m/s^2]
    idm_decel_max_mps2: Positive = 3.0  # [m/s^2]
    idm_exponent: Positive = 10.0  # [-]
    rule_based: bool = True  # add PDM's proposals (off: the learned-only ablation, gcpgp-opt-learned-only)
    previous_plan: bool = True  # add the previous executed plan, shifted to now
    mode_centerline: bool = True  # add each predictor mode's speed profile driven along the route centreline
    previous_blend_s: Positive = 2.0  # [s] the offset of the shifted plan to the current pose decays over this
    emergency_decel_mps2: Positive = 3.5  # [m/s^2] emergency-stop candidate deceleration (positive)
    window_roadblocks: AtLeastOne = 30  # [-] route centreline search window
    path_step_m: Positive = 0.5  # [m] centreline vertex spacing


@dataclass(frozen=True, config=VALIDATION)
class GateConfig:
    """Hard gates (multipliers of the score)."""

    collision_margin_m: NonNegative = 0.3  # [m] the ego box is inflated by this on every side for the margin gate
    margin_horizon_s: Positive = 3.0  # [s] the margin gate looks this far ahead
    static_collision_score: Fraction = 0.5  # [-] at-fault gate value of a hit on a static object (nuPlan)
    direction_compliant_m: Positive = 2.0  # [m] wrong-way distance for gate 1
    direction_partial_m: float = 6.0  # [m] wrong-way distance for gate 0.5 (>= direction_compliant_m)

    def __post_init__(self) -> None:
        if self.direction_partial_m < self.direction_compliant_m:
            raise ValueError("GateConfig.direction_partial_m must be >= direction_compliant_m")


PROGRESS_REFERENCES: tuple[str, ...] = get_args(ProgressReference)
"""The values of :data:`ProgressReference`."""


@dataclass(frozen=True, config=VALIDATION)
class CostWeights:
    """Weights [-] of the soft terms (each term is a cost in [0, 1]; the score is gates x (1 - weighted mean))."""

    progress: NonNegative = 5.0
    ttc: NonNegative = 5.0
    comfort: NonNegative = 0.5
    speed_limit: NonNegative = 4.0
    route_deviation: NonNegative = 1.0
    mode_probability: NonNegative = 0.5
    consistency: NonNegative = 0.5

    def __post_init__(self) -> None:
        if sum(getattr(self, f.name) for f in fields(self)) <= 0:
            raise ValueError("CostWeights must not all be 0")


@dataclass(frozen=True, config=VALIDATION)
class CostConfig:
    """Soft-term settings."""

    weights: CostWeights = field(default_factory=CostWeights)
    ttc_shifts_s: tuple[NonNegative, ...] = (0.0, 0.3, 0.6, 0.9)  # [s] constant-velocity look-ahead of the TTC term
    progress_min_m: Positive = 0.1  # [m] below this best progress every candidate gets full progress
    speed_tolerance_mps: Positive = 2.23  # [m/s] overspeed normaliser (nuPlan)
    route_deviation_scale_m: Positive = 2.0  # [m] mean |lateral offset| at which the term saturates
    consistency_scale_m: Positive = 6.0  # [m] mean distance to the previous plan at which the term saturates
    consistency_horizon_s: Positive = 8.0  # [s] compared part of the previous plan (time-weighted)
    # "best": best gated progress; "predictor": expected progress of the modes
    progress_reference: ProgressReference = "predictor"
    progress_reference_min_fraction: OpenFraction = 0.95  # [-] the predictor reference is at least this x the best


@dataclass(frozen=True, config=VALIDATION)
class SelectorConfig:
    """Selection with hysteresis and emergency brake."""

    rollout_steps: Steps = 40  # [-] candidates are simulated through the controller for this many 0.1 s steps
    # [-] another candidate replaces the previous plan only if it scores this much more
    hysteresis: Annotated[float, Field(ge=0, lt=1)] = 0.0
    emergency_ttc_s: Positive = 2.0  # [s] brake when the selected candidate hits (at fault) within this ...
    emergency_max_speed_mps: NonNegative = 5.0  # [m/s] ... and the ego is not faster than this (PDM)
    final_check: bool = True  # re-gate the smoothed plan on a controller rollout; else try the next candidate
    max_retries: Count = 2  # [-] next-best candidates tried when the smoothed plan fails the final check
    final_check_horizon_s: Positive = 2.0  # [s] the final check's at-fault collisions count only this early


@dataclass(frozen=True, config=VALIDATION)
class LimitsConfig:
    """Executed-plan limits: the ``violations.*`` counters check every returned trajectory against these."""

    v_max_mps: Positive = 25.0  # [m/s]
    a_max_mps2: Positive = 2.0  # [m/s^2] longitudinal acceleration (nuPlan comfort: 2.40)
    a_min_mps2: Negative = -4.0  # [m/s^2] longitudinal deceleration (nuPlan comfort: -4.05)
    j_max_mps3: Positive = 4.0  # [m/s^3] |longitudinal jerk| (nuPlan comfort: 4.13)
    lat_accel_max_mps2: Positive = 4.0  # [m/s^2] |v^2 kappa| (nuPlan comfort: 4.89)
    curvature_max_1pm: Positive = 0.3  # [1/m] |kappa| of the executed path
    tolerance: NonNegative = 1e-3  # [-] relative slack of the checks (floating point)
    emergency_a_min_mps2: float = -6.0  # [m/s^2] deceleration of an emergency stop (<= a_min_mps2)
    emergency_j_max_mps3: Positive = 10.0  # [m/s^3] |jerk| of an emergency stop (>= j_max_mps3)

    def __post_init__(self) -> None:
        if self.emergency_a_min_mps2 > self.a_min_mps2:
            raise ValueError("LimitsConfig.emergency_a_min_mps2 must be <= a_min_mps2")
        if self.emergency_j_max_mps3 < self.j_max_mps3:
            raise ValueError("LimitsConfig.emergency_j_max_mps3 must be >= j_max_mps3")


@dataclass(frozen=True, config=VALIDATION)
class PathQPConfig:
    """Lateral piecewise-jerk QP l(s) along the route reference path."""

    enabled: bool = True
    n_knots: Annotated[int, Field(ge=5)] = 41  # [-]
    # [m] knot spacings (one persistent QP each), increasing
    ds_options_m: Annotated[tuple[Positive, ...], Field(min_length=1)] = (0.5, 1.0, 2.0, 3.0)
    clearance_m: NonNegative = 0.2  # [m] corridor = lane area minus half ego width minus this
    static_speed_mps: NonNegative = 0.5  # [m/s] slower objects are static obstacles of the corridor
    max_steer_rad: Annotated[float, Field(gt=0, lt=1.2)] = 0.6  # [rad] road-wheel angle -> curvature limit tan(d)/L
    max_steer_rate_radps: Positive = 0.5  # [rad/s] road-wheel rate -> |l'''| limit
    dl_max: Positive = 1.0  # [-] |dl/ds|
    lateral_blend_s: NonNegative = 2.5  # [s] the candidate's offset is approached from the ego's over this time ...
    lateral_blend_min_m: Positive = 8.0  # [m] ... or at least this distance (smoothstep)
    lat_accel_max_mps2: Positive = 3.0  # [m/s^2] path curvature <= this / v^2 at the planned speed ...
    kappa_margin_1pm: NonNegative = 0.01  # [1/m] ... but never below |reference curvature| + this (roads stay drivable)
    reference_curvature_fraction: Fraction = 0.9  # [-] route reference curving more than this x tan(max_steer)/L
    # anywhere is refitted by a smoothing spline (0 = never; recorded maps have kinked lanelet joins)
    reference_max_deviation_m: Positive = 0.5  # [m] ... that moves no centreline vertex farther than this
    reference_max_curvature_rate_1pm2: NonNegative = 0.001  # [1/m^2] ... or whose |dkappa/ds| exceeds this (a kinked
    # join, or a recorded lane's centimetre wiggles: curvature swings a few metres long that the path QP's knots
    # cannot see, 0.005 1/m is 1.6 m/s^2 at 18 m/s; 0 = no rate bound) ...
    reference_rate_max_deviation_m: Positive = 0.05  # [m] ... a rate-only refit then moves no vertex farther than this
    w_l: NonNegative = 1.0
    w_dl: NonNegative = 20.0
    w_ddl: NonNegative = 1000.0
    w_dddl: NonNegative = 50000.0
    w_ref: NonNegative = 100.0
    osqp_max_iter: MaxIter = 2000  # [-] ADMM iteration cap per solve (a non-converged solve is a fallback)
    max_violation: Positive = 1e-2  # [row units] accept INACCURATE solutions up to this violation

    def __post_init__(self) -> None:
        if list(self.ds_options_m) != sorted(self.ds_options_m):
            raise ValueError("PathQPConfig.ds_options_m must be increasing")


@dataclass(frozen=True, config=VALIDATION)
class SpeedQPConfig:
    """Longitudinal piecewise-jerk QP s(t) (81 knots at 0.1 s over the 8 s horizon)."""

    enabled: bool = True
    w_s: NonNegative = 0.5
    w_v: NonNegative = 10.0
    w_a: NonNegative = 1.0
    w_j: NonNegative = 3.0
    a_min_mps2: Negative = -3.0  # [m/s^2]
    a_max_mps2: Positive = 1.2  # [m/s^2] (the centre adds d (w^2 + alpha) in turns; nuPlan bound 2.40)
    j_max_mps3: Positive = 3.0  # [m/s^3] symmetric
    a_lat_max_mps2: Positive = 3.0  # [m/s^2] curvature speed limit sqrt(a_lat / |kappa|)
    v_curve_min_mps: Positive = 2.0  # [m/s] floor of the curvature limit
    yaw_rate_max_radps: Positive = 0.7  # [rad/s] curve speed limit omega / |kappa| (the centre adds d omega^2 in turns)
    centre_accel_max_mps2: Positive = 1.8  # [m/s^2] a_max is lowered so that a + d (omega^2 + alpha) stays below this
    standstill_gap_m: NonNegative = 1.0  # [m] bumper gap to a stopped lead
    time_gap_s: NonNegative = 0.7  # [s] extra gap per lead speed
    gap_recovery_s: NonNegative = 4.0  # [s] a lead closer than the gap: its current gap opens to the full one over this
    # A lead measured braking harder than lead_brake_min_mps2 (the least-squares slope of its speed over
    # forecast.accel_window_s) while the ego follows it closer than standstill_gap_m + lead_brake_headway_s x the
    # ego speed is taken, in its station bound, to brake on at that rate for lead_brake_horizon_s (or to a stop)
    # and to keep the speed it reached after; the object forecast the scorer sees keeps constant speed. Behind a
    # close lead the tracker's lag leaves too little room to react a step later; at a longer gap the next step
    # can, so the plan is not bent by every braking a lead measures. false = constant speed here too.
    lead_braking: bool = True
    lead_brake_min_mps2: Positive = 1.0  # [m/s^2]
    lead_brake_headway_s: Positive = 1.5  # [s]
    lead_brake_horizon_s: Positive = 1.5  # [s]
    stop_margin_m: NonNegative = 1.0  # [m] stop this far before a red-light stop line / path end
    route_end_decel_mps2: NonNegative = 2.0  # [m/s^2] the stop before the route end is planned once it needs this
    # deceleration (v^2 / 2a + v a / j); until then the road is taken to go on (0 = planned at any distance)
    crossing_margin_m: NonNegative = 2.0  # [m] yield this far before a crossing agent's occupied stretch
    crossing_time_buffer_s: NonNegative = 0.5  # [s] the crossing window is widened by this
    crossing_horizon_s: NonNegative = 4.0  # [s] only crossings that start within this are yielded to
    corridor_margin_m: NonNegative = 0.0  # [m] objects this close laterally to the path count as on it
    soft_stop_weight: NonNegative = 1000.0  # [1/m] L1 slack weight of the station upper bound (0 = hard bound)
    # the controller's acceleration command (nuPlan's LQR: command_gain x the plan's speed change over its
    # command_lookahead_s look-ahead from the measured speed) is kept within command_step_max_mps2 of the measured
    # acceleration: a plan that leaves the measured acceleration at jerk j asks for a command step of ~j x
    # lookahead / 2 at once (the comfort metric's start-up jerk); false = no such bound
    command_window: bool = True
    command_lookahead_s: Positive = 1.0  # [s]
    command_gain: Positive = 10.0 / 11.0  # [-] q / (q + r) of the LQR's speed loop
    command_step_max_mps2: Positive = 0.9  # [m/s^2] j_max x (dt + tau_a): the lagged command's jerk stays at j_max
    command_gap_loss_m: NonNegative = 1.0  # [m] the window may cost a softened station bound this much more
    osqp_max_iter: MaxIter = 4000  # [-] ADMM iteration cap per solve (a non-converged solve is a fallback)
    max_violation: Positive = 1e-2  # [row units] accept INACCURATE solutions up to this violation


@dataclass(frozen=True, config=VALIDATION)
class RuckigConfig:
    """Executed jerk-limited profile (ruckig) through the speed QP's knots."""

    # [s] strictly increasing
    knot_times_s: Annotated[tuple[Positive, ...], Field(min_length=1)] = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
    limit_slack: NonNegative = 0.1  # [-] ruckig limits = QP limits x (1 + slack), capped by ``limits``
    st_tolerance_m: NonNegative = 0.5  # [m] allowed excess of the profile over the ST upper bound

    def __post_init__(self) -> None:
        if list(self.knot_times_s) != sorted(set(self.knot_times_s)):
            raise ValueError("RuckigConfig.knot_times_s must be strictly increasing")


@dataclass(frozen=True, config=VALIDATION)
class CasadiConfig:
    """Optional CasADi kinematic-bicycle refinement (``solvers.casadi_refine``)."""

    enabled: bool = False
    max_cpu_time_s: Positive = 0.03  # [s] solver time cap
    horizon_steps: Steps = 40  # [-] refined samples (0.1 s each)


@dataclass(frozen=True, config=VALIDATION)
class TailConfig:
    """Learned long-horizon tail of the plan (PDM-Hybrid's split of short-term execution and long-term forecast).

    The plan is replanned every 0.1 s, so only its first second or two are ever driven; its later part is the
    planner's forecast of its own motion (what open-loop metrics and downstream consumers read). With the tail
    on, the stations of the most probable predictor mode that keeps every hard gate (filtered over the steps with
    ``previous_weight``) supply the speed-QP station reference from ``start_s`` on, reached over ``ramp_s`` with
    a smoothstep. A step where no mode keeps the gates takes a second selection over the same scored candidates
    instead — the progress term normalised by the expected progress of the modes (floored at
    ``progress_reference_min_fraction`` x the best). The tail is decoupled from the driven plan: the driven plan
    (the planner's own previous plan, consistency and initial state) carries none, and the returned plan is the
    same candidate smoothed again with the tail. One speed QP keeps every constraint (leads, red lights,
    curvature, limits) over the whole horizon and ruckig makes the result jerk-limited.
    """

    enabled: bool = True
    start_s: Positive = 3.0  # [s] the tail's reference starts here ...
    ramp_s: Positive = 1.0  # [s] ... and takes over fully after this (smoothstep on the stations)
    progress_reference_min_fraction: OpenFraction = 0.5  # [-] the second selection's progress floor x the best
    # [-] weight of the previous step's tail in a first-order filter of the tail's speed (re-drawn modes are noisy
    # step to step); 0 = none
    previous_weight: Annotated[float, Field(ge=0, lt=1)] = 0.9
    station_weight: NonNegative = 5.0  # [1/m^2] station-tracking weight of the speed QP from start_s on (smoothstep
    # over ramp_s; a second persistent QP): the plan ends where the tail ends even when the driven part changes;
    # 0 = speed_qp.w_s throughout (one QP)


@dataclass(frozen=True, config=VALIDATION)
class InitialStateConfig:
    """Autoware's initial-state rule: start from the previous driven plan (the selection's, without the tail) unless
    it deviates from the measurement."""

    replan_velocity_deviation_mps: Positive = 0.5  # [m/s]
    replan_position_deviation_m: Positive = 1.5  # [m]


@dataclass(frozen=True, config=VALIDATION)
class SafetyConfig:
    """Safety gates on the returned plan (after smoothing): a plan that heads against the route or breaks the
    dynamic limits by far is replaced by a straight braking trajectory (``fallback.safety_heading`` /
    ``fallback.safety_limits``, with ``fallback.emergency_stop``)."""

    # [rad] mean |plan heading - route heading| over the moving samples, in (0, pi]
    max_heading_error_rad: Annotated[float, Field(gt=0, le=math.pi)] = 1.5708
    # [-] the plan's speed / lateral acceleration / curvature above this x ``limits``
    limit_factor: Annotated[float, Field(ge=1)] = 1.5


@dataclass(frozen=True, config=VALIDATION)
class GCPGPOptConfig:
    """The whole planner configuration."""

    horizon_s: float = 8.0  # [s] output horizon (>= 8 s, a multiple of dt_s)
    dt_s: Annotated[float, Field(gt=0, le=0.5)] = 0.1  # [s] output step
    reference_ds_m: Positive = 0.5  # [m] reference-path resampling
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    forecast: ForecastConfig = field(default_factory=ForecastConfig)
    candidates: CandidateConfig = field(default_factory=CandidateConfig)
    gates: GateConfig = field(default_factory=GateConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    selector: SelectorConfig = field(default_factory=SelectorConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    path_qp: PathQPConfig = field(default_factory=PathQPConfig)
    speed_qp: SpeedQPConfig = field(default_factory=SpeedQPConfig)
    ruckig: RuckigConfig = field(default_factory=RuckigConfig)
    casadi: CasadiConfig = field(default_factory=CasadiConfig)
    initial_state: InitialStateConfig = field(default_factory=InitialStateConfig)
    tail: TailConfig = field(default_factory=TailConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def __post_init__(self) -> None:
        if self.horizon_s < 8.0 - 1e-9:
            raise ValueError("GCPGPOptConfig.horizon_s must be >= 8 s (nuPlan rule)")
        n = self.horizon_s / self.dt_s
        if abs(n - round(n)) > 1e-6:
            raise ValueError("GCPGPOptConfig.horizon_s must be a multiple of dt_s")
        if self.ruckig.knot_times_s[-1] > self.horizon_s + 1e-9:
            raise ValueError("ruckig.knot_times_s must lie within the horizon")
        if self.tail.start_s + self.tail.ramp_s > self.horizon_s + 1e-9:
            raise ValueError("tail.start_s + tail.ramp_s must lie within the horizon")
        if self.selector.rollout_steps > self.num_steps:
            raise ValueError("selector.rollout_steps must not exceed the horizon")
        lim, qp = self.limits, self.speed_qp
        if qp.a_max_mps2 > lim.a_max_mps2 or qp.a_min_mps2 < lim.a_min_mps2 or qp.j_max_mps3 > lim.j_max_mps3:
            raise ValueError("speed_qp acceleration / jerk bounds must lie within limits")
        if qp.a_lat_max_mps2 > lim.lat_accel_max_mps2:
            raise ValueError("speed_qp.a_lat_max_mps2 must be <= limits.lat_accel_max_mps2")
        kappa = math.tan(self.path_qp.max_steer_rad) / 3.089
        if kappa > lim.curvature_max_1pm * 1.5:
            raise ValueError("path_qp.max_steer_rad allows curvatures far above limits.curvature_max_1pm")

    @property
    def num_steps(self) -> int:
        """Output steps (80 for 8 s at 0.1 s); the trajectory has num_steps + 1 samples."""
        return int(round(self.horizon_s / self.dt_s))

    def ruckig_limits(self) -> dict[str, float]:
        """Limits the ruckig profile is planned with (QP bounds loosened by the slack, capped by ``limits``)."""
        f = 1.0 + self.ruckig.limit_slack
        qp, lim = self.speed_qp, self.limits
        return {
            "a_max": min(qp.a_max_mps2 * f, lim.a_max_mps2),
            "a_min": max(qp.a_min_mps2 * f, lim.a_min_mps2),
            "j_max": min(qp.j_max_mps3 * f, lim.j_max_mps3),
        }


SECTIONS = tuple(f.name for f in fields(GCPGPOptConfig))


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["tail.enabled=false", ...]`` (dotted key ``=`` YAML value) -> overrides for :func:`load_opt_config`.

    Raises:
        ConfigError: an item without ``=`` or with an empty key (one line).
    """
    import yaml

    from gcpgp_opt.config import ConfigError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"override {item!r} is not KEY=VALUE")
        out[key.strip()] = yaml.safe_load(value)
    return out


def load_opt_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> GCPGPOptConfig:
    """Load ``path`` (default ``configs/gcpgp_opt.yaml``) and apply nested ``overrides``.

    Override keys may be dotted (``{"casadi.enabled": True}``) or nested mappings.

    Raises:
        ConfigError: missing file, unknown key, wrong type or failed range check (one line).
    """
    import yaml

    from gcpgp_opt.config import ConfigError

    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    if not overrides:
        return load_config(GCPGPOptConfig, p)
    load_config(GCPGPOptConfig, p)  # validates the file itself first (clear error location)
    data = yaml.safe_load(p.read_text()) or {}
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        parts = key.split(".")
        cur = nested
        for part in parts[:-1]:
            nxt = cur.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"{p}: override {key!r} conflicts with another override")
            cur = nxt
        cur[parts[-1]] = value
    return config_from_dict(GCPGPOptConfig, _merge(data, nested), where=f"{p} (with overrides)")
