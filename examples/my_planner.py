"""Write your own planner against the API and benchmark it beside the built-in ones.

    python examples/my_planner.py [--planners idm,gcpgp-opt] [--num 3] [--out DIR]

``ConstantSpeedPlanner`` is the smallest useful planner: nuPlan-shaped (``initialize`` once per scenario with the
map and route, ``compute_planner_trajectory`` every 0.1 s with the recent ego and object states), it drives along
the route's lane centreline at the speed the ego has now, blind to traffic, lights and curves. Registered as
``constant-speed`` it runs in the benchmark like any built-in planner (``build_planner``, ``--planners``).
Replace :meth:`ConstantSpeedPlanner.compute_planner_trajectory` with your own idea.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import gcpgp_opt as g
from gcpgp_opt.benchmark.report import format_table, summarize

NAME = "constant-speed"
HORIZON_S = 8.0  # [s] planned horizon (the API asks for at least 8 s)
DT_S = 0.1  # [s] sample step of the returned trajectory


def arc_length(path: np.ndarray) -> np.ndarray:
    """(P,) [m] cumulative length of a (P, 2) [m] polyline."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])


def project(path: np.ndarray, s_path: np.ndarray, xy: np.ndarray) -> float:
    """[m] station of the point of the polyline nearest to ``xy`` (2,) [m]."""
    a, d = path[:-1], np.diff(path, axis=0)
    u = np.clip(np.einsum("ij,ij->i", xy - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12), 0.0, 1.0)
    i = int(np.argmin(np.hypot(*(a + u[:, None] * d - xy).T)))
    return float(s_path[i] + u[i] * (s_path[i + 1] - s_path[i]))


class ConstantSpeedPlanner(g.AbstractPlanner):
    """Lane following along the route centreline at the current speed (a lane change of the route's lane path
    shows as a sideways step, which the simulator's tracker smooths)."""

    name = NAME

    def __init__(self, **options: Any) -> None:
        if options:
            raise ValueError(f"{NAME} takes no options, got {sorted(options)}")
        self._path = np.zeros((0, 2))
        self._s = np.zeros(0)

    def initialize(self, initialization: g.PlannerInitialization) -> None:
        lanes = [lid for lid in initialization.route.lane_ids if lid in initialization.map.lanes]
        path = initialization.map.concatenate_centerlines(lanes)
        keep = np.concatenate([[True], np.hypot(*np.diff(path, axis=0).T) > 1e-6])  # no zero-length segments
        self._path = path[keep]
        self._s = arc_length(self._path)

    def compute_planner_trajectory(self, current_input: g.PlannerInput) -> g.Trajectory:
        ego = current_input.ego_state  # the current state (rear axle, map frame)
        v = max(float(ego.velocity[0]), 0.0)
        t = np.arange(0.0, HORIZON_S + DT_S / 2, DT_S)
        s0 = project(self._path, self._s, np.array([float(ego.x[0]), float(ego.y[0])]))
        s = np.minimum(s0 + v * t, self._s[-1])  # stands still at the end of the route
        seg_heading = np.unwrap(np.arctan2(*np.diff(self._path, axis=0).T[::-1]))
        seg = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(seg_heading) - 1)
        velocity = np.where(s < self._s[-1], v, 0.0)
        return g.Trajectory(
            time_s=t,
            x=np.interp(s, self._s, self._path[:, 0]),
            y=np.interp(s, self._s, self._path[:, 1]),
            heading=seg_heading[seg],
            velocity=velocity,
            acceleration=np.zeros_like(t),
        )


def register() -> None:
    """Make ``constant-speed`` a planner name (once per process)."""
    if NAME not in g.available_planners():
        g.register_planner(NAME, ConstantSpeedPlanner)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--planners", default="idm,gcpgp-opt", help="built-in planners to run beside it")
    parser.add_argument("--num", type=int, default=3, help="number of synthetic scenarios")
    parser.add_argument("--seed", type=int, default=12, help="suite seed")
    parser.add_argument("--max-iterations", type=int, default=None, help="simulate at most this many 0.1 s steps")
    parser.add_argument("--out", type=Path, default=Path("runs/my_planner"), help="output directory")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    register()
    others = tuple(p.strip() for p in args.planners.split(",") if p.strip() and p.strip() != NAME)
    config = g.BenchmarkConfig(
        planners=(NAME, *others),
        num_scenarios=args.num,
        seed=args.seed,
        max_iterations=args.max_iterations,
        workers=1,  # the planner is registered in this process only
    )
    run = g.run_benchmark(config, out_dir=args.out, overwrite=True)
    summary, timings = summarize(run)
    print(format_table(summary, timings))
    print(f"result files in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
