"""Where does gcpgp-opt's temporal plan instability (TPI) come from? End-point jumps, split by direction and cause.

    python benchmarks/tpi_breakdown.py [--num 5] [--seed 7] [--set tail.previous_weight=0.8 ...]

Runs gcpgp-opt open loop (as the benchmark's TPI does) and, for every pair of consecutive plans (tau, tau + 1),
takes the metric's jump: the end point of plan tau against plan tau + 1 at the same absolute time
(:func:`gcpgp_opt.metrics.planning.temporal_plan_instability`). Each jump is split into its longitudinal and
lateral part in plan tau's end heading, and the pairs are grouped by whether the selector changed the kind of
the selected candidate (predictor mode, previous plan, rule-based proposal, emergency stop) between the two
steps, and by the kind chosen at tau + 1. Large jumps where the kind changes point at the selection leaking into
the plan end; large jumps where it is kept point at the tail (the re-drawn modes, its filter).
``--set`` overrides a config key (dotted, a YAML value).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from gcpgp_opt.opt.candidates import CandidateKind
from gcpgp_opt.opt.config import parse_overrides
from gcpgp_opt.opt.planner import GCPGPOptPlanner
from gcpgp_opt.planners.base import PlannerInput
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.scenarios.suite import load_suite
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.types import Trajectory


def end_jumps(trajectories: list[Trajectory], dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(lon, lat) [m] end-point jump of every consecutive plan pair (P - 1,), in plan tau's end heading.

    The compared point of plan tau + 1 is at plan tau's end time minus ``dt`` (its own clock starts ``dt``
    later), clamped to its end, exactly as the TPI metric takes it.
    """
    lon, lat = [], []
    for a, b in zip(trajectories[:-1], trajectories[1:], strict=True):
        t = min(float(a.time_s[-1]) - dt, float(b.time_s[-1]))
        dx = float(np.interp(t, b.time_s, b.x)) - float(a.x[-1])
        dy = float(np.interp(t, b.time_s, b.y)) - float(a.y[-1])
        h = float(a.heading[-1])
        lon.append(dx * np.cos(h) + dy * np.sin(h))
        lat.append(-dx * np.sin(h) + dy * np.cos(h))
    return np.asarray(lon), np.asarray(lat)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=5, help="number of scenarios")
    parser.add_argument("--seed", type=int, default=7, help="suite seed (7 = tuning seed)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    args = parser.parse_args()
    overrides = parse_overrides(args.set)

    lon_all, lat_all, prev_kind, next_kind = [], [], [], []
    for sc in load_suite("synthetic-intersections", args.num, args.seed):
        planner = build_planner("gcpgp-opt", **overrides)
        assert isinstance(planner, GCPGPOptPlanner)
        kinds: list[int] = []
        inner = planner.compute_planner_trajectory

        def wrapped(current_input: PlannerInput, inner: Any = inner, planner: Any = planner, kinds: Any = kinds) -> Any:
            traj = inner(current_input)
            kinds.append(int(planner.step_report().get("selected.kind", -1)))
            return traj

        planner.compute_planner_trajectory = wrapped  # type: ignore[method-assign]
        history = simulate(sc, planner, SimulationMode.OPEN_LOOP)
        lon, lat = end_jumps(history.trajectories, history.dt)
        lon_all.append(lon)
        lat_all.append(lat)
        prev_kind += kinds[:-1]
        next_kind += kinds[1:]
    lon, lat = np.abs(np.concatenate(lon_all)), np.abs(np.concatenate(lat_all))
    if lon.size == 0:
        print("no plan pairs")
        return
    d = np.hypot(lon, lat)
    pk, nk = np.asarray(prev_kind), np.asarray(next_kind)
    print(f"{d.size} plan pairs; TPI {d.mean():.3f} m (|lon| {lon.mean():.3f}, |lat| {lat.mean():.3f})")
    for name, m in (("kind kept", pk == nk), ("kind changed", pk != nk)):
        if m.any():
            print(
                f"  {name:12s} share {m.mean():4.2f}: jump {d[m].mean():.3f} (|lon| {lon[m].mean():.3f}, "
                f"|lat| {lat[m].mean():.3f}); part of TPI {d[m].sum() / d.sum():4.2f}"
            )
    for k in np.unique(nk):
        m = nk == k
        label = CandidateKind(int(k)).name.lower() if k >= 0 else "none"
        print(f"  next {label:10s} n {int(m.sum()):4d}: jump {d[m].mean():.3f} (|lon| {lon[m].mean():.3f})")


if __name__ == "__main__":
    main()
