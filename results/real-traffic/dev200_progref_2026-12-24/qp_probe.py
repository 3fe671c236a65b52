"""Per smoothing call in the first N planner steps: candidate speed (from its stations), the QP's reference and
upper bound, the QP's v and the composed plan's v at 0 / 0.5 / 1 / 2 s. Usage: qp_probe.py '{over}' N ID"""
import json, pickle, sys
from pathlib import Path
import numpy as np, torch
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate
torch.set_num_threads(1)
over, nsteps, sid = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
sc = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
calls = [0]
def idx(t, ts): return [int(np.argmin(np.abs(t - x))) for x in ts]
def wrap_plan_speed(orig):
    def f(self, bounds, init_st, **k):
        out = orig(self, bounds, init_st, **k)
        if calls[0] < nsteps:
            sp, fb = out
            t = bounds.t; ii = idx(t, (0, 0.5, 1, 2, 4))
            r = sp.result
            print(f"call {calls[0]} init v/a={init_st[0]:.2f}/{init_st[1]:.2f} meas={k.get('measured')} a_max={sp.a_max:.2f} fb={fb}")
            print("   v_ref", np.round(sp.v_ref[ii], 2).tolist(), "s_ref", np.round(sp.s_ref[ii], 1).tolist(), "s_hi", np.round(sp.s_hi[ii], 1).tolist(), "vmax", np.round(sp.v_max[ii], 2).tolist())
            if r is not None:
                ri = idx(r.t, (0, 0.5, 1, 2, 4))
                print("   qp v", np.round(r.v[ri], 2).tolist(), "a", np.round(r.a[ri], 2).tolist(), "s", np.round(r.s[ri], 1).tolist())
        calls[0] += 1
        return out
    return f
from gcpgp_opt.opt import speed_plan
for name in dir(speed_plan):
    obj = getattr(speed_plan, name)
    if isinstance(obj, type) and hasattr(obj, "plan_speed"):
        obj.plan_speed = wrap_plan_speed(obj.plan_speed)
pl = build_planner("gcpgp-opt", **over)
orig = pl.compute_planner_trajectory
step = [0]
def hook(*a, **k):
    out = orig(*a, **k)
    if step[0] < 3:
        print(f"== step {step[0]} sel {pl.last_selection.index} plan v", np.round(np.asarray(out.velocity)[[0, 5, 10, 20, 40]], 2).tolist())
    step[0] += 1
    return out
pl.compute_planner_trajectory = hook
simulate(sc, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
