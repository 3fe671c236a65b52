"""The steps where the TTC metric fails for one dev ego, with the nearby tracks over the 22 steps before.
Usage: PYTHONPATH=<tree> python ttcwhen.py ID ['{"dotted.key": v}' [MODE]]"""
import sys, pickle, os, json
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, torch; torch.set_num_threads(1)
from pathlib import Path
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.metrics.aggregate import build_closed_loop_inputs
from gcpgp_opt.metrics.ttc import compute_ttc
sid = sys.argv[1]; over = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}; MODE = SimulationMode(sys.argv[3]) if len(sys.argv) > 3 else SimulationMode.CLOSED_LOOP_NONREACTIVE
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
pl = build_planner("gcpgp-opt", **over)
reps = []
orig = pl.compute_planner_trajectory
def wrap(inp):
    t = orig(inp); r = pl.step_report()
    reps.append((int(r.get("selected.kind", -1)), round(float(t.velocity[10]),2), [k.split(".",1)[1] for k, v in r.items() if k.startswith("fallback.") and v]))
    return t
pl.compute_planner_trajectory = wrap
h = simulate(s, pl, MODE)
x = build_closed_loop_inputs(h)
r = compute_ttc(x.ego, x.params, x.agents, x.route.single_lane, x.rear_in_intersection, x.collisions)
bad = np.flatnonzero(r.ttc_s <= 0.95)
print(sid, over, "ttc fail iterations", bad[:20], "min", r.min_ttc_s)
for i in range(0, len(reps)):
    if len(bad) and bad[0] - 22 <= i <= bad[0] and i % 2 == 0:
        e = h.ego
        A = h.agents; 
        near = []
        for n in range(A.x.shape[0]):
            if not A.valid[n, i]: continue
            dx, dy = A.x[n, i]-e.x[i], A.y[n, i]-e.y[i]
            lon = dx*np.cos(e.heading[i])+dy*np.sin(e.heading[i]); lat = -dx*np.sin(e.heading[i])+dy*np.cos(e.heading[i])
            if -2 < lon < 25 and abs(lat) < 4: near.append(f"#{int(A.track_id[n])} lon={lon:.1f} lat={lat:+.1f} v={np.hypot(A.vx[n,i],A.vy[n,i]):.2f}")
        print(i, f"ttc={r.ttc_s[i]:.2f} v={e.velocity[i]:.2f} a={e.acceleration[i]:+.2f}", reps[i], near)
