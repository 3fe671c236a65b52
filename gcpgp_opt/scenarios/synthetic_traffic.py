"""Traffic and ego-expert simulation for the procedural scenarios (vectorised per time step with numpy).

Model (all vehicles, the ego expert is vehicle 0 of the same arrays, so agents react to it):

* every vehicle drives along a *path* (a chain of lanes, resampled every 0.5 m) with arc length ``s``,
  speed ``v`` and a lateral offset ``d(s)`` used for lane-change blends (quintic in s, so the lateral
  acceleration stays small);
* longitudinal control is the IDM (``nuplan_benchmark.md`` §3.5, exponent 4) against the nearest obstacle
  among: the leader on the own lane chain (lane-based occupancy, also through lane changes), the stop line
  (red / yellow light that can still be stopped for, stop sign not yet served, no accepted gap), conflict
  zones with other connectors and pedestrians on crosswalks; the desired speed is the lane speed limit
  times the driver's factor, capped by a curvature envelope (lateral acceleration, yaw rate and yaw
  acceleration limits, braking envelope computed once per path);
* junctions: gap acceptance by conflict-zone time windows: a vehicle may enter its zone only if every
  conflicting vehicle with priority (committed first, then static rank, then first-come-first-served at
  all-way stops) is predicted to arrive after it cleared the zone plus the driver's gap, or clears it before
  it arrives; vehicles commit (latch) when they get within comfortable stopping distance of the stop line;
* traffic lights: green goes; yellow goes only if the vehicle can no longer stop comfortably; red stops;
* agents change lanes with MOBIL (safety: new follower decel <= 2 m/s^2, 1 m/s^2 if the new follower is the
  ego); the ego's lane change (changing_lane) uses stricter gaps;
* pedestrians wait at the curb and cross when their signal allows (signalised) or when no vehicle is unable
  to stop before the crosswalk; vehicles yield to walking pedestrians in their crosswalk zone;
* the ego's acceleration is jerk-limited (rate-limited IDM command) and clipped to comfortable bounds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.scenarios.synthetic_maps import ConflictTable, Control, SyntheticMap
from gcpgp_opt.types import DT_S, AgentType, FloatArray, VehicleParameters

PATH_STEP_M = 0.5
"""[m] uniform resampling step of vehicle paths."""

EGO_PARAMS = VehicleParameters()

# curvature-envelope design limits (comfort bounds: |yaw rate| < 0.95, |yaw acc| < 1.93, |lat acc| < 4.89)
_YAW_RATE_DESIGN = 0.5  # [rad/s]
_YAW_ACC_DESIGN = 0.9  # [rad/s^2]  (v^2 |dkappa/ds|)
_LAT_ACC_DESIGN = 2.2  # [m/s^2]
_ENV_DECEL = 1.0  # [m/s^2] braking envelope towards curves
_EGO_ENV_DECEL = 0.8  # [m/s^2] the ego's braking envelope towards curves (reached under its jerk limit)
_EGO_CURVE_LOOKAHEAD_S = 1.5  # [s] the ego reads its curve envelope this far ahead (jerk ramp + margin)
_EGO_CURVE_GAIN_S = 0.6  # [s] time constant of the ego's curve-speed tracking (hard cap on the IDM command)
_AGENT_EGO_EXTRA_GAP_S = 1.0  # [s] extra junction gap agents keep to the ego (TTC of the expert)
_EGO_CURVE_MARGIN = 0.92  # design the ego envelope slightly inside its lateral limit (tracking lag, smoothing)
_LIMIT_DECEL = 0.8  # [m/s^2] braking envelope towards lower speed limits
_EGO_DECEL_MAX = 3.6  # [m/s^2] ego hard clip (comfort bound -4.05 after smoothing)
_EGO_JERK_EMERGENCY = 3.0  # [m/s^3]


@dataclass(frozen=True)
class DriverStyle:
    """A driver's longitudinal/lateral style (drawn per scenario for the ego, per vehicle for agents).

    Attributes:
        speed_factor: desired speed / lane speed limit.
        headway_s: [s] IDM time headway T.
        min_gap_m: [m] IDM standstill gap s0.
        accel_max: [m/s^2] IDM maximum acceleration.
        decel_comf: [m/s^2] IDM comfortable deceleration b.
        jerk_max: [m/s^3] acceleration rate limit (ego only; agents are not jerk limited).
        gap_accept_s: [s] time gap accepted at junctions (before/after a conflicting vehicle).
        curve_factor: scale of the curvature speed envelope (agents; the ego uses ``lat_acc_max``).
        lane_change_s: [s] duration of a lane-change blend.
        lat_acc_max: [m/s^2] lateral acceleration the driver accepts on curves (ego: its curve speed is capped
            at sqrt(lat_acc_max / |kappa|) ahead of time; human urban junction turns keep 1.5-3 m/s^2).
    """

    speed_factor: float
    headway_s: float
    min_gap_m: float
    accel_max: float
    decel_comf: float
    jerk_max: float
    gap_accept_s: float
    curve_factor: float
    lane_change_s: float
    lat_acc_max: float = _LAT_ACC_DESIGN

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"DriverStyle.{name} must be positive and finite, got {v}")

    @classmethod
    def sample_ego(cls, rng: np.random.Generator) -> DriverStyle:
        """A human-like expert: never faster than the limit, comfortable, varied."""
        return cls(
            speed_factor=float(rng.uniform(0.82, 0.98)),
            headway_s=float(rng.uniform(1.6, 2.4)),
            min_gap_m=float(rng.uniform(2.5, 4.0)),
            accel_max=float(rng.uniform(0.9, 1.8)),
            decel_comf=float(rng.uniform(1.5, 2.5)),
            jerk_max=float(rng.uniform(1.2, 2.2)),
            gap_accept_s=float(rng.uniform(2.4, 3.4)),
            curve_factor=float(rng.uniform(0.8, 1.0)),
            lane_change_s=float(rng.uniform(4.5, 6.5)),
            lat_acc_max=float(rng.uniform(1.5, 2.5)),
        )

    @classmethod
    def sample_agent(cls, rng: np.random.Generator) -> DriverStyle:
        return cls(
            speed_factor=float(rng.uniform(0.85, 1.08)),
            headway_s=float(rng.uniform(1.0, 1.8)),
            min_gap_m=float(rng.uniform(1.5, 2.5)),
            accel_max=float(rng.uniform(1.0, 2.2)),
            decel_comf=float(rng.uniform(1.5, 2.8)),
            jerk_max=50.0,
            gap_accept_s=float(rng.uniform(1.5, 2.8)),
            curve_factor=float(rng.uniform(0.9, 1.15)),
            lane_change_s=float(rng.uniform(3.5, 5.0)),
        )

    def to_dict(self) -> dict[str, float]:
        return {k: round(float(getattr(self, k)), 4) for k in self.__dataclass_fields__}


# ---------------------------------------------------------------------------------------------- paths
class PathTable:
    """Lane chains resampled uniformly (0.5 m) and padded into (n_paths, P_max) arrays.

    Arrays: ``x, y, h`` (unwrapped heading [rad]), ``kappa`` [1/m], ``limit`` [m/s], ``env_c`` (curvature
    speed envelope [m/s]), ``env_l`` (speed-limit braking envelope [m/s]), ``length`` (n_paths,) [m],
    ``lane_off`` (n_paths, n_lanes + 1) start arc length of each lane on each path (NaN if absent; the last
    column is an always-NaN sentinel), ``seq`` / ``seq_off`` lane order per path.
    """

    def __init__(self, graph: LaneGraph) -> None:
        self.graph = graph
        self.paths: list[tuple[str, ...]] = []
        self._ids: dict[tuple[str, ...], int] = {}

    def add(self, lanes: tuple[str, ...]) -> int:
        if lanes not in self._ids:
            self._ids[lanes] = len(self.paths)
            self.paths.append(lanes)
        return self._ids[lanes]

    def id_of(self, lanes: tuple[str, ...]) -> int:
        return self._ids[lanes]

    def finalize(self, ego_lat_acc: float = _LAT_ACC_DESIGN) -> None:
        """Resample every path; ``ego_lat_acc`` [m/s^2] is the ego's curve limit (array ``env_e``)."""
        if not (np.isfinite(ego_lat_acc) and ego_lat_acc > 0):
            raise ValueError(f"ego_lat_acc must be positive, got {ego_lat_acc}")
        g = self.graph
        n_l = len(g.lane_ids)
        lane_len = {lid: g.lanes[lid].length for lid in g.lane_ids}
        lane_lim = {lid: g.speed_limit(lid) or 15.0 for lid in g.lane_ids}
        geoms = [_resample(g, lanes, lane_len, lane_lim, ego_lat_acc) for lanes in self.paths]
        p_max = max(len(gm.x) for gm in geoms) + 2
        n_p = len(geoms)
        self.x = np.zeros((n_p, p_max))
        self.y = np.zeros((n_p, p_max))
        self.h = np.zeros((n_p, p_max))
        self.kappa = np.zeros((n_p, p_max))
        self.limit = np.zeros((n_p, p_max))
        self.env_c = np.zeros((n_p, p_max))
        self.env_l = np.zeros((n_p, p_max))
        self.env_e = np.zeros((n_p, p_max))
        self.length = np.zeros(n_p)
        self.lane_off = np.full((n_p, n_l + 1), np.nan)
        k_max = max(len(gm.lanes) for gm in geoms)
        self.seq = np.full((n_p, k_max), n_l, np.int64)
        self.seq_off = np.full((n_p, k_max + 1), np.inf)
        for i, gm in enumerate(geoms):
            n = len(gm.x)
            for arr, src in (
                (self.x, gm.x),
                (self.y, gm.y),
                (self.h, gm.h),
                (self.kappa, gm.kappa),
                (self.limit, gm.limit),
                (self.env_c, gm.env_c),
                (self.env_l, gm.env_l),
                (self.env_e, gm.env_e),
            ):
                arr[i, :n] = src
                arr[i, n:] = src[-1]
            self.length[i] = gm.length
            idx = [g.lane_index[lid] for lid in gm.lanes]
            offs = gm.offs
            self.lane_off[i, idx] = offs[:-1]
            self.seq[i, : len(idx)] = idx
            self.seq_off[i, : len(offs)] = offs
        self.p_max = p_max
        self.n_lanes = n_l
        self._seq_end = np.ascontiguousarray(self.seq_off[:, 1:])

    def sample(self, pid: np.ndarray, s: np.ndarray, arr: np.ndarray) -> np.ndarray:
        """Linear interpolation of a per-path array at arc lengths s (vectorised over vehicles)."""
        f = np.maximum(s, 0.0) * (1.0 / PATH_STEP_M)
        i0 = np.minimum(f.astype(np.int64), self.p_max - 2)
        w = np.minimum(f - i0, 1.0)
        flat = arr.reshape(arr.shape[0] * arr.shape[1], *arr.shape[2:])  # (n_paths * P_max, ...) view
        idx = pid * arr.shape[1] + i0
        if arr.ndim == 3:
            w = w[..., None]
        return flat.take(idx, axis=0) * (1.0 - w) + flat.take(idx + 1, axis=0) * w

    @property
    def stacked(self) -> np.ndarray:
        """(n_paths, P_max, 8): x, y, h, env_l, env_c, kappa, dkappa/ds, env_e (one gather per step)."""
        if not hasattr(self, "_stacked"):
            dk = np.gradient(self.kappa, PATH_STEP_M, axis=1)
            self._stacked = np.stack(
                [self.x, self.y, self.h, self.env_l, self.env_c, self.kappa, dk, self.env_e], axis=-1
            )
        return self._stacked

    def lane_at(self, pid: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Global lane index and lane-local arc length at path arc length s."""
        k = self.seq.shape[1]
        ends = self._seq_end.take(pid, axis=0)  # (N, K) lane end offsets
        m = np.minimum((ends <= s[:, None]).sum(axis=1), k - 1)
        lane = self.seq.ravel().take(pid * k + m)
        loc = s - self.seq_off.ravel().take(pid * (k + 1) + m)
        return lane, loc


@dataclass(frozen=True)
class _PathSamples:
    """One lane chain resampled every ``PATH_STEP_M`` (P samples).

    Attributes:
        lanes: the lane chain.
        x, y: (P,) [m] centreline; ``h`` (P,) [rad] unwrapped heading; ``kappa`` (P,) [1/m] curvature.
        limit: (P,) [m/s] speed limit.
        env_c, env_l, env_e: (P,) [m/s] curve, speed-limit and the ego's curve braking envelopes.
        length: [m] arc length of the last sample.
        offs: (len(lanes) + 1,) [m] start arc length of every lane, then the chain's end.
    """

    lanes: tuple[str, ...]
    x: FloatArray
    y: FloatArray
    h: FloatArray
    kappa: FloatArray
    limit: FloatArray
    env_c: FloatArray
    env_l: FloatArray
    env_e: FloatArray
    length: float
    offs: FloatArray


def _resample(
    g: LaneGraph, lanes: tuple[str, ...], lane_len: dict[str, float], lane_lim: dict[str, float], ego_lat_acc: float
) -> _PathSamples:
    """Resample a lane chain (``lane_len`` / ``lane_lim``: [m] length and [m/s] speed limit of every lane;
    ``ego_lat_acc`` [m/s^2] the ego's curve limit)."""
    pts = g.concatenate_centerlines(lanes)
    d = np.diff(pts, axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    keep = np.concatenate([[True], seg > 1e-6])
    pts = pts[keep]
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    hx, hy = _gradient(pts.T, cum)  # = np.gradient(pts[:, 0], cum), np.gradient(pts[:, 1], cum)
    h = np.unwrap(np.arctan2(hy, hx))
    n = int(np.floor(cum[-1] / PATH_STEP_M)) + 1
    sq = np.arange(n) * PATH_STEP_M
    x = np.interp(sq, cum, pts[:, 0])
    y = np.interp(sq, cum, pts[:, 1])
    hh = np.interp(sq, cum, h)
    kap = _gradient_uniform(hh, PATH_STEP_M)
    # light smoothing of the numerical curvature (vertex-spacing changes at lane joints)
    kap = np.convolve(np.pad(kap, 2, mode="edge"), np.ones(5) / 5.0, mode="valid")
    lens = np.array([lane_len[lid] for lid in lanes])
    offs = np.concatenate([[0.0], np.cumsum(lens)])
    lane_at = np.clip(np.searchsorted(offs, sq, side="right") - 1, 0, len(lanes) - 1)
    lims = np.array([lane_lim[lid] for lid in lanes])[lane_at]
    dk = np.abs(_gradient_uniform(kap, PATH_STEP_M))
    with np.errstate(divide="ignore"):
        vc = np.minimum.reduce(
            [
                np.sqrt(_LAT_ACC_DESIGN / np.maximum(np.abs(kap), 1e-9)),
                _YAW_RATE_DESIGN / np.maximum(np.abs(kap), 1e-9),
                np.sqrt(_YAW_ACC_DESIGN / np.maximum(dk, 1e-9)),
                np.full(n, 40.0),
            ]
        )
    env_c = _braking_envelope(vc, sq, _ENV_DECEL)
    with np.errstate(divide="ignore"):
        ve = np.minimum(vc, np.sqrt(_EGO_CURVE_MARGIN * ego_lat_acc / np.maximum(np.abs(kap), 1e-9)))
    env_e = _braking_envelope(ve, sq, _EGO_ENV_DECEL)
    env_l = _braking_envelope(lims, sq, _LIMIT_DECEL)
    return _PathSamples(
        lanes=lanes,
        x=x,
        y=y,
        h=hh,
        kappa=kap,
        limit=lims,
        env_c=env_c,
        env_l=env_l,
        env_e=env_e,
        length=float(sq[-1]),
        offs=offs,
    )


def _gradient_uniform(f: FloatArray, h: float) -> FloatArray:
    """``np.gradient(f, h)`` of a 1-D array (same formulas: central inside, one-sided at the ends)."""
    if len(f) < 2:
        raise ValueError("gradient needs at least 2 samples")
    out = np.empty_like(f)
    out[1:-1] = (f[2:] - f[:-2]) / (2.0 * h)
    out[0] = (f[1] - f[0]) / h
    out[-1] = (f[-1] - f[-2]) / h
    return out


def _gradient(f: FloatArray, x: FloatArray) -> FloatArray:
    """``np.gradient(f_k, x)`` for every row f_k of (K, P) ``f`` at sample positions x (P,) (numpy's formulas,
    including its reduction to the uniform case for constant spacing; the coefficients are shared by the rows)."""
    if f.shape[-1] < 2 or x.shape != f.shape[-1:]:
        raise ValueError("gradient needs at least 2 samples and one position per sample")
    dx = np.diff(x)
    if (dx == dx[0]).all():
        return np.stack([_gradient_uniform(fk, float(dx[0])) for fk in f])
    out = np.empty_like(f)
    dx1 = dx[0:-1]
    dx2 = dx[1:]
    a = -(dx2) / (dx1 * (dx1 + dx2))
    b = (dx2 - dx1) / (dx1 * dx2)
    c = dx1 / (dx2 * (dx1 + dx2))
    out[:, 1:-1] = a * f[:, :-2] + b * f[:, 1:-1] + c * f[:, 2:]
    out[:, 0] = (f[:, 1] - f[:, 0]) / dx[0]
    out[:, -1] = (f[:, -1] - f[:, -2]) / dx[-1]
    return out


def _braking_envelope(vmax: np.ndarray, s: np.ndarray, decel: float) -> FloatArray:
    """V(s) = min_{s' >= s} sqrt(vmax(s')^2 + 2 decel (s' - s)) (vectorised reverse cumulative minimum)."""
    q = vmax**2 + 2.0 * decel * s
    rc = np.minimum.accumulate(q[::-1])[::-1]
    return np.sqrt(np.maximum(rc - 2.0 * decel * s, 0.0))


def _travel_time(d: FloatArray, v: FloatArray, a: FloatArray, vmax: FloatArray) -> FloatArray:
    """[s] time to cover d >= 0 [m] from speed v accelerating at a up to vmax (vectorised)."""
    d = np.maximum(d, 0.0)
    v = np.maximum(v, 0.0)
    vmax = np.maximum(np.maximum(vmax, v), 1e-3)
    a = np.maximum(a, 1e-3)
    v2 = v * v
    d1 = (vmax * vmax - v2) / (2.0 * a)
    t_acc = (np.sqrt(v2 + 2.0 * a * np.minimum(d, d1)) - v) / a
    return t_acc + np.maximum(d - d1, 0.0) / vmax


def _idm(
    v: FloatArray,
    v0: FloatArray,
    gap: FloatArray,
    v_lead: FloatArray,
    s0: FloatArray,
    t_h: FloatArray,
    a_max: FloatArray,
    b: FloatArray,
) -> FloatArray:
    """IDM acceleration (same equation as :func:`gcpgp_opt.sim.idm.idm_acceleration`, exponent 4) with
    per-vehicle parameters broadcast against (N, K) obstacle arrays; returns the min over obstacles (N,)."""
    vv = v[:, None]
    s0 = s0 if s0.ndim == 2 else s0[:, None]
    t_h = t_h if t_h.ndim == 2 else t_h[:, None]
    s_star = s0 + vv * t_h + vv * (vv - v_lead) / (2.0 * np.sqrt(a_max * b))[:, None]
    s_star = np.maximum(s_star, 0.0)
    free = 1.0 - (np.maximum(v, 0.0) / np.maximum(v0, 1e-3)) ** 4
    g = np.maximum(gap, 1e-2)
    inter = np.where(np.isfinite(gap), (s_star / g) ** 2, 0.0)
    return np.min(a_max[:, None] * (free[:, None] - inter), axis=1)


def _idm2(
    v: FloatArray,
    v0: FloatArray,
    gap_lead: FloatArray,
    v_lead: FloatArray,
    gap_static: FloatArray,
    s0: FloatArray,
    t_h: FloatArray,
    a_max: FloatArray,
    sq: FloatArray,
    t_h_static: FloatArray,
) -> FloatArray:
    """IDM (exponent 4) against the leader and against the nearest static obstacle (stop line, conflict zone,
    crosswalk: standstill gap 1 m, headway ``t_h_static`` = min(t_h, 0.6 s), so vehicles stop close to the
    line), min of both. ``sq`` = 2 sqrt(a_max b) per vehicle (precomputed per fleet, like ``t_h_static``);
    the caller ignores invalid-value warnings (NaN gaps)."""
    free = 1.0 - (np.maximum(v, 0.0) / np.maximum(v0, 1e-3)) ** 4
    s_l = np.maximum(s0 + v * t_h + v * (v - v_lead) / sq, 0.0)
    s_s = np.maximum(1.0 + v * t_h_static + v * v / sq, 0.0)
    i_l = np.where(np.isfinite(gap_lead), (s_l / np.maximum(gap_lead, 1e-2)) ** 2, 0.0)
    i_s = np.where(np.isfinite(gap_static), (s_s / np.maximum(gap_static, 1e-2)) ** 2, 0.0)
    return a_max * (free - np.maximum(i_l, i_s))


# ---------------------------------------------------------------------------------------------- spec/result
@dataclass(frozen=True)
class EgoPlan:
    """What the scenario wants from the ego expert.

    Attributes:
        lanes: the ego's lane chain (from its start lane to the map boundary).
        s0: [m] rear-axle arc length on ``lanes`` at simulation start.
        v0: [m/s] initial speed.
        style: driver style.
        lane_change_to: for changing_lane, the lane chain of the target lane (parallel to ``lanes``).
        lane_change_after_s: [s] earliest lane-change time relative to iteration 0.
    """

    lanes: tuple[str, ...]
    s0: float
    v0: float
    style: DriverStyle
    lane_change_to: tuple[str, ...] | None = None
    lane_change_after_s: float = 0.0


@dataclass(frozen=True)
class TrafficSpec:
    """Traffic set-up for one simulation.

    Attributes:
        density_per_m: initial vehicle density per lane [1/m].
        inflow_per_s: vehicle inflow per entry lane [1/s].
        num_pedestrians: pedestrians that appear at crosswalk curbs.
        signal_offset_s: [s] signal-plan offset (cycle time at iteration 0).
        warmup_steps: steps simulated before the recorded window.
        num_steps: recorded steps T.
        num_history: steps before iteration 0 in the recorded window.
        lead_vehicle: place a (slower) leader ahead of the ego (following_lane).
        avoid_ego_radius_m: no initial agent within this distance of the ego on its lane chain.
    """

    density_per_m: float
    inflow_per_s: float
    num_pedestrians: int
    signal_offset_s: float
    warmup_steps: int
    num_steps: int
    num_history: int
    lead_vehicle: bool = False
    avoid_ego_radius_m: float = 12.0


@dataclass(frozen=True)
class SimResult:
    """Recorded simulation (recorded window only, T steps).

    Attributes:
        ego_s, ego_v, ego_a, ego_d, ego_ddds: (T,) ego rear-axle arc length [m] on its path, speed [m/s],
            acceleration [m/s^2], lateral offset [m] and its s-derivative.
        ego_pid: (T,) path id of the ego at each step (changes at a lane change).
        ego_x, ego_y, ego_heading: (T,) rear-axle pose.
        agent_*: (N, T) vehicle + pedestrian tracks (box centres), ``agent_type`` (N,).
        tl_status: (C, T) connector statuses (signalised maps; else (0, T)).
        ego_lane_change_k: recorded step where the ego's lane change began (-1: none).
        ego_leader_gap: (T,) [m] gap to the ego's lane leader (inf: none).
        paths: the path table (for lane lookups).
        ego_path_lanes: lane chains of the ego (before / after the lane change).
    """

    ego_s: FloatArray
    ego_v: FloatArray
    ego_a: FloatArray
    ego_d: FloatArray
    ego_ddds: FloatArray
    ego_pid: np.ndarray
    ego_x: FloatArray
    ego_y: FloatArray
    ego_heading: FloatArray
    agent_type: np.ndarray
    agent_x: FloatArray
    agent_y: FloatArray
    agent_heading: FloatArray
    agent_v: FloatArray
    agent_length: FloatArray
    agent_width: FloatArray
    agent_valid: np.ndarray
    tl_status: np.ndarray
    ego_lane_change_k: int
    ego_leader_gap: FloatArray
    paths: PathTable
    ego_path_lanes: tuple[tuple[str, ...], ...]
    counters: dict[str, int] = field(default_factory=dict)


def _quintic(sig: FloatArray) -> tuple[FloatArray, FloatArray]:
    s = np.clip(sig, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2), 30 * s**2 * (1 - s) ** 2


# ---------------------------------------------------------------------------------------------- simulation
def simulate(
    smap: SyntheticMap,
    conflicts: ConflictTable | None,
    ego: EgoPlan,
    spec: TrafficSpec,
    rng: np.random.Generator,
    monitor: Callable[[SimResult], None] | None = None,
    checkpoints: Sequence[int] = (),
) -> SimResult:
    """Run the traffic + ego simulation; see the module docstring for the model.

    Args:
        monitor: called with the recorded prefix (a :class:`SimResult` of the first ``n`` recorded steps,
            the same values the full result holds for those steps) after recorded step ``n - 1`` has been
            simulated, for every ``n`` in ``checkpoints``; it may raise to abort the simulation early (the
            generator rejects attempts as soon as their fate is known). It never changes the simulation.
        checkpoints: recorded prefix lengths ``n`` (1 .. ``spec.num_steps``) at which ``monitor`` is called.
    """
    # NaN comparisons (absent lanes / conflict zones) are part of the model: one errstate for the whole run
    with np.errstate(invalid="ignore"):
        return _simulate(smap, conflicts, ego, spec, rng, monitor, checkpoints)


@dataclass(frozen=True)
class _Paths:
    """The paths vehicles drive on and what the simulation looks up on them."""

    table: PathTable
    route_choices: dict[int, list[int]]  # entry chain index -> path ids
    full_of: dict[str, int]  # lane id -> path id of the full lane chain through it (lane-change targets)
    ego_pid0: int  # the ego's path
    lc_pid: int  # the ego's lane-change target path (-1: none)
    path_conn: np.ndarray  # (n_paths,) connector index of each path (-1: none)
    path_c0: np.ndarray  # (n_paths,) [m] arc length where that connector starts (inf: none)
    path_c1: np.ndarray  # (n_paths,) [m] and where it ends


def _build_paths(smap: SyntheticMap, ego: EgoPlan) -> _Paths:
    """Every entry chain through every connector, every exit chain, the full lane chains and the ego's paths."""
    g = smap.graph
    paths = PathTable(g)
    conn_index = smap.connector_index
    route_choices: dict[int, list[int]] = {}  # entry chain index -> path ids
    for ci, chain in enumerate(smap.entry_chains):
        last = g.lanes[chain[-1]]
        if last.successors and smap.connectors:
            ids = []
            for c in last.successors:
                dst = g.lanes[c].successors[0]
                ids.append(paths.add((*chain, c, *smap.exit_chains[dst])))
            route_choices[ci] = ids
        else:
            route_choices[ci] = [paths.add(tuple(chain))]
    # full lane chains (no suffixes): lane changes switch to the full chain of the neighbour lane
    full_chains = [
        ch
        for lid, ch in smap.exit_chains.items()
        if not g.lanes[lid].predecessors or g.lanes[g.lanes[lid].predecessors[0]].is_connector
    ]
    for ch in full_chains:
        paths.add(ch)
    ego_pid0 = paths.add(ego.lanes)
    lc_pid = paths.add(ego.lane_change_to) if ego.lane_change_to is not None else -1
    paths.finalize(ego_lat_acc=ego.style.lat_acc_max)
    n_paths = len(paths.paths)
    full_of: dict[str, int] = {}
    for ch in full_chains:
        pid_ch = paths.id_of(ch)
        for lid in ch:
            full_of[lid] = pid_ch
    # connector of each path (index, arc length where it starts and ends)
    path_conn = np.full(n_paths, -1, np.int64)
    path_c0 = np.full(n_paths, np.inf)
    path_c1 = np.full(n_paths, np.inf)
    for pi, lanes in enumerate(paths.paths):
        for lid in lanes:
            if lid in conn_index:
                path_conn[pi] = conn_index[lid]
                off = paths.lane_off[pi, g.lane_index[lid]]
                path_c0[pi] = off
                path_c1[pi] = off + g.lanes[lid].length
    return _Paths(
        table=paths,
        route_choices=route_choices,
        full_of=full_of,
        ego_pid0=ego_pid0,
        lc_pid=lc_pid,
        path_conn=path_conn,
        path_c0=path_c0,
        path_c1=path_c1,
    )


@dataclass(frozen=True)
class _ConflictTables:
    """The connector conflict tables padded with a NaN row / column (kind: -1) for "no connector"."""

    c_in: np.ndarray
    c_out: np.ndarray
    kind: np.ndarray
    w_in: np.ndarray
    w_out: np.ndarray
    w_lo: np.ndarray
    w_hi: np.ndarray


def _conflict_tables(conflicts: ConflictTable | None, n_conn: int, n_crosswalks: int) -> _ConflictTables:
    if conflicts is not None and n_conn:
        return _ConflictTables(
            np.pad(conflicts.c_in, ((0, 1), (0, 1)), constant_values=np.nan),
            np.pad(conflicts.c_out, ((0, 1), (0, 1)), constant_values=np.nan),
            np.pad(conflicts.kind, ((0, 1), (0, 1)), constant_values=-1),
            np.pad(conflicts.w_in, ((0, 1), (0, 0)), constant_values=np.nan),
            np.pad(conflicts.w_out, ((0, 1), (0, 0)), constant_values=np.nan),
            np.pad(conflicts.w_lo, ((0, 1), (0, 0)), constant_values=np.nan),
            np.pad(conflicts.w_hi, ((0, 1), (0, 0)), constant_values=np.nan),
        )
    nan = np.full((1, 1), np.nan)
    walks = np.full((1, max(n_crosswalks, 1)), np.nan)
    return _ConflictTables(nan, nan, np.full((1, 1), -1), walks, walks, walks, walks)


@dataclass(frozen=True)
class _InitialFleet:
    """Every vehicle of a run (ego first, then initial agents, a lead vehicle, inflow agents) as fleet arrays."""

    arrays: dict[str, np.ndarray]  # (n_all,) per field, the keys of the simulation's fleet
    spawn_k: np.ndarray  # (n_all,) step at which each vehicle enters (0: present from the start)
    length: np.ndarray  # (n_all,) [m] (the array of arrays["length"])
    width: np.ndarray  # (n_all,) [m]


_NearEgo = Callable[[int, float, float], bool]


@dataclass
class _FleetDraft:
    """The vehicles of a run as they are sampled (ego first), one list entry per vehicle."""

    pid: list[int] = field(default_factory=list)  # path
    s: list[float] = field(default_factory=list)  # [m] arc length on the path
    v: list[float] = field(default_factory=list)  # [m/s]
    spawn: list[int] = field(default_factory=list)  # step at which the vehicle enters (0: from the start)
    styles: list[DriverStyle] = field(default_factory=list)
    lengths: list[float] = field(default_factory=list)  # [m]
    widths: list[float] = field(default_factory=list)  # [m]

    def add(self, pid: int, s: float, v: float, spawn: int, style: DriverStyle, length: float, width: float) -> None:
        self.pid.append(pid)
        self.s.append(s)
        self.v.append(v)
        self.spawn.append(spawn)
        self.styles.append(style)
        self.lengths.append(length)
        self.widths.append(width)


def _near_ego_test(ego: EgoPlan, spec: TrafficSpec, ps: _Paths) -> _NearEgo:
    """``near(pid, s, length)``: a vehicle of that length at arc length s on path pid would be within the exclusion
    radius around the ego (on the ego's lane chain or its lane-change target chain)."""
    paths = ps.table
    ego_front0 = ego.s0 + EGO_PARAMS.front_length
    ego_rear0 = ego.s0 - EGO_PARAMS.rear_length
    # ego position in lane terms for exclusion of initial agents around it
    ego_off = paths.lane_off[ps.ego_pid0]
    lc_off = paths.lane_off[ps.lc_pid] if ps.lc_pid >= 0 else None

    def _near_ego(pid: int, s: float, length: float) -> bool:
        lane, loc = paths.lane_at(np.array([pid]), np.array([s]))
        li = int(lane[0])
        r = spec.avoid_ego_radius_m + ego.v0 * 1.2
        for off in (ego_off, lc_off):
            if off is None or not np.isfinite(off[li]):
                continue
            pos = off[li] + float(loc[0])
            if ego_rear0 - r - length / 2 < pos < ego_front0 + r + length / 2:
                return True
        return False

    return _near_ego


def _entry_agents(
    smap: SyntheticMap, spec: TrafficSpec, rng: np.random.Generator, ps: _Paths, near: _NearEgo, draft: _FleetDraft
) -> None:
    """Initial vehicles over the first part of every entry chain (up to the stop line / road end)."""
    paths, route_choices, path_c0 = ps.table, ps.route_choices, ps.path_c0
    for ci in range(len(smap.entry_chains)):
        for pid in route_choices[ci][:1]:
            length = paths.length[pid]
            stop_at = path_c0[pid] if np.isfinite(path_c0[pid]) else length - 30.0
            s = float(rng.uniform(3.0, 25.0))
            while s < stop_at - 6.0:
                route_pid = int(rng.choice(route_choices[ci]))
                st = DriverStyle.sample_agent(rng)
                ln = float(rng.uniform(4.2, 5.4))
                if not near(route_pid, s, ln):
                    v = float(rng.uniform(0.6, 1.0)) * float(paths.limit[route_pid, 0]) * st.speed_factor
                    draft.add(route_pid, s, v, 0, st, ln, float(rng.uniform(1.8, 2.1)))
                s += ln + float(rng.exponential(1.0 / spec.density_per_m)) + 8.0


def _exit_agents(
    smap: SyntheticMap, spec: TrafficSpec, rng: np.random.Generator, ps: _Paths, near: _NearEgo, draft: _FleetDraft
) -> None:
    """Vehicles already on the first segments of the exit chains (junction maps)."""
    g, paths = smap.graph, ps.table
    if not smap.connectors:
        return
    for lid, ch in smap.exit_chains.items():
        if g.lanes[lid].predecessors and not g.lanes[g.lanes[lid].predecessors[0]].is_connector:
            continue
        pid = paths.id_of(ch)
        s = float(rng.uniform(10.0, 40.0))
        while s < min(paths.length[pid] - 20.0, 160.0):
            st = DriverStyle.sample_agent(rng)
            ln = float(rng.uniform(4.2, 5.4))
            if not near(pid, s, ln):
                v = float(rng.uniform(0.7, 1.0)) * float(paths.limit[pid, 0]) * st.speed_factor
                draft.add(pid, s, v, 0, st, ln, float(rng.uniform(1.8, 2.1)))
            s += ln + float(rng.exponential(1.0 / spec.density_per_m)) + 8.0


def _lead_agent(ego: EgoPlan, rng: np.random.Generator, ps: _Paths, draft: _FleetDraft) -> None:
    """A slower leader ahead of the ego (following_lane)."""
    st = DriverStyle.sample_agent(rng)
    st = DriverStyle(**{**st.__dict__, "speed_factor": float(rng.uniform(0.6, 0.85))})
    ln = float(rng.uniform(4.3, 5.2))
    gap = ego.v0 * ego.style.headway_s + ego.style.min_gap_m + float(rng.uniform(2.0, 15.0))
    s = ego.s0 + EGO_PARAMS.front_length + gap + ln / 2
    v = ego.v0 * float(rng.uniform(0.8, 1.0))
    draft.add(ps.ego_pid0, s, v, 0, st, ln, float(rng.uniform(1.8, 2.1)))


def _inflow_agents(
    smap: SyntheticMap, spec: TrafficSpec, rng: np.random.Generator, ps: _Paths, k_total: int, draft: _FleetDraft
) -> None:
    """Vehicles entering at the start of every entry chain over the run (exponential headways + 1.5 s)."""
    dt, paths, route_choices = DT_S, ps.table, ps.route_choices
    for ci in range(len(smap.entry_chains)):
        t = float(rng.exponential(1.0 / spec.inflow_per_s))
        while t < k_total * dt:
            st = DriverStyle.sample_agent(rng)
            route_pid = int(rng.choice(route_choices[ci]))
            v = float(paths.limit[route_pid, 0]) * st.speed_factor * 0.9
            draft.add(route_pid, 0.0, v, int(t / dt), st, float(rng.uniform(4.2, 5.4)), float(rng.uniform(1.8, 2.1)))
            t += float(rng.exponential(1.0 / spec.inflow_per_s)) + 1.5


def _initial_fleet(
    smap: SyntheticMap, ego: EgoPlan, spec: TrafficSpec, rng: np.random.Generator, ps: _Paths, k_total: int
) -> _InitialFleet:
    """Sample the agents around (not on) the ego, on exit chains, ahead of it and flowing in (draws from ``rng``)."""
    draft = _FleetDraft()
    draft.add(ps.ego_pid0, ego.s0, ego.v0, 0, ego.style, EGO_PARAMS.length, EGO_PARAMS.width)
    near = _near_ego_test(ego, spec, ps)
    _entry_agents(smap, spec, rng, ps, near, draft)
    _exit_agents(smap, spec, rng, ps, near, draft)
    if spec.lead_vehicle:
        _lead_agent(ego, rng, ps, draft)
    _inflow_agents(smap, spec, rng, ps, k_total, draft)
    return _fleet_arrays(draft, ps.table)


def _fleet_arrays(draft: _FleetDraft, paths: PathTable) -> _InitialFleet:
    """The sampled vehicles as fleet arrays (initial speeds capped by the curve envelope)."""
    styles = draft.styles
    n_all = len(draft.pid)
    length_all = np.array(draft.lengths)
    fleet_all: dict[str, np.ndarray] = {
        "gid": np.arange(n_all, dtype=np.int64),
        "pid": np.array(draft.pid, np.int64),
        "s": np.array(draft.s, np.float64),
        "v": np.array(draft.v, np.float64),
        "a": np.zeros(n_all),
        "length": length_all,
        "front_off": length_all / 2.0,
        "rear_off": length_all / 2.0,
        "f_speed": np.array([st.speed_factor for st in styles]),
        "t_h": np.array([st.headway_s for st in styles]),
        "s0g": np.array([st.min_gap_m for st in styles]),
        "a_max": np.array([st.accel_max for st in styles]),
        "b_comf": np.array([st.decel_comf for st in styles]),
        "gap_acc": np.array([st.gap_accept_s for st in styles]),
        "f_curve": np.array([st.curve_factor for st in styles]),
        "lc_dur": np.array([st.lane_change_s for st in styles]),
        "is_ego": np.arange(n_all) == 0,
        "lc_s0": np.zeros(n_all),
        "lc_len": np.zeros(n_all),
        "lc_d0": np.zeros(n_all),
        "src_pid": np.full(n_all, -1, np.int64),
        "src_shift": np.zeros(n_all),
        "crossed": np.zeros(n_all, bool),
        "go": np.zeros(n_all, bool),
        "commit_k": np.full(n_all, 1 << 40, np.int64),
        "stop_k": np.full(n_all, -1, np.int64),
        "last_mobil": np.full(n_all, -100, np.int64),
        "obs_gap": np.full(n_all, np.inf),
    }
    fleet_all["front_off"][0] = EGO_PARAMS.front_length
    fleet_all["rear_off"][0] = EGO_PARAMS.rear_length
    fleet_all["v"] = np.minimum(fleet_all["v"], paths.sample(fleet_all["pid"], fleet_all["s"], paths.env_c))
    return _InitialFleet(
        arrays=fleet_all, spawn_k=np.array(draft.spawn, np.int64), length=length_all, width=np.array(draft.widths)
    )


# ---------------------------------------------------------------------------------------------- run state
_BIG = 1e9  # [s] arrival time of a vehicle that has not stopped at its stop sign / never reaches a zone


@dataclass(frozen=True)
class _World:
    """What a run reads and never changes.

    Attributes:
        graph: the map's lane graph.
        ego: the ego plan.
        ps: the paths.
        conn_rank: (C + 1,) static priority rank of each connector (last entry: no connector).
        conn_stop: (C + 1,) bool: the connector has a stop line.
        stop_sign: (C + 1,) bool: that stop line is a stop sign.
        ct: the conflict tables (padded for "no connector").
        t_rel: (K,) [s] time of every simulated step relative to iteration 0.
        tl: (C, K) int8 connector signal status of every simulated step (0: green, 1: yellow).
        tl_p: (C + 1, K) int8 the same with a green row for "no connector".
        walk: (W, K) bool: pedestrians may start crossing crosswalk w at step k.
        is_signal: the junction is signalised.
        warmup: simulated steps before the recorded window.
        num_steps: recorded steps T.
    """

    graph: LaneGraph
    ego: EgoPlan
    ps: _Paths
    conn_rank: np.ndarray
    conn_stop: np.ndarray
    stop_sign: np.ndarray
    ct: _ConflictTables
    t_rel: np.ndarray
    tl: np.ndarray
    tl_p: np.ndarray
    walk: np.ndarray
    is_signal: bool
    warmup: int
    num_steps: int

    @property
    def k_total(self) -> int:
        """Simulated steps K (warm-up and recorded window)."""
        return self.warmup + self.num_steps


def _world(smap: SyntheticMap, conflicts: ConflictTable | None, ego: EgoPlan, spec: TrafficSpec) -> _World:
    ps = _build_paths(smap, ego)
    n_conn = len(smap.connectors)
    conn_rank = np.array([c.rank for c in smap.connectors] + [0], np.int64)
    conn_stop = np.array([c.stop_kind is not None for c in smap.connectors] + [False])
    stop_sign = np.array(
        [c.stop_kind is not None and c.stop_kind.name == "STOP_SIGN" for c in smap.connectors] + [False]
    )
    ct = _conflict_tables(conflicts, n_conn, len(smap.crosswalks))
    k_total = spec.warmup_steps + spec.num_steps
    t_rel = (np.arange(k_total) - spec.warmup_steps - spec.num_history) * DT_S
    if smap.signal is not None:
        tl = smap.signal.status(n_conn, t_rel, spec.signal_offset_s)
        walk = smap.signal.walk_allowed(len(smap.crosswalks), t_rel, spec.signal_offset_s)
    else:
        tl = np.zeros((n_conn, k_total), np.int8)
        walk = np.ones((len(smap.crosswalks), k_total), bool)
    tl_p = np.vstack([tl, np.zeros((1, k_total), np.int8)])
    is_signal = smap.control is Control.SIGNAL
    return _World(
        graph=smap.graph,
        ego=ego,
        ps=ps,
        conn_rank=conn_rank,
        conn_stop=conn_stop,
        stop_sign=stop_sign,
        ct=ct,
        t_rel=t_rel,
        tl=tl,
        tl_p=tl_p,
        walk=walk,
        is_signal=is_signal,
        warmup=spec.warmup_steps,
        num_steps=spec.num_steps,
    )


@dataclass
class _Pedestrians:
    """The P pedestrians of a run; ``u`` and ``state`` change every step.

    Attributes:
        cw: (P,) crosswalk index.
        direction: (P,) +1 / -1: walking along / against the crosswalk axis.
        speed: (P,) [m/s] walking speed.
        appear: (P,) step at which the pedestrian appears at the curb.
        cw_length: (P,) [m] length of its crosswalk.
        p0: (P, 2) [m] start of its crosswalk.
        axis: (P, 2) unit axis of its crosswalk.
        heading: (P,) [rad] walking heading.
        offset: (P, 2) [m] lateral offset from the crossing line.
        step: (P,) [m] signed walking distance per step.
        u: (P,) [m] position along the axis.
        state: (P,) 0: not yet there, 1: waiting, 2: walking, 3: gone.
    """

    cw: np.ndarray
    direction: np.ndarray
    speed: np.ndarray
    appear: np.ndarray
    cw_length: np.ndarray
    p0: np.ndarray
    axis: np.ndarray
    heading: np.ndarray
    offset: np.ndarray
    step: np.ndarray
    u: np.ndarray
    state: np.ndarray

    @property
    def n(self) -> int:
        return len(self.cw)


def _pedestrians(smap: SyntheticMap, spec: TrafficSpec, rng: np.random.Generator, k_total: int) -> _Pedestrians:
    """Pedestrians at the crosswalk curbs (draws from ``rng``; none on maps without crosswalks)."""
    cws = smap.crosswalks
    n_ped = spec.num_pedestrians if cws else 0
    ped_cw = rng.integers(0, max(len(cws), 1), n_ped)
    ped_dir = rng.choice([-1.0, 1.0], n_ped)
    ped_speed = rng.uniform(1.0, 1.6, n_ped)
    ped_jit = np.array([rng.uniform(-0.3, 0.3) * cws[c].width for c in ped_cw]) if n_ped else np.zeros(0)
    ped_appear = rng.integers(0, max(k_total - 60, 1), n_ped)
    ped_len = np.array([cws[c].length for c in ped_cw]) if n_ped else np.zeros(0)
    ped_u = np.where(ped_dir > 0, -0.5, ped_len + 0.5)
    if n_ped:
        cw_p0 = np.array([cws[c].p0 for c in ped_cw])
        ax = np.array([(cws[c].p1 - cws[c].p0) / cws[c].length for c in ped_cw])
    else:
        cw_p0 = ax = np.zeros((0, 2))
    nrm = np.stack([-ax[:, 1], ax[:, 0]], axis=-1) if n_ped else np.zeros((0, 2))
    heading = np.arctan2(ax[:, 1] * ped_dir, ax[:, 0] * ped_dir)
    return _Pedestrians(
        cw=ped_cw,
        direction=ped_dir,
        speed=ped_speed,
        appear=ped_appear,
        cw_length=ped_len,
        p0=cw_p0,
        axis=ax,
        heading=heading,
        offset=nrm * ped_jit[:, None],
        step=ped_dir * ped_speed * DT_S,
        u=ped_u,
        state=np.zeros(n_ped, np.int64),
    )


@dataclass
class _Recording:
    """The recorded window as it fills (T steps; vehicles by global id, row 0 the ego).

    Attributes:
        x, y, h, v: (n_all, T) [m], [m], [rad], [m/s] vehicle poses and speeds; ``valid`` (n_all, T) bool.
        length, width: (n_all,) [m] vehicle dimensions.
        ped_x, ped_y, ped_h, ped_v: (P, T) pedestrian poses and speeds; ``ped_valid`` (P, T) bool.
        ego: (T,) per key: arc length ``s`` [m], ``v`` [m/s], ``a`` [m/s^2], lateral offset ``d`` [m], its
            s-derivative ``ddds``, leader ``gap`` [m].
        ego_pid: (T,) path of the ego.
        ego_lc_k: recorded step where the ego's lane change began (-1: none).
        counters: MOBIL lane changes, spawned and culled vehicles.
    """

    x: FloatArray
    y: FloatArray
    h: FloatArray
    v: FloatArray
    valid: np.ndarray
    length: FloatArray
    width: FloatArray
    ped_x: FloatArray
    ped_y: FloatArray
    ped_h: FloatArray
    ped_v: FloatArray
    ped_valid: np.ndarray
    ego: dict[str, FloatArray]
    ego_pid: np.ndarray
    ego_lc_k: int = -1
    counters: dict[str, int] = field(default_factory=lambda: {"mobil_lane_changes": 0, "spawned": 0, "culled": 0})


def _recording(fleet: _InitialFleet, n_ped: int, T: int) -> _Recording:
    n_all = len(fleet.spawn_k)
    return _Recording(
        x=np.zeros((n_all, T)),
        y=np.zeros((n_all, T)),
        h=np.zeros((n_all, T)),
        v=np.zeros((n_all, T)),
        valid=np.zeros((n_all, T), bool),
        length=fleet.length,
        width=fleet.width,
        ped_x=np.zeros((n_ped, T)),
        ped_y=np.zeros((n_ped, T)),
        ped_h=np.zeros((n_ped, T)),
        ped_v=np.zeros((n_ped, T)),
        ped_valid=np.zeros((n_ped, T), bool),
        ego={key: np.zeros(T) for key in ("s", "v", "a", "d", "ddds", "gap")},
        ego_pid=np.zeros(T, np.int64),
    )


def _result(world: _World, rec: _Recording, nt: int) -> SimResult:
    """The recorded window's first ``nt`` steps (nt = T: the whole window)."""
    # agent tracks: vehicles (except the ego) then pedestrians; drop never-valid rows
    keep = np.nonzero(rec.valid[1:, :nt].any(axis=1))[0] + 1
    kp = np.nonzero(rec.ped_valid[:, :nt].any(axis=1))[0]
    agent_type = np.concatenate(
        [np.full(len(keep), int(AgentType.VEHICLE)), np.full(len(kp), int(AgentType.PEDESTRIAN))]
    ).astype(np.int64)
    cat = np.concatenate
    paths, lc_pid = world.ps.table, world.ps.lc_pid
    lanes_before = paths.paths[world.ps.ego_pid0]
    lanes_after = paths.paths[lc_pid] if (lc_pid >= 0 and rec.ego_lc_k >= 0) else None
    kw = world.warmup
    return SimResult(
        ego_s=rec.ego["s"][:nt],
        ego_v=rec.ego["v"][:nt],
        ego_a=rec.ego["a"][:nt],
        ego_d=rec.ego["d"][:nt],
        ego_ddds=rec.ego["ddds"][:nt],
        ego_pid=rec.ego_pid[:nt],
        ego_x=rec.x[0, :nt],
        ego_y=rec.y[0, :nt],
        ego_heading=rec.h[0, :nt],
        agent_type=agent_type,
        agent_x=cat([rec.x[keep, :nt], rec.ped_x[kp, :nt]]),
        agent_y=cat([rec.y[keep, :nt], rec.ped_y[kp, :nt]]),
        agent_heading=cat([rec.h[keep, :nt], rec.ped_h[kp, :nt]]),
        agent_v=cat([rec.v[keep, :nt], rec.ped_v[kp, :nt]]),
        agent_length=cat([np.repeat(rec.length[keep, None], nt, 1), np.full((len(kp), nt), 0.7)]),
        agent_width=cat([np.repeat(rec.width[keep, None], nt, 1), np.full((len(kp), nt), 0.7)]),
        agent_valid=cat([rec.valid[keep, :nt], rec.ped_valid[kp, :nt]]),
        tl_status=world.tl[:, kw : kw + nt],
        ego_lane_change_k=rec.ego_lc_k,
        ego_leader_gap=rec.ego["gap"][:nt],
        paths=paths,
        ego_path_lanes=(lanes_before,) if lanes_after is None else (lanes_before, lanes_after),
        counters=dict(rec.counters),
    )


@dataclass(frozen=True)
class _FleetConsts:
    """Constants of the n vehicles present (recomputed only when vehicles are added or removed).

    Attributes:
        version: the fleet version they belong to.
        rows: (n,) row indices.
        occ_j2, occ_j4: (2n,) / (4n,) vehicle of each occupancy point (2 or 4 points per vehicle).
        not_self2, not_self4: (n, 2n) / (n, 4n) bool: the point belongs to another vehicle than the row.
        half_l2, half_l4: (1, 2n) / (1, 4n) [m] half length of the vehicle of each point.
        idm_sq: (n,) [m/s^2] 2 sqrt(a_max b_comf).
        t_h_static: (n,) [s] IDM headway towards static obstacles.
        not_ego: (n,) bool.
        zeros: (n,) zeros.
        gid_mod: (n,) global id modulo 10 (the MOBIL stagger).
        row_of: (n_all,) row of each global id (-1: not present).
    """

    version: int
    rows: np.ndarray
    occ_j2: np.ndarray
    occ_j4: np.ndarray
    not_self2: np.ndarray
    not_self4: np.ndarray
    half_l2: np.ndarray
    half_l4: np.ndarray
    idm_sq: FloatArray
    t_h_static: FloatArray
    not_ego: np.ndarray
    zeros: FloatArray
    gid_mod: np.ndarray
    row_of: np.ndarray


def _fleet_consts(F: dict[str, np.ndarray], version: int, n_all: int) -> _FleetConsts:
    n = len(F["s"])
    rows = np.arange(n)
    occ_j2, occ_j4 = np.repeat(rows, 2), np.repeat(rows, 4)
    row_of = np.full(n_all, -1, np.int64)  # global id -> row
    row_of[F["gid"]] = rows
    return _FleetConsts(
        version=version,
        rows=rows,
        occ_j2=occ_j2,
        occ_j4=occ_j4,
        not_self2=occ_j2[None, :] != rows[:, None],
        not_self4=occ_j4[None, :] != rows[:, None],
        half_l2=(0.5 * F["length"][occ_j2])[None, :],
        half_l4=(0.5 * F["length"][occ_j4])[None, :],
        idm_sq=2.0 * np.sqrt(F["a_max"] * F["b_comf"]),
        t_h_static=np.minimum(F["t_h"], 0.6),
        not_ego=~F["is_ego"],
        zeros=np.zeros(n),
        gid_mod=F["gid"] % 10,
        row_of=row_of,
    )


@dataclass(frozen=True)
class _HeldDecisions:
    """The pairwise junction decisions of every vehicle (n_all,) by global id, held between full evaluations.

    Attributes:
        seen: step of the last full evaluation (-10: never).
        block: a conflicting vehicle blocks the zone; ``zone`` [m] the nearest blocked zone entry (from the
            connector start).
        block_p: pedestrians block a crosswalk zone; ``zone_p`` [m] its entry.
        follow_gid: global id of the aligned leader in a merge / diverge zone (-1: none); ``follow_off`` [m]
            the offset between the two connectors' zone coordinates.
    """

    seen: np.ndarray
    block: np.ndarray
    zone: FloatArray
    block_p: np.ndarray
    zone_p: FloatArray
    follow_gid: np.ndarray
    follow_off: FloatArray


def _held_decisions(n_all: int) -> _HeldDecisions:
    return _HeldDecisions(
        seen=np.full(n_all, -10, np.int64),
        block=np.zeros(n_all, bool),
        zone=np.full(n_all, np.inf),
        block_p=np.zeros(n_all, bool),
        zone_p=np.full(n_all, np.inf),
        follow_gid=np.full(n_all, -1, np.int64),
        follow_off=np.zeros(n_all),
    )


@dataclass(frozen=True)
class _Subset:
    """Constants of the junction subset J (vehicles before / on a connector) while it is unchanged (nj,).

    Attributes:
        key: fleet version and the subset's rows and paths.
        rj: (nj,) subset indices.
        cidx: (nj,) connector index.
        c0: (nj,) [m] connector start on the path.
        a_max: (nj,) [m/s^2].
        ego: (nj,) bool.
        b_stop: (nj,) [m/s^2] deceleration a vehicle still stops with for a light; ``two_b_stop`` twice that.
        stop_sign: (nj,) bool: the connector has a stop sign; ``not_sign`` its negation.
        has_line: (nj,) bool: the connector has a stop line.
        gid: (nj,) global ids.
        two_b_comf: (nj,) [m/s^2] twice the comfortable deceleration.
        half_len: (1, nj) [m] half vehicle length.
        rank: (nj,) static priority rank of the connector.
    """

    key: tuple[int, bytes, bytes]
    rj: np.ndarray
    cidx: np.ndarray
    c0: FloatArray
    a_max: FloatArray
    ego: np.ndarray
    b_stop: FloatArray
    two_b_stop: FloatArray
    stop_sign: np.ndarray
    not_sign: np.ndarray
    has_line: np.ndarray
    gid: np.ndarray
    two_b_comf: FloatArray
    half_len: FloatArray
    rank: np.ndarray

    @property
    def nj(self) -> int:
        return len(self.rj)


def _subset(world: _World, F: dict[str, np.ndarray], J: np.ndarray, key: tuple[int, bytes, bytes]) -> _Subset:
    pidJ = F["pid"][J]
    cidx = world.ps.path_conn[pidJ]
    ego_j = F["is_ego"][J]
    b_stop = np.where(ego_j, 2.8, 3.5)
    sk = world.stop_sign[cidx]
    return _Subset(
        key=key,
        rj=np.arange(len(J)),
        cidx=cidx,
        c0=world.ps.path_c0[pidJ],
        a_max=F["a_max"][J],
        ego=ego_j,
        b_stop=b_stop,
        two_b_stop=2.0 * b_stop,
        stop_sign=sk,
        not_sign=~sk,
        has_line=world.conn_stop[cidx],
        gid=F["gid"][J],
        two_b_comf=2.0 * F["b_comf"][J],
        half_len=0.5 * F["length"][J][None, :],
        rank=world.conn_rank[cidx],
    )


@dataclass(frozen=True)
class _Pairs:
    """Pairwise constants of the junction subset (nj, nj): row i, column j.

    Attributes:
        ZI, ZO: [m] entry / exit of the conflict zone on i's connector w.r.t. j (from the connector start);
            ``ZIj`` / ``ZOj`` their transposes (j's zone w.r.t. i).
        k_cross, k_merge: bool: the connectors cross / merge; ``cross_like`` either, ``same_dir`` merge or
            diverge.
        lower: bool: j has a lower subset index than i; ``not_same``: j is not i.
        gi: [s] i's accepted gap towards j.
    """

    ZI: FloatArray
    ZO: FloatArray
    ZIj: FloatArray
    ZOj: FloatArray
    k_cross: np.ndarray
    k_merge: np.ndarray
    cross_like: np.ndarray
    same_dir: np.ndarray
    lower: np.ndarray
    not_same: np.ndarray
    gi: FloatArray


def _pairs(world: _World, sub: _Subset, F: dict[str, np.ndarray], J: np.ndarray) -> _Pairs:
    cidx, rj, ego_j, ct = sub.cidx, sub.rj, sub.ego, world.ct
    ZI = ct.c_in[cidx[:, None], cidx[None, :]]  # zone on i's connector w.r.t. j (row i, column j)
    ZO = ct.c_out[cidx[:, None], cidx[None, :]]
    K = ct.kind[cidx[:, None], cidx[None, :]]
    k_cross = K == 0
    k_merge = K == 1
    # agents keep an extra margin to the (defensive, slower-reacting) ego expert
    gi = F["gap_acc"][J][:, None] + np.where(ego_j[None, :] & ~ego_j[:, None], _AGENT_EGO_EXTRA_GAP_S, 0.0)
    return _Pairs(
        ZI=ZI,
        ZO=ZO,
        ZIj=ZI.T,
        ZOj=ZO.T,
        k_cross=k_cross,
        k_merge=k_merge,
        cross_like=k_cross | k_merge,
        same_dir=k_merge | (K == 2),
        lower=rj[None, :] < rj[:, None],
        not_same=rj[None, :] != rj[:, None],
        gi=gi,
    )


@dataclass
class _JunctionCache:
    """The junction subset's constants, its pairwise and pedestrian tables filled when first needed."""

    sub: _Subset | None = None
    pairs: _Pairs | None = None
    walks: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None  # (nj, P) WI, WO, lo, hi


@dataclass
class _Run:
    """The state a run carries from step to step.

    Attributes:
        fleet: (n,) per field: the vehicles present (row 0 the ego; the keys of :class:`_InitialFleet`).
        pending: global ids of the vehicles not yet entered, by spawn step.
        spawn_k: spawn step of every global id.
        version: changes whenever vehicles are added or removed.
        consts: the constants of the current fleet.
        held: the held junction decisions.
        junction: the junction subset's cached tables.
        lc_waiting: the ego wants to change lanes but has no gap.
    """

    fleet: dict[str, np.ndarray]
    pending: list[int]
    spawn_k: list[int]
    held: _HeldDecisions
    version: int = 0
    consts: _FleetConsts | None = None
    junction: _JunctionCache = field(default_factory=_JunctionCache)
    lc_waiting: bool = False


def _run_state(fleet: _InitialFleet) -> _Run:
    init = fleet.spawn_k == 0
    F = {key: arr[init].copy() for key, arr in fleet.arrays.items()}
    spawn_list: list[int] = fleet.spawn_k.tolist()
    pending = sorted(np.nonzero(~init)[0].tolist(), key=lambda i: spawn_list[i])
    return _Run(F, pending, spawn_list, _held_decisions(len(spawn_list)))


# ---------------------------------------------------------------------------------------------- time steps
def _simulate(
    smap: SyntheticMap,
    conflicts: ConflictTable | None,
    ego: EgoPlan,
    spec: TrafficSpec,
    rng: np.random.Generator,
    monitor: Callable[[SimResult], None] | None,
    checkpoints: Sequence[int],
) -> SimResult:
    world = _world(smap, conflicts, ego, spec)
    fleet = _initial_fleet(smap, ego, spec, rng, world.ps, world.k_total)
    peds = _pedestrians(smap, spec, rng, world.k_total)
    T = spec.num_steps
    rec = _recording(fleet, peds.n, T)
    run = _run_state(fleet)
    check_at = sorted({int(c) for c in checkpoints} if monitor is not None else set())
    if check_at and not (1 <= check_at[0] and check_at[-1] <= T):
        raise ValueError(f"checkpoints must lie in 1..{T}, got {check_at}")
    next_check = 0
    for k in range(world.k_total):
        _step(world, fleet, run, peds, rec, k)
        kr = k - world.warmup
        while monitor is not None and next_check < len(check_at) and kr + 1 == check_at[next_check]:
            next_check += 1
            monitor(_result(world, rec, kr + 1))
    return _result(world, rec, T)


def _step(world: _World, fleet: _InitialFleet, run: _Run, peds: _Pedestrians, rec: _Recording, k: int) -> None:
    """Simulated step k: spawn, decide, record the state of step k, change lanes, walk, integrate, cull."""
    paths = world.ps.table
    _activate(paths, fleet, run, k, rec.counters)
    if run.consts is None or run.consts.version != run.version:
        run.consts = _fleet_consts(run.fleet, run.version, len(run.spawn_k))
    fc, F = run.consts, run.fleet
    geo = _geometry(paths, F, fc)
    gapL, vL = _leaders(paths, F, geo, fc.rows)
    here, v0, v_curve_e = _desired_speed(paths, F, run.lc_waiting)
    jn = _junction(world, run, fc, geo, peds, k, v0, gapL, vL)
    mo = _motion(world.ego, F, fc, here, v0, v_curve_e, gapL, vL, jn)
    pose = _poses(paths, F, here, fc.zeros)
    kr = k - world.warmup
    if kr >= 0:
        _record(rec, F, kr, pose, mo.a_eff, gapL, peds)
    veh = _Vehicles(
        pid=F["pid"],
        s=F["s"],
        v=F["v"],
        length=F["length"],
        front_off=F["front_off"],
        rear_off=F["rear_off"],
        occ_lane=geo.occ_lane,
        occ_pos=geo.occ_pos,
        s0g=F["s0g"],
        t_h=F["t_h"],
        a_max=F["a_max"],
        b_comf=F["b_comf"],
        v0=v0,
        a_cmd=mo.a_cmd,
        is_ego=F["is_ego"],
    )
    _end_lane_changes(F, geo, pose)
    _ego_lane_change(world, run, rec, veh, mo.s_new, k)
    _agent_lane_changes(world, F, fc, veh, mo.s_new, k, jn.jc, gapL, geo.lane_f, rec.counters)
    _walk(world, peds, k, jn, geo, F["v"])
    _integrate(run, fc, paths, mo, pose.x, pose.y, rec.counters)


def _activate(paths: PathTable, fleet: _InitialFleet, run: _Run, k: int, counters: dict[str, int]) -> None:
    """Inflow: the vehicles due at step k enter when their entry is free (else they wait; far ones are dropped)."""
    fleet_all, F, pending = fleet.arrays, run.fleet, run.pending
    due = [i for i in pending if run.spawn_k[i] <= k]
    for i in due:
        pid_i = int(fleet_all["pid"][i])
        e_xy = _xy(paths, F["pid"][:1], F["s"][:1])
        if np.hypot(paths.x[pid_i, 0] - e_xy[0][0], paths.y[pid_i, 0] - e_xy[1][0]) > 170.0:
            pending.remove(i)
            continue
        lane0 = paths.seq[pid_i, 0]
        s_sp = float(fleet_all["rear_off"][i]) + 0.5
        occ = np.isfinite(paths.lane_off[F["pid"], lane0])
        if np.any(occ):
            lane_j, loc_j = paths.lane_at(F["pid"][occ], F["s"][occ] - F["rear_off"][occ])
            clear = s_sp + float(fleet_all["front_off"][i]) + max(10.0, 1.5 * float(fleet_all["v"][i])) + 5.0
            if np.any((lane_j == lane0) & (loc_j < clear)):
                continue  # entry occupied: try again next step
        pending.remove(i)
        row = {key: arr[i : i + 1].copy() for key, arr in fleet_all.items()}
        row["s"][:] = s_sp
        F = {key: np.concatenate([F[key], row[key]]) for key in F}
        counters["spawned"] += 1
        run.version += 1
    run.fleet = F


@dataclass(frozen=True)
class _Geometry:
    """Where the n vehicles of one step are and the points they occupy.

    Attributes:
        front, rear, center: (n,) [m] bumper and box-centre arc lengths on the own path.
        lane_f: (n,) lane index of the front bumper.
        in_lc: (n,) bool: a lane change is in progress (the source lane is still occupied); ``any_lc``: any.
        src: (n,) path of the source-lane points (the own path outside a lane change).
        occ_lane: (n, P) lane of every occupancy point (P = 4 during a lane change, else 2; the sentinel lane
            for none); ``occ_pos`` (n, P) [m] rear position of the vehicle on that lane.
        occ: the same points flattened for :func:`_leaders_fast`.
    """

    front: FloatArray
    rear: FloatArray
    center: FloatArray
    lane_f: np.ndarray
    in_lc: np.ndarray
    any_lc: bool
    src: np.ndarray
    occ_lane: np.ndarray
    occ_pos: FloatArray
    occ: _Occupancy


def _geometry(paths: PathTable, F: dict[str, np.ndarray], fc: _FleetConsts) -> _Geometry:
    pid, s, length, src_pid, src_shift = F["pid"], F["s"], F["length"], F["src_pid"], F["src_shift"]
    n = len(s)
    front = s + F["front_off"]
    rear = s - F["rear_off"]
    center = 0.5 * (front + rear)
    # occupancy points: (lane, rear position in that lane)
    lane_rf, loc_rf = paths.lane_at(np.concatenate([pid, pid]), np.concatenate([rear, front]))
    lane_r, lane_f = lane_rf[:n], lane_rf[n:]
    loc_r, loc_f = loc_rf[:n], loc_rf[n:]
    in_lc = src_pid >= 0
    any_lc = bool(in_lc.any())
    if any_lc:  # (n, 4): rear/front points on the own path, then on the source path (sentinel: none)
        sentinel = paths.n_lanes
        occ_lane = np.full((n, 4), sentinel, np.int64)
        occ_pos = np.zeros((n, 4))
        occ_lane[:, 0], occ_lane[:, 1] = lane_r, lane_f
        occ_pos[:, 0], occ_pos[:, 1] = loc_r, loc_f - length
        sp = np.where(in_lc, src_pid, pid)
        lane_sr, loc_sr = paths.lane_at(sp, rear + src_shift)
        lane_sf, loc_sf = paths.lane_at(sp, front + src_shift)
        occ_lane[:, 2] = np.where(in_lc, lane_sr, sentinel)
        occ_lane[:, 3] = np.where(in_lc, lane_sf, sentinel)
        occ_pos[:, 2], occ_pos[:, 3] = loc_sr, loc_sf - length
        occ = _Occupancy(occ_lane.ravel(), occ_pos.ravel(), fc.occ_j4, fc.not_self4, fc.half_l4)
    else:  # no lane change in progress: no source-lane points, (n, 2) occupancy (same gaps in _gaps_on)
        sp = pid
        occ_lane = lane_rf.reshape(2, n).T
        occ_pos = np.concatenate([loc_r, loc_f - length]).reshape(2, n).T
        occ = _Occupancy(occ_lane.ravel(), occ_pos.ravel(), fc.occ_j2, fc.not_self2, fc.half_l2)
    return _Geometry(
        front=front,
        rear=rear,
        center=center,
        lane_f=lane_f,
        in_lc=in_lc,
        any_lc=any_lc,
        src=sp,
        occ_lane=occ_lane,
        occ_pos=occ_pos,
        occ=occ,
    )


def _leaders(
    paths: PathTable, F: dict[str, np.ndarray], geo: _Geometry, rows: np.ndarray
) -> tuple[FloatArray, FloatArray]:
    """(n,) gap [m] to and speed [m/s] of the leader on the own path (and on the source path during a lane change)."""
    pid, v = F["pid"], F["v"]
    gapL, vL = _leaders_fast(paths.lane_off, pid, geo.occ, geo.front, geo.center, rows, v)
    if geo.any_lc:
        shift = F["src_shift"]
        gap2, v2 = _leaders_fast(paths.lane_off, geo.src, geo.occ, geo.front + shift, geo.center + shift, rows, v)
        gap2 = np.where(geo.in_lc, gap2, np.inf)
        use2 = gap2 < gapL
        gapL = np.where(use2, gap2, gapL)
        vL = np.where(use2, v2, vL)
    return gapL, vL


def _desired_speed(
    paths: PathTable, F: dict[str, np.ndarray], lc_waiting: bool
) -> tuple[np.ndarray, FloatArray, float]:
    """(here (n, 8): the path samples at s, see :attr:`PathTable.stacked`; desired speed v0 (n,) [m/s]; the
    ego's curve-speed cap [m/s]): limit and curvature envelopes with 1 s anticipation."""
    pid, s, v = F["pid"], F["s"], F["v"]
    n = len(s)
    s_la = s + np.maximum(v, 0.0) * 1.0
    # the ego reads its own curve envelope (per-style lateral limit) further ahead: one gather for all
    s_la_e = s[:1] + max(float(v[0]), 0.0) * _EGO_CURVE_LOOKAHEAD_S
    smp = paths.sample(np.concatenate([pid, pid, pid[:1]]), np.concatenate([s, s_la, s_la_e]), paths.stacked)
    here = smp[:n]  # (n, 8): x, y, h, env_l, env_c, kappa, dkappa/ds, env_e at s
    la = smp[n : 2 * n]  # the same 1 s ahead
    v0 = np.minimum(F["f_speed"] * np.minimum(here[:, 3], la[:, 3]), F["f_curve"] * la[:, 4])
    env_e_now = here[0, 7]
    v_curve_e = float(min(env_e_now, smp[2 * n, 7]))
    v0[0] = min(float(v0[0]), v_curve_e)
    if lc_waiting:  # the ego wants to change lanes but has no gap: drop back to let one open
        v0[0] *= 0.85
    return here, v0, v_curve_e


# ---------------------------------------------------------------------------------------------- junctions
@dataclass(frozen=True)
class _JunctionGaps:
    """The junction's part of one step (n vehicles).

    Attributes:
        jc: (n,) bool: the vehicle is before or on a connector; ``J`` their rows.
        conn: (n,) connector of each vehicle's path (-1: none); ``c0`` (n,) [m] its start on the path.
        gap_s: (n,) [m] to the stop line (or the zone entry) while waiting.
        gap_z: (n,) [m] to a blocked conflict zone once inside the junction.
        gap_p: (n,) [m] to a crosswalk zone with pedestrians once inside.
    """

    jc: np.ndarray
    J: np.ndarray
    conn: np.ndarray
    c0: FloatArray
    gap_s: FloatArray
    gap_z: FloatArray
    gap_p: FloatArray


def _junction(
    world: _World,
    run: _Run,
    fc: _FleetConsts,
    geo: _Geometry,
    peds: _Pedestrians,
    k: int,
    v0: FloatArray,
    gapL: FloatArray,
    vL: FloatArray,
) -> _JunctionGaps:
    """Lights, signs, gap acceptance and commit latches on the junction subset; the aligned leader in merge zones
    replaces the lane leader in ``gapL`` / ``vL`` where nearer."""
    ps, F = world.ps, run.fleet
    pid = F["pid"]
    n = len(pid)
    gapS, gapZ, gapP = np.full((3, n), np.inf)
    conn = ps.path_conn[pid]
    c0_all = ps.path_c0[pid]
    jc = (conn >= 0) & ~(geo.rear - c0_all > ps.path_c1[pid] - c0_all)
    J = np.nonzero(jc)[0]
    if len(J):
        jcache = run.junction
        key = (fc.version, J.tobytes(), pid[J].tobytes())
        sub = jcache.sub
        if sub is None or key != sub.key:  # same vehicles on the same paths: same constants
            sub = _subset(world, F, J, key)
            jcache.sub, jcache.pairs, jcache.walks = sub, None, None
        front_j = geo.front[J]
        ap = _Approach(rows=J, front=front_j, fl=front_j - sub.c0, rl=geo.rear[J] - sub.c0, v=F["v"][J])
        pm = _permit(world, sub, F, ap, k)
        # pairwise conflict logic at 3.3 Hz (decisions held for 0.2 s, about a fifth of a human reaction
        # time; the commit latch, lights and signs are evaluated every step); at once for a new vehicle
        full = (k % 3 == 0) or bool((run.held.seen[sub.gid] < k - 3).any())
        if full:
            dec = _decide(world, run, sub, peds, ap, v0, pm, k)
        else:
            dec = _held_decision(run, fc, sub, geo.rear, c0_all, ap.fl)
        gs, gz, gp = _commit(sub, F, ap, pm, dec, k)
        gapS[J], gapZ[J], gapP[J] = gs, gz, gp
        use_f = np.isfinite(dec.gap_f) & (dec.gap_f < gapL[J])
        gapL[J] = np.where(use_f, dec.gap_f, gapL[J])
        vL[J] = np.where(use_f, dec.v_f, vL[J])
    return _JunctionGaps(jc=jc, J=J, conn=conn, c0=c0_all, gap_s=gapS, gap_z=gapZ, gap_p=gapP)


@dataclass(frozen=True)
class _Approach:
    """The junction subset's vehicles (nj,) relative to their connectors.

    Attributes:
        rows: (nj,) fleet rows J.
        front: (nj,) [m] front bumper arc length on the path.
        fl, rl: (nj,) [m] front / rear bumper relative to the connector start (negative: before it).
        v: (nj,) [m/s] speed.
    """

    rows: np.ndarray
    front: FloatArray
    fl: FloatArray
    rl: FloatArray
    v: FloatArray


@dataclass(frozen=True)
class _Permit:
    """Lights and signs on the junction subset (nj,).

    Attributes:
        light_ok: bool: green, or yellow that can no longer be stopped for (always on unsignalised maps).
        permit: bool: light and sign let the vehicle enter (or it has crossed the line).
        crossed: bool: the front bumper has passed the connector start.
        committed: bool: latched or crossed.
        commit_k: step of the commit (large: not committed).
        stop_k: step the vehicle stopped at its stop sign (-1: not yet).
    """

    light_ok: np.ndarray
    permit: np.ndarray
    crossed: np.ndarray
    committed: np.ndarray
    commit_k: np.ndarray
    stop_k: np.ndarray


def _permit(world: _World, sub: _Subset, F: dict[str, np.ndarray], ap: _Approach, k: int) -> _Permit:
    """Update the crossed / commit / stop-sign latches of the subset; what lights and signs allow."""
    J, fl, vj = ap.rows, ap.fl, ap.v
    crossed, commit_k, stop_k = F["crossed"], F["commit_k"], F["stop_k"]
    aj = F["a"][J]
    crossed[J] |= fl >= 0.0
    cr = crossed[J]
    commit_k[J] = np.where(cr & (commit_k[J] > k), k, commit_k[J])
    status = world.tl_p[sub.cidx, k]
    d_line = -fl
    ramp = np.where(sub.ego, (sub.b_stop + np.maximum(aj, 0.0)) / max(world.ego.style.jerk_max, 0.5), 0.3)
    can_stop = d_line > vj**2 / sub.two_b_stop + vj * ramp * 0.5 + 0.5
    light_ok = ((status == 0) | ((status == 1) & ~can_stop)) if world.is_signal else np.ones(sub.nj, bool)
    at_line = (fl > -4.5) & (fl <= 0.5)
    newly_stopped = sub.stop_sign & at_line & (vj < 0.3) & (stop_k[J] < 0)
    stop_k[J[newly_stopped]] = k
    stop_kj = stop_k[J]
    sign_ok = sub.not_sign | ((stop_kj >= 0) & (k - stop_kj >= 5))
    permit = (light_ok & sign_ok) | cr
    committed = F["go"][J] | cr
    return _Permit(
        light_ok=light_ok, permit=permit, crossed=cr, committed=committed, commit_k=commit_k[J], stop_k=stop_kj
    )


@dataclass(frozen=True)
class _Decision:
    """The pairwise junction decision of the subset (nj,).

    Attributes:
        any_block: bool: a conflicting vehicle blocks the zone; ``zone_entry`` [m] the nearest blocked zone
            entry (from the connector start).
        block_p: bool: pedestrians block a crosswalk zone; ``zone_p`` [m] its entry.
        gap_f: [m] gap to the aligned leader in a merge / diverge zone (inf: none); ``v_f`` [m/s] its speed.
    """

    any_block: np.ndarray
    zone_entry: FloatArray
    block_p: np.ndarray
    zone_p: FloatArray
    gap_f: FloatArray
    v_f: FloatArray


@dataclass(frozen=True)
class _ZoneTimes:
    """Arrival and clearing times (nj, nj) [s] of every vehicle (row i) at its zone w.r.t. every other (column j).

    Attributes:
        occ_z: bool: j occupies its zone w.r.t. i; ``before``: i has not reached its zone w.r.t. j.
        t_arr_i, t_clr_i: i reaches / clears its zone; ``t_arr_j``, ``t_clr_j``: j reaches / clears its zone.
        eta_i, eta_j: the arrival times with NaN (no zone) replaced by a large time.
    """

    occ_z: np.ndarray
    before: np.ndarray
    t_arr_i: FloatArray
    t_clr_i: FloatArray
    t_arr_j: FloatArray
    t_clr_j: FloatArray
    eta_i: FloatArray
    eta_j: FloatArray


def _zone_times(pr: _Pairs, ap: _Approach, amj: FloatArray, vmax_i: FloatArray) -> _ZoneTimes:
    fl, rl, vj = ap.fl, ap.rl, ap.v
    occ_z = (fl[None, :] > pr.ZIj) & (rl[None, :] < pr.ZOj)
    before = fl[:, None] < pr.ZI
    tt = _travel_time(np.stack([pr.ZI - fl[:, None], pr.ZO - rl[:, None]]), vj[:, None], amj[:, None], vmax_i[:, None])
    t_arr_i, t_clr_i = tt[0], tt[1]
    t_arr_j = np.where(occ_z, 0.0, t_arr_i.T)
    t_clr_j = (np.maximum(pr.ZO - rl[:, None], 0.0) / np.maximum(vj, 1.0)[:, None]).T
    eta_i = np.where(np.isnan(t_arr_i), _BIG, t_arr_i)
    if not np.isfinite(eta_i).all():  # as nan_to_num: +-inf -> the largest finite floats
        eta_i = np.nan_to_num(t_arr_i, nan=_BIG)
    eta_j = np.where(occ_z, 0.0, eta_i.T)
    return _ZoneTimes(
        occ_z=occ_z,
        before=before,
        t_arr_i=t_arr_i,
        t_clr_i=t_clr_i,
        t_arr_j=t_arr_j,
        t_clr_j=t_clr_j,
        eta_i=eta_i,
        eta_j=eta_j,
    )


def _priority(sub: _Subset, pr: _Pairs, tm: _ZoneTimes, pm: _Permit) -> np.ndarray:
    """(nj, nj) bool: j has priority over i (committed first, then static rank, then first come first served)."""
    lower, ck, rank = pr.lower, pm.commit_k, sub.rank
    arrival = np.where(pm.stop_k >= 0, pm.stop_k, _BIG).astype(np.float64)
    cj = pm.committed[None, :]
    ci_ = pm.committed[:, None]
    earlier = (arrival[None, :] < arrival[:, None]) | (
        (arrival[None, :] == arrival[:, None]) & ((tm.eta_j < tm.eta_i) | ((tm.eta_j == tm.eta_i) & lower))
    )
    return (
        (cj & ~ci_)
        | (cj & ci_ & ((ck[None, :] < ck[:, None]) | ((ck[None, :] == ck[:, None]) & lower)))
        | (~cj & ~ci_ & ((rank[None, :] > rank[:, None]) | ((rank[None, :] == rank[:, None]) & earlier)))
    )


def _pedestrian_block(
    world: _World,
    jcache: _JunctionCache,
    sub: _Subset,
    peds: _Pedestrians,
    ap: _Approach,
    vmax_i: FloatArray,
) -> tuple[np.ndarray, FloatArray]:
    """(nj,) bool: walking pedestrians block a crosswalk zone ahead of the vehicle; (nj,) [m] that zone's entry."""
    fl, rl, vj = ap.fl, ap.rl, ap.v
    blockP = np.zeros(sub.nj, bool)
    zoneP = np.full(sub.nj, np.inf)
    walking = peds.state == 2
    if not (peds.n and walking.any()):
        return blockP, zoneP
    if jcache.walks is None:
        cidx, ct, pcw = sub.cidx, world.ct, peds.cw[None, :]
        jcache.walks = (
            ct.w_in[cidx[:, None], pcw],
            ct.w_out[cidx[:, None], pcw],
            ct.w_lo[cidx[:, None], pcw],
            ct.w_hi[cidx[:, None], pcw],
        )
    WI, WO, lo, hi = jcache.walks
    amj = sub.a_max
    up = peds.u[None, :]
    in_strip = (up >= lo) & (up <= hi)
    t_pin = np.where(peds.direction[None, :] > 0, (lo - up), (up - hi)) / peds.speed[None, :]
    t_pout = np.where(peds.direction[None, :] > 0, (hi - up), (up - lo)) / peds.speed[None, :]
    ta = _travel_time(WI - fl[:, None], vj[:, None], amj[:, None], vmax_i[:, None])
    tc = _travel_time(WO - rl[:, None], vj[:, None], amj[:, None], vmax_i[:, None])
    coming = (t_pout > 0) & (t_pin < tc + 1.5) & (t_pout > ta - 1.0)
    bp = walking[None, :] & (fl[:, None] < WI) & (in_strip | coming)
    return np.any(bp, axis=1), np.min(np.where(bp, WI, np.inf), axis=1)


def _decide(
    world: _World,
    run: _Run,
    sub: _Subset,
    peds: _Pedestrians,
    ap: _Approach,
    v0: FloatArray,
    pm: _Permit,
    k: int,
) -> _Decision:
    """The full pairwise evaluation (gap acceptance by conflict-zone time windows); stored in ``run.held``."""
    jcache, F = run.junction, run.fleet
    J, fl, rl, vj = ap.rows, ap.fl, ap.rl, ap.v
    if jcache.pairs is None:
        jcache.pairs = _pairs(world, sub, F, J)
    pr = jcache.pairs
    vmax_i = np.maximum(v0[J], 1.0)
    tm = _zone_times(pr, ap, sub.a_max, vmax_i)
    prio = _priority(sub, pr, tm, pm)
    blockP, zoneP = _pedestrian_block(world, jcache, sub, peds, ap, vmax_i)
    flj, rlj = fl[None, :], rl[None, :]
    # a slow vehicle held by its leader short of its zone (queue) or by pedestrians does not compete
    held = ((F["obs_gap"][J] + 1.0 < pr.ZIj - flj) & (vj < 2.0)[None, :] & ~tm.occ_z) | (blockP & ~pm.committed)[
        None, :
    ]
    competing = (pm.committed | pm.permit)[None, :] & pr.not_same & ~held
    # crossing: j must arrive after i cleared (+gap) or clear before i arrives (-gap); merge: j must
    # arrive after i entered (+gap) so that it ends up following i
    t_free_i = np.where(pr.k_merge, tm.t_arr_i, tm.t_clr_i)
    overlap = (tm.t_arr_j < t_free_i + pr.gi) & (tm.t_clr_j + pr.gi > tm.t_arr_i) & (tm.t_arr_j < 12.0)
    block = tm.before & competing & pr.cross_like & ((tm.occ_z & pr.k_cross) | (prio & overlap))
    # same-direction vehicles inside merge/diverge zones: aligned leader
    follow = competing & pr.same_dir & tm.occ_z
    aligned_rear = pr.ZI + (rlj - pr.ZIj)
    ahead = (aligned_rear + sub.half_len) > (0.5 * (fl + rl))[:, None]
    fgap = np.where(follow & ahead, aligned_rear - fl[:, None], np.inf)
    rj = sub.rj
    jf = np.argmin(fgap, axis=1)
    gf = fgap[rj, jf]
    any_block = np.any(block, axis=1)
    zone_entry = np.min(np.where(block, pr.ZI, np.inf), axis=1)
    hd, gidJ = run.held, sub.gid
    hd.seen[gidJ] = k
    hd.block[gidJ] = any_block
    hd.zone[gidJ] = zone_entry
    hd.block_p[gidJ] = blockP
    hd.zone_p[gidJ] = zoneP
    has_f = np.isfinite(gf)
    hd.follow_gid[gidJ] = np.where(has_f, gidJ[jf], -1)
    hd.follow_off[gidJ] = np.where(has_f, pr.ZI[rj, jf] - pr.ZIj[rj, jf], 0.0)
    return _Decision(any_block=any_block, zone_entry=zone_entry, block_p=blockP, zone_p=zoneP, gap_f=gf, v_f=vj[jf])


def _held_decision(
    run: _Run, fc: _FleetConsts, sub: _Subset, rear: FloatArray, c0_all: FloatArray, fl: FloatArray
) -> _Decision:
    """The decision held from the last full evaluation; the aligned leader's gap from its current position."""
    hd, gidJ, F = run.held, sub.gid, run.fleet
    lead = fc.row_of[hd.follow_gid[gidJ]]
    ok_f = (hd.follow_gid[gidJ] >= 0) & (lead >= 0)
    lead_c = np.where(ok_f, lead, 0)
    rl_lead = rear[lead_c] - c0_all[lead_c]
    gf = np.where(ok_f, hd.follow_off[gidJ] + rl_lead - fl, np.inf)
    return _Decision(
        any_block=hd.block[gidJ],
        zone_entry=hd.zone[gidJ],
        block_p=hd.block_p[gidJ],
        zone_p=hd.zone_p[gidJ],
        gap_f=gf,
        v_f=F["v"][lead_c],
    )


def _commit(
    sub: _Subset,
    F: dict[str, np.ndarray],
    ap: _Approach,
    pm: _Permit,
    dec: _Decision,
    k: int,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Commit latch (permitted, no conflict, within comfortable stopping distance, or crossed); the subset's
    (nj,) [m] gaps to the stop line, to a blocked zone and to a blocked crosswalk zone."""
    J, front_j, fl, vj = ap.rows, ap.front, ap.fl, ap.v
    go, commit_k = F["go"], F["commit_k"]
    c0, cr, permit, ck = sub.c0, pm.crossed, pm.permit, pm.commit_k
    any_block, zone_entry, blockP, zoneP = dec.any_block, dec.zone_entry, dec.block_p, dec.zone_p
    d_commit = vj**2 / sub.two_b_comf + 0.5 * vj + 2.0
    gj = go[J]
    newly = ~gj & permit & ~any_block & ~blockP & (fl > -d_commit)
    gj = gj | newly
    commit_k[J] = np.where(newly & (ck > k), k, ck)
    wait_line = ~cr & (~permit | (~gj & (any_block | blockP)))
    line_gap = c0 - 0.3 - front_j
    gs = np.where(wait_line & sub.has_line, line_gap, np.inf)
    gs = np.where(wait_line & ~sub.has_line, c0 + np.minimum(zone_entry, zoneP) - 0.5 - front_j, gs)
    inside = gj & ~wait_line
    gz = np.where(inside & any_block, c0 + zone_entry - 0.5 - front_j, np.inf)
    gp = np.where(inside & blockP, c0 + zoneP - 0.5 - front_j, np.inf)
    # yellow / red: a vehicle that has not crossed and can still stop must stop at the line
    stop_light = ~cr & ~pm.light_ok
    gs = np.where(stop_light, line_gap, gs)
    gj &= ~stop_light
    go[J] = gj
    return gs, gz, gp


# ---------------------------------------------------------------------------------------------- motion
@dataclass(frozen=True)
class _Motion:
    """The longitudinal update of one step (n,).

    Attributes:
        a_cmd: [m/s^2] IDM command (before the ego's limits and clipping).
        a_eff: [m/s^2] acceleration actually applied over the step (stopping vehicles stop exactly).
        v_new: [m/s] speed after the step; ``a_state`` [m/s^2] acceleration state after the step.
        s_new: [m] arc length after the step (changed in place by lane changes).
    """

    a_cmd: FloatArray
    a_eff: FloatArray
    v_new: FloatArray
    a_state: FloatArray
    s_new: FloatArray


def _motion(
    ego: EgoPlan,
    F: dict[str, np.ndarray],
    fc: _FleetConsts,
    here: np.ndarray,
    v0: FloatArray,
    v_curve_e: float,
    gapL: FloatArray,
    vL: FloatArray,
    jn: _JunctionGaps,
) -> _Motion:
    """IDM over the obstacles (stop lines and zones: short headway, 1 m standstill gap); the ego's limits; Euler
    step. Stores the leader gaps as ``obs_gap``."""
    dt = DT_S
    v, a, s, a_max = F["v"], F["a"], F["s"], F["a_max"]
    g_static = np.minimum(np.minimum(jn.gap_s, jn.gap_z), jn.gap_p)
    a_cmd = _idm2(v, v0, gapL, vL, g_static, F["s0g"], F["t_h"], a_max, fc.idm_sq, fc.t_h_static)
    F["obs_gap"] = gapL  # leader only: "held in a queue" (not by the own stop line)
    # finish a stop decisively (IDM's asymptotic creep is not human-like)
    a_cmd = np.where((v < 0.6) & (a_cmd < -0.05), np.minimum(a_cmd, -0.6), a_cmd)
    a_new = np.minimum(np.maximum(a_cmd, -7.0), a_max)
    a_new[0] = _ego_acceleration(ego, float(v[0]), float(a[0]), here[0], float(a_cmd[0]), v_curve_e)
    v_new = v + a_new * dt
    stopped = v_new < 0.0
    a_eff = np.where(stopped, -v / dt, a_new)
    v_new = np.maximum(v_new, 0.0)
    a_state = np.where(stopped | ((v_new <= 0.0) & (a_new < 0)), 0.0, a_new)
    s_new = s + v * dt + 0.5 * a_eff * dt * dt
    return _Motion(a_cmd=a_cmd, a_eff=a_eff, v_new=v_new, a_state=a_state, s_new=s_new)


def _ego_acceleration(ego: EgoPlan, v_e: float, a0: float, here_e: np.ndarray, a_cmd: float, v_curve: float) -> float:
    """[m/s^2] the ego's acceleration: the centre acceleration a + d (w^2 + dw/dt) (nuPlan's longitudinal comfort
    signal) kept in bounds on curves, the curve-speed cap, the command rate-limited (jerk) and clipped.

    ``here_e`` (8,): the ego's path sample (:attr:`PathTable.stacked`); ``a0`` its current acceleration.
    """
    om2 = (v_e * float(here_e[5])) ** 2
    alp = abs(v_e * v_e * float(here_e[6]))
    dctr = EGO_PARAMS.rear_axle_to_center
    ego_hi = max(min(ego.style.accel_max, 2.0 - dctr * (om2 + alp)), 0.0)
    ego_lo = -_EGO_DECEL_MAX + dctr * max(0.0, alp - om2)
    # hard curve-speed cap: track the envelope from above (the IDM free term alone lets the speed overshoot)
    a_curve = (v_curve - v_e) / _EGO_CURVE_GAIN_S
    a_c = min(max(min(a_cmd, a_curve), ego_lo), ego_hi)
    j_e = (_EGO_JERK_EMERGENCY if a_c < -2.0 else ego.style.jerk_max) * DT_S
    return min(max(a0 + min(max(a_c - a0, -j_e), j_e), ego_lo), ego_hi)


@dataclass(frozen=True)
class _Pose:
    """Poses of the n vehicles at the step (lane-change blends applied).

    Attributes:
        x, y, h: (n,) [m], [m], [rad] pose at s (the ego's rear axle, an agent's box centre).
        d, ddds: (n,) [m] lateral blend offset and its s-derivative.
        any_blend: a lane-change blend is in progress.
    """

    x: FloatArray
    y: FloatArray
    h: FloatArray
    d: FloatArray
    ddds: FloatArray
    any_blend: bool


def _poses(paths: PathTable, F: dict[str, np.ndarray], here: np.ndarray, zeros: FloatArray) -> _Pose:
    if bool((F["lc_len"] > 0).any()):
        x, y, hd, dlat, ddds = _pose(paths, F["pid"], F["s"], F["lc_s0"], F["lc_len"], F["lc_d0"], here)
        return _Pose(x=x, y=y, h=hd, d=dlat, ddds=ddds, any_blend=True)
    # no lateral blend in progress: poses on the paths
    return _Pose(x=here[:, 0], y=here[:, 1], h=here[:, 2], d=zeros, ddds=zeros, any_blend=False)


def _record(
    rec: _Recording,
    F: dict[str, np.ndarray],
    kr: int,
    pose: _Pose,
    a_eff: FloatArray,
    gapL: FloatArray,
    peds: _Pedestrians,
) -> None:
    """Recorded step kr: the state at the step (before integration)."""
    gid = F["gid"]
    rec.x[gid, kr] = pose.x
    rec.y[gid, kr] = pose.y
    rec.h[gid, kr] = pose.h
    rec.v[gid, kr] = F["v"]
    rec.valid[gid, kr] = True
    rec.ego["s"][kr] = F["s"][0]
    rec.ego["v"][kr] = F["v"][0]
    rec.ego["a"][kr] = a_eff[0]
    rec.ego["d"][kr] = pose.d[0]
    rec.ego["ddds"][kr] = pose.ddds[0]
    rec.ego["gap"][kr] = gapL[0]
    rec.ego_pid[kr] = F["pid"][0]
    if peds.n:
        pxy = peds.p0 + peds.axis * peds.u[:, None] + peds.offset
        rec.ped_x[:, kr] = pxy[:, 0]
        rec.ped_y[:, kr] = pxy[:, 1]
        rec.ped_h[:, kr] = peds.heading
        rec.ped_v[:, kr] = np.where(peds.state == 2, peds.speed, 0.0)
        rec.ped_valid[:, kr] = (peds.state == 1) | (peds.state == 2)


# ---------------------------------------------------------------------------------------------- lane changes
def _end_lane_changes(F: dict[str, np.ndarray], geo: _Geometry, pose: _Pose) -> None:
    """Release the source lane once the vehicle is close to the target lane; end blends that are over."""
    if geo.any_lc:
        lc_done = geo.in_lc & (np.abs(pose.d) < 0.3)
        F["src_pid"][lc_done] = -1
    if pose.any_blend:
        blend_over = (F["lc_len"] > 0) & (F["s"] > F["lc_s0"] + F["lc_len"])
        F["lc_len"][blend_over] = 0.0


def _begin_lane_change(
    veh: _Vehicles, F: dict[str, np.ndarray], s_new: FloatArray, i: int, tp: int, s_t: float, blend: tuple[float, float]
) -> None:
    """Vehicle i moves to path tp at arc length s_t; ``blend``: ([m] blend length, [m] initial lateral offset)."""
    pid, s = veh.pid, veh.s
    F["src_shift"][i] = s[i] - s_t
    F["src_pid"][i] = pid[i]
    pid[i] = tp
    F["lc_s0"][i] = s_t
    F["lc_len"][i] = blend[0]
    F["lc_d0"][i] = blend[1]
    s_new[i] = s_t + (s_new[i] - s[i])


def _ego_lane_change(world: _World, run: _Run, rec: _Recording, veh: _Vehicles, s_new: FloatArray, k: int) -> None:
    """The ego's planned lane change (changing_lane), once due and a strict gap is free."""
    ego, paths, lc_pid = world.ego, world.ps.table, world.ps.lc_pid
    pid, s, v = veh.pid, veh.s, veh.v
    if not (
        ego.lane_change_to is not None and rec.ego_lc_k < 0 and world.t_rel[k] >= ego.lane_change_after_s and v[0] > 3.0
    ):
        return
    ok = _lane_change_ok(paths, lc_pid, 0, veh, ego_follow_decel=1.5, strict=True)
    run.lc_waiting = ok is None
    if ok is not None:
        sgn = _side(world.graph, paths.paths[lc_pid], paths.lane_at(pid[:1], s[:1])[0][0])
        w_lane = float(world.graph.lanes[paths.paths[lc_pid][0]].width)
        blend = (max(v[0] * ego.style.lane_change_s, 30.0), -sgn * w_lane)
        _begin_lane_change(veh, run.fleet, s_new, 0, lc_pid, ok, blend)
        rec.ego_lc_k = k - world.warmup
        run.lc_waiting = False


def _agent_lane_changes(
    world: _World,
    F: dict[str, np.ndarray],
    fc: _FleetConsts,
    veh: _Vehicles,
    s_new: FloatArray,
    k: int,
    jc: np.ndarray,
    gapL: FloatArray,
    lane_f: np.ndarray,
    counters: dict[str, int],
) -> None:
    """Agents: MOBIL every second (staggered), only on chains without a connector ahead."""
    g, ps = world.graph, world.ps
    paths = ps.table
    pid, s, v, v0, rear_off = veh.pid, veh.s, veh.v, veh.v0, veh.rear_off
    last_mobil, src_pid = F["last_mobil"], F["src_pid"]
    cand = np.nonzero(fc.gid_mod == k % 10)[0]
    if len(cand):
        cand = cand[
            fc.not_ego[cand]
            & (src_pid[cand] < 0)
            & (k - last_mobil[cand] >= 10)
            & ~jc[cand]
            & (gapL[cand] < 80.0)
            & (v[cand] < 0.92 * v0[cand])
            & (v[cand] > 2.0)
        ]
    for i in cand.tolist():
        last_mobil[i] = k
        if jc[i] or ps.path_conn[pid[i]] >= 0 and not (s[i] - rear_off[i] > ps.path_c1[pid[i]]):
            continue
        li = int(lane_f[i])
        if li >= paths.n_lanes:
            continue
        lane = g.lanes[g.lane_ids[li]]
        best = None
        for nb, sgn in ((lane.left_neighbor, 1.0), (lane.right_neighbor, -1.0)):
            if nb is None or nb not in ps.full_of:
                continue
            tp = ps.full_of[nb]
            res = _mobil(paths, tp, i, veh, bias=0.1 if sgn < 0 else 0.0)
            if res is not None and (best is None or res[1] > best[1]):
                best = (tp, res[1], res[0], sgn, float(g.lanes[nb].width))
        if best is not None:
            tp, _, s_t, sgn, w_lane = best
            _begin_lane_change(veh, F, s_new, i, tp, s_t, (max(v[i] * F["lc_dur"][i], 20.0), -sgn * w_lane))
            counters["mobil_lane_changes"] += 1


# ---------------------------------------------------------------------------------------------- walking, integration
def _walk(world: _World, peds: _Pedestrians, k: int, jn: _JunctionGaps, geo: _Geometry, v: FloatArray) -> None:
    """Pedestrians appear, start crossing when their signal allows and no vehicle is unable to stop before the
    crosswalk, walk, and leave at the far curb."""
    if not peds.n:
        return
    state, J = peds.state, jn.J
    appear = (state == 0) & (peds.appear <= k)
    state[appear] = 1
    for p in np.nonzero((state == 1) & world.walk[peds.cw, k])[0]:
        wi = int(peds.cw[p])
        if len(J):
            WIp = world.ct.w_in[jn.conn[J], wi]
            WOp = world.ct.w_out[jn.conn[J], wi]
            fl_ = geo.front[J] - jn.c0[J]
            rl_ = geo.rear[J] - jn.c0[J]
            rel = np.isfinite(WIp) & (rl_ < WOp)
            dist = WIp - fl_
            vj_ = v[J]
            cannot = rel & (dist < vj_**2 / (2.0 * 2.0) + 3.0) & ((vj_ > 0.3) | (dist < 1.0))
            if cannot.any():
                continue
        state[p] = 2
    wk = state == 2
    if wk.any():
        peds.u = np.where(wk, peds.u + peds.step, peds.u)
        d, u, ln = peds.direction, peds.u, peds.cw_length
        gone = wk & (((d > 0) & (u > ln + 0.5)) | ((d < 0) & (u < -0.5)))
        state[gone] = 3


def _integrate(
    run: _Run,
    fc: _FleetConsts,
    paths: PathTable,
    mo: _Motion,
    x: FloatArray,
    y: FloatArray,
    counters: dict[str, int],
) -> None:
    """Take the step; drop agents far from the ego (at pose x, y) or at the end of their paths."""
    F = run.fleet
    F["s"], F["v"], F["a"] = mo.s_new, mo.v_new, mo.a_state
    far = fc.not_ego & (np.hypot(x - x[0], y - y[0]) > 180.0)
    off_end = fc.not_ego & (mo.s_new + F["front_off"] > paths.length[F["pid"]] - 0.5)
    cull = far | off_end
    if cull.any():
        counters["culled"] += int(np.count_nonzero(far))
        keep_rows = ~cull
        run.fleet = {key: arr[keep_rows] for key, arr in F.items()}
        run.version += 1


def _xy(paths: PathTable, pid: np.ndarray, s: np.ndarray) -> tuple[FloatArray, FloatArray]:
    return paths.sample(pid, s, paths.x), paths.sample(pid, s, paths.y)


def _pose(
    paths: PathTable,
    pid: np.ndarray,
    s: np.ndarray,
    lc_s0: np.ndarray,
    lc_len: np.ndarray,
    lc_d0: np.ndarray,
    here: np.ndarray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Poses on paths with the lane-change lateral blend d(s) = d0 (1 - quintic((s - s0) / len))."""
    if here is None:
        here = paths.sample(pid, s, paths.stacked)
    x, y, h = here[:, 0], here[:, 1], here[:, 2]
    in_lc = lc_len > 0
    if not np.any(in_lc):
        z = np.zeros(len(s))
        return x, y, h, z, z
    sig = np.where(in_lc, (s - lc_s0) / np.where(in_lc, lc_len, 1.0), 1.0)
    q, dq = _quintic(sig)
    d = np.where(in_lc, lc_d0 * (1.0 - q), 0.0)
    ddds = np.where(in_lc, -lc_d0 * dq / np.where(in_lc, lc_len, 1.0), 0.0)
    x = x - np.sin(h) * d
    y = y + np.cos(h) * d
    return x, y, h + np.arctan(ddds), d, ddds


@dataclass(frozen=True)
class _Occupancy:
    """The M occupancy points of one step that :func:`_leaders_fast` searches (rear / front of every vehicle,
    and of its source lane during a lane change)."""

    lane: np.ndarray  # (M,) lane index of each point
    pos: np.ndarray  # (M,) [m] rear position of the occupying vehicle in that lane
    vehicle: np.ndarray  # (M,) the vehicle of each point
    not_self: np.ndarray  # (N, M) bool: ``vehicle != row``
    half_l: np.ndarray  # (1, M) [m] half length of ``vehicle``


def _leaders_fast(
    lane_off: np.ndarray,
    pid: np.ndarray,
    occ: _Occupancy,
    front: np.ndarray,
    center: np.ndarray,
    rows: np.ndarray,
    v: np.ndarray,
) -> tuple[FloatArray, FloatArray]:
    """Gap [m] and speed of the nearest vehicle ahead on each vehicle's path (lane-based occupancy).

    ``lane_off`` (n_paths, n_lanes + 1): lane start offsets on every path (NaN: lane not on the path);
    ``pid`` (N,) the followers' paths; ``occ`` the occupancy points. A point on a lane that is not on the
    follower's path is NaN and never ahead.
    """
    pos = lane_off[pid[:, None], occ.lane[None, :]] + occ.pos[None, :]  # (N, M) rear of j in i's path coordinates
    ok = occ.not_self & (pos + occ.half_l > center[:, None])
    gap = np.where(ok, pos - front[:, None], np.inf)
    jm = np.argmin(gap, axis=1)
    g = gap[rows, jm]
    return g, np.where(np.isfinite(g), v[occ.vehicle[jm]], 0.0)


def _side(g: LaneGraph, dst: tuple[str, ...], lane_idx: int) -> float:
    """+1 if the target chain is the left neighbour of the current lane, -1 if right."""
    lid = g.lane_ids[int(lane_idx)]
    lane = g.lanes[lid]
    if lane.left_neighbor is not None and lane.left_neighbor in dst:
        return 1.0
    return -1.0


def _target_s(paths: PathTable, tp: int, i: int, pid: np.ndarray, s: np.ndarray) -> float | None:
    """Arc length on target path tp of vehicle i (same lane-local fraction on the parallel lane)."""
    lane, loc = paths.lane_at(pid[i : i + 1], s[i : i + 1])
    g = paths.graph
    lane_obj = g.lanes[g.lane_ids[int(lane[0])]]
    for nb in (lane_obj.left_neighbor, lane_obj.right_neighbor):
        if nb is None:
            continue
        off = paths.lane_off[tp, g.lane_index[nb]]
        if np.isfinite(off):
            frac = float(loc[0]) / max(lane_obj.length, 1e-6)
            return float(off + frac * g.lanes[nb].length)
    return None


@dataclass(frozen=True)
class _Vehicles:
    """The per-vehicle arrays (N,) of one step that the lane-change decisions read (index 0 is the ego).

    The arrays are the simulation's own (not copies): a lane change written into ``pid`` / ``s`` is seen by the
    next decision of the same step.
    """

    pid: np.ndarray  # path index
    s: np.ndarray  # [m] arc length on the path
    v: np.ndarray  # [m/s]
    length: np.ndarray  # [m]
    front_off: np.ndarray  # [m] rear axle -> front bumper
    rear_off: np.ndarray  # [m] rear axle -> rear bumper
    occ_lane: np.ndarray  # (N, P) lane of every occupancy point (P = 2 or 4; sentinel lanes are absent)
    occ_pos: np.ndarray  # (N, P) [m] rear position of every occupancy point on its lane
    s0g: np.ndarray  # [m] IDM standstill gap
    t_h: np.ndarray  # [s] IDM time headway
    a_max: np.ndarray  # [m/s^2] IDM maximum acceleration
    b_comf: np.ndarray  # [m/s^2] IDM comfortable deceleration
    v0: np.ndarray  # [m/s] desired speed
    a_cmd: np.ndarray  # [m/s^2] this step's commanded acceleration
    is_ego: np.ndarray  # bool


def _gaps_on(paths: PathTable, tp: int, i: int, s_t: float, veh: _Vehicles) -> tuple[float, float, int, float]:
    """(gap to new leader, leader speed, new follower index or -1, gap of the new follower) on path tp.

    ``veh.occ_lane`` / ``veh.occ_pos``: the occupancy points of every vehicle.
    """
    length, front_off, rear_off, occ_lane, occ_pos, v = (
        veh.length,
        veh.front_off,
        veh.rear_off,
        veh.occ_lane,
        veh.occ_pos,
        veh.v,
    )
    tab = paths.lane_off[tp]
    pos = tab[occ_lane] + occ_pos  # (N, P) rear positions of every vehicle on tp
    pos[i] = np.nan
    fin = np.isfinite(pos)
    rear_min = np.where(fin, pos, np.inf).min(axis=1)
    front_max = np.where(fin, pos, -np.inf).max(axis=1) + length
    fi, ri = s_t + front_off[i], s_t - rear_off[i]
    ahead = np.isfinite(rear_min) & (rear_min + 0.5 * length > s_t)
    gl = np.where(ahead, rear_min - fi, np.inf)
    jl = int(np.argmin(gl))
    behind = np.isfinite(front_max) & ~ahead
    gf = np.where(behind, ri - front_max, np.inf)
    jf = int(np.argmin(gf))
    return float(gl[jl]), float(v[jl]) if np.isfinite(gl[jl]) else 0.0, jf if np.isfinite(gf[jf]) else -1, float(gf[jf])


def _lane_change_ok(
    paths: PathTable, tp: int, i: int, veh: _Vehicles, ego_follow_decel: float, strict: bool
) -> float | None:
    """Target arc length if vehicle i can safely change to path tp, else None."""
    v, s0g, t_h, a_max, b_comf, v0 = veh.v, veh.s0g, veh.t_h, veh.a_max, veh.b_comf, veh.v0
    s_t = _target_s(paths, tp, i, veh.pid, veh.s)
    if s_t is None:
        return None
    gl, vl, jf, gf = _gaps_on(paths, tp, i, s_t, veh)
    # gap acceptance of a human driver: a short headway behind the new leader is accepted for a while (the
    # IDM then opens the gap gently), the new follower must not need to brake harder than ego_follow_decel
    min_lead = max(6.0, 0.5 * v[i]) if strict else 2.0
    if gl < min_lead:
        return None
    one = slice(i, i + 1)
    a_i = _idm(
        v[one],
        v0[one],
        np.array([[gl]]),
        np.array([[vl]]),
        s0g[one],
        np.minimum(t_h[one], 0.8),
        a_max[one],
        b_comf[one],
    )[0]
    if a_i < -1.5:
        return None
    if jf >= 0:
        if gf < (max(6.0, 0.6 * v[jf]) if strict else 2.0):
            return None
        f = slice(jf, jf + 1)
        a_f = _idm(v[f], v0[f], np.array([[gf]]), np.array([[v[i]]]), s0g[f], t_h[f], a_max[f], b_comf[f])[0]
        if a_f < -ego_follow_decel:
            return None
    return s_t


def _mobil(
    paths: PathTable,
    tp: int,
    i: int,
    veh: _Vehicles,
    bias: float,
    politeness: float = 0.3,
    threshold: float = 0.3,
) -> tuple[float, float] | None:
    """MOBIL (Kesting et al. 2007): (target s, incentive) if safe and worthwhile, else None."""
    v, s0g, t_h, a_max, b_comf, v0 = veh.v, veh.s0g, veh.t_h, veh.a_max, veh.b_comf, veh.v0
    a_cmd, is_ego = veh.a_cmd, veh.is_ego
    s_t = _target_s(paths, tp, i, veh.pid, veh.s)
    if s_t is None:
        return None
    gl, vl, jf, gf = _gaps_on(paths, tp, i, s_t, veh)
    if gl < 3.0:
        return None
    one = slice(i, i + 1)
    a_new = _idm(v[one], v0[one], np.array([[gl]]), np.array([[vl]]), s0g[one], t_h[one], a_max[one], b_comf[one])[0]
    d_f = 0.0
    if jf >= 0:
        if gf < 3.0:
            return None
        f = slice(jf, jf + 1)
        a_f = _idm(v[f], v0[f], np.array([[gf]]), np.array([[v[i]]]), s0g[f], t_h[f], a_max[f], b_comf[f])[0]
        safe = 1.0 if is_ego[jf] else 2.0
        if a_f < -safe or (is_ego[jf] and gf < max(10.0, 1.0 * v[jf])):
            return None
        d_f = a_f - a_cmd[jf]
    incentive = a_new - a_cmd[i] + politeness * d_f + bias
    if incentive < threshold:
        return None
    return s_t, float(incentive)
