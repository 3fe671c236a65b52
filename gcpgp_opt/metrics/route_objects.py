"""Lane / lane-connector assignment of ego poses ("route objects", ``nuplan_benchmark.md`` §1.2).

Transcribed from the devkit's ``nuplan/planning/metrics/utils/route_extractor.py`` (checked against a literal
transcription in ``tests/test_metrics_route_extractor_oracle.py``):

* :func:`assign_route` — ``get_route`` for centre points: keep the previous objects that still contain the point
  (or, with exactly one previous object, its successors containing it), else re-query the map (the lane
  containing the point, else every connector containing it); a jump from a connector into another connector
  (or into an intersection with no connector) keeps the previous connectors within 5 m; finally
  :func:`remove_extra_lane_connectors` walks backwards over the entries.
* :func:`remove_extra_lane_connectors` — an entry with several objects is replaced by the (already reduced)
  next entry only when that one is shorter and all its objects are in the entry (so an empty next entry clears
  it), then, when the next entry starts with a lane, by its own objects that are predecessors of that lane.
* :func:`extract_corners_route` — ``extract_corners_route`` for the four footprint corners (FL, RL, RR, FR):
  each corner is first looked up among the objects found for any corner at the previous step (candidates, with
  the single-candidate successor rule), the map is queried only when that gives nothing; at the second step
  (index 1, as the devkit writes it) objects found by a map query are also added to that step's candidates.
* :func:`assign_corners` — the plain per-corner map query (no candidates); not what the devkit's metrics use.
* :func:`common_or_connected` — ``extract_common_or_connecting_route_objs``, the per-step "common or connected"
  test of the corner assignments: ``frozenset()`` = all corners off every lane (non-drivable), ``None`` =
  ambiguous (some corners off, or corners in unconnected objects), a non-empty set = "ego in a single lane".
  Connected = the rear corners share an object or one's object is an outgoing edge of the other's, and the
  objects (or incoming edges) of the front-left corner that are the rear-right corner's objects (or outgoing
  edges) *intersected with* the same set for front-right / rear-left are not empty (``get_connecting_route_object``).

All map look-ups go through one :meth:`LaneGraph.lanes_containing_many` query (one STRtree query for every
centre and corner point); the per-step logic is set arithmetic on lane ids.
"""

from __future__ import annotations

from collections.abc import Container, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.types import BoolArray, FloatArray

PROXIMAL_CONNECTOR_DISTANCE_M = 5.0
"""[m] previous connectors within this distance are kept when ego jumps between connectors (nuPlan)."""

RouteEntry = tuple[str, ...]
"""Lane / connector ids assigned to one point (empty = no lane or connector)."""


def current_route_objects(graph: LaneGraph, containing: Sequence[str]) -> RouteEntry:
    """nuPlan's ``get_current_route_objects``: the (first) lane containing a point, else all its connectors.

    Args:
        graph: the map.
        containing: ids of every lane and connector whose polygon contains the point (lane-index order).
    """
    lanes = [lid for lid in containing if not graph.lanes[lid].is_connector]
    if lanes:
        return (lanes[0],)
    return tuple(containing)


def _is_connector(graph: LaneGraph, entry: RouteEntry) -> bool:
    return bool(entry) and graph.lanes[entry[0]].is_connector


def route_obj_with_candidates(graph: LaneGraph, candidates: Sequence[str], containing: Container[str]) -> RouteEntry:
    """nuPlan's ``get_route_obj_with_candidates``: the candidates containing the point, else (only with exactly
    one candidate) its successors containing the point; ``containing`` holds the ids containing the point."""
    found = tuple(o for o in candidates if o in containing)
    if not found and len(candidates) == 1:
        found = tuple(o for o in graph.lanes[candidates[0]].successors if o in containing)
    return found


def assign_route(
    graph: LaneGraph,
    xy: npt.ArrayLike,
    containing: Sequence[Sequence[str]] | None = None,
    in_intersection: npt.ArrayLike | None = None,
) -> list[RouteEntry]:
    """Route objects (T,) of a sequence of (T, 2) [m] points (nuPlan ``get_route``, see module docstring).

    ``containing`` / ``in_intersection`` may be passed when already computed (one shared map query).
    """
    pts = np.atleast_2d(np.asarray(xy, np.float64))
    n = len(pts)
    if containing is None:
        containing = graph.lanes_containing_many(pts) if n else []
    inter = graph.in_intersection(pts) if in_intersection is None else np.asarray(in_intersection, bool)
    sets = [set(c) for c in containing]
    out: list[RouteEntry] = []
    prev: RouteEntry = ()
    for i in range(n):
        cur: RouteEntry = ()
        if prev:
            cur = route_obj_with_candidates(graph, prev, sets[i])
        if not cur:
            cur = current_route_objects(graph, containing[i])
            if (
                i > 1
                and _is_connector(graph, out[i - 1])
                and ((cur and _is_connector(graph, cur)) or (not cur and bool(inter[i])))
            ):
                p = shapely.points(pts[i])
                near = tuple(
                    o
                    for o in out[i - 1]
                    if float(shapely.distance(graph.lanes[o].polygon, p)) < PROXIMAL_CONNECTOR_DISTANCE_M
                )
                if near:
                    cur = near
        out.append(cur)
        prev = cur
    return remove_extra_lane_connectors(graph, out)


def remove_extra_lane_connectors(graph: LaneGraph, route: Sequence[RouteEntry]) -> list[RouteEntry]:
    """nuPlan's ``remove_extra_lane_connectors``: from the second-to-last entry back to the first, an entry with
    more than one object, compared with the (already reduced) next entry ``nxt``:

    1. if it is longer than ``nxt`` and holds every object of ``nxt``, it becomes ``nxt`` (an empty ``nxt``
       clears it; a ``nxt`` sharing only some of its objects changes nothing);
    2. then, if ``nxt`` starts with a lane, the entry's own objects (as they were before step 1) that are
       predecessors of that lane replace it, when there are any.

    Entries with at most one object are kept.
    """
    out = list(route)
    for i in range(len(out) - 2, -1, -1):
        cur, nxt = route[i], out[i + 1]
        if len(cur) <= 1:
            continue
        if len(cur) > len(nxt) and all(o in cur for o in nxt):
            out[i] = nxt
        if nxt and not graph.lanes[nxt[0]].is_connector:
            preds = graph.lanes[nxt[0]].predecessors
            keep = tuple(o for o in cur if o in preds)
            if keep:
                out[i] = keep
    return out


CornerEntries = tuple[RouteEntry, RouteEntry, RouteEntry, RouteEntry]
"""Route objects of the four footprint corners (FL, RL, RR, FR) at one step."""


def extract_corners_route(
    graph: LaneGraph, corners: npt.ArrayLike, containing: Sequence[Sequence[str]] | None = None
) -> list[CornerEntries]:
    """nuPlan's ``extract_corners_route``: route objects of the corners (T, 4, 2) [m] (FL, RL, RR, FR) of a
    footprint sequence, with the previous step's objects as candidates (module docstring).

    ``containing`` (4 T lists, entry 4 i + j for corner j of step i) may be passed when already computed.
    """
    c = np.asarray(corners, np.float64)
    t = c.shape[0]
    if containing is None:
        containing = graph.lanes_containing_many(c.reshape(-1, 2)) if t else []
    out: list[CornerEntries] = []
    candidates: list[str] = []
    for i in range(t):
        next_candidates: list[str] = []
        e: list[RouteEntry] = []
        for j in range(4):
            k = 4 * i + j
            obj: RouteEntry = ()
            if candidates:
                obj = route_obj_with_candidates(graph, candidates, set(containing[k]))
            if not obj:
                obj = current_route_objects(graph, containing[k])
                if i == 1:  # the devkit's "first pose" candidate update runs at index 1
                    candidates += [o for o in obj if o not in candidates]
            next_candidates += [o for o in obj if o not in next_candidates]
            e.append(obj)
        out.append((e[0], e[1], e[2], e[3]))
        candidates = next_candidates
    return out


def assign_corners(
    graph: LaneGraph, corners: npt.ArrayLike, containing: Sequence[Sequence[str]] | None = None
) -> list[CornerEntries]:
    """Map query of each of the four corners (T, 4, 2) [m] of each footprint (FL, RL, RR, FR), step by step
    without candidates (the metrics use :func:`extract_corners_route`)."""
    c = np.asarray(corners, np.float64)
    t = c.shape[0]
    if containing is None:
        containing = graph.lanes_containing_many(c.reshape(-1, 2)) if t else []
    out = []
    for i in range(t):
        e = [current_route_objects(graph, containing[4 * i + j]) for j in range(4)]
        out.append((e[0], e[1], e[2], e[3]))
    return out


def common_or_connected(graph: LaneGraph, corner_objs: CornerEntries) -> frozenset[str] | None:
    """nuPlan's "common or connected route objects" of one footprint (see module docstring)."""
    empty = [not c for c in corner_objs]
    if all(empty):
        return frozenset()
    if any(empty):
        return None
    fl, rl, rr, fr = (set(c) for c in corner_objs)
    common = fl & rl & rr & fr
    if common:
        return frozenset(common)
    rl_out = rl | graph.successors_of(rl)
    rr_out = rr | graph.successors_of(rr)
    fl_in = fl | graph.predecessors_of(fl)
    fr_in = fr | graph.predecessors_of(fr)
    rear_connected = bool(rl & rr_out) or bool(rr & rl_out)
    connecting = (fl_in & rr_out) & (fr_in & rl_out)  # the devkit intersects the two front-corner sets
    if rear_connected and connecting:
        return frozenset(connecting)
    return None


@dataclass(frozen=True)
class RouteObjects:
    """Lane assignment of a driven footprint sequence (T steps).

    Attributes:
        center: (T,) route objects of the geometric centre (:func:`assign_route`).
        corners: (T,) per-step corner assignments (FL, RL, RR, FR), each a tuple of lane ids
            (:func:`extract_corners_route`).
        common: (T,) common-or-connected objects (``frozenset()`` non-drivable, ``None`` ambiguous).
        single_lane: (T,) bool, True where ``common`` is non-empty ("ego in a single lane"); False means
            "ego in multiple lanes or non-drivable area" (collision lateral fault, TTC cone).
    """

    center: tuple[RouteEntry, ...]
    corners: tuple[CornerEntries, ...]
    common: tuple[frozenset[str] | None, ...]
    single_lane: BoolArray

    def __post_init__(self) -> None:
        t = len(self.center)
        if len(self.corners) != t or len(self.common) != t or self.single_lane.shape != (t,):
            raise ValueError("RouteObjects fields must all have T entries")

    @property
    def corner_off_lane(self) -> BoolArray:
        """(T, 4) bool: True where a corner has no lane / connector assignment."""
        return np.array([[not e for e in c] for c in self.corners], bool).reshape(len(self.corners), 4)


def compute_route_objects(graph: LaneGraph, centers: FloatArray, corners: FloatArray) -> RouteObjects:
    """Centre and corner assignments of a footprint sequence: centres (T, 2), corners (T, 4, 2) [m]."""
    t = centers.shape[0]
    if corners.shape != (t, 4, 2):
        raise ValueError(f"corners must be ({t}, 4, 2), got {corners.shape}")
    if t == 0:
        return RouteObjects((), (), (), np.zeros(0, bool))
    pts = np.concatenate([centers, corners.reshape(-1, 2)])
    containing = graph.lanes_containing_many(pts)
    center = assign_route(graph, centers, containing[:t])
    corner_objs = extract_corners_route(graph, corners, containing[t:])
    common = tuple(common_or_connected(graph, c) for c in corner_objs)
    single = np.array([bool(c) for c in common], bool)
    return RouteObjects(center=tuple(center), corners=tuple(corner_objs), common=common, single_lane=single)
