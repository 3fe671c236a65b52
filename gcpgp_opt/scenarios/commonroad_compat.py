"""The few commonroad-io API differences between the 2024.x line (what the ``[peers]`` extra installs) and 2026.x.

Both lines read and write the same 2020a files; only these Python names differ:

* intersection incomings: 2024.x ``IntersectionIncomingElement(incoming_id, incoming_lanelets, successors_right,
  successors_straight, successors_left)``; 2026.x ``IncomingGroup(incoming_id, incoming_lanelets,
  outgoing_group_id, outgoing_right, outgoing_straight, outgoing_left)``.
* obstacle shapes: 2024.x ``commonroad.geometry.shape.Rectangle(length, width)`` / ``Circle(radius)``;
  2026.x ``RectObstacleShape(width, length)`` / ``CircleObstacleShape(radius)`` in
  ``commonroad.geometry.obstacle_shapes``.

Every function imports commonroad lazily, so importing this module never needs commonroad-io.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


def incoming_successors(incoming: Any) -> tuple[Iterable[Any], ...]:
    """(left, straight, right) successor lanelet-id sets of an intersection incoming (``None`` -> empty)."""
    names = ("outgoing_left", "outgoing_straight", "outgoing_right")
    if not hasattr(incoming, names[0]):
        names = ("successors_left", "successors_straight", "successors_right")
    return tuple(getattr(incoming, n, None) or () for n in names)


def make_incoming(
    incoming_id: int,
    incoming_lanelets: set[int],
    *,
    straight: set[int] | None = None,
    right: set[int] | None = None,
    left: set[int] | None = None,
) -> Any:
    """An intersection incoming for the installed commonroad-io (ids are lanelet ids)."""
    from commonroad.scenario import intersection as cr_int

    if hasattr(cr_int, "IncomingGroup"):
        return cr_int.IncomingGroup(
            incoming_id,
            incoming_lanelets=incoming_lanelets,
            outgoing_straight=straight,
            outgoing_right=right,
            outgoing_left=left,
        )
    return cr_int.IntersectionIncomingElement(
        incoming_id,
        incoming_lanelets=incoming_lanelets,
        successors_straight=straight,
        successors_right=right,
        successors_left=left,
    )


def rect_shape(length: float, width: float) -> Any:
    """A rectangle obstacle shape [m] centred on the obstacle's reference point."""
    try:
        from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape
    except ImportError:
        from commonroad.geometry.shape import Rectangle

        return Rectangle(float(length), float(width))
    return RectObstacleShape(float(width), float(length))


def circle_shape(radius: float) -> Any:
    """A circle obstacle shape [m] centred on the obstacle's reference point."""
    try:
        from commonroad.geometry.obstacle_shapes.circle_obstacle_shape import CircleObstacleShape
    except ImportError:
        from commonroad.geometry.shape import Circle

        return Circle(float(radius))
    return CircleObstacleShape(float(radius))
