"""Oriented-box geometry: corners, separating-axis overlap and segment tests against shapely."""

import numpy as np
import pytest
import shapely
from handbuilt import ego_states
from hypothesis import given, settings
from hypothesis import strategies as st

from gcpgp_opt.metrics.boxes import (
    FL,
    FR,
    RL,
    RR,
    _project,
    box_corners,
    boxes_overlap,
    ego_footprint,
    footprint_polygons,
    oriented_boxes_overlap,
    segment_box_overlap,
)
from gcpgp_opt.types import VehicleParameters


def test_corner_order_and_ego_footprint_centre_shift() -> None:
    c = box_corners(0.0, 0.0, 0.0, 4.0, 2.0)
    np.testing.assert_allclose(c[FL], [2, 1])
    np.testing.assert_allclose(c[RL], [-2, 1])
    np.testing.assert_allclose(c[RR], [-2, -1])
    np.testing.assert_allclose(c[FR], [2, -1])
    p = VehicleParameters()
    ego = ego_states(np.array([0.0]), 10.0, 5.0, np.pi / 2, 0.0)
    fp = ego_footprint(ego, p)[0]
    # heading north: front-left corner is at x - w/2, y + front_length
    np.testing.assert_allclose(fp[FL], [10.0 - p.width / 2, 5.0 + p.front_length], atol=1e-12)
    np.testing.assert_allclose(fp[RR], [10.0 + p.width / 2, 5.0 - p.rear_length], atol=1e-12)


def test_overlap_touching_and_separated() -> None:
    a = box_corners(0.0, 0.0, 0.0, 4.0, 2.0)
    assert boxes_overlap(a, box_corners(4.0, 0.0, 0.0, 4.0, 2.0))  # touching edge
    assert not boxes_overlap(a, box_corners(4.01, 0.0, 0.0, 4.0, 2.0))
    # rotated box whose bounding boxes overlap but which is separated (SAT needs the rotated axes)
    assert not boxes_overlap(a, box_corners(3.9, 2.4, np.pi / 4, 2.0, 2.0))
    grid = boxes_overlap(a[None, None], np.stack([box_corners(x, 0.0, 0.0, 4.0, 2.0) for x in (1.0, 5.0)])[None])
    assert grid.shape == (1, 2) and grid.tolist() == [[True, False]]


boxes = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-np.pi, np.pi), st.floats(0.5, 6), st.floats(0.3, 3))


@settings(max_examples=300, deadline=None)
@given(boxes, boxes)
def test_overlap_matches_shapely(b1: tuple, b2: tuple) -> None:
    c1, c2 = box_corners(*b1), box_corners(*b2)
    p1, p2 = footprint_polygons(c1), footprint_polygons(c2)
    dist = shapely.distance(p1, p2)
    if 0 < dist < 1e-6:
        return  # numerically touching
    assert bool(boxes_overlap(c1, c2)) == bool(shapely.intersects(p1, p2))


@settings(max_examples=300, deadline=None)
@given(boxes, st.floats(-6, 6), st.floats(-6, 6), st.floats(-6, 6), st.floats(-6, 6))
def test_segment_overlap_matches_shapely(b: tuple, x0: float, y0: float, x1: float, y1: float) -> None:
    c = box_corners(*b)
    poly = footprint_polygons(c)
    seg = shapely.linestrings([[x0, y0], [x1, y1]])
    if 0 < shapely.distance(poly, seg) < 1e-6:
        return
    assert bool(segment_box_overlap([x0, y0], [x1, y1], c)) == bool(shapely.intersects(poly, seg))


@settings(max_examples=300, deadline=None)
@given(boxes, boxes)
def test_parametric_overlap_matches_corner_sat(b1: tuple, b2: tuple) -> None:
    c1, c2 = box_corners(*b1), box_corners(*b2)
    if 0 < shapely.distance(footprint_polygons(c1), footprint_polygons(c2)) < 1e-6:
        return
    assert bool(oriented_boxes_overlap(*b1, *b2)) == bool(boxes_overlap(c1, c2))


@pytest.mark.parametrize("points", [4, 2])
def test_projection_equals_einsum_and_reduction_exactly(points: int) -> None:
    """The separating-axis projections (per point, running min / max) are bit for bit the einsum's."""
    rng = np.random.default_rng(points)
    corners = rng.normal(scale=40.0, size=(300, points, 2))
    axes = rng.normal(size=(300, 4, 2))
    proj = np.einsum("...pk,...ak->...ap", corners, axes)
    lo, hi = _project(corners, axes)
    assert np.array_equal(lo, proj.min(axis=-1)) and np.array_equal(hi, proj.max(axis=-1))
