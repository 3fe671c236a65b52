"""Vectorised oriented-box geometry: corners, separating-axis overlap, segment tests, footprint polygons.

Corner order everywhere is nuPlan's ``OrientedBox.all_corners()``: front-left, rear-left, rear-right,
front-right (FL, RL, RR, FR). All functions broadcast over leading dimensions, so an (I, N) grid of ego-vs-agent
tests is one call. Touching boxes count as overlapping (shapely ``intersects`` semantics).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import shapely

from gcpgp_opt.types import EgoStates, FloatArray, VehicleParameters

FL, RL, RR, FR = 0, 1, 2, 3
"""Corner indices along the corner axis of :func:`box_corners`."""

_EPS = 1e-9  # [m] tolerance of the separating-axis test (touching counts as overlap)


def box_corners(
    x: npt.ArrayLike, y: npt.ArrayLike, heading: npt.ArrayLike, length: npt.ArrayLike, width: npt.ArrayLike
) -> FloatArray:
    """Corners (..., 4, 2) [m] of oriented boxes given centre (x, y) [m], heading [rad], length, width [m].

    Inputs broadcast against each other; order FL, RL, RR, FR.
    """
    x, y, h, ln, w = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in (x, y, heading, length, width)))
    c, s = np.cos(h), np.sin(h)
    hl, hw = 0.5 * ln, 0.5 * w
    # local offsets of FL, RL, RR, FR
    lx = np.stack([hl, -hl, -hl, hl], axis=-1)
    ly = np.stack([hw, hw, -hw, -hw], axis=-1)
    cx = x[..., None] + lx * c[..., None] - ly * s[..., None]
    cy = y[..., None] + lx * s[..., None] + ly * c[..., None]
    return np.stack([cx, cy], axis=-1)


def ego_center_pose(ego: EgoStates, params: VehicleParameters) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Geometric-centre x, y [m] and heading [rad] (T,) of rear-axle ego states."""
    d = params.rear_axle_to_center
    return ego.x + d * np.cos(ego.heading), ego.y + d * np.sin(ego.heading), ego.heading


def ego_footprint(ego: EgoStates, params: VehicleParameters) -> FloatArray:
    """(T, 4, 2) [m] ego footprint corners (centre box of ``params``), order FL, RL, RR, FR."""
    cx, cy, h = ego_center_pose(ego, params)
    return box_corners(cx, cy, h, params.length, params.width)


def _project(corners: FloatArray, axes: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Min/max (..., A) of the projection of (..., P, 2) points on (..., A, 2) axes.

    One x a_x + y a_y product per point and running minimum / maximum: the same numbers as an einsum and a
    reduction over the point axis, without numpy's slow reductions over a length-P (2 or 4) axis.
    """
    ax, ay = axes[..., 0], axes[..., 1]
    lo = hi = corners[..., 0, 0, None] * ax + corners[..., 0, 1, None] * ay
    for i in range(1, corners.shape[-2]):
        q = corners[..., i, 0, None] * ax + corners[..., i, 1, None] * ay
        lo, hi = np.minimum(lo, q), np.maximum(hi, q)
    return lo, hi


def _edge_normals(corners: FloatArray) -> FloatArray:
    """(..., 2, 2) unit normals of the two distinct edge directions of a box (..., 4, 2)."""
    e0 = corners[..., FL, :] - corners[..., RL, :]  # along the length
    e1 = corners[..., RL, :] - corners[..., RR, :]  # along the width
    axes = np.stack([e0, e1], axis=-2)
    norm = np.linalg.norm(axes, axis=-1, keepdims=True)
    return axes / np.maximum(norm, 1e-12)


def boxes_overlap(corners_a: npt.ArrayLike, corners_b: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Separating-axis overlap test of oriented boxes (..., 4, 2) vs (..., 4, 2) (broadcasting).

    Returns a bool array of the broadcast leading shape; touching boxes overlap.
    """
    a = np.asarray(corners_a, np.float64)
    b = np.asarray(corners_b, np.float64)
    a, b = np.broadcast_arrays(a, b)
    axes = np.concatenate([_edge_normals(a), _edge_normals(b)], axis=-2)  # (..., 4, 2)
    amin, amax = _project(a, axes)
    bmin, bmax = _project(b, axes)
    separated = (amax < bmin - _EPS) | (bmax < amin - _EPS)
    return np.asarray(~separated.any(axis=-1), bool)


def oriented_boxes_overlap(
    x1: npt.ArrayLike,
    y1: npt.ArrayLike,
    h1: npt.ArrayLike,
    l1: npt.ArrayLike,
    w1: npt.ArrayLike,
    x2: npt.ArrayLike,
    y2: npt.ArrayLike,
    h2: npt.ArrayLike,
    l2: npt.ArrayLike,
    w2: npt.ArrayLike,
) -> npt.NDArray[np.bool_]:
    """Separating-axis overlap of boxes given by centre [m], heading [rad], length and width [m] (broadcasting).

    Same result as :func:`boxes_overlap` on their corners, without building corner arrays: on each of the four
    edge axes a, the boxes are separated iff |(c2 - c1) . a| > r1(a) + r2(a), r(a) = l/2 |u . a| + w/2 |v . a|.
    """
    dx = np.asarray(x2, np.float64) - np.asarray(x1, np.float64)
    dy = np.asarray(y2, np.float64) - np.asarray(y1, np.float64)
    c1, s1 = np.cos(h1), np.sin(h1)
    c2, s2 = np.cos(h2), np.sin(h2)
    hl1, hw1 = 0.5 * np.asarray(l1, np.float64), 0.5 * np.asarray(w1, np.float64)
    hl2, hw2 = 0.5 * np.asarray(l2, np.float64), 0.5 * np.asarray(w2, np.float64)
    cd = np.abs(c1 * c2 + s1 * s2)  # |u1 . u2| = |v1 . v2|
    sd = np.abs(s2 * c1 - c2 * s1)  # |u1 . v2| = |v1 . u2|
    # axis u1, v1 (box 1's frame)
    sep = np.abs(dx * c1 + dy * s1) > hl1 + hl2 * cd + hw2 * sd + _EPS
    sep |= np.abs(-dx * s1 + dy * c1) > hw1 + hl2 * sd + hw2 * cd + _EPS
    # axis u2, v2
    sep |= np.abs(dx * c2 + dy * s2) > hl2 + hl1 * cd + hw1 * sd + _EPS
    sep |= np.abs(-dx * s2 + dy * c2) > hw2 + hl1 * sd + hw1 * cd + _EPS
    return np.asarray(~sep, bool)


def segment_box_overlap(p0: npt.ArrayLike, p1: npt.ArrayLike, corners: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Whether segments p0 -> p1 (..., 2) intersect oriented boxes (..., 4, 2) (boundary counts; broadcasting)."""
    c = np.asarray(corners, np.float64)
    seg = np.stack(np.broadcast_arrays(np.asarray(p0, np.float64), np.asarray(p1, np.float64)), axis=-2)
    lead = np.broadcast_shapes(seg.shape[:-2], c.shape[:-2])
    seg = np.broadcast_to(seg, lead + (2, 2))
    c = np.broadcast_to(c, lead + (4, 2))
    d = seg[..., 1, :] - seg[..., 0, :]
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    axes = np.concatenate([_edge_normals(c), n[..., None, :]], axis=-2)  # (..., 3, 2)
    smin, smax = _project(seg, axes)
    bmin, bmax = _project(c, axes)
    separated = (smax < bmin - _EPS) | (bmax < smin - _EPS)
    return np.asarray(~separated.any(axis=-1), bool)


def circles_may_overlap(
    center_a: npt.ArrayLike, diag_a: npt.ArrayLike, center_b: npt.ArrayLike, diag_b: npt.ArrayLike
) -> npt.NDArray[np.bool_]:
    """nuPlan's circle pre-check: centres (..., 2) closer than half the sum of the box diagonals [m]."""
    ca = np.asarray(center_a, np.float64)
    cb = np.asarray(center_b, np.float64)
    dist = np.linalg.norm(ca - cb, axis=-1)
    return np.asarray(dist <= 0.5 * (np.asarray(diag_a) + np.asarray(diag_b)), bool)


def footprint_polygons(corners: npt.ArrayLike) -> npt.NDArray[np.object_]:
    """Shapely polygons (...) of boxes (..., 4, 2) (for rendering and exact-geometry cross-checks)."""
    c = np.asarray(corners, np.float64)
    return np.asarray(shapely.polygons(c), dtype=object)
