"""The first speed-QP calls of gcpgp-opt on one cached dev ego: its initial (v, a), the station upper bound at
0-4 s (leads with their gap, stops), the hard part of it, v_max, the candidate's station at 3 s and the QP's.
Usage: PYTHONPATH=<worktree> python station_bound_trace.py SCENARIO_ID '{"dotted.key": value}'
(scene pickles: /tmp/d13/dev)"""

import json
import pickle
import sys
from pathlib import Path

import numpy as np
import torch

import gcpgp_opt.opt.speed_plan as sp
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate

torch.set_num_threads(1)
_plan_speed = sp.SpeedPlanner.plan_speed
calls = [0]


def plan_speed(self, plan, init, tail=False, measured=None):  # type: ignore[no-untyped-def]
    out = _plan_speed(self, plan, init, tail, measured)
    if calls[0] < 12 and not tail:
        r = out[0].result
        qp_s3 = None if r is None else round(float(r.s[30]), 1)
        print(f"init {np.round(init, 2)} s_hi@0..4s {np.round(plan.s_hi[[0, 10, 20, 30, 40]], 1).tolist()} "
              f"s_hard@1,3s {np.round(plan.s_hard[[10, 30]], 1).tolist()} v_max@1,3s {np.round(plan.v_max[[10, 30]], 1).tolist()} "
              f"s_ref@3s {plan.s_ref[30]:.1f} qp s@3s {qp_s3}")
    calls[0] += 1
    return out


sp.SpeedPlanner.plan_speed = plan_speed
scene = pickle.loads(Path(f"/tmp/d13/dev/{sys.argv[1]}.bin").read_bytes())
over = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
simulate(scene, build_planner("gcpgp-opt", overrides=over), SimulationMode.CLOSED_LOOP_NONREACTIVE)
