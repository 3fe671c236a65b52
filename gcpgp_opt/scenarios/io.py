"""On-disk scenario format (version ``SCENARIO_FORMAT_VERSION``).

One scenario = one ``<scenario_id>.npz`` file (numpy, no pickles) holding:

* ``meta``: a 0-d unicode array with a JSON document: format version, id, type, source, dt, time-axis
  layout, ego geometry, route (roadblock ids, lane path, on-route lanes), mission goal, traffic-light lane
  ids, metadata, and the map's non-array parts (per-lane topology, speed limits, flags; stop lines,
  crosswalks, intersections and extra drivable polygons as WKT);
* ``ego.<field>``: (T,) arrays of :class:`~gcpgp_opt.types.EgoStates`;
* ``agents.<field>``: (N,) / (N, T) arrays of :class:`~gcpgp_opt.types.AgentTracks`;
* ``tl.status``: (L, T) int8;
* ``lane.<i>.centerline`` / ``.left`` / ``.right``: (P, 2) float64 per lane, i = position in the map's lane
  order.

A suite directory also holds ``manifest.json`` (see :mod:`gcpgp_opt.scenarios.suite`).
Files are written atomically (temp file + rename). Any read problem raises :class:`ScenarioFormatError`
naming the file.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from gcpgp_opt.maps.lane_graph import Crosswalk, Lane, LaneGraph, StopLine, StopLineKind
from gcpgp_opt.maps.route import Route
from gcpgp_opt.scenarios.scenario import Scenario, ScenarioType
from gcpgp_opt.types import AgentTracks, EgoStates, MissionGoal, TrafficLights, VehicleParameters

SCENARIO_FORMAT_VERSION = 1


class ScenarioFormatError(ValueError):
    """A scenario file is missing, unreadable or inconsistent."""


def _map_meta(graph: LaneGraph) -> dict[str, Any]:
    lanes = []
    for lane in graph.lanes.values():
        lanes.append(
            {
                "id": lane.id,
                "successors": list(lane.successors),
                "predecessors": list(lane.predecessors),
                "left_neighbor": lane.left_neighbor,
                "right_neighbor": lane.right_neighbor,
                "speed_limit_mps": lane.speed_limit_mps,
                "roadblock_id": lane.roadblock_id,
                "is_connector": lane.is_connector,
                "has_traffic_light": lane.has_traffic_light,
            }
        )
    return {
        "map_id": graph.map_id,
        "lanes": lanes,
        "stop_lines": [
            {"id": s.id, "kind": int(s.kind), "lane_ids": list(s.lane_ids), "wkt": s.polygon.wkt}
            for s in graph.stop_lines
        ],
        "crosswalks": [{"id": c.id, "wkt": c.polygon.wkt} for c in graph.crosswalks],
        "intersections": [p.wkt for p in graph.intersections],
        "extra_drivable": [p.wkt for p in graph.extra_drivable],
    }


def save_scenario(scenario: Scenario, path: str | os.PathLike[str]) -> Path:
    """Write a scenario to ``path`` (a ``.npz`` file) atomically; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "format_version": SCENARIO_FORMAT_VERSION,
        "scenario_id": scenario.scenario_id,
        "scenario_type": scenario.scenario_type.value,
        "source": scenario.source,
        "dt": scenario.dt,
        "num_history": scenario.num_history,
        "num_iterations": scenario.num_iterations,
        "num_future": scenario.num_future,
        "ego_params": {
            f: getattr(scenario.ego_params, f) for f in ("width", "front_length", "rear_length", "wheel_base", "height")
        },
        "route": {
            "roadblock_ids": list(scenario.route.roadblock_ids),
            "lane_ids": list(scenario.route.lane_ids),
            "on_route_lane_ids": sorted(scenario.route.on_route_lane_ids),
        },
        "mission_goal": [scenario.mission_goal.x, scenario.mission_goal.y, scenario.mission_goal.heading],
        "traffic_light_lane_ids": list(scenario.traffic_lights.lane_ids),
        "metadata": scenario.metadata,
        "map": _map_meta(scenario.map),
    }
    arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
    for f in EgoStates.__dataclass_fields__:
        arrays[f"ego.{f}"] = getattr(scenario.ego, f)
    for f in AgentTracks.__dataclass_fields__:
        arrays[f"agents.{f}"] = getattr(scenario.agents, f)
    arrays["tl.status"] = scenario.traffic_lights.status
    for i, lane in enumerate(scenario.map.lanes.values()):
        arrays[f"lane.{i}.centerline"] = lane.centerline
        arrays[f"lane.{i}.left"] = lane.left_boundary
        arrays[f"lane.{i}.right"] = lane.right_boundary
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read a scenario written by :func:`save_scenario`.

    Raises:
        ScenarioFormatError: missing file, corrupt archive, unknown format version, inconsistent content.
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioFormatError(f"{path}: no such scenario file")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(str(data["meta"]))
        if meta.get("format_version") != SCENARIO_FORMAT_VERSION:
            raise ScenarioFormatError(
                f"{path}: scenario format version {meta.get('format_version')} != {SCENARIO_FORMAT_VERSION}"
            )
        mm = meta["map"]
        lanes = {}
        for i, lm in enumerate(mm["lanes"]):
            lanes[lm["id"]] = Lane(
                id=lm["id"],
                centerline=data[f"lane.{i}.centerline"],
                left_boundary=data[f"lane.{i}.left"],
                right_boundary=data[f"lane.{i}.right"],
                successors=tuple(lm["successors"]),
                predecessors=tuple(lm["predecessors"]),
                left_neighbor=lm["left_neighbor"],
                right_neighbor=lm["right_neighbor"],
                speed_limit_mps=lm["speed_limit_mps"],
                roadblock_id=lm["roadblock_id"],
                is_connector=lm["is_connector"],
                has_traffic_light=lm["has_traffic_light"],
            )
        graph = LaneGraph(
            lanes=lanes,
            stop_lines=tuple(
                StopLine(s["id"], shapely.from_wkt(s["wkt"]), StopLineKind(s["kind"]), tuple(s["lane_ids"]))
                for s in mm["stop_lines"]
            ),
            crosswalks=tuple(Crosswalk(c["id"], shapely.from_wkt(c["wkt"])) for c in mm["crosswalks"]),
            intersections=tuple(shapely.from_wkt(w) for w in mm["intersections"]),
            extra_drivable=tuple(shapely.from_wkt(w) for w in mm["extra_drivable"]),
            map_id=mm["map_id"],
        )
        ego = EgoStates(**{f: data[f"ego.{f}"] for f in EgoStates.__dataclass_fields__})
        agents = AgentTracks(**{f: data[f"agents.{f}"] for f in AgentTracks.__dataclass_fields__})
        r = meta["route"]
        route = Route(tuple(r["roadblock_ids"]), tuple(r["lane_ids"]), frozenset(r["on_route_lane_ids"]))
        g = meta["mission_goal"]
        return Scenario(
            scenario_id=meta["scenario_id"],
            scenario_type=ScenarioType(meta["scenario_type"]),
            source=meta["source"],
            map=graph,
            agents=agents,
            ego=ego,
            ego_params=VehicleParameters(**meta["ego_params"]),
            route=route,
            mission_goal=MissionGoal(float(g[0]), float(g[1]), float(g[2])),
            traffic_lights=TrafficLights(tuple(meta["traffic_light_lane_ids"]), data["tl.status"].astype(np.int8)),
            dt=float(meta["dt"]),
            num_history=int(meta["num_history"]),
            num_iterations=int(meta["num_iterations"]),
            num_future=int(meta["num_future"]),
            metadata=meta["metadata"],
        )
    except ScenarioFormatError:
        raise
    except Exception as exc:  # corrupt zip, missing key, bad JSON, failed validation
        raise ScenarioFormatError(f"{path}: unreadable scenario file ({type(exc).__name__}: {exc})") from exc
