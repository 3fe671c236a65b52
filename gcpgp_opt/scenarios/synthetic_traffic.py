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
        geoms = []
        lane_len = {lid: g.lanes[lid].length for lid in g.lane_ids}
        lane_lim = {lid: g.speed_limit(lid) or 15.0 for lid in g.lane_ids}
        for lanes in self.paths:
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
            geoms.append((x, y, hh, kap, lims, env_c, env_l, float(sq[-1]), lanes, offs, env_e))
        p_max = max(len(gm[0]) for gm in geoms) + 2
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
        k_max = max(len(gm[8]) for gm in geoms)
        self.seq = np.full((n_p, k_max), n_l, np.int64)
        self.seq_off = np.full((n_p, k_max + 1), np.inf)
        for i, (x, y, hh, kap, lims, env_c, env_l, length, lanes, offs, env_e) in enumerate(geoms):
            n = len(x)
            for arr, src in (
                (self.x, x),
                (self.y, y),
                (self.h, hh),
                (self.kappa, kap),
                (self.limit, lims),
                (self.env_c, env_c),
                (self.env_l, env_l),
                (self.env_e, env_e),
            ):
                arr[i, :n] = src
                arr[i, n:] = src[-1]
            self.length[i] = length
            idx = [g.lane_index[lid] for lid in lanes]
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
    return _Paths(paths, route_choices, full_of, ego_pid0, lc_pid, path_conn, path_c0, path_c1)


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


def _initial_fleet(
    smap: SyntheticMap, ego: EgoPlan, spec: TrafficSpec, rng: np.random.Generator, ps: _Paths, k_total: int
) -> _InitialFleet:
    """Sample the agents around (not on) the ego, on exit chains, ahead of it and flowing in (draws from ``rng``)."""
    g = smap.graph
    dt = DT_S
    paths, route_choices, ego_pid0, lc_pid, path_c0 = ps.table, ps.route_choices, ps.ego_pid0, ps.lc_pid, ps.path_c0
    veh_pid: list[int] = [ego_pid0]
    veh_s: list[float] = [ego.s0]
    veh_v: list[float] = [ego.v0]
    veh_spawn: list[int] = [0]
    styles: list[DriverStyle] = [ego.style]
    lengths: list[float] = [EGO_PARAMS.length]
    widths: list[float] = [EGO_PARAMS.width]
    ego_front0 = ego.s0 + EGO_PARAMS.front_length
    ego_rear0 = ego.s0 - EGO_PARAMS.rear_length
    # ego position in lane terms for exclusion of initial agents around it
    ego_off = paths.lane_off[ego_pid0]
    lc_off = paths.lane_off[lc_pid] if lc_pid >= 0 else None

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

    n_entries = len(smap.entry_chains)
    for ci in range(n_entries):
        for pid in route_choices[ci][:1]:
            length = paths.length[pid]
            # initial vehicles over the first part of the chain (up to the stop line / road end)
            stop_at = path_c0[pid] if np.isfinite(path_c0[pid]) else length - 30.0
            s = float(rng.uniform(3.0, 25.0))
            while s < stop_at - 6.0:
                route_pid = int(rng.choice(route_choices[ci]))
                st = DriverStyle.sample_agent(rng)
                ln = float(rng.uniform(4.2, 5.4))
                if not _near_ego(route_pid, s, ln):
                    veh_pid.append(route_pid)
                    veh_s.append(s)
                    veh_v.append(float(rng.uniform(0.6, 1.0)) * float(paths.limit[route_pid, 0]) * st.speed_factor)
                    veh_spawn.append(0)
                    styles.append(st)
                    lengths.append(ln)
                    widths.append(float(rng.uniform(1.8, 2.1)))
                s += ln + float(rng.exponential(1.0 / spec.density_per_m)) + 8.0
    # vehicles already on exit chains (junction maps): first segments
    if smap.connectors:
        for lid, ch in smap.exit_chains.items():
            if g.lanes[lid].predecessors and not g.lanes[g.lanes[lid].predecessors[0]].is_connector:
                continue
            pid = paths.id_of(ch)
            s = float(rng.uniform(10.0, 40.0))
            while s < min(paths.length[pid] - 20.0, 160.0):
                st = DriverStyle.sample_agent(rng)
                ln = float(rng.uniform(4.2, 5.4))
                if not _near_ego(pid, s, ln):
                    veh_pid.append(pid)
                    veh_s.append(s)
                    veh_v.append(float(rng.uniform(0.7, 1.0)) * float(paths.limit[pid, 0]) * st.speed_factor)
                    veh_spawn.append(0)
                    styles.append(st)
                    lengths.append(ln)
                    widths.append(float(rng.uniform(1.8, 2.1)))
                s += ln + float(rng.exponential(1.0 / spec.density_per_m)) + 8.0
    if spec.lead_vehicle:
        st = DriverStyle.sample_agent(rng)
        st = DriverStyle(**{**st.__dict__, "speed_factor": float(rng.uniform(0.6, 0.85))})
        ln = float(rng.uniform(4.3, 5.2))
        gap = ego.v0 * ego.style.headway_s + ego.style.min_gap_m + float(rng.uniform(2.0, 15.0))
        veh_pid.append(ego_pid0)
        veh_s.append(ego_front0 + gap + ln / 2)
        veh_v.append(ego.v0 * float(rng.uniform(0.8, 1.0)))
        veh_spawn.append(0)
        styles.append(st)
        lengths.append(ln)
        widths.append(float(rng.uniform(1.8, 2.1)))
    # inflow
    for ci in range(n_entries):
        t = float(rng.exponential(1.0 / spec.inflow_per_s))
        while t < k_total * dt:
            st = DriverStyle.sample_agent(rng)
            route_pid = int(rng.choice(route_choices[ci]))
            veh_pid.append(route_pid)
            veh_s.append(0.0)
            veh_v.append(float(paths.limit[route_pid, 0]) * st.speed_factor * 0.9)
            veh_spawn.append(int(t / dt))
            styles.append(st)
            lengths.append(float(rng.uniform(4.2, 5.4)))
            widths.append(float(rng.uniform(1.8, 2.1)))
            t += float(rng.exponential(1.0 / spec.inflow_per_s)) + 1.5

    n_all = len(veh_pid)
    spawn_k = np.array(veh_spawn, np.int64)
    length_all = np.array(lengths)
    width_all = np.array(widths)
    fleet_all: dict[str, np.ndarray] = {
        "gid": np.arange(n_all, dtype=np.int64),
        "pid": np.array(veh_pid, np.int64),
        "s": np.array(veh_s, np.float64),
        "v": np.array(veh_v, np.float64),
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
    return _InitialFleet(fleet_all, spawn_k, length_all, width_all)


def _simulate(
    smap: SyntheticMap,
    conflicts: ConflictTable | None,
    ego: EgoPlan,
    spec: TrafficSpec,
    rng: np.random.Generator,
    monitor: Callable[[SimResult], None] | None,
    checkpoints: Sequence[int],
) -> SimResult:
    g = smap.graph
    dt = DT_S
    # -------- paths
    ps = _build_paths(smap, ego)
    paths, full_of, ego_pid0, lc_pid = ps.table, ps.full_of, ps.ego_pid0, ps.lc_pid
    path_conn, path_c0, path_c1 = ps.path_conn, ps.path_c0, ps.path_c1
    n_conn = len(smap.connectors)
    conn_rank = np.array([c.rank for c in smap.connectors] + [0], np.int64)
    conn_stop = np.array([c.stop_kind is not None for c in smap.connectors] + [False])
    stop_sign_kind = np.array(
        [c.stop_kind is not None and c.stop_kind.name == "STOP_SIGN" for c in smap.connectors] + [False]
    )
    ct = _conflict_tables(conflicts, n_conn, len(smap.crosswalks))
    ci_tab, co_tab, kind_tab = ct.c_in, ct.c_out, ct.kind
    wi_tab, wo_tab, wlo_tab, whi_tab = ct.w_in, ct.w_out, ct.w_lo, ct.w_hi

    k_total = spec.warmup_steps + spec.num_steps
    t_rel = (np.arange(k_total) - spec.warmup_steps - spec.num_history) * dt  # [s] relative to iteration 0
    if smap.signal is not None:
        tl_all = smap.signal.status(n_conn, t_rel, spec.signal_offset_s)
        walk_all = smap.signal.walk_allowed(len(smap.crosswalks), t_rel, spec.signal_offset_s)
    else:
        tl_all = np.zeros((n_conn, k_total), np.int8)
        walk_all = np.ones((len(smap.crosswalks), k_total), bool)
    tl_all_p = np.vstack([tl_all, np.zeros((1, k_total), np.int8)])

    # -------- vehicles: ego + initial agents + inflow agents
    fleet = _initial_fleet(smap, ego, spec, rng, ps, k_total)
    fleet_all, spawn_k, length_all, width_all = fleet.arrays, fleet.spawn_k, fleet.length, fleet.width
    n_all = len(spawn_k)
    init = spawn_k == 0
    F = {key: arr[init].copy() for key, arr in fleet_all.items()}
    spawn_list: list[int] = spawn_k.tolist()
    pending = sorted(np.nonzero(~init)[0].tolist(), key=lambda i: spawn_list[i])

    # -------- pedestrians
    cws = smap.crosswalks
    n_ped = spec.num_pedestrians if cws else 0
    ped_cw = rng.integers(0, max(len(cws), 1), n_ped)
    ped_dir = rng.choice([-1.0, 1.0], n_ped)
    ped_speed = rng.uniform(1.0, 1.6, n_ped)
    ped_jit = np.array([rng.uniform(-0.3, 0.3) * cws[c].width for c in ped_cw]) if n_ped else np.zeros(0)
    ped_appear = rng.integers(0, max(k_total - 60, 1), n_ped)
    ped_len = np.array([cws[c].length for c in ped_cw]) if n_ped else np.zeros(0)
    ped_u = np.where(ped_dir > 0, -0.5, ped_len + 0.5)
    ped_state = np.zeros(n_ped, np.int64)  # 0 not yet, 1 waiting, 2 walking, 3 gone
    if n_ped:
        cw_p0 = np.array([cws[c].p0 for c in ped_cw])
        ax = np.array([(cws[c].p1 - cws[c].p0) / cws[c].length for c in ped_cw])
    else:
        cw_p0 = ax = np.zeros((0, 2))
    nrm = np.stack([-ax[:, 1], ax[:, 0]], axis=-1) if n_ped else np.zeros((0, 2))
    ped_heading = np.arctan2(ax[:, 1] * ped_dir, ax[:, 0] * ped_dir)
    ped_off = nrm * ped_jit[:, None]  # [m] lateral offset of each pedestrian from the crossing line
    ped_step = ped_dir * ped_speed * dt  # [m] walking distance per step

    # -------- recording
    T = spec.num_steps
    kw = spec.warmup_steps
    rec_x = np.zeros((n_all, T))
    rec_y = np.zeros((n_all, T))
    rec_h = np.zeros((n_all, T))
    rec_v = np.zeros((n_all, T))
    rec_valid = np.zeros((n_all, T), bool)
    ped_x = np.zeros((n_ped, T))
    ped_y = np.zeros((n_ped, T))
    ped_h = np.zeros((n_ped, T))
    ped_v = np.zeros((n_ped, T))
    ped_valid = np.zeros((n_ped, T), bool)
    ego_rec = {key: np.zeros(T) for key in ("s", "v", "a", "d", "ddds", "gap")}
    ego_pid_rec = np.zeros(T, np.int64)
    ego_lc_k = -1
    counters = {"mobil_lane_changes": 0, "spawned": 0, "culled": 0}
    big = 1e9
    sentinel = paths.n_lanes
    is_signal = smap.control is Control.SIGNAL
    lc_waiting = False
    # per-vehicle (global id) cache of the held pairwise junction decisions
    cache_seen = np.full(n_all, -10, np.int64)
    cache_block = np.zeros(n_all, bool)
    cache_zone = np.full(n_all, np.inf)
    cache_bp = np.zeros(n_all, bool)
    cache_zp = np.full(n_all, np.inf)
    cache_fgid = np.full(n_all, -1, np.int64)
    cache_foff = np.zeros(n_all)

    def _result(nt: int) -> SimResult:
        """The recorded window's first ``nt`` steps (nt = T: the whole window)."""
        # agent tracks: vehicles (except the ego) then pedestrians; drop never-valid rows
        keep = np.nonzero(rec_valid[1:, :nt].any(axis=1))[0] + 1
        kp = np.nonzero(ped_valid[:, :nt].any(axis=1))[0]
        agent_type = np.concatenate(
            [np.full(len(keep), int(AgentType.VEHICLE)), np.full(len(kp), int(AgentType.PEDESTRIAN))]
        ).astype(np.int64)
        cat = np.concatenate
        lanes_before = paths.paths[ego_pid0]
        lanes_after = paths.paths[lc_pid] if (lc_pid >= 0 and ego_lc_k >= 0) else None
        return SimResult(
            ego_s=ego_rec["s"][:nt],
            ego_v=ego_rec["v"][:nt],
            ego_a=ego_rec["a"][:nt],
            ego_d=ego_rec["d"][:nt],
            ego_ddds=ego_rec["ddds"][:nt],
            ego_pid=ego_pid_rec[:nt],
            ego_x=rec_x[0, :nt],
            ego_y=rec_y[0, :nt],
            ego_heading=rec_h[0, :nt],
            agent_type=agent_type,
            agent_x=cat([rec_x[keep, :nt], ped_x[kp, :nt]]),
            agent_y=cat([rec_y[keep, :nt], ped_y[kp, :nt]]),
            agent_heading=cat([rec_h[keep, :nt], ped_h[kp, :nt]]),
            agent_v=cat([rec_v[keep, :nt], ped_v[kp, :nt]]),
            agent_length=cat([np.repeat(length_all[keep, None], nt, 1), np.full((len(kp), nt), 0.7)]),
            agent_width=cat([np.repeat(width_all[keep, None], nt, 1), np.full((len(kp), nt), 0.7)]),
            agent_valid=cat([rec_valid[keep, :nt], ped_valid[kp, :nt]]),
            tl_status=tl_all[:, kw : kw + nt],
            ego_lane_change_k=ego_lc_k,
            ego_leader_gap=ego_rec["gap"][:nt],
            paths=paths,
            ego_path_lanes=(lanes_before,) if lanes_after is None else (lanes_before, lanes_after),
            counters=dict(counters),
        )

    check_at = sorted({int(c) for c in checkpoints} if monitor is not None else set())
    if check_at and not (1 <= check_at[0] and check_at[-1] <= T):
        raise ValueError(f"checkpoints must lie in 1..{T}, got {check_at}")
    next_check = 0
    fleet_ver, cache_ver = 0, -1  # fleet_ver changes whenever vehicles are added or removed
    stacked = paths.stacked
    jcache_key: tuple[int, bytes, bytes] | None = None
    pair_ready = ped_ready = False

    for k in range(k_total):
        # ---- activation (inflow): the entry must be free
        due = [i for i in pending if spawn_list[i] <= k]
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
            fleet_ver += 1
        n = len(F["s"])
        if cache_ver != fleet_ver:  # per-fleet constants (recomputed only when the fleet changes)
            cache_ver = fleet_ver
            rows = np.arange(n)
            occ_j2, occ_j4 = np.repeat(rows, 2), np.repeat(rows, 4)
            not_self2 = occ_j2[None, :] != rows[:, None]
            not_self4 = occ_j4[None, :] != rows[:, None]
            half_l2 = (0.5 * F["length"][occ_j2])[None, :]
            half_l4 = (0.5 * F["length"][occ_j4])[None, :]
            idm_sq = 2.0 * np.sqrt(F["a_max"] * F["b_comf"])
            t_h_static = np.minimum(F["t_h"], 0.6)
            not_ego = ~F["is_ego"]
            zeros_n = np.zeros(n)
            gid_mod = F["gid"] % 10
            row_of = np.full(n_all, -1, np.int64)  # global id -> row
            row_of[F["gid"]] = rows
        pid, s, v, a = F["pid"], F["s"], F["v"], F["a"]
        length, front_off, rear_off = F["length"], F["front_off"], F["rear_off"]
        s0g, t_h, a_max, b_comf = F["s0g"], F["t_h"], F["a_max"], F["b_comf"]
        is_ego = F["is_ego"]
        src_pid, src_shift = F["src_pid"], F["src_shift"]
        crossed, go, commit_k, stop_k = F["crossed"], F["go"], F["commit_k"], F["stop_k"]
        # ---- geometry
        front = s + front_off
        rear = s - rear_off
        center = 0.5 * (front + rear)
        # ---- occupancy points: (lane, rear position in that lane)
        lane_rf, loc_rf = paths.lane_at(np.concatenate([pid, pid]), np.concatenate([rear, front]))
        lane_r, lane_f = lane_rf[:n], lane_rf[n:]
        loc_r, loc_f = loc_rf[:n], loc_rf[n:]
        in_lc = src_pid >= 0
        any_lc = bool(in_lc.any())
        if any_lc:  # (n, 4): rear/front points on the own path, then on the source path (sentinel: none)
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
        # ---- leader on own path (and on the source path during a lane change)
        if any_lc:
            ol, op, occ_j, not_self, half_l = occ_lane.ravel(), occ_pos.ravel(), occ_j4, not_self4, half_l4
        else:  # no lane change in progress: no source-lane points, (n, 2) occupancy (same gaps in _gaps_on)
            occ_lane = lane_rf.reshape(2, n).T
            occ_pos = np.concatenate([loc_r, loc_f - length]).reshape(2, n).T
            ol, op = occ_lane.ravel(), occ_pos.ravel()
            occ_j, not_self, half_l = occ_j2, not_self2, half_l2
        occ = _Occupancy(ol, op, occ_j, not_self, half_l)
        gapL, vL = _leaders_fast(paths.lane_off, pid, occ, front, center, rows, v)
        if any_lc:
            gap2, v2 = _leaders_fast(paths.lane_off, sp, occ, front + src_shift, center + src_shift, rows, v)
            gap2 = np.where(in_lc, gap2, np.inf)
            use2 = gap2 < gapL
            gapL = np.where(use2, gap2, gapL)
            vL = np.where(use2, v2, vL)
        # ---- desired speed: limit and curvature envelopes (with 1 s anticipation)
        s_la = s + np.maximum(v, 0.0) * 1.0
        # the ego reads its own curve envelope (per-style lateral limit) further ahead: one gather for all
        s_la_e = s[:1] + max(float(v[0]), 0.0) * _EGO_CURVE_LOOKAHEAD_S
        smp = paths.sample(np.concatenate([pid, pid, pid[:1]]), np.concatenate([s, s_la, s_la_e]), stacked)
        here = smp[:n]  # (n, 8): x, y, h, env_l, env_c, kappa, dkappa/ds, env_e at s
        la = smp[n : 2 * n]  # the same 1 s ahead
        v0 = np.minimum(F["f_speed"] * np.minimum(here[:, 3], la[:, 3]), F["f_curve"] * la[:, 4])
        env_e_now = here[0, 7]
        v_curve_e = float(min(env_e_now, smp[2 * n, 7]))
        v0[0] = min(float(v0[0]), v_curve_e)
        if lc_waiting:  # the ego wants to change lanes but has no gap: drop back to let one open
            v0[0] *= 0.85
        # ---- junction logic (on the subset J of vehicles before / on a connector)
        gapS, gapZ, gapP = np.full((3, n), np.inf)
        conn = path_conn[pid]
        c0_all = path_c0[pid]
        jc = (conn >= 0) & ~(rear - c0_all > path_c1[pid] - c0_all)
        J = np.nonzero(jc)[0]
        if len(J):
            pidJ = pid[J]
            jkey = (cache_ver, J.tobytes(), pidJ.tobytes())
            if jkey != jcache_key:  # constants of the junction subset (same vehicles on the same paths)
                jcache_key, pair_ready, ped_ready = jkey, False, False
                nj = len(J)
                rj = np.arange(nj)
                cidx = path_conn[pidJ]
                c0 = path_c0[pidJ]
                amj = a_max[J]
                ego_j = is_ego[J]
                b_stop = np.where(ego_j, 2.8, 3.5)
                two_b_stop = 2.0 * b_stop
                sk = stop_sign_kind[cidx]
                not_sk = ~sk
                has_line = conn_stop[cidx]
                gidJ = F["gid"][J]
                two_b_comf_j = 2.0 * b_comf[J]
                half_len_j = 0.5 * length[J][None, :]
                rank = conn_rank[cidx]
            fl = front[J] - c0
            rl = rear[J] - c0
            vj, aj = v[J], a[J]
            crossed[J] |= fl >= 0.0
            cr = crossed[J]
            commit_k[J] = np.where(cr & (commit_k[J] > k), k, commit_k[J])
            status = tl_all_p[cidx, k]
            d_line = -fl
            ramp = np.where(ego_j, (b_stop + np.maximum(aj, 0.0)) / max(ego.style.jerk_max, 0.5), 0.3)
            can_stop = d_line > vj**2 / two_b_stop + vj * ramp * 0.5 + 0.5
            light_ok = ((status == 0) | ((status == 1) & ~can_stop)) if is_signal else np.ones(nj, bool)
            at_line = (fl > -4.5) & (fl <= 0.5)
            newly_stopped = sk & at_line & (vj < 0.3) & (stop_k[J] < 0)
            stop_k[J[newly_stopped]] = k
            stop_kj = stop_k[J]
            sign_ok = not_sk | ((stop_kj >= 0) & (k - stop_kj >= 5))
            permit = (light_ok & sign_ok) | cr
            committed = go[J] | cr
            ck = commit_k[J]
            # pairwise conflict logic at 3.3 Hz (decisions held for 0.2 s, about a fifth of a human reaction
            # time; the commit latch, lights and signs are evaluated every step); at once for a new vehicle
            full = (k % 3 == 0) or bool((cache_seen[gidJ] < k - 3).any())
            if full:
                if not pair_ready:  # pairwise constants of the junction subset
                    pair_ready = True
                    ZI = ci_tab[cidx[:, None], cidx[None, :]]  # zone on i's connector w.r.t. j (row i, column j)
                    ZO = co_tab[cidx[:, None], cidx[None, :]]
                    K = kind_tab[cidx[:, None], cidx[None, :]]
                    ZIj = ZI.T
                    ZOj = ZO.T
                    k_cross = K == 0
                    k_merge = K == 1
                    cross_like = k_cross | k_merge
                    same_dir = k_merge | (K == 2)
                    lower = rj[None, :] < rj[:, None]
                    not_same = rj[None, :] != rj[:, None]
                    # agents keep an extra margin to the (defensive, slower-reacting) ego expert
                    gi = F["gap_acc"][J][:, None] + np.where(
                        ego_j[None, :] & ~ego_j[:, None], _AGENT_EGO_EXTRA_GAP_S, 0.0
                    )
                flj = fl[None, :]
                rlj = rl[None, :]
                occ_z = (flj > ZIj) & (rlj < ZOj)
                before = fl[:, None] < ZI
                vmax_i = np.maximum(v0[J], 1.0)
                # time for every vehicle (row) to reach / clear its zone w.r.t. every other vehicle (column)
                tt = _travel_time(
                    np.stack([ZI - fl[:, None], ZO - rl[:, None]]), vj[:, None], amj[:, None], vmax_i[:, None]
                )
                t_arr_i, t_clr_i = tt[0], tt[1]
                t_arr_j = np.where(occ_z, 0.0, t_arr_i.T)
                t_clr_j = (np.maximum(ZO - rl[:, None], 0.0) / np.maximum(vj, 1.0)[:, None]).T
                arrival = np.where(stop_kj >= 0, stop_kj, big).astype(np.float64)
                cj = committed[None, :]
                ci_ = committed[:, None]
                eta_i = np.where(np.isnan(t_arr_i), big, t_arr_i)
                if not np.isfinite(eta_i).all():  # as nan_to_num: +-inf -> the largest finite floats
                    eta_i = np.nan_to_num(t_arr_i, nan=big)
                eta_j = np.where(occ_z, 0.0, eta_i.T)
                earlier = (arrival[None, :] < arrival[:, None]) | (
                    (arrival[None, :] == arrival[:, None]) & ((eta_j < eta_i) | ((eta_j == eta_i) & lower))
                )
                prio = (
                    (cj & ~ci_)
                    | (cj & ci_ & ((ck[None, :] < ck[:, None]) | ((ck[None, :] == ck[:, None]) & lower)))
                    | (~cj & ~ci_ & ((rank[None, :] > rank[:, None]) | ((rank[None, :] == rank[:, None]) & earlier)))
                )
                # pedestrians in crosswalk zones
                blockP = np.zeros(nj, bool)
                zoneP = np.full(nj, np.inf)
                walking = ped_state == 2
                if n_ped and walking.any():
                    if not ped_ready:
                        ped_ready = True
                        WI = wi_tab[cidx[:, None], ped_cw[None, :]]
                        WO = wo_tab[cidx[:, None], ped_cw[None, :]]
                        lo = wlo_tab[cidx[:, None], ped_cw[None, :]]
                        hi = whi_tab[cidx[:, None], ped_cw[None, :]]
                    up = ped_u[None, :]
                    in_strip = (up >= lo) & (up <= hi)
                    t_pin = np.where(ped_dir[None, :] > 0, (lo - up), (up - hi)) / ped_speed[None, :]
                    t_pout = np.where(ped_dir[None, :] > 0, (hi - up), (up - lo)) / ped_speed[None, :]
                    ta = _travel_time(WI - fl[:, None], vj[:, None], amj[:, None], vmax_i[:, None])
                    tc = _travel_time(WO - rl[:, None], vj[:, None], amj[:, None], vmax_i[:, None])
                    coming = (t_pout > 0) & (t_pin < tc + 1.5) & (t_pout > ta - 1.0)
                    bp = walking[None, :] & (fl[:, None] < WI) & (in_strip | coming)
                    zoneP = np.min(np.where(bp, WI, np.inf), axis=1)
                    blockP = np.any(bp, axis=1)
                # a slow vehicle held by its leader short of its zone (queue) or by pedestrians does not compete
                held = ((F["obs_gap"][J] + 1.0 < ZIj - flj) & (vj < 2.0)[None, :] & ~occ_z) | (blockP & ~committed)[
                    None, :
                ]
                competing = (committed | permit)[None, :] & not_same & ~held
                # crossing: j must arrive after i cleared (+gap) or clear before i arrives (-gap); merge: j must
                # arrive after i entered (+gap) so that it ends up following i
                t_free_i = np.where(k_merge, t_arr_i, t_clr_i)
                overlap = (t_arr_j < t_free_i + gi) & (t_clr_j + gi > t_arr_i) & (t_arr_j < 12.0)
                block = before & competing & cross_like & ((occ_z & k_cross) | (prio & overlap))
                # same-direction vehicles inside merge/diverge zones: aligned leader
                follow = competing & same_dir & occ_z
                aligned_rear = ZI + (rlj - ZIj)
                ahead = (aligned_rear + half_len_j) > (0.5 * (fl + rl))[:, None]
                fgap = np.where(follow & ahead, aligned_rear - fl[:, None], np.inf)
                jf = np.argmin(fgap, axis=1)
                gf = fgap[rj, jf]
                any_block = np.any(block, axis=1)
                zone_entry = np.min(np.where(block, ZI, np.inf), axis=1)
                cache_seen[gidJ] = k
                cache_block[gidJ] = any_block
                cache_zone[gidJ] = zone_entry
                cache_bp[gidJ] = blockP
                cache_zp[gidJ] = zoneP
                has_f = np.isfinite(gf)
                cache_fgid[gidJ] = np.where(has_f, gidJ[jf], -1)
                cache_foff[gidJ] = np.where(has_f, ZI[rj, jf] - ZIj[rj, jf], 0.0)
            else:
                any_block = cache_block[gidJ]
                zone_entry = cache_zone[gidJ]
                blockP = cache_bp[gidJ]
                zoneP = cache_zp[gidJ]
                lead = row_of[cache_fgid[gidJ]]
                ok_f = (cache_fgid[gidJ] >= 0) & (lead >= 0)
                lead_c = np.where(ok_f, lead, 0)
                rl_lead = rear[lead_c] - c0_all[lead_c]
                gf = np.where(ok_f, cache_foff[gidJ] + rl_lead - fl, np.inf)
                jf = np.zeros(nj, np.int64)
                vj_lead = v[lead_c]
            # commit latch: permitted, no conflict, within comfortable stopping distance (or crossed)
            d_commit = vj**2 / two_b_comf_j + 0.5 * vj + 2.0
            gj = go[J]
            newly = ~gj & permit & ~any_block & ~blockP & (fl > -d_commit)
            gj = gj | newly
            commit_k[J] = np.where(newly & (ck > k), k, ck)
            wait_line = ~cr & (~permit | (~gj & (any_block | blockP)))
            line_gap = c0 - 0.3 - front[J]
            gs = np.where(wait_line & has_line, line_gap, np.inf)
            gs = np.where(wait_line & ~has_line, c0 + np.minimum(zone_entry, zoneP) - 0.5 - front[J], gs)
            inside = gj & ~wait_line
            gz = np.where(inside & any_block, c0 + zone_entry - 0.5 - front[J], np.inf)
            gp = np.where(inside & blockP, c0 + zoneP - 0.5 - front[J], np.inf)
            # yellow / red: a vehicle that has not crossed and can still stop must stop at the line
            stop_light = ~cr & ~light_ok
            gs = np.where(stop_light, line_gap, gs)
            gj &= ~stop_light
            go[J] = gj
            gapS[J], gapZ[J], gapP[J] = gs, gz, gp
            use_f = np.isfinite(gf) & (gf < gapL[J])
            gapL[J] = np.where(use_f, gf, gapL[J])
            vL[J] = np.where(use_f, vj[jf] if full else vj_lead, vL[J])
        # ---- IDM over obstacles (stop lines and zones: short headway, 1 m standstill gap)
        g_static = np.minimum(np.minimum(gapS, gapZ), gapP)
        a_cmd = _idm2(v, v0, gapL, vL, g_static, s0g, t_h, a_max, idm_sq, t_h_static)
        F["obs_gap"] = gapL  # leader only: "held in a queue" (not by the own stop line)
        # finish a stop decisively (IDM's asymptotic creep is not human-like)
        a_cmd = np.where((v < 0.6) & (a_cmd < -0.05), np.minimum(a_cmd, -0.6), a_cmd)
        # ego (row 0): keep the centre acceleration a + d (w^2 + dw/dt) (nuPlan's lon. comfort signal) in bounds
        # on curves, rate-limit the command (jerk), clip; agents: clipped only
        v_e = float(v[0])
        om2 = (v_e * float(here[0, 5])) ** 2
        alp = abs(v_e * v_e * float(here[0, 6]))
        dctr = EGO_PARAMS.rear_axle_to_center
        ego_hi = max(min(ego.style.accel_max, 2.0 - dctr * (om2 + alp)), 0.0)
        ego_lo = -_EGO_DECEL_MAX + dctr * max(0.0, alp - om2)
        a_new = np.minimum(np.maximum(a_cmd, -7.0), a_max)
        # hard curve-speed cap: track the envelope from above (the IDM free term alone lets the speed overshoot)
        a_curve = (v_curve_e - v_e) / _EGO_CURVE_GAIN_S
        a_c = min(max(min(float(a_cmd[0]), a_curve), ego_lo), ego_hi)
        j_e = (_EGO_JERK_EMERGENCY if a_c < -2.0 else ego.style.jerk_max) * dt
        a0 = float(a[0])
        a_new[0] = min(max(a0 + min(max(a_c - a0, -j_e), j_e), ego_lo), ego_hi)
        v_new = v + a_new * dt
        stopped = v_new < 0.0
        a_eff = np.where(stopped, -v / dt, a_new)
        v_new = np.maximum(v_new, 0.0)
        a_state = np.where(stopped | ((v_new <= 0.0) & (a_new < 0)), 0.0, a_new)
        s_new = s + v * dt + 0.5 * a_eff * dt * dt

        # ---- record (state at step k, before integration)
        any_blend = bool((F["lc_len"] > 0).any())
        if any_blend:
            x, y, hd, dlat, ddds = _pose(paths, pid, s, F["lc_s0"], F["lc_len"], F["lc_d0"], here)
        else:  # no lateral blend in progress: poses on the paths
            x, y, hd = here[:, 0], here[:, 1], here[:, 2]
            dlat = ddds = zeros_n if len(zeros_n) == n else np.zeros(n)
        kr = k - kw
        if kr >= 0:
            gid = F["gid"]
            rec_x[gid, kr] = x
            rec_y[gid, kr] = y
            rec_h[gid, kr] = hd
            rec_v[gid, kr] = v
            rec_valid[gid, kr] = True
            ego_rec["s"][kr] = s[0]
            ego_rec["v"][kr] = v[0]
            ego_rec["a"][kr] = a_eff[0]
            ego_rec["d"][kr] = dlat[0]
            ego_rec["ddds"][kr] = ddds[0]
            ego_rec["gap"][kr] = gapL[0]
            ego_pid_rec[kr] = pid[0]
            if n_ped:
                pxy = cw_p0 + ax * ped_u[:, None] + ped_off
                ped_x[:, kr] = pxy[:, 0]
                ped_y[:, kr] = pxy[:, 1]
                ped_h[:, kr] = ped_heading
                ped_v[:, kr] = np.where(ped_state == 2, ped_speed, 0.0)
                ped_valid[:, kr] = (ped_state == 1) | (ped_state == 2)

        # ---- lane changes (after recording the pre-step state)
        veh = _Vehicles(
            pid, s, v, length, front_off, rear_off, occ_lane, occ_pos, s0g, t_h, a_max, b_comf, v0, a_cmd, is_ego
        )
        if any_lc:
            lc_done = in_lc & (np.abs(dlat) < 0.3)
            src_pid[lc_done] = -1
        if any_blend:
            blend_over = (F["lc_len"] > 0) & (s > F["lc_s0"] + F["lc_len"])
            F["lc_len"][blend_over] = 0.0
        if ego.lane_change_to is not None and ego_lc_k < 0 and t_rel[k] >= ego.lane_change_after_s and v[0] > 3.0:
            ok = _lane_change_ok(paths, lc_pid, 0, veh, ego_follow_decel=1.5, strict=True)
            lc_waiting = ok is None
            if ok is not None:
                s_t = ok
                sgn = _side(g, paths.paths[lc_pid], paths.lane_at(pid[:1], s[:1])[0][0])
                w_lane = float(g.lanes[paths.paths[lc_pid][0]].width)
                src_shift[0] = s[0] - s_t
                src_pid[0] = pid[0]
                pid[0] = lc_pid
                F["lc_s0"][0] = s_t
                F["lc_len"][0] = max(v[0] * ego.style.lane_change_s, 30.0)
                F["lc_d0"][0] = -sgn * w_lane
                s_new[0] = s_t + (s_new[0] - s[0])
                ego_lc_k = kr
                lc_waiting = False
        # agents: MOBIL every second (staggered), only on chains without a connector ahead
        last_mobil = F["last_mobil"]
        cand = np.nonzero(gid_mod == k % 10)[0]
        if len(cand):
            cand = cand[
                not_ego[cand]
                & (src_pid[cand] < 0)
                & (k - last_mobil[cand] >= 10)
                & ~jc[cand]
                & (gapL[cand] < 80.0)
                & (v[cand] < 0.92 * v0[cand])
                & (v[cand] > 2.0)
            ]
        for i in cand.tolist():
            last_mobil[i] = k
            if jc[i] or path_conn[pid[i]] >= 0 and not (s[i] - rear_off[i] > path_c1[pid[i]]):
                continue
            li = int(lane_f[i])
            if li >= paths.n_lanes:
                continue
            lane = g.lanes[g.lane_ids[li]]
            best = None
            for nb, sgn in ((lane.left_neighbor, 1.0), (lane.right_neighbor, -1.0)):
                if nb is None or nb not in full_of:
                    continue
                tp = full_of[nb]
                res = _mobil(paths, tp, i, veh, bias=0.1 if sgn < 0 else 0.0)
                if res is not None and (best is None or res[1] > best[1]):
                    best = (tp, res[1], res[0], sgn, float(g.lanes[nb].width))
            if best is not None:
                tp, _, s_t, sgn, w_lane = best
                src_shift[i] = s[i] - s_t
                src_pid[i] = pid[i]
                pid[i] = tp
                F["lc_s0"][i] = s_t
                F["lc_len"][i] = max(v[i] * F["lc_dur"][i], 20.0)
                F["lc_d0"][i] = -sgn * w_lane
                s_new[i] = s_t + (s_new[i] - s[i])
                counters["mobil_lane_changes"] += 1
        # ---- pedestrians
        if n_ped:
            appear = (ped_state == 0) & (ped_appear <= k)
            ped_state[appear] = 1
            for p in np.nonzero((ped_state == 1) & walk_all[ped_cw, k])[0]:
                wi = int(ped_cw[p])
                if len(J):
                    WIp = wi_tab[conn[J], wi]
                    WOp = wo_tab[conn[J], wi]
                    fl_ = front[J] - c0_all[J]
                    rl_ = rear[J] - c0_all[J]
                    rel = np.isfinite(WIp) & (rl_ < WOp)
                    dist = WIp - fl_
                    vj_ = v[J]
                    cannot = rel & (dist < vj_**2 / (2.0 * 2.0) + 3.0) & ((vj_ > 0.3) | (dist < 1.0))
                    if cannot.any():
                        continue
                ped_state[p] = 2
            wk = ped_state == 2
            if wk.any():
                ped_u = np.where(wk, ped_u + ped_step, ped_u)
                gone = wk & (((ped_dir > 0) & (ped_u > ped_len + 0.5)) | ((ped_dir < 0) & (ped_u < -0.5)))
                ped_state[gone] = 3

        # ---- integrate, cull
        F["s"], F["v"], F["a"] = s_new, v_new, a_state
        far = not_ego & (np.hypot(x - x[0], y - y[0]) > 180.0)
        off_end = not_ego & (s_new + front_off > paths.length[pid] - 0.5)
        cull = far | off_end
        if cull.any():
            counters["culled"] += int(np.count_nonzero(far))
            keep_rows = ~cull
            F = {key: arr[keep_rows] for key, arr in F.items()}
            fleet_ver += 1
        while monitor is not None and next_check < len(check_at) and kr + 1 == check_at[next_check]:
            next_check += 1
            monitor(_result(kr + 1))

    return _result(T)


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
