"""Where does gcpgp-opt's open-loop error come from? Plan vs expert, split by stage and direction.

    python benchmarks/open_loop_breakdown.py [--num 5] [--seed 7] [--set tail.enabled=false ...]

Runs gcpgp-opt open loop (the ego is put on the expert's state every step) and, at every 1 Hz evaluated step,
compares three trajectories with the expert at +3 s and +8 s, in the expert's frame (longitudinal: along its
heading, + = ahead of it; lateral: left +):

* ``final``     — the returned plan (what OLS scores);
* ``selected``  — the candidate the cost-based selector chose, before the QPs and ruckig;
* ``top mode``  — GC-PGP's most probable route-compliant mode (what the ``gcpgp`` planner returns).

A selected candidate far from the top mode points at the selection (weights, progress reference); a final plan
far from its selected candidate points at the smoothing (speed QP reference, limits). ``--set`` overrides a
config key (dotted, a YAML value) for a quick comparison, e.g. ``--set cost.progress_reference=best``.
"""

from __future__ import annotations

import argparse

import numpy as np

from gcpgp_opt.opt.candidates import CandidateKind, CandidateSet
from gcpgp_opt.opt.config import parse_overrides
from gcpgp_opt.opt.planner import GCPGPOptPlanner
from gcpgp_opt.opt.selector import Selection
from gcpgp_opt.planners.base import PlannerInput
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.scenarios.suite import load_suite
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.types import Trajectory

HORIZONS_S = (3.0, 8.0)
"""[s] compared plan times."""


def _errors(sc: Scenario, t0: float, t: np.ndarray, x: np.ndarray, y: np.ndarray) -> list[float]:
    """[m] (lon, lat) error per horizon of a rear-axle path (t, x, y) against the expert, in its frame."""
    ex = sc.ego
    heading = np.unwrap(ex.heading)
    out: list[float] = []
    for h in HORIZONS_S:
        q = min(h, float(t[-1]))
        dx = float(np.interp(q, t, x) - np.interp(t0 + q, ex.time_s, ex.x))
        dy = float(np.interp(q, t, y) - np.interp(t0 + q, ex.time_s, ex.y))
        th = float(np.interp(t0 + q, ex.time_s, heading))
        out += [dx * np.cos(th) + dy * np.sin(th), -dx * np.sin(th) + dy * np.cos(th)]
    return out


def _record(planner: GCPGPOptPlanner) -> list[tuple[CandidateSet | None, Selection | None, Trajectory]]:
    """Wrap the planner so that every step's candidates, selection and returned plan are kept."""
    steps: list[tuple[CandidateSet | None, Selection | None, Trajectory]] = []
    inner = planner.compute_planner_trajectory

    def wrapped(current_input: PlannerInput) -> Trajectory:
        traj = inner(current_input)
        steps.append((planner.last_candidates, planner.last_selection, traj))
        return traj

    planner.compute_planner_trajectory = wrapped  # type: ignore[method-assign]
    return steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=5, help="number of scenarios")
    parser.add_argument("--seed", type=int, default=7, help="suite seed (7 = tuning seed)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    args = parser.parse_args()
    overrides = parse_overrides(args.set)

    rows: list[list[float]] = []
    kinds: list[int] = []
    for sc in load_suite("synthetic-intersections", args.num, args.seed):
        planner = build_planner("gcpgp-opt", **overrides)
        assert isinstance(planner, GCPGPOptPlanner)
        steps = _record(planner)
        simulate(sc, planner, SimulationMode.OPEN_LOOP)
        for i in range(0, len(steps), int(round(1.0 / sc.dt))):
            cands, sel, traj = steps[i]
            if cands is None or sel is None or sel.index < 0:
                continue
            modes = cands.indices_of(CandidateKind.PREDICTOR)
            if modes.size == 0:
                continue
            top = int(modes[np.argmax(cands.probability[modes])])
            t0 = float(sc.ego.time_s[sc.num_history + i])
            row = _errors(sc, t0, traj.time_s, traj.x, traj.y)
            for j in (sel.index, top):
                row += _errors(sc, t0, cands.time_s, cands.x[j], cands.y[j])
            rows.append(row)
            kinds.append(int(cands.kind[sel.index]))
    if not rows:
        print("no evaluated step had predictor modes")
        return
    r = np.asarray(rows)
    print(f"{len(rows)} evaluated steps; errors [m] vs the expert (mean signed lon, mean |lon|, mean |lat|)")
    for k, name in enumerate(("final", "selected", "top mode")):
        b = r[:, 4 * k : 4 * k + 4]
        parts = [
            f"+{h:.0f} s: lon {b[:, 2 * n].mean():+6.2f} |lon| {np.abs(b[:, 2 * n]).mean():5.2f} "
            f"|lat| {np.abs(b[:, 2 * n + 1]).mean():5.2f}"
            for n, h in enumerate(HORIZONS_S)
        ]
        print(f"  {name:9s} " + "   ".join(parts))
    ks = np.asarray(kinds)
    counts = [f"{CandidateKind(k).name.lower()} {int(np.sum(ks == k))}" for k in np.unique(ks)]
    print("selected kind: " + ", ".join(counts))


if __name__ == "__main__":
    main()
