"""Procedural map families for the synthetic scenario suites.

Families (:class:`MapFamily`): signalised and unsignalised 4-way junctions, signalised T junctions and
yield/stop-controlled T junctions, straight and curved multi-lane roads. Conventions (nuPlan-like, US
right-hand traffic, ``nuplan_benchmark.md`` §7.2):

* every approach lane group (one arm, one direction, one segment) is a roadblock; the connectors from
  approach A to exit B form one roadblock (a nuPlan lane-group connector) ``rbc-a<A>-a<B>``;
* lane index 0 of a lane group is the lane next to the road centre (leftmost in driving direction);
  ``left_neighbor`` / ``right_neighbor`` link same-direction lanes of one roadblock;
* approach lanes end at the stop line, connectors start there, cross the crosswalk and the junction box and
  end at the exit lane start (beyond the exit crosswalk); approaches may carry dedicated left / right turn
  lanes (only connected to turn connectors);
* connectors are quintic Bezier curves whose first and last three control points are collinear, so their
  curvature is 0 at both ends and matches the straight lanes they join (curvature-continuous: the yaw
  acceleration stays bounded at connector entry); the control length is chosen per connector to minimise
  the peak curvature.

Geometry is in metres in a map frame centred on the junction (roads: starting at the origin).
"""

from __future__ import annotations

import enum
import hashlib
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from math import comb

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from gcpgp_opt.maps.builders import (
    lane_from_centerline,
    link_lanes,
    offset_polyline,
    shoulder_polygons,
    straight,
)
from gcpgp_opt.maps.lane_graph import (
    Crosswalk,
    Lane,
    LaneGraph,
    StopLine,
    StopLineKind,
    polyline_arclength,
    resample_polyline,
)
from gcpgp_opt.types import FloatArray, wrap_angle

CONNECTOR_STEP_M = 0.5
"""[m] vertex spacing of connector centrelines (lanes use 1 m)."""


class MapFamily(str, enum.Enum):
    FOUR_WAY_SIGNAL = "four_way_signal"
    FOUR_WAY_STOP = "four_way_stop"
    T_SIGNAL = "t_signal"
    T_YIELD = "t_yield"
    STRAIGHT_ROAD = "straight_road"
    CURVED_ROAD = "curved_road"

    @property
    def is_junction(self) -> bool:
        return self not in (MapFamily.STRAIGHT_ROAD, MapFamily.CURVED_ROAD)

    @property
    def is_signalised(self) -> bool:
        return self in (MapFamily.FOUR_WAY_SIGNAL, MapFamily.T_SIGNAL)


class Control(str, enum.Enum):
    """Junction control."""

    SIGNAL = "signal"
    ALL_WAY_STOP = "all_way_stop"
    MINOR_STOP = "minor_stop"  # T: stem approach has a stop sign, major road has priority
    MINOR_YIELD = "minor_yield"  # T: stem approach has a yield sign
    NONE = "none"


class Turn(str, enum.Enum):
    LEFT = "left"
    STRAIGHT = "straight"
    RIGHT = "right"


@dataclass(frozen=True)
class ConnectorInfo:
    """A junction lane connector.

    Attributes:
        lane_id: connector lane id.
        from_arm / to_arm: approach and exit arm indices.
        turn: manoeuvre.
        src_lane / dst_lane: approach lane (ends at the stop line) and exit lane ids.
        rank: static priority (higher goes first; equal ranks: first come first served).
        protected: True for a protected (conflict-free) signal movement.
        stop_kind: the stop polygon governing this connector (None: no stop line, e.g. major road of a T).
    """

    lane_id: str
    from_arm: int
    to_arm: int
    turn: Turn
    src_lane: str
    dst_lane: str
    rank: int
    protected: bool
    stop_kind: StopLineKind | None


@dataclass(frozen=True)
class CrosswalkInfo:
    """A crosswalk across one arm; pedestrians walk from ``p0`` to ``p1`` (or back), curb to curb.

    Attributes:
        id: crosswalk id (as in the lane graph).
        arm: arm index it crosses.
        p0, p1: (2,) [m] curb end points of the walking line (outside the road by 1 m).
        width: [m] crosswalk width (along the arm).
    """

    id: str
    arm: int
    p0: FloatArray
    p1: FloatArray
    width: float

    @property
    def length(self) -> float:
        return float(np.hypot(*(self.p1 - self.p0)))


@dataclass(frozen=True)
class SignalPlan:
    """Fixed-time signal plan: phases run in order, each followed by yellow then all-red.

    Attributes:
        phases: per phase, the connector indices (into ``SyntheticMap.connectors``) that are green.
        green_s: (n_phases,) [s] green durations.
        yellow_s: [s] yellow duration (every phase).
        all_red_s: [s] all-red clearance after each yellow.
        walk: per phase, the crosswalk indices whose pedestrians may start walking during that phase's green.
    """

    phases: tuple[tuple[int, ...], ...]
    green_s: FloatArray
    yellow_s: float
    all_red_s: float
    walk: tuple[tuple[int, ...], ...]

    def __post_init__(self) -> None:
        if len(self.phases) == 0 or len(self.phases) != len(self.green_s) or len(self.walk) != len(self.phases):
            raise ValueError("SignalPlan: phases, green_s and walk must have the same non-zero length")
        if np.any(self.green_s <= 0) or self.yellow_s <= 0 or self.all_red_s < 0:
            raise ValueError("SignalPlan: durations must be positive")

    @property
    def cycle_s(self) -> float:
        return float(np.sum(self.green_s) + len(self.phases) * (self.yellow_s + self.all_red_s))

    def phase_starts(self) -> FloatArray:
        """(n_phases,) [s] cycle time at which each phase's green begins."""
        per = self.green_s + self.yellow_s + self.all_red_s
        return np.concatenate([[0.0], np.cumsum(per)[:-1]])

    def status(self, num_connectors: int, times_s: np.ndarray, offset_s: float) -> np.ndarray:
        """(C, K) int8 TrafficLightStatus codes of every connector at times ``times_s`` [s].

        Cycle time = (t + offset) mod cycle. Connectors green in no phase stay red.
        """
        ct = np.mod(np.asarray(times_s, np.float64) + offset_s, self.cycle_s)
        out = np.full((num_connectors, len(ct)), 2, np.int8)
        for start, g, conns in zip(self.phase_starts(), self.green_s, self.phases, strict=True):
            tau = ct - start
            green = (tau >= 0) & (tau < g)
            yellow = (tau >= g) & (tau < g + self.yellow_s)
            idx = np.asarray(conns, np.int64)
            if len(idx):
                out[idx[:, None], np.nonzero(green)[0][None, :]] = 0
                out[idx[:, None], np.nonzero(yellow)[0][None, :]] = 1
        return out

    def walk_allowed(self, num_crosswalks: int, times_s: np.ndarray, offset_s: float) -> np.ndarray:
        """(W, K) bool: pedestrians may *start* crossing (first 55 % of the green of a walk phase)."""
        ct = np.mod(np.asarray(times_s, np.float64) + offset_s, self.cycle_s)
        out = np.zeros((num_crosswalks, len(ct)), bool)
        for start, g, cws in zip(self.phase_starts(), self.green_s, self.walk, strict=True):
            tau = ct - start
            ok = (tau >= 0) & (tau < 0.55 * g)
            for w in cws:
                out[w] |= ok
        return out


@dataclass(frozen=True)
class SyntheticMap:
    """A generated map with the structure the traffic simulator needs besides the lane graph.

    Attributes:
        graph: the lane graph.
        family: map family.
        control: junction control.
        connectors: junction connectors (index = connector index used by the simulator / signal plan).
        entry_chains: lane chains on which traffic enters the map (from the map boundary to the stop line
            for approaches, whole roads for road maps), each a tuple of lane ids.
        exit_chains: first exit lane id -> chain of lanes to the map boundary (roads: lane -> rest of road).
        crosswalks: crosswalks (pedestrian crossing lines).
        signal: the signal plan (signalised families) or None.
        speed_limits: lane id -> [m/s].
        params: generation parameters (JSON-serialisable, for metadata).
    """

    graph: LaneGraph
    family: MapFamily
    control: Control
    connectors: tuple[ConnectorInfo, ...]
    entry_chains: tuple[tuple[str, ...], ...]
    exit_chains: dict[str, tuple[str, ...]]
    crosswalks: tuple[CrosswalkInfo, ...]
    signal: SignalPlan | None
    params: dict[str, object] = field(default_factory=dict)

    @cached_property
    def connector_index(self) -> dict[str, int]:
        return {c.lane_id: i for i, c in enumerate(self.connectors)}


# ---------------------------------------------------------------------------------------------- geometry
@lru_cache(maxsize=64)
def _bernstein(num: int, degree: int) -> FloatArray:
    """(num, degree + 1) Bernstein basis of ``degree`` at ``np.linspace(0, 1, num)`` (cached, read-only)."""
    tt = np.linspace(0.0, 1.0, num)[:, None]
    b = np.stack([comb(degree, k) * (1 - tt) ** (degree - k) * tt**k for k in range(degree + 1)], axis=-2)[..., 0]
    b.setflags(write=False)
    return b


def _bezier5(ctrl: FloatArray, num: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Quintic Bezier points, first and second derivatives for (..., 6, 2) control points at
    ``np.linspace(0, 1, num)``."""
    n = 5
    d1c = n * (ctrl[..., 1:, :] - ctrl[..., :-1, :])  # (..., 5, 2)
    d2c = (n - 1) * (d1c[..., 1:, :] - d1c[..., :-1, :])  # (..., 4, 2)
    p = _bezier5_points(ctrl, num)
    d1 = np.einsum("kj,...jd->...kd", _bernstein(num, n - 1), d1c)
    d2 = np.einsum("kj,...jd->...kd", _bernstein(num, n - 2), d2c)
    return p, d1, d2


def _bezier5_points(ctrl: FloatArray, num: int) -> FloatArray:
    """Quintic Bezier points (..., num, 2) for (..., 6, 2) control points at ``np.linspace(0, 1, num)``."""
    return np.einsum("kj,...jd->...kd", _bernstein(num, 5), ctrl)


def smooth_connector(
    p0: FloatArray, h0: float, p1: FloatArray, h1: float, step: float = CONNECTOR_STEP_M
) -> FloatArray:
    """(P, 2) curvature-continuous connector from pose (p0, h0) to (p1, h1) [m, rad].

    Quintic Bezier with control points p0, p0 + a t0, p0 + 2a t0, p1 - 2a t1, p1 - a t1, p1 (zero curvature at
    both ends); the control length a is chosen from a grid to minimise the peak |curvature|.
    """
    p0 = np.asarray(p0, np.float64)
    p1 = np.asarray(p1, np.float64)
    t0 = np.array([np.cos(h0), np.sin(h0)])
    t1 = np.array([np.cos(h1), np.sin(h1)])
    chord = float(np.hypot(*(p1 - p0)))
    lam = np.linspace(0.08, 0.34, 14)[:, None, None] * chord  # (G, 1, 1)
    ctrl = np.stack(
        [
            np.broadcast_to(p0, (len(lam), 2)),
            p0 + lam[:, 0] * t0,
            p0 + 2 * lam[:, 0] * t0,
            p1 - 2 * lam[:, 0] * t1,
            p1 - lam[:, 0] * t1,
            np.broadcast_to(p1, (len(lam), 2)),
        ],
        axis=1,
    )  # (G, 6, 2)
    t = np.linspace(0.0, 1.0, 60)
    _, d1, d2 = _bezier5(ctrl, len(t))
    sp = np.hypot(d1[..., 0], d1[..., 1])
    kappa = (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / np.maximum(sp, 1e-9) ** 3
    # peak curvature plus a penalty on its rate (yaw acceleration) per unit length
    ds = sp * (t[1] - t[0])
    dk = np.abs(np.diff(kappa, axis=1)) / np.maximum(ds[:, 1:], 1e-6)
    cost = np.max(np.abs(kappa), axis=1) + 2.0 * np.max(dk, axis=1)
    best = int(np.argmin(cost))
    pts = _bezier5_points(ctrl[best], max(int(chord * 8), 50))
    return resample_polyline(pts, step)


def _quintic(sigma: FloatArray) -> FloatArray:
    s = np.clip(sigma, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def _content_id(family: MapFamily, lanes: dict[str, Lane]) -> str:
    """Map id unique per geometry (feature caches key on it): ``<family>-<12 hex digits of a SHA-1>``."""
    h = hashlib.sha1(family.value.encode())
    for lid, lane in lanes.items():
        h.update(lid.encode())
        h.update(np.ascontiguousarray(lane.centerline).tobytes())
    return f"{family.value}-{h.hexdigest()[:12]}"


# ---------------------------------------------------------------------------------------------- junctions
@dataclass(frozen=True)
class _Arm:
    angle: float
    n_left: int
    n_through: int
    n_right: int
    n_out: int
    speed: float
    major: bool

    @property
    def n_in(self) -> int:
        return self.n_left + self.n_through + self.n_right


def _turn_of(a_angle: float, b_angle: float) -> Turn | None:
    d = float(wrap_angle(b_angle - (a_angle + np.pi)))
    if abs(d) < np.pi / 4:
        return Turn.STRAIGHT
    if np.pi / 4 <= d <= 3 * np.pi / 4:
        return Turn.LEFT
    if -3 * np.pi / 4 <= d <= -np.pi / 4:
        return Turn.RIGHT
    return None  # U-turn


@dataclass(frozen=True)
class _ArmFrame:
    """Frame of a junction arm at its mouth (the stop line).

    Attributes:
        u: (2,) unit vector from the junction centre outwards along the arm.
        n: (2,) unit normal, ``u`` turned left by 90 degrees: approach lanes lie at +n, exit lanes at -n.
        mouth_m: [m] distance of the stop line from the junction centre along ``u``.
        lane_width: [m] lane width.
        edge_in: [m] lateral offset (along ``n``) of the approach side's road edge (>= 0).
        edge_out: [m] lateral offset of the exit side's road edge (<= 0).
    """

    u: FloatArray
    n: FloatArray
    mouth_m: float
    lane_width: float
    edge_in: float
    edge_out: float

    def __post_init__(self) -> None:
        if self.u.shape != (2,) or self.n.shape != (2,):
            raise ValueError("_ArmFrame: u and n must have shape (2,)")
        if self.mouth_m <= 0 or self.lane_width <= 0 or self.edge_in < 0 or self.edge_out > 0:
            raise ValueError("_ArmFrame: mouth distance and lane width must be positive, edges on their sides")

    def at(self, s: float, y: float) -> FloatArray:
        """(2,) [m] the point ``s`` along the arm from the centre, ``y`` to its left."""
        return self.u * s + self.n * y


@dataclass(frozen=True)
class _ArmLanes:
    """Straight lanes of one junction arm.

    Attributes:
        lanes: lane id -> lane: the approach lanes, then the exit lanes (lane by lane, segments in driving order).
        entry_chains: per approach lane (index 0 next to the road centre), its lane ids from the map boundary
            to the stop line.
        exit_chains: per exit lane (index 0 next to the road centre), its lane ids from the mouth to the map
            boundary.
        entry_xy: (n_in, 2) [m] end points of the approach lanes (on the stop line).
        exit_xy: (n_out, 2) [m] start points of the exit lanes (on the mouth).
    """

    lanes: dict[str, Lane]
    entry_chains: tuple[tuple[str, ...], ...]
    exit_chains: tuple[tuple[str, ...], ...]
    entry_xy: FloatArray
    exit_xy: FloatArray

    def __post_init__(self) -> None:
        if self.entry_xy.shape != (len(self.entry_chains), 2) or self.exit_xy.shape != (len(self.exit_chains), 2):
            raise ValueError("_ArmLanes: entry_xy / exit_xy must be (n_in, 2) / (n_out, 2)")


def _draw_arm(
    rng: np.random.Generator, angle: float, major: bool, n_through: int, speed: float, signal: bool, pocket: bool
) -> _Arm:
    """An approach of ``n_through`` through lanes [speed: m/s] with random turn pockets (signalised
    junctions only; ``pocket``: a left-turn lane is required). Its exit lane count is set later."""
    want_left = signal and (pocket or rng.random() < 0.55)
    n_left = (2 if (n_through >= 3 and rng.random() < 0.4) else 1) if want_left else 0
    n_right = 1 if (signal and rng.random() < 0.3) else 0
    return _Arm(angle, n_left, n_through, n_right, 0, speed, major)


def _draw_arms(
    rng: np.random.Generator, family: MapFamily, require_left_pocket_on: int | None
) -> tuple[float, float, list[_Arm]]:
    """Rotation [rad], lane width [m] and the arms of a random junction of ``family``.

    Arms run counter-clockwise from the first major arm (4-way: major, minor, major, minor; T: the stem is
    arm 1). Exit lanes: enough for the straight traffic from the opposite arm and for dual lefts; the T stem
    has as many exit lanes as approach lanes.
    """
    four = family in (MapFamily.FOUR_WAY_SIGNAL, MapFamily.FOUR_WAY_STOP)
    rot = float(rng.uniform(-np.pi, np.pi))
    w = float(np.round(rng.uniform(3.0, 3.8), 2))
    base = np.array([0.0, 0.5, 1.0, 1.5] if four else [0.0, 0.5, 1.0]) * np.pi
    majors = [True, False, True, False] if four else [True, False, True]
    angles = wrap_angle(base + rot + rng.uniform(-0.08, 0.08, len(base)))
    v_major = float(np.round(rng.uniform(10.0, 17.0), 1))
    v_minor = float(np.round(rng.uniform(8.0, min(v_major, 13.5)), 1))
    signal = family.is_signalised
    n_major = int(rng.choice([1, 2, 3], p=[0.3, 0.5, 0.2]))
    n_minor = int(rng.choice([1, 2], p=[0.6, 0.4]))
    if not signal:
        n_major = min(n_major, 2)
        n_minor = 1
    arms: list[_Arm] = []
    for a, ang in enumerate(angles):
        if not four and a == 1:  # T stem: 1 or 2 lanes, no pockets (left-most turns left, right-most right)
            arms.append(_Arm(float(ang), 0, n_minor, 0, 0, v_minor, False))
            continue
        major = majors[a]
        n_th = n_major if major else n_minor
        arms.append(
            _draw_arm(rng, float(ang), major, n_th, v_major if major else v_minor, signal, require_left_pocket_on == a)
        )
    return rot, w, [replace(ar, n_out=_exit_lane_count(arms, b, four)) for b, ar in enumerate(arms)]


def _exit_lane_count(arms: list[_Arm], b: int, four: bool) -> int:
    """Number of exit lanes of arm ``b``: straight traffic from the opposite arm, lefts (dual lefts too)."""
    need = 1
    for a, ar in enumerate(arms):
        if a == b:
            continue
        t = _turn_of(ar.angle, arms[b].angle)
        if t is Turn.STRAIGHT:
            need = max(need, ar.n_through)
        elif t is Turn.LEFT:
            need = max(need, ar.n_left, 1)
    if not four and b == 1:
        need = max(need, arms[1].n_through)
    return need


def _mouth_distances(arms: list[_Arm], w: float, four: bool, crosswalk_w: float, corner: float) -> FloatArray:
    """(A,) [m] stop-line distances from the centre: clear the crossing roads (lane width ``w`` [m]), the curb
    corner allowance ``corner`` [m] and the crosswalk (``crosswalk_w`` [m] wide)."""
    na = len(arms)
    dist = np.zeros(na)
    for a in range(na):
        ext = 0.0
        for b in range(na):
            if b == a:
                continue
            rel = float(wrap_angle(arms[b].angle - arms[a].angle))
            if abs(rel) > 3 * np.pi / 4:
                continue
            side_w = (arms[b].n_out if rel > 0 else arms[b].n_in) * w  # the side of road b facing arm a
            ext = max(ext, side_w / max(np.sin(abs(rel)), 0.7))
        if not four and a != 1:  # major arms of a T: clear the stem's width too
            ext = max(ext, max(arms[1].n_in, arms[1].n_out) * w)
        dist[a] = ext + corner + crosswalk_w + 1.3
    # T: the side of the major road away from the stem has no crossing road; keep symmetric boxes anyway
    return dist


def _arm_frame(ar: _Arm, mouth_m: float, w: float) -> _ArmFrame:
    u = np.array([np.cos(ar.angle), np.sin(ar.angle)])
    return _ArmFrame(u, np.array([-u[1], u[0]]), mouth_m, w, ar.n_in * w, -ar.n_out * w)


def _lane_chain(
    tag: str, j: int, n_lanes: int, frame: _ArmFrame, y: float, stations: list[float], speed: float
) -> dict[str, Lane]:
    """Lane ``j`` (of ``n_lanes`` side by side) of a straight chain ``y`` [m] left of the arm axis: one lane
    ``<tag><k>.<j>`` (roadblock ``rb-<tag><k>``) from ``stations[k]`` to ``stations[k + 1]`` [m] along the arm."""
    lanes: dict[str, Lane] = {}
    for k in range(len(stations) - 1):
        lid = f"{tag}{k}.{j}"
        lanes[lid] = lane_from_centerline(
            lid,
            straight(frame.at(stations[k], y), frame.at(stations[k + 1], y), step=5.0),
            frame.lane_width,
            resample_m=None,
            roadblock_id=f"rb-{tag}{k}",
            speed_limit_mps=speed,
            left_neighbor=f"{tag}{k}.{j - 1}" if j > 0 else None,
            right_neighbor=f"{tag}{k}.{j + 1}" if j + 1 < n_lanes else None,
            successors=(f"{tag}{k + 1}.{j}",) if k + 2 < len(stations) else (),
        )
    return lanes


def _arm_lanes(a: int, ar: _Arm, frame: _ArmFrame, seg_in: list[float], seg_out: FloatArray) -> _ArmLanes:
    """Approach lanes (``a<a>i<k>.<j>``, segments ``seg_in`` [m] far to near) and exit lanes
    (``a<a>o<k>.<j>``, segments ``seg_out`` [m] near to far) of arm ``a``."""
    w, d0 = frame.lane_width, frame.mouth_m
    inbound = [d0 + sum(seg_in)]
    for length in seg_in:
        inbound.append(inbound[-1] - length)
    outbound = [d0]
    for length in seg_out:
        outbound.append(outbound[-1] + length)
    lanes: dict[str, Lane] = {}
    entry: list[tuple[str, ...]] = []
    for j in range(ar.n_in):  # towards the centre, at +n (j + 0.5) w; j = 0 next to the centre line
        chain = _lane_chain(f"a{a}i", j, ar.n_in, frame, (j + 0.5) * w, inbound, ar.speed)
        lanes.update(chain)
        entry.append(tuple(chain))
    exits: list[tuple[str, ...]] = []
    for j in range(ar.n_out):  # outwards, at -n (j + 0.5) w
        chain = _lane_chain(f"a{a}o", j, ar.n_out, frame, -(j + 0.5) * w, outbound, ar.speed)
        lanes.update(chain)
        exits.append(tuple(chain))
    entry_xy = np.array([frame.at(d0, (j + 0.5) * w) for j in range(ar.n_in)]).reshape(-1, 2)
    exit_xy = np.array([frame.at(d0, -(j + 0.5) * w) for j in range(ar.n_out)]).reshape(-1, 2)
    return _ArmLanes(lanes, tuple(entry), tuple(exits), entry_xy, exit_xy)


def _draw_control(rng: np.random.Generator, family: MapFamily) -> Control:
    """Junction control of ``family`` (T yield: a stop or a yield sign on the stem; that draw is made for every
    family)."""
    minor = Control.MINOR_STOP if rng.random() < 0.5 else Control.MINOR_YIELD
    return {
        MapFamily.FOUR_WAY_SIGNAL: Control.SIGNAL,
        MapFamily.T_SIGNAL: Control.SIGNAL,
        MapFamily.FOUR_WAY_STOP: Control.ALL_WAY_STOP,
        MapFamily.T_YIELD: minor,
    }[family]


def _connector_pairs(ar: _Arm, br: _Arm, turn: Turn) -> list[tuple[int, int]]:
    """(approach lane, exit lane) index pairs connected for the movement ``turn`` from arm ``ar`` to ``br``:
    straight lanes one to one, left pockets one to one (else the inner through lane), the outer lane right."""
    if turn is Turn.STRAIGHT:
        return [(ar.n_left + j, j) for j in range(min(ar.n_through, br.n_out))]
    if turn is Turn.LEFT:
        if ar.n_left:
            return [(j, j) for j in range(min(ar.n_left, br.n_out))]
        return [(0, 0)] if ar.n_through else []
    return [(ar.n_in - 1, br.n_out - 1)] if ar.n_in else []


def _connector_priority(control: Control, turn: Turn, ar: _Arm, stem: bool) -> tuple[int, bool, StopLineKind | None]:
    """(rank, protected, stop kind) of the connectors leaving arm ``ar`` with ``turn`` (``stem``: the arm is
    the stem of a T)."""
    if control is Control.SIGNAL:
        if turn is Turn.LEFT and ar.n_left:
            return 2, True, StopLineKind.TRAFFIC_LIGHT
        rank = 1 if turn is Turn.LEFT and not stem else 2  # permitted left: yields to opposing traffic
        return rank, False, StopLineKind.TRAFFIC_LIGHT
    if control is Control.ALL_WAY_STOP:
        return 1, False, StopLineKind.STOP_SIGN
    if stem:
        return 1, False, StopLineKind.STOP_SIGN if control is Control.MINOR_STOP else StopLineKind.YIELD
    return (2 if turn is Turn.LEFT else 3), False, None


def _junction_connectors(
    arms: list[_Arm], arm_lanes: list[_ArmLanes], control: Control, four: bool, w: float
) -> tuple[dict[str, Lane], list[ConnectorInfo]]:
    """Connector lanes ``c<a>.<ja>-<b>.<jb>`` (roadblock ``rbc-a<a>-a<b>``) from approach lane ja of arm a to
    exit lane jb of arm b, and their :class:`ConnectorInfo`."""
    lanes: dict[str, Lane] = {}
    conns: list[ConnectorInfo] = []
    for a, ar in enumerate(arms):
        for b, br in enumerate(arms):
            turn = None if a == b else _turn_of(ar.angle, br.angle)
            if turn is None:
                continue
            rank, protected, stop_kind = _connector_priority(control, turn, ar, not four and a == 1)
            for ja, jb in _connector_pairs(ar, br, turn):
                cid = f"c{a}.{ja}-{b}.{jb}"
                src_lane = arm_lanes[a].entry_chains[ja][-1]
                dst_lane = arm_lanes[b].exit_chains[jb][0]
                lanes[cid] = lane_from_centerline(
                    cid,
                    smooth_connector(
                        arm_lanes[a].entry_xy[ja], float(ar.angle + np.pi), arm_lanes[b].exit_xy[jb], float(br.angle)
                    ),
                    w,
                    resample_m=None,
                    roadblock_id=f"rbc-a{a}-a{b}",
                    speed_limit_mps=min(ar.speed, br.speed),
                    successors=(dst_lane,),
                    is_connector=True,
                    has_traffic_light=control is Control.SIGNAL,
                )
                conns.append(ConnectorInfo(cid, a, b, turn, src_lane, dst_lane, rank, protected, stop_kind))
    return lanes, conns


def _arm_markings(
    a: int, ar: _Arm, frame: _ArmFrame, crosswalk_w: float, conns: list[ConnectorInfo]
) -> tuple[StopLine | None, Crosswalk, CrosswalkInfo]:
    """Stop line of arm ``a`` (a 0.5 m strip upstream of the approach ends; None: none or mixed kinds) and its
    crosswalk (``crosswalk_w`` [m] wide, 0.8 m inside the mouth) as polygon and walking line."""
    u, n, d0 = frame.u, frame.n, frame.mouth_m
    ymin, ymax = frame.edge_out, frame.edge_in
    kinds_here = {c.stop_kind for c in conns if c.from_arm == a}
    sl_kind = next(iter(kinds_here)) if len(kinds_here) == 1 else None
    stop_line = None
    if sl_kind is not None and ar.n_in:
        poly = Polygon([u * d0, u * d0 + n * ymax, u * (d0 + 0.5) + n * ymax, u * (d0 + 0.5)])
        stop_line = StopLine(f"stop-a{a}", poly, sl_kind, tuple(c.lane_id for c in conns if c.from_arm == a))
    c_hi, c_lo = d0 - 0.8, d0 - 0.8 - crosswalk_w
    cid = f"cw-a{a}"
    poly = Polygon(
        [
            u * c_lo + n * (ymin - 0.5),
            u * c_hi + n * (ymin - 0.5),
            u * c_hi + n * (ymax + 0.5),
            u * c_lo + n * (ymax + 0.5),
        ]
    )
    um = 0.5 * (c_hi + c_lo)
    walk = CrosswalkInfo(cid, a, u * um + n * (ymin - 1.5), u * um + n * (ymax + 1.5), crosswalk_w)
    return stop_line, Crosswalk(cid, poly), walk


def _intersection_polygon(frames: list[_ArmFrame], conns: list[ConnectorInfo], lanes: dict[str, Lane]) -> Polygon:
    """Convex hull of the arm mouths and of the connector boundaries (connectors may bulge slightly outside
    the mouths)."""
    pts = [np.asarray([fr.at(fr.mouth_m, y) for fr in frames for y in (fr.edge_out, fr.edge_in)])]
    for c in conns:
        ln = lanes[c.lane_id]
        pts += [ln.left_boundary, ln.right_boundary]
    return shapely.convex_hull(shapely.MultiPoint(np.concatenate(pts)))


def _junction_params(w: float, rot: float, arms: list[_Arm], control: Control) -> dict[str, object]:
    """Generation parameters of a junction (JSON-serialisable)."""
    return {
        "lane_width_m": w,
        "rotation_rad": round(rot, 4),
        "arms": [
            {
                "angle": round(ar.angle, 4),
                "left": ar.n_left,
                "through": ar.n_through,
                "right": ar.n_right,
                "out": ar.n_out,
                "speed_limit_mps": ar.speed,
            }
            for ar in arms
        ],
        "control": control.value,
    }


def build_junction(
    rng: np.random.Generator,
    family: MapFamily,
    *,
    require_left_pocket_on: int | None = None,
    min_exit_length: float = 0.0,
    shoulders: bool = True,
) -> SyntheticMap:
    """A random 4-way or T junction of ``family``.

    Args:
        rng: random generator (all geometry and control parameters are drawn from it).
        family: a junction family.
        require_left_pocket_on: arm index that must have a dedicated left-turn lane (protected-left phase).
        min_exit_length: [m] minimum length of every exit arm (the ego must stay on the map for 25 s).
        shoulders: build the shoulder ring (``extra_drivable``); False defers it to :func:`with_shoulders`
            (same map otherwise; the generator adds it only to attempts that survive the simulation).
    """
    if not family.is_junction:
        raise ValueError(f"{family.value} is not a junction family")
    four = family in (MapFamily.FOUR_WAY_SIGNAL, MapFamily.FOUR_WAY_STOP)
    rot, w, arms = _draw_arms(rng, family, require_left_pocket_on)
    cw = float(rng.uniform(3.0, 4.0))  # [m] crosswalk width
    corner = float(rng.uniform(4.5, 7.5))  # [m] curb corner allowance (right-turn peak radius >= ~8 m)
    dist = _mouth_distances(arms, w, four, cw, corner)
    frames = [_arm_frame(ar, dist[a], w) for a, ar in enumerate(arms)]
    l_in = 170.0  # [m] approach length
    l_out = max(min_exit_length, 26.0 * max(ar.speed for ar in arms) + 60.0)
    n_seg_out = max(int(np.ceil(l_out / 90.0)), 2)
    arm_lanes = [
        _arm_lanes(a, ar, frames[a], [l_in - 60.0, 60.0], np.full(n_seg_out, l_out / n_seg_out))
        for a, ar in enumerate(arms)
    ]
    control = _draw_control(rng, family)
    conn_lanes, conns = _junction_connectors(arms, arm_lanes, control, four, w)
    lanes = {lid: ln for al in arm_lanes for lid, ln in al.lanes.items()} | conn_lanes
    succ_add: dict[str, list[str]] = {}
    for c in conns:
        succ_add.setdefault(c.src_lane, []).append(c.lane_id)
    for lid, extra in succ_add.items():
        lanes[lid] = replace(lanes[lid], successors=tuple(lanes[lid].successors) + tuple(extra))
    lanes = link_lanes(lanes)
    marks = [_arm_markings(a, ar, frames[a], cw, conns) for a, ar in enumerate(arms)]
    crosswalks = [walk for _, _, walk in marks]
    inter_poly = _intersection_polygon(frames, conns, lanes)
    graph = LaneGraph(
        lanes=lanes,
        stop_lines=tuple(sl for sl, _, _ in marks if sl is not None),
        crosswalks=tuple(poly for _, poly, _ in marks),
        intersections=(inter_poly,),
        extra_drivable=shoulder_polygons([ln.polygon for ln in lanes.values()] + [inter_poly]) if shoulders else (),
        map_id=_content_id(family, lanes),
    )
    return SyntheticMap(
        graph=graph,
        family=family,
        control=control,
        connectors=tuple(conns),
        entry_chains=tuple(chain for al in arm_lanes for chain in al.entry_chains),
        exit_chains={chain[k]: chain[k:] for al in arm_lanes for chain in al.exit_chains for k in range(len(chain))},
        crosswalks=tuple(crosswalks),
        signal=_signal_plan(rng, arms, conns, crosswalks, four) if control is Control.SIGNAL else None,
        params=_junction_params(w, rot, arms, control),
    )


def _signal_plan(
    rng: np.random.Generator, arms: list[_Arm], conns: list[ConnectorInfo], crosswalks: list[CrosswalkInfo], four: bool
) -> SignalPlan:
    """Per axis: an optional protected-left phase (turn pockets), then a through phase (straight, right and
    permitted lefts). Pedestrians cross the arms of the *other* axes during a through phase."""
    axes = [(0, 2), (1, 3)] if four else [(0, 2), (1,)]
    phases: list[tuple[int, ...]] = []
    greens: list[float] = []
    walks: list[tuple[int, ...]] = []
    for axis in axes:
        prot = tuple(i for i, c in enumerate(conns) if c.from_arm in axis and c.protected)
        if prot:
            phases.append(prot)
            greens.append(float(rng.uniform(6.0, 10.0)))
            walks.append(())
        thr = tuple(i for i, c in enumerate(conns) if c.from_arm in axis and not c.protected)
        phases.append(thr)
        greens.append(float(rng.uniform(12.0, 22.0)))
        walks.append(tuple(k for k, cw in enumerate(crosswalks) if cw.arm not in axis))
    return SignalPlan(
        phases=tuple(phases),
        green_s=np.asarray(greens),
        yellow_s=float(rng.uniform(3.5, 4.0)),
        all_red_s=float(rng.uniform(1.5, 2.5)),
        walk=tuple(walks),
    )


# ---------------------------------------------------------------------------------------------- roads
def build_road(
    rng: np.random.Generator, curved: bool, *, min_lanes: int = 1, min_length: float = 0.0, shoulders: bool = True
) -> SyntheticMap:
    """A straight or curved two-way road with 1-3 lanes per direction, split into ~100 m roadblocks.

    Curved roads follow a smooth curvature profile (sum of raised-cosine bumps, |radius| >= 120 m), so the
    curvature is continuous everywhere. ``shoulders``: as in :func:`build_junction`.
    """
    w = float(np.round(rng.uniform(3.0, 3.8), 2))
    n_fwd = int(rng.integers(max(min_lanes, 1), 4))
    n_bwd = int(rng.integers(1, 3))
    v = float(np.round(rng.uniform(8.0, 17.0), 1))
    length = max(min_length, 27.0 * v + 140.0)
    ds = 1.0
    s = np.arange(0.0, length + ds, ds)
    kappa = np.zeros_like(s)
    if curved:
        n_b = int(rng.integers(1, 4))
        for _ in range(n_b):
            c = rng.uniform(0.1, 0.9) * length
            half = rng.uniform(60.0, 150.0)
            k_peak = rng.choice([-1.0, 1.0]) * rng.uniform(1 / 400.0, 1 / 120.0)
            m = np.abs(s - c) < half
            kappa[m] += k_peak * 0.5 * (1 + np.cos(np.pi * (s[m] - c) / half))
        kappa = np.clip(kappa, -1 / 120.0, 1 / 120.0)
    rot = float(rng.uniform(-np.pi, np.pi))
    heading = rot + np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds)])
    xy = np.zeros((len(s), 2))
    xy[1:, 0] = np.cumsum(0.5 * (np.cos(heading[1:]) + np.cos(heading[:-1])) * ds)
    xy[1:, 1] = np.cumsum(0.5 * (np.sin(heading[1:]) + np.sin(heading[:-1])) * ds)
    n_seg = max(int(np.round(length / 100.0)), 2)
    cuts = np.linspace(0, len(s) - 1, n_seg + 1).astype(int)
    lanes: dict[str, Lane] = {}
    chains: list[tuple[str, ...]] = []
    exit_chains: dict[str, tuple[str, ...]] = {}
    for direction, n_l in (("f", n_fwd), ("b", n_bwd)):
        for j in range(n_l):
            # forward lanes on the right of the reference line (offset -), backward lanes on the left
            off = -(j + 0.5) * w if direction == "f" else (j + 0.5) * w
            ref = offset_polyline(xy, off)
            if direction == "b":
                ref = ref[::-1]
            chain = []
            for k in range(n_seg):
                lo, hi = cuts[k], cuts[k + 1]
                pts = ref[lo : hi + 1]
                lid = f"r{direction}{k}.{j}"
                chain.append(lid)
                lanes[lid] = lane_from_centerline(
                    lid,
                    pts,
                    w,
                    resample_m=None,
                    roadblock_id=f"rb-r{direction}{k}",
                    speed_limit_mps=v,
                    left_neighbor=f"r{direction}{k}.{j - 1}" if j > 0 else None,
                    right_neighbor=f"r{direction}{k}.{j + 1}" if j + 1 < n_l else None,
                    successors=(f"r{direction}{k + 1}.{j}",) if k + 1 < n_seg else (),
                )
            chains.append(tuple(chain))
            for k in range(len(chain)):
                exit_chains[chain[k]] = tuple(chain[k:])
    lanes = link_lanes(lanes)
    family = MapFamily.CURVED_ROAD if curved else MapFamily.STRAIGHT_ROAD
    graph = LaneGraph(
        lanes=lanes,
        extra_drivable=shoulder_polygons([ln.polygon for ln in lanes.values()]) if shoulders else (),
        map_id=_content_id(family, lanes),
    )
    params: dict[str, object] = {
        "lane_width_m": w,
        "lanes_forward": n_fwd,
        "lanes_backward": n_bwd,
        "speed_limit_mps": v,
        "length_m": round(length, 1),
    }
    return SyntheticMap(
        graph=graph,
        family=family,
        control=Control.NONE,
        connectors=(),
        entry_chains=tuple(chains),
        exit_chains=exit_chains,
        crosswalks=(),
        signal=None,
        params=params,
    )


def build_map(rng: np.random.Generator, family: MapFamily, **kwargs: object) -> SyntheticMap:
    """Dispatch to :func:`build_junction` / :func:`build_road`."""
    if family.is_junction:
        return build_junction(rng, family, **kwargs)  # type: ignore[arg-type]
    return build_road(rng, family is MapFamily.CURVED_ROAD, **kwargs)  # type: ignore[arg-type]


def with_shoulders(smap: SyntheticMap) -> SyntheticMap:
    """The map with its shoulder ring (``extra_drivable``), exactly as ``build_map(..., shoulders=True)``
    builds it: the ring around the lane polygons and the junction box. A map that has it is returned as is."""
    g = smap.graph
    if g.extra_drivable:
        return smap
    graph = LaneGraph(
        lanes=g.lanes,
        stop_lines=g.stop_lines,
        crosswalks=g.crosswalks,
        intersections=g.intersections,
        extra_drivable=shoulder_polygons([ln.polygon for ln in g.lanes.values()] + list(g.intersections)),
        map_id=g.map_id,
    )
    return replace(smap, graph=graph)


# ---------------------------------------------------------------------------------------------- conflicts
@dataclass(frozen=True)
class ConflictTable:
    """Pairwise connector conflict zones and connector/crosswalk zones (connector-local arc lengths).

    Attributes:
        c_in, c_out: (C, C) [m] arc-length interval on connector a (row) overlapped by connector b's swept
            strip (NaN: no conflict).
        kind: (C, C) int8: 0 crossing, 1 same direction (merge), 2 diverge (same source lane), -1 none.
        w_in, w_out: (C, W) [m] interval on connector c where a vehicle is on crosswalk w (NaN: none).
        w_lo, w_hi: (C, W) [m] interval along the crosswalk walking line (from p0) covered by connector c.
    """

    c_in: FloatArray
    c_out: FloatArray
    kind: np.ndarray
    w_in: FloatArray
    w_out: FloatArray
    w_lo: FloatArray
    w_hi: FloatArray


def conflict_table(smap: SyntheticMap, half_width: float = 1.45, ped_margin: float = 1.6) -> ConflictTable:
    """Conflict zones of a junction map (vectorised with shapely)."""
    cons = smap.connectors
    nc, nw = len(cons), len(smap.crosswalks)
    c_in = np.full((nc, nc), np.nan)
    c_out = np.full((nc, nc), np.nan)
    kind = np.full((nc, nc), -1, np.int8)
    w_in = np.full((nc, nw), np.nan)
    w_out = np.full((nc, nw), np.nan)
    w_lo = np.full((nc, nw), np.nan)
    w_hi = np.full((nc, nw), np.nan)
    if nc == 0:
        return ConflictTable(c_in, c_out, kind, w_in, w_out, w_lo, w_hi)
    lines = [smap.graph.lanes[c.lane_id].centerline for c in cons]
    strips = shapely.buffer(np.array([LineString(c) for c in lines], dtype=object), half_width, cap_style="flat")
    hit = shapely.intersects(strips[:, None], strips[None, :])
    ii, jj = np.nonzero(np.triu(hit, 1))
    if len(ii):
        inter = shapely.intersection(strips[ii], strips[jj])
        ls = [LineString(c) for c in lines]
        for a, b, g in zip(ii, jj, inter, strict=True):
            if g.is_empty or g.area < 0.05:
                continue
            pts = shapely.points(shapely.get_coordinates(g.boundary))
            for p, q in ((a, b), (b, a)):
                s = shapely.line_locate_point(ls[p], pts)
                c_in[p, q], c_out[p, q] = float(s.min()), float(s.max())
            if cons[a].src_lane == cons[b].src_lane:
                k = 2
            else:
                # heading difference in the middle of the zone
                sa = 0.5 * (c_in[a, b] + c_out[a, b])
                sb = 0.5 * (c_in[b, a] + c_out[b, a])
                ha = _heading_at(lines[a], sa)
                hb = _heading_at(lines[b], sb)
                k = 1 if abs(float(wrap_angle(ha - hb))) < np.pi / 5 else 0
            kind[a, b] = kind[b, a] = k
    for wi, cw in enumerate(smap.crosswalks):
        axis = cw.p1 - cw.p0
        length = float(np.hypot(*axis))
        ax = axis / length
        nrm = np.array([-ax[1], ax[0]])
        for ci, line in enumerate(lines):
            rel = line - cw.p0
            along = rel @ ax
            across = rel @ nrm
            m = np.abs(across) <= 0.5 * cw.width + ped_margin
            if not np.any(m):
                continue
            s = polyline_arclength(line)
            w_in[ci, wi], w_out[ci, wi] = float(s[m].min()), float(s[m].max())
            w_lo[ci, wi] = float(along[m].min()) - half_width - 0.6
            w_hi[ci, wi] = float(along[m].max()) + half_width + 0.6
    return ConflictTable(c_in, c_out, kind, w_in, w_out, w_lo, w_hi)


def _heading_at(line: FloatArray, s: float) -> float:
    cum = polyline_arclength(line)
    i = int(np.clip(np.searchsorted(cum, s) - 1, 0, len(line) - 2))
    d = line[i + 1] - line[i]
    return float(np.arctan2(d[1], d[0]))
