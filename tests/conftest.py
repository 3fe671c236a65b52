"""Shared fixtures: the shared CommonRoad data folder, a hand-built lane graph and a tiny scenario on it.

``small_lane_graph`` (3.5 m wide lanes, 10 m radius right turn)::

    y = 3.5   B0 ─────────► B1 ───► B2            roadblocks: "in" = {A0, B0} (A0.left = B0)
    y = 0     A0 ─────────► A1 ───► A2                        "cs" = {A1, B1} straight connectors
              x=0        x=50 │  x=70     x=120               "out" = {A2, B2} (A2.left = B2)
                              R (right turn, connector)       "cr" = {R}
                              │ x=60                          "south" = {S}: (60, -10) -> (60, -60)
                              S                               "iso" = {Z}: isolated lane at y = 200

Speed limits: 13.4 m/s on A0/B0/A2/B2/Z, 11.2 m/s on S, None on the connectors (LaneGraph falls back).
A1 and R carry a traffic light; a stop polygon ends A0; a crosswalk crosses A2/B2 at x = 72..75.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import settings

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import Crosswalk, LaneGraph, StopLine, StopLineKind
from gcpgp_opt.maps.route import find_route
from gcpgp_opt.scenarios.scenario import Scenario, ScenarioType
from gcpgp_opt.types import AgentTracks, AgentType, EgoStates, MissionGoal, TrafficLights, VehicleParameters

# property tests draw the same examples on every run (CI is reproducible); HYPOTHESIS_PROFILE=explore draws new ones
settings.register_profile("deterministic", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def one_torch_thread():  # type: ignore[no-untyped-def]
    """One torch thread: fast on the shared 2-core machine and bitwise reproducible (resume tests)."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


LANE_WIDTH_M = 3.5


@pytest.fixture(scope="session")
def shared_data_dir() -> Path:
    """``../shared/data/commonroad`` relative to the repository root; skips the test when absent."""
    path = REPO_ROOT / ".." / "shared" / "data" / "commonroad"
    if not path.is_dir() or not any(path.glob("*.xml")):
        pytest.skip(f"shared CommonRoad data not found at {path}")
    return path


def right_turn_arc(start: tuple[float, float], radius: float, num: int = 20) -> np.ndarray:
    """(num, 2) quarter circle from ``start`` heading +x, turning right (clockwise) to heading -y."""
    cx, cy = start[0], start[1] - radius
    a = np.linspace(np.pi / 2, 0.0, num)
    return np.stack([cx + radius * np.cos(a), cy + radius * np.sin(a)], axis=-1)


def build_small_lane_graph() -> LaneGraph:
    """The graph drawn in the module docstring (also callable directly, outside pytest fixtures)."""
    w = LANE_WIDTH_M
    spec = {
        "A0": (
            straight((0, 0), (50, 0)),
            dict(successors=("A1", "R"), left_neighbor="B0", roadblock_id="in", speed_limit_mps=13.4),
        ),
        "B0": (
            straight((0, w), (50, w)),
            dict(successors=("B1",), right_neighbor="A0", roadblock_id="in", speed_limit_mps=13.4),
        ),
        "A1": (
            straight((50, 0), (70, 0)),
            dict(successors=("A2",), roadblock_id="cs", is_connector=True, has_traffic_light=True),
        ),
        "B1": (straight((50, w), (70, w)), dict(successors=("B2",), roadblock_id="cs", is_connector=True)),
        "A2": (straight((70, 0), (120, 0)), dict(left_neighbor="B2", roadblock_id="out", speed_limit_mps=13.4)),
        "B2": (straight((70, w), (120, w)), dict(right_neighbor="A2", roadblock_id="out", speed_limit_mps=13.4)),
        "R": (
            right_turn_arc((50, 0), 10.0),
            dict(successors=("S",), roadblock_id="cr", is_connector=True, has_traffic_light=True),
        ),
        "S": (straight((60, -10), (60, -60)), dict(roadblock_id="south", speed_limit_mps=11.2)),
        "Z": (straight((0, 200), (50, 200)), dict(roadblock_id="iso", speed_limit_mps=13.4)),
    }
    lanes = {lid: lane_from_centerline(lid, c, w, **kw) for lid, (c, kw) in spec.items()}  # type: ignore[arg-type]
    lanes = link_lanes(lanes)
    from shapely.geometry import box

    return LaneGraph(
        lanes=lanes,
        stop_lines=(StopLine("stop_A0", box(49.5, -w / 2, 50.0, w / 2), StopLineKind.TRAFFIC_LIGHT, ("A1", "R")),),
        crosswalks=(Crosswalk("cw", box(72.0, -w / 2, 75.0, 1.5 * w)),),
        intersections=(box(50.0, -12.0, 70.0, 1.5 * w),),
        map_id="small",
    )


@pytest.fixture(scope="session")
def small_lane_graph() -> LaneGraph:
    """The hand-built graph of the module docstring (shared, immutable)."""
    return build_small_lane_graph()


def build_small_scenario(graph: LaneGraph, num_iterations: int = 30, num_future: int = 20) -> Scenario:
    """Ego drives A0 -> A1 -> A2 at 8 m/s; one vehicle ahead in B0 at 6 m/s; a static cone; light on A1 and R."""
    dt, nh = 0.1, 20
    t_count = nh + num_iterations + num_future + 1
    time_s = (np.arange(t_count) - nh) * dt
    params = VehicleParameters()
    x = 10.0 + 8.0 * (time_s - time_s[0])
    ego = EgoStates.from_kinematics(time_s, x, np.zeros(t_count), np.zeros(t_count), np.full(t_count, 8.0))
    n = 2
    shape = (n, t_count)
    agents = AgentTracks(
        track_id=np.array([1, 2], np.int64),
        agent_type=np.array([int(AgentType.VEHICLE), int(AgentType.STATIC)], np.int64),
        x=np.stack([25.0 + 6.0 * (time_s - time_s[0]), np.full(t_count, 90.0)]),
        y=np.stack([np.full(t_count, LANE_WIDTH_M), np.full(t_count, -1.0)]),
        heading=np.zeros(shape),
        vx=np.stack([np.full(t_count, 6.0), np.zeros(t_count)]),
        vy=np.zeros(shape),
        length=np.stack([np.full(t_count, 4.5), np.full(t_count, 0.5)]),
        width=np.stack([np.full(t_count, 1.9), np.full(t_count, 0.5)]),
        valid=np.ones(shape, bool),
    )
    status = np.zeros((2, t_count), np.int8)
    status[:, : nh + 10] = 2  # red for the first second of the run, then green
    route = find_route(graph, (float(ego.x[nh]), 0.0), 0.0, (115.0, 0.0), 0.0)
    return Scenario(
        scenario_id="small_0",
        scenario_type=ScenarioType.TRAVERSING_INTERSECTION,
        source="synthetic",
        map=graph,
        agents=agents,
        ego=ego,
        ego_params=params,
        route=route,
        mission_goal=MissionGoal(115.0, 0.0, 0.0),
        traffic_lights=TrafficLights(("A1", "R"), status),
        dt=dt,
        num_history=nh,
        num_iterations=num_iterations,
        num_future=num_future,
        metadata={"fixture": True},
    )


@pytest.fixture(scope="session")
def small_scenario(small_lane_graph: LaneGraph) -> Scenario:
    """A 3 s scenario on ``small_lane_graph`` (see :func:`build_small_scenario`)."""
    return build_small_scenario(small_lane_graph)


def spawned_children() -> list[Any]:
    """This process's live child processes started by multiprocessing ``spawn`` (Dask workers, pool workers; not
    the resource tracker); skips the test without psutil."""
    psutil = pytest.importorskip("psutil")
    out = []
    for child in psutil.Process().children(recursive=True):
        with contextlib.suppress(psutil.Error):
            if "spawn_main" in " ".join(child.cmdline()) and child.status() != psutil.STATUS_ZOMBIE:
                out.append(child)
    return out
