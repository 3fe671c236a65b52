"""Per speed-QP call of gcpgp-opt on one cached dev ego: the measured (v, a), the speed bound at the
controller's look-ahead knot, the command window, each QP solve (status, station-bound overrun, v there).
Usage: PYTHONPATH=<worktree> python window_trace.py SCENARIO_ID [ITERATIONS]   (scene pickles: /tmp/d13/dev)"""

import pickle
import sys
from pathlib import Path

import numpy as np
import torch

import gcpgp_opt.opt.speed_plan as sp
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate

torch.set_num_threads(1)
_window, _solve = sp.SpeedPlanner._command_window, sp._solve_retry


def window(self, prob, measured, v_floor):  # type: ignore[no-untyped-def]
    w = _window(self, prob, measured, v_floor)
    k = int(round(self.cfg.speed_qp.command_lookahead_s / self.cfg.dt_s))
    edges = None if w is None else (round(float(w[0][k]), 2), round(float(w[1][k]), 2))
    print(f"measured {np.round(measured, 2)} v_max {prob.v_max[k]:.2f} floor {v_floor[k]:.2f} window {edges}")
    return w


def solve(qp, prob):  # type: ignore[no-untyped-def]
    r = _solve(qp, prob)
    v = f"{r.v[10]:.2f}" if r.status.has_solution else "-"
    print(f"  solve {r.status.name} overrun {r.s_hi_violation:.2f} v_min {prob.v_min[10]:.2f} v {v}")
    return r


sp.SpeedPlanner._command_window, sp._solve_retry = window, solve
sid = sys.argv[1]
scene = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
h = simulate(scene, build_planner("gcpgp-opt"), SimulationMode.CLOSED_LOOP_NONREACTIVE)
n = int(sys.argv[2]) if len(sys.argv) > 2 else 10
print("driven a", np.round(h.ego.acceleration[:n], 2).tolist())
