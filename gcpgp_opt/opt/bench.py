"""Per-step timing of the gcpgp-opt planner on one CPU thread: ``python -m gcpgp_opt.opt.bench``.

Runs the planner closed loop (non-reactive) over a few ``synthetic-intersections`` scenarios (tuning seed 7
by default) and prints the median and p95 of the whole step (``time_ms.total`` of the step report, which is
the planner's own wall time) and of every stage, plus the fallback / violation counts. BLAS/OpenMP and torch
are pinned to one thread before anything numeric is imported.

Also home of :func:`toy_scenario`, a hand-built two-lane straight road with an optional lead vehicle that the
tests and the example use when a generated suite is not wanted.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from gcpgp_opt.maps.lane_graph import LaneGraph
    from gcpgp_opt.scenarios.scenario import Scenario

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def _toy_graph(lane_width: float, speed_limit: float) -> LaneGraph:
    """The two-lane, two-roadblock straight road of :func:`toy_scenario`."""
    from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
    from gcpgp_opt.maps.lane_graph import LaneGraph

    w = lane_width
    lanes = {
        "r1": lane_from_centerline(
            "r1",
            straight((0, 0), (200, 0)),
            w,
            successors=("r2",),
            left_neighbor="l1",
            roadblock_id="rb1",
            speed_limit_mps=speed_limit,
        ),
        "r2": lane_from_centerline(
            "r2", straight((200, 0), (400, 0)), w, left_neighbor="l2", roadblock_id="rb2", speed_limit_mps=speed_limit
        ),
        "l1": lane_from_centerline(
            "l1",
            straight((0, w), (200, w)),
            w,
            successors=("l2",),
            right_neighbor="r1",
            roadblock_id="rb1",
            speed_limit_mps=speed_limit,
        ),
        "l2": lane_from_centerline(
            "l2", straight((200, w), (400, w)), w, right_neighbor="r2", roadblock_id="rb2", speed_limit_mps=speed_limit
        ),
    }
    return LaneGraph(lanes=link_lanes(lanes), map_id="toy-straight")


def toy_scenario(
    *,
    ego_speed: float = 10.0,
    lead_gap_m: float | None = 30.0,
    lead_speed: float = 5.0,
    num_iterations: int = 60,
    lane_width: float = 3.5,
    speed_limit: float = 15.0,
    scenario_id: str = "toy-straight",
) -> Scenario:
    """Two same-direction lanes along +x (right lane y = 0, left lane y = lane width), 2 x 200 m long.

    The ego starts at x = 20 m in the right lane at ``ego_speed``; an optional lead vehicle drives
    ``lead_gap_m`` ahead (centre to ego rear axle) at constant ``lead_speed``. The expert keeps its speed.
    """
    import numpy as np

    from gcpgp_opt.maps.route import route_from_lane_path
    from gcpgp_opt.scenarios.scenario import NUM_FUTURE, NUM_HISTORY, Scenario, ScenarioType
    from gcpgp_opt.types import AgentTracks, AgentType, EgoStates, MissionGoal, TrafficLights, VehicleParameters

    graph = _toy_graph(lane_width, speed_limit)
    route = route_from_lane_path(graph, ["r1", "r2"])
    n_t = NUM_HISTORY + num_iterations + NUM_FUTURE + 1
    t = (np.arange(n_t, dtype=np.float64) - NUM_HISTORY) * 0.1
    x = 20.0 + ego_speed * t
    ego = EgoStates.from_kinematics(t, x, np.zeros(n_t), np.zeros(n_t), np.full(n_t, ego_speed), np.zeros(n_t))
    params = VehicleParameters()
    if lead_gap_m is None:
        agents = AgentTracks.empty(n_t)
    else:
        ax = 20.0 + lead_gap_m + lead_speed * t

        def row(v: float) -> np.ndarray:
            return np.full((1, n_t), v)

        agents = AgentTracks(
            track_id=np.array([1], np.int64),
            agent_type=np.array([int(AgentType.VEHICLE)], np.int64),
            x=ax[None],
            y=row(0.0),
            heading=row(0.0),
            vx=row(lead_speed),
            vy=row(0.0),
            length=row(4.5),
            width=row(1.9),
            valid=np.ones((1, n_t), bool),
        )
    return Scenario(
        scenario_id=scenario_id,
        scenario_type=ScenarioType.FOLLOWING_LANE,
        source="synthetic",
        map=graph,
        agents=agents,
        ego=ego,
        ego_params=params,
        route=route,
        mission_goal=MissionGoal(390.0, 0.0, 0.0),
        traffic_lights=TrafficLights.none(n_t),
        num_iterations=num_iterations,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (see the module docstring); returns the exit status."""
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    parser = argparse.ArgumentParser(prog="python -m gcpgp_opt.opt.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="synthetic-intersections")
    parser.add_argument("--num-scenarios", type=int, default=3)
    parser.add_argument("--seed", type=int, default=7, help="suite seed (tuning seed by default)")
    parser.add_argument("--iterations", type=int, default=150, help="simulated iterations per scenario")
    parser.add_argument("--toy", action="store_true", help="use the hand-built toy scenario instead of the suite")
    args = parser.parse_args(argv)

    import numpy as np

    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # torch is optional for the planner (only the predictor needs it)
        pass
    from gcpgp_opt.planners.registry import build_planner
    from gcpgp_opt.sim.history import SimulationMode
    from gcpgp_opt.sim.simulator import simulate

    if args.toy:
        scenarios = [toy_scenario(num_iterations=min(args.iterations, 150))]
    else:
        from gcpgp_opt.scenarios.suite import load_suite

        scenarios = load_suite(args.suite, args.num_scenarios, args.seed)
    reports: list[dict[str, float]] = []
    failures = 0
    for sc in scenarios:
        if args.iterations < sc.num_iterations:
            sc = sc.with_iterations(max(args.iterations, 2))
        planner = build_planner("gcpgp-opt")
        hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
        failures += len(hist.failures) + int(hist.error is not None)
        reports.extend(hist.step_reports[1:])  # the first step builds the solvers and the route frame
    if not reports:
        print("no steps were simulated", file=sys.stderr)
        return 1
    keys = sorted(set().union(*reports))
    stages = [k for k in keys if k.startswith("time_ms.") and k != "time_ms.total"]
    print(f"gcpgp-opt step timing, one thread: {len(scenarios)} scenario(s), {len(reports)} steps, failures {failures}")
    print(f"{'stage':28s} {'median ms':>10s} {'p95 ms':>9s}")
    total = np.array([r.get("time_ms.total", np.nan) for r in reports])
    for k in stages:
        vals = np.array([r.get(k, np.nan) for r in reports])
        print(f"{k[8:]:28s} {np.nanmedian(vals):10.2f} {np.nanpercentile(vals, 95):9.2f}")
    print(f"{'WHOLE STEP':28s} {np.nanmedian(total):10.2f} {np.nanpercentile(total, 95):9.2f}")
    for prefix in ("fallback.", "violations."):
        counts = {
            k[len(prefix) :]: int(np.nansum([r.get(k, 0.0) for r in reports])) for k in keys if k.startswith(prefix)
        }
        print(prefix[:-1] + " steps: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
