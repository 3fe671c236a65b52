"""Scene rendering with matplotlib: map, route, traffic lights, agents, ego, expert, plans; PNGs and animated GIFs.

Layers (bottom to top): drivable area, intersections, on-route lanes (highlighted), lane boundaries and faint
centrelines, crosswalks, stop lines, signalised connectors coloured by their status at time index ``k``,
expert path, executed path, plans / candidate sets, agent boxes, ego box, mission goal.

Figures get an explicit matplotlib ``Agg`` canvas inside the functions that create them (no pyplot, no global
backend switch, nothing at import), so rendering works headless and importing this module has no side effects.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from shapely.geometry.base import BaseGeometry

from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import AgentTracks, AgentType, EgoStates, FloatArray, TrafficLightStatus, Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

AGENT_COLORS = {
    AgentType.VEHICLE: "#1f77b4",
    AgentType.PEDESTRIAN: "#ff7f0e",
    AgentType.BICYCLE: "#2ca02c",
    AgentType.STATIC: "#7f7f7f",
}
LIGHT_COLORS = {
    TrafficLightStatus.GREEN: "#2ca02c",
    TrafficLightStatus.YELLOW: "#ffbf00",
    TrafficLightStatus.RED: "#d62728",
    TrafficLightStatus.UNKNOWN: "#7f7f7f",
}
EGO_COLOR = "#e377c2"
PLAN_COLOR = "#9467bd"
EXPERT_COLOR = "#17becf"
EXECUTED_COLOR = "#d62728"

PlanLike = Trajectory | npt.ArrayLike


def _path_patch(geom: BaseGeometry, **kw: Any) -> Any:
    """A matplotlib PathPatch for a shapely (Multi)Polygon, holes included."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    verts: list[np.ndarray] = []
    codes: list[np.ndarray] = []
    polys = (
        [geom] if geom.geom_type == "Polygon" else [g for g in getattr(geom, "geoms", []) if g.geom_type == "Polygon"]
    )
    for poly in polys:
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords)[:, :2]
            if len(xy) < 3:
                continue
            c = np.full(len(xy), MplPath.LINETO, dtype=np.uint8)
            c[0] = MplPath.MOVETO
            c[-1] = MplPath.CLOSEPOLY
            verts.append(xy)
            codes.append(c)
    if not verts:
        return None
    return PathPatch(MplPath(np.concatenate(verts), np.concatenate(codes)), **kw)


def box_corners(
    x: npt.ArrayLike, y: npt.ArrayLike, heading: npt.ArrayLike, length: npt.ArrayLike, width: npt.ArrayLike
) -> FloatArray:
    """(N, 4, 2) [m] corners (front-left, rear-left, rear-right, front-right) of centre-pose boxes."""
    x, y, h = np.atleast_1d(x).astype(float), np.atleast_1d(y).astype(float), np.atleast_1d(heading).astype(float)
    hl, hw = 0.5 * np.atleast_1d(length).astype(float), 0.5 * np.atleast_1d(width).astype(float)
    c, s = np.cos(h), np.sin(h)
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)  # (4, 2) signs (along, across)
    dx = local[None, :, 0] * hl[:, None]
    dy = local[None, :, 1] * hw[:, None]
    cx = x[:, None] + dx * c[:, None] - dy * s[:, None]
    cy = y[:, None] + dx * s[:, None] + dy * c[:, None]
    return np.stack([cx, cy], axis=-1)


def _draw_boxes(
    ax: Axes, corners: FloatArray, colors: Sequence[str], heading_marks: bool = True, **kw: Any
) -> list[Any]:
    from matplotlib.collections import LineCollection, PolyCollection

    if len(corners) == 0:
        return []
    arts: list[Any] = [
        ax.add_collection(PolyCollection(list(corners), facecolors=colors, edgecolors="k", linewidths=0.5, **kw))
    ]
    if heading_marks:  # a line from the box centre to the middle of the front edge
        centre = corners.mean(axis=1)
        front = 0.5 * (corners[:, 0] + corners[:, 3])
        arts.append(
            ax.add_collection(
                LineCollection(
                    list(np.stack([centre, front], axis=1)),
                    colors="k",
                    linewidths=0.6,
                    zorder=kw.get("zorder", 5) + 0.1,
                )
            )
        )
    return arts


def _plan_arrays(plans: PlanLike | Sequence[PlanLike] | None) -> list[FloatArray]:
    """Normalise plans to a list of (M, 2) or (C, M, 2) arrays."""
    if plans is None:
        return []
    if isinstance(plans, Trajectory):
        return [plans.xy()]
    if isinstance(plans, np.ndarray):
        return [np.asarray(plans, float)]
    out: list[FloatArray] = []
    for p in plans:  # type: ignore[union-attr]
        if p is None:
            continue
        arr = p.xy() if isinstance(p, Trajectory) else np.asarray(p, float)
        if arr.ndim not in (2, 3) or arr.shape[-1] != 2:
            raise ValueError(f"a plan must be (M, 2) or (C, M, 2) xy points, got shape {arr.shape}")
        out.append(arr)
    return out


def draw_map(ax: Axes, scenario: Scenario, *, route: bool = True) -> None:
    """Static map layers: drivable area, intersections, route lanes, boundaries, centrelines, crosswalks, stops."""
    from matplotlib.collections import LineCollection

    graph = scenario.map
    p = _path_patch(graph.drivable_area, facecolor="#e6e6e6", edgecolor="none", zorder=0)
    if p is not None:
        ax.add_patch(p)
    for inter in graph.intersections:
        p = _path_patch(inter, facecolor="#d9d2c5", edgecolor="none", alpha=0.6, zorder=0.5)
        if p is not None:
            ax.add_patch(p)
    if route:
        for lid in scenario.route.on_route_lane_ids:
            if lid in graph.lanes:
                p = _path_patch(graph.lanes[lid].polygon, facecolor="#c6dbef", edgecolor="none", alpha=0.8, zorder=1)
                if p is not None:
                    ax.add_patch(p)
    bounds = [ln.left_boundary for ln in graph.lanes.values()] + [ln.right_boundary for ln in graph.lanes.values()]
    ax.add_collection(LineCollection(bounds, colors="#8c8c8c", linewidths=0.6, zorder=2))
    ax.add_collection(
        LineCollection(
            [ln.centerline for ln in graph.lanes.values()], colors="#b0b0b0", linewidths=0.4, linestyles="--", zorder=2
        )
    )
    if route and scenario.route.lane_ids:
        path = graph.concatenate_centerlines([lid for lid in scenario.route.lane_ids if lid in graph.lanes])
        ax.plot(path[:, 0], path[:, 1], color="#3182bd", lw=1.0, alpha=0.7, zorder=2.5)
    for cw in graph.crosswalks:
        p = _path_patch(cw.polygon, facecolor="white", edgecolor="#555555", hatch="///", lw=0.5, zorder=3)
        if p is not None:
            ax.add_patch(p)
    for sl in graph.stop_lines:
        p = _path_patch(sl.polygon, facecolor="#d62728", edgecolor="none", alpha=0.8, zorder=3)
        if p is not None:
            ax.add_patch(p)
    g = scenario.mission_goal
    ax.plot([g.x], [g.y], marker="*", color="#ff7f0e", ms=12, mec="k", mew=0.5, zorder=9)


def draw_traffic_lights(ax: Axes, scenario: Scenario, k: int) -> list[Any]:
    """Signalised connectors' centrelines coloured by their status at time index k; returns the artists."""
    from matplotlib.collections import LineCollection

    tl = scenario.traffic_lights
    if not tl.lane_ids:
        return []
    k = int(np.clip(k, 0, tl.status.shape[1] - 1))
    lines, colors = [], []
    for lid, code in zip(tl.lane_ids, tl.status[:, k], strict=True):
        if lid in scenario.map.lanes:
            lines.append(scenario.map.lanes[lid].centerline)
            colors.append(LIGHT_COLORS[TrafficLightStatus(int(code))])
    return [ax.add_collection(LineCollection(lines, colors=colors, linewidths=2.5, zorder=4))]


def draw_agents(ax: Axes, agents: AgentTracks, k: int = 0) -> list[Any]:
    """Valid agents at time index k as oriented boxes coloured by type; returns the artists."""
    if agents.num_agents == 0:
        return []
    k = int(np.clip(k, 0, agents.num_steps - 1))
    m = agents.valid[:, k]
    corners = box_corners(agents.x[m, k], agents.y[m, k], agents.heading[m, k], agents.length[m, k], agents.width[m, k])
    colors = [AGENT_COLORS[AgentType(int(t))] for t in agents.agent_type[m]]
    return _draw_boxes(ax, corners, colors, zorder=6)


def draw_ego(ax: Axes, scenario: Scenario, x: float, y: float, heading: float) -> list[Any]:
    """The ego box for a rear-axle pose; returns the artists."""
    prm = scenario.ego_params
    d = prm.rear_axle_to_center
    corners = box_corners(x + d * np.cos(heading), y + d * np.sin(heading), heading, prm.length, prm.width)
    arts = _draw_boxes(ax, corners, [EGO_COLOR], zorder=7)
    arts.append(ax.plot([x], [y], "k.", ms=2, zorder=7.5)[0])
    return arts


def draw_plans(
    ax: Axes, plans: PlanLike | Sequence[PlanLike] | None, *, color: str = PLAN_COLOR, linestyle: str = "-"
) -> list[Any]:
    """(M, 2) plans as bold lines, (C, M, 2) candidate sets (or forecasts) as thin lines; returns the artists."""
    from matplotlib.collections import LineCollection

    arts: list[Any] = []
    for arr in _plan_arrays(plans):
        if arr.ndim == 3:
            lines = LineCollection(list(arr), colors=color, linewidths=0.6, alpha=0.35, linestyles=linestyle, zorder=5)
            arts.append(ax.add_collection(lines))
        else:
            arts.append(ax.plot(arr[:, 0], arr[:, 1], color=color, lw=2.0, ls=linestyle, zorder=8)[0])
    return arts


def draw_scene(
    ax: Axes,
    scenario: Scenario,
    k: int | None = None,
    *,
    ego_states: EgoStates | None = None,
    plans: PlanLike | Sequence[PlanLike] | None = None,
    executed: EgoStates | npt.ArrayLike | None = None,
    agents: AgentTracks | None = None,
    view_radius: float | None = 60.0,
) -> None:
    """Draw a scenario at time index ``k`` (default: iteration 0, ``k = num_history``).

    Args:
        ax: matplotlib axes.
        scenario: the scenario (map, route, lights, expert, agents).
        k: scenario time index for agents, lights and the expert ego box.
        ego_states: ego states to show instead of the expert: the box at its last sample.
        plans: a :class:`Trajectory`, an (M, 2) xy array, a (C, M, 2) candidate set, or a sequence of those.
        executed: executed ego path, :class:`EgoStates` or (M, 2) xy [m] (drawn as a solid line).
        agents: tracks to draw instead of the scenario's (at index ``k``, or 0 when they have one sample).
        view_radius: [m] half-size of the view around the ego; None shows the whole map.
    """
    k = scenario.num_history if k is None else int(k)
    if not 0 <= k < scenario.num_steps:
        raise ValueError(f"time index k={k} outside the scenario's [0, {scenario.num_steps})")
    draw_map(ax, scenario)
    draw_traffic_lights(ax, scenario, k)
    exp = scenario.expert_states()
    ax.plot(exp.x, exp.y, color=EXPERT_COLOR, lw=1.2, ls="--", zorder=4.5, label="expert")
    if executed is not None:
        path = (
            np.stack([executed.x, executed.y], -1) if isinstance(executed, EgoStates) else np.asarray(executed, float)
        )
        ax.plot(path[:, 0], path[:, 1], color=EXECUTED_COLOR, lw=1.6, zorder=8.5, label="executed")
    draw_plans(ax, plans)
    if agents is not None:
        draw_agents(ax, agents, 0 if agents.num_steps == 1 else k)
    else:
        draw_agents(ax, scenario.agents, k)
    if ego_states is not None and len(ego_states):
        ex, ey, eh = float(ego_states.x[-1]), float(ego_states.y[-1]), float(ego_states.heading[-1])
    else:
        ex, ey, eh = float(scenario.ego.x[k]), float(scenario.ego.y[k]), float(scenario.ego.heading[k])
    draw_ego(ax, scenario, ex, ey, eh)
    _set_view(ax, scenario, (ex, ey), view_radius)
    ax.set_title(f"{scenario.scenario_id}  t = {(k - scenario.num_history) * scenario.dt:+.1f} s", fontsize=9)


def _set_view(ax: Axes, scenario: Scenario, centre: tuple[float, float], view_radius: float | None) -> None:
    ax.set_aspect("equal")
    if view_radius is None:
        xmin, ymin, xmax, ymax = scenario.map.bounds
        ax.set_xlim(xmin - 5, xmax + 5)
        ax.set_ylim(ymin - 5, ymax + 5)
    else:
        ax.set_xlim(centre[0] - view_radius, centre[0] + view_radius)
        ax.set_ylim(centre[1] - view_radius, centre[1] + view_radius)
    ax.tick_params(labelsize=7)


def _new_figure(figsize: tuple[float, float], dpi: int) -> tuple[Figure, Axes]:
    # An explicit Agg canvas: no pyplot, no global backend switch, works headless.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    return fig, ax


def render_scenario(
    scenario: Scenario,
    out_png: str | os.PathLike[str],
    k: int | None = None,
    *,
    figsize: tuple[float, float] = (8.0, 8.0),
    dpi: int = 100,
    **kw: Any,
) -> Path:
    """Draw :func:`draw_scene` into a PNG file (parent folders created); returns the path."""
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = _new_figure(figsize, dpi)
    draw_scene(ax, scenario, k, **kw)
    fig.tight_layout()
    fig.savefig(out)
    return out


def render_frames(
    out_gif: str | os.PathLike[str],
    num_frames: int,
    draw_frame: Callable[[Axes, int], Sequence[Any]],
    *,
    setup: Callable[[Axes], None] | None = None,
    fps: float = 10.0,
    figsize: tuple[float, float] = (6.0, 6.0),
    dpi: int = 80,
) -> Path:
    """Animated GIF from a frame callback.

    ``setup(ax)`` draws the static background once; ``draw_frame(ax, i)`` adds frame i's artists and returns them
    (they are removed after the frame is captured).
    """
    from PIL import Image

    if num_frames < 1:
        raise ValueError("an animation needs at least one frame")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    out = Path(out_gif)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = _new_figure(figsize, dpi)
    if setup is not None:
        setup(ax)
    images = []
    for i in range(num_frames):
        arts = draw_frame(ax, i)
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())  # type: ignore[attr-defined]  # Agg canvas
        images.append(Image.fromarray(rgba[..., :3].copy()).quantize(colors=128))
        for a in arts:
            a.remove()
    images[0].save(out, save_all=True, append_images=images[1:], duration=int(round(1000.0 / fps)), loop=0)
    return out


def render_animation(
    scenario: Scenario,
    out_gif: str | os.PathLike[str],
    ego_poses: npt.ArrayLike,
    *,
    frame_k: Sequence[int] | None = None,
    agent_boxes: Sequence[npt.ArrayLike] | None = None,
    plans_xy: Sequence[npt.ArrayLike | None] | None = None,
    fps: float = 10.0,
    view_radius: float | None = 40.0,
    figsize: tuple[float, float] = (6.0, 6.0),
    dpi: int = 80,
) -> Path:
    """Animated GIF of a (closed-loop) run from simple per-frame arrays.

    Args:
        scenario: the scenario (map, route, lights, expert; agents when ``agent_boxes`` is None).
        out_gif: output path.
        ego_poses: (F, 3) rear-axle [x, y, heading] per frame; the executed path up to each frame is drawn.
        frame_k: (F,) scenario time index per frame (lights, scenario agents); default ``num_history + i``.
        agent_boxes: per frame an (N_f, 5) or (N_f, 6) array [x, y, heading, length, width(, AgentType)]
            of box centres; default: the scenario's agents at ``frame_k``.
        plans_xy: per frame an (M, 2) plan, a (C, M, 2) candidate set, or None.
        fps: frames per second.
        view_radius: [m] view half-size around the ego (None: whole map).
    """
    poses = np.asarray(ego_poses, float)
    if poses.ndim != 2 or poses.shape[1] != 3 or not np.all(np.isfinite(poses)):
        raise ValueError(f"ego_poses must be finite (F, 3) [x, y, heading], got shape {poses.shape}")
    n = len(poses)
    ks = [scenario.num_history + i for i in range(n)] if frame_k is None else [int(k) for k in frame_k]
    if (
        len(ks) != n
        or (agent_boxes is not None and len(agent_boxes) != n)
        or (plans_xy is not None and len(plans_xy) != n)
    ):
        raise ValueError("frame_k, agent_boxes and plans_xy must have one entry per ego pose")
    ks = [int(np.clip(k, 0, scenario.num_steps - 1)) for k in ks]

    def setup(ax: Axes) -> None:
        draw_map(ax, scenario)
        exp = scenario.expert_states()
        ax.plot(exp.x, exp.y, color=EXPERT_COLOR, lw=1.2, ls="--", zorder=4.5)

    def frame(ax: Axes, i: int) -> list[Any]:
        arts = draw_traffic_lights(ax, scenario, ks[i])
        arts += ax.plot(poses[: i + 1, 0], poses[: i + 1, 1], color=EXECUTED_COLOR, lw=1.6, zorder=8.5)
        if plans_xy is not None and plans_xy[i] is not None:
            arts += draw_plans(ax, [np.asarray(plans_xy[i], float)])
        if agent_boxes is None:
            arts += draw_agents(ax, scenario.agents, ks[i])
        else:
            b = np.asarray(agent_boxes[i], float).reshape(
                -1, np.shape(agent_boxes[i])[-1] if np.size(agent_boxes[i]) else 5
            )
            if b.shape[1] not in (5, 6):
                raise ValueError(f"agent boxes must be (N, 5) or (N, 6), got {b.shape}")
            types = b[:, 5].astype(int) if b.shape[1] == 6 else np.zeros(len(b), int)
            arts += _draw_boxes(
                ax,
                box_corners(b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4]),
                [AGENT_COLORS[AgentType(t)] for t in types],
                zorder=6,
            )
        arts += draw_ego(ax, scenario, *poses[i])
        _set_view(ax, scenario, (poses[i, 0], poses[i, 1]), view_radius)
        arts.append(
            ax.text(
                0.02,
                0.97,
                f"t = {(ks[i] - scenario.num_history) * scenario.dt:+.1f} s",
                transform=ax.transAxes,
                va="top",
                fontsize=8,
                zorder=10,
            )
        )
        return arts

    return render_frames(out_gif, n, frame, setup=setup, fps=fps, figsize=figsize, dpi=dpi)
