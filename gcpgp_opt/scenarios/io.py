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
naming the file. :func:`scenario_to_bytes` / :func:`scenario_from_bytes` are the same archive in memory (the
benchmark's tasks carry scenarios so; no temporary file).

Reading is bounded: an archive may hold at most :data:`MAX_MEMBERS` members, each at most
:data:`MAX_MEMBER_BYTES` and all together at most :data:`MAX_TOTAL_BYTES` uncompressed (scenarios written
by this module are below 2 MB; a CommonRoad scene below 1 MB), checked on the sizes the archive declares
before anything is decompressed (the zip reader stops at the declared size and fails the CRC check past it).
Each member's ``.npy`` header must describe exactly the bytes stored (no object arrays, no shape larger than
its data), so a small file can never make the loader allocate or decompress gigabytes.
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import shapely

from gcpgp_opt.maps.lane_graph import Crosswalk, Lane, LaneGraph, StopLine, StopLineKind
from gcpgp_opt.maps.route import Route
from gcpgp_opt.scenarios.scenario import Scenario, ScenarioType
from gcpgp_opt.types import AgentTracks, EgoStates, MissionGoal, TrafficLights, VehicleParameters

SCENARIO_FORMAT_VERSION = 1
MAX_MEMBERS = 100_000  # [-] arrays in one scenario archive (3 per lane + ~20)
MAX_MEMBER_BYTES = 64 * 2**20  # [B] uncompressed size of one archive member
MAX_TOTAL_BYTES = 256 * 2**20  # [B] uncompressed size of all members together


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


def _arrays(scenario: Scenario) -> dict[str, np.ndarray]:
    """The members of a scenario's ``.npz`` archive."""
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
    return arrays


def save_scenario(scenario: Scenario, path: str | os.PathLike[str]) -> Path:
    """Write a scenario to ``path`` (a ``.npz`` file) atomically; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = _arrays(scenario)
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


def scenario_to_bytes(scenario: Scenario) -> bytes:
    """The bytes of the scenario's ``.npz`` file, built in memory (no file is written)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **_arrays(scenario))  # type: ignore[arg-type]
    return buf.getvalue()


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path | str) -> np.ndarray:
    """One ``.npy`` member whose header must describe exactly its stored bytes (read without ``np.load``)."""
    name = info.filename
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise ScenarioFormatError(f"{path}: member {name} has unsupported .npy version {version}")
        if dtype.hasobject:
            raise ScenarioFormatError(f"{path}: member {name} holds Python objects (refused)")
        nbytes = math.prod(shape) * dtype.itemsize
        header = fh.tell()
        if header + nbytes != info.file_size:
            raise ScenarioFormatError(
                f"{path}: member {name} declares shape {shape} of {dtype} ({nbytes} B) but stores "
                f"{info.file_size - header} B"
            )
        buf = bytearray(nbytes)
        view, got = memoryview(buf), 0
        while got < nbytes:
            n = fh.readinto(view[got:])  # type: ignore[attr-defined]  # a ZipExtFile (BufferedIOBase)
            if not n:
                raise ScenarioFormatError(f"{path}: member {name} is truncated")
            got += n
    arr = np.frombuffer(buf, dtype=dtype)
    return arr.reshape(shape, order="F" if fortran else "C")


def _read_npz(path: Path | str, source: Path | BinaryIO | None = None) -> dict[str, np.ndarray]:
    """The arrays of a ``.npz`` archive (``source``, default the file ``path``; ``path`` names it in messages),
    within :data:`MAX_MEMBERS` / :data:`MAX_MEMBER_BYTES` / :data:`MAX_TOTAL_BYTES` (checked on the declared
    sizes before decompressing)."""
    with zipfile.ZipFile(path if source is None else source) as zf:
        infos = zf.infolist()
        if len(infos) > MAX_MEMBERS:
            raise ScenarioFormatError(f"{path}: {len(infos)} archive members exceed the limit of {MAX_MEMBERS}")
        total = 0
        for info in infos:
            if info.file_size > MAX_MEMBER_BYTES:
                raise ScenarioFormatError(
                    f"{path}: member {info.filename} would decompress to {info.file_size} B, over the limit of "
                    f"{MAX_MEMBER_BYTES} B"
                )
            total += info.file_size
        if total > MAX_TOTAL_BYTES:
            raise ScenarioFormatError(
                f"{path}: members would decompress to {total} B together, over the limit of {MAX_TOTAL_BYTES} B"
            )
        out: dict[str, np.ndarray] = {}
        for info in infos:
            if not info.filename.endswith(".npy"):
                raise ScenarioFormatError(f"{path}: member {info.filename} is not a .npy array")
            out[info.filename[: -len(".npy")]] = _read_member(zf, info, path)
    return out


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read a scenario written by :func:`save_scenario`.

    Raises:
        ScenarioFormatError: missing file, corrupt archive, unknown format version, inconsistent content.
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioFormatError(f"{path}: no such scenario file")
    return _decode(path, path)


def scenario_from_bytes(data: bytes, name: str = "<scenario bytes>") -> Scenario:
    """The scenario of :func:`scenario_to_bytes` (or a ``.npz`` file's bytes), read in memory with the same
    checks as :func:`load_scenario` (no file is written).

    Raises:
        ScenarioFormatError: corrupt archive, unknown format version, inconsistent content (naming ``name``).
    """
    return _decode(name, io.BytesIO(data))


def _decode(path: Path | str, source: Path | BinaryIO) -> Scenario:
    try:
        data = _read_npz(path, source)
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
