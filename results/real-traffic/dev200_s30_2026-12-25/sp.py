"""The speed QP's inputs and solution (v_ref, s_ref, v_max, s_hi, v, s) at chosen steps of one dev ego (NR).
Usage: PYTHONPATH=<tree> python sp.py ID STEP[,STEP...] ['{"dotted.key": v}']"""
import sys, pickle, os, json
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, torch; torch.set_num_threads(1)
from pathlib import Path
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.opt import speed_plan as SPM
sid = sys.argv[1]; its = [int(x) for x in sys.argv[2].split(",")]; over = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
pl = build_planner("gcpgp-opt", **over)
calls = []
orig_ps = SPM.SpeedPlanner.plan_speed
def ps(self, plan, init, tail=False, measured=None):
    out = orig_ps(self, plan, init, tail, measured)
    calls.append((plan, init, tail, measured, out))
    return out
SPM.SpeedPlanner.plan_speed = ps
orig = pl.compute_planner_trajectory
it = [0]
def wrap(inp):
    calls.clear()
    t = orig(inp)
    if it[0] in its:
        print(f"=== iteration {it[0]}: {len(calls)} speed QP calls")
        for plan, init, tail, measured, (p2, fb) in calls:
            r = p2.result
            print(f" init={init} tail={tail} measured={measured} fb={fb} a_max={plan.a_max:.2f}")
            for k in (0, 5, 10, 15, 20, 30, 40, 60, 80):
                if k < len(plan.t):
                    print(f"   t={plan.t[k]:.1f} vref={plan.v_ref[k]:6.2f} sref={plan.s_ref[k]:6.1f} vmax={p2.v_max[k]:6.2f} s_hi={plan.s_hi[k]:7.1f} | v={r.v[k] if r else float('nan'):6.2f} s={r.s[k] if r else float('nan'):6.1f}")
        print(" returned v:", np.round(t.velocity[[0,5,10,20,30]],2))
    it[0] += 1
    return t
pl.compute_planner_trajectory = wrap
h = simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
