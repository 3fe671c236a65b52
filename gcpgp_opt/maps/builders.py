"""Helpers to build lanes from centrelines (procedural maps, hand-built test graphs)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from gcpgp_opt.maps.lane_graph import Lane, polyline_headings, resample_polyline
from gcpgp_opt.types import FloatArray


def offset_polyline(points: FloatArray, offset: float) -> FloatArray:
    """Shift a (P, 2) polyline sideways by ``offset`` [m] (positive = left), using vertex normals."""
    h = polyline_headings(points)
    if len(points) > 2:
        # average the headings of the two adjacent segments at interior vertices
        d = np.diff(points, axis=0)
        seg_h = np.arctan2(d[:, 1], d[:, 0])
        mid = np.arctan2(np.sin(seg_h[:-1]) + np.sin(seg_h[1:]), np.cos(seg_h[:-1]) + np.cos(seg_h[1:]))
        h = np.concatenate([seg_h[:1], mid, seg_h[-1:]])
    n = np.stack([-np.sin(h), np.cos(h)], axis=-1)
    return points + offset * n


def lane_from_centerline(
    lane_id: str,
    centerline: FloatArray,
    width: float,
    *,
    resample_m: float | None = 1.0,
    **kwargs: object,
) -> Lane:
    """A :class:`Lane` whose boundaries are the centreline offset by ±width/2 [m].

    ``kwargs`` are passed to :class:`Lane` (successors, roadblock_id, speed_limit_mps, ...).
    """
    c = np.asarray(centerline, np.float64)
    if resample_m is not None:
        c = resample_polyline(c, resample_m)
    return Lane(
        id=lane_id,
        centerline=c,
        left_boundary=offset_polyline(c, width / 2.0),
        right_boundary=offset_polyline(c, -width / 2.0),
        **kwargs,  # type: ignore[arg-type]
    )


def straight(p0: Sequence[float] | FloatArray, p1: Sequence[float] | FloatArray, step: float = 1.0) -> FloatArray:
    """(P, 2) straight segment from p0 to p1 sampled every ``step`` [m]."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    n = max(int(np.ceil(np.hypot(*(b - a)) / step)), 1) + 1
    return np.linspace(a, b, n)


def link_lanes(lanes: Mapping[str, Lane]) -> dict[str, Lane]:
    """Fill ``predecessors`` from ``successors`` (returns new Lane objects)."""
    preds: dict[str, list[str]] = {lid: [] for lid in lanes}
    for lid, lane in lanes.items():
        for s in lane.successors:
            preds[s].append(lid)
    from dataclasses import replace

    return {lid: replace(lane, predecessors=tuple(preds[lid])) for lid, lane in lanes.items()}


SHOULDER_WIDTH_M = 1.0
"""[m] paved shoulder / curb margin around the lane surfaces (part of the drivable area, never of a lane).

nuPlan's drivable area is the union of road segments, intersections and generic drivable areas, which are
wider than the lanes they carry (shoulders, parking strips, curb corners). The synthetic maps and the
CommonRoad reader model that with a ring of this width around the lanes and the junction interiors; lane
polygons themselves are unchanged, so lane-level features and metrics (route objects, PGP node flags) do not
see it.
"""


def shoulder_polygons(surfaces: list[BaseGeometry], width: float = SHOULDER_WIDTH_M) -> tuple[Polygon, ...]:
    """The ring of ``width`` [m] around the union of ``surfaces``, as polygons (the surfaces excluded)."""
    road = shapely.union_all(surfaces)
    ring = road.buffer(width, join_style="mitre", mitre_limit=2.0).difference(road)
    geoms = getattr(ring, "geoms", [ring])
    return tuple(g for g in geoms if isinstance(g, Polygon) and not g.is_empty and g.area > 1e-6)
