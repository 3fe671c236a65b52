"""At-fault collisions of one dev ego (which track, when, the approach and the selected kind / fallbacks).
Usage: PYTHONPATH=<tree> python collR.py ID MODE ['{"dotted.key": v}' [PLANNER]]"""
import sys, pickle, os, json
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, torch; torch.set_num_threads(1)
from pathlib import Path
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.metrics.aggregate import score_closed_loop
import gcpgp_opt.metrics.aggregate as agg
sid = sys.argv[1]; mode = SimulationMode(sys.argv[2]); over = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
name = sys.argv[4] if len(sys.argv) > 4 else "gcpgp-opt"
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
pl = build_planner(name, **over)
reps = []
orig = pl.compute_planner_trajectory
def wrap(inp):
    t = orig(inp)
    r = pl.step_report() if hasattr(pl, "step_report") else {}
    reps.append((int(r.get("selected.kind", -1)), ",".join(k.split(".",1)[1] for k, v in r.items() if k.startswith("fallback.") and v), round(float(t.velocity[10]),2)))
    return t
pl.compute_planner_trajectory = wrap
h = simulate(s, pl, mode)
orig_cc = agg.compute_collisions
def spy(ego, params, agents, single_lane, corners):
    c = orig_cc(ego, params, agents, single_lane, corners)
    for n in np.flatnonzero(c.at_fault):
        i = int(c.first_index[n]); dx, dy = agents.x[n, i] - ego.x[i], agents.y[n, i] - ego.y[i]
        co, si = np.cos(ego.heading[i]), np.sin(ego.heading[i])
        print(f"AT FAULT track {int(agents.track_id[n])} type {c.collision_type[n]} at iteration {i}: ahead {dx*co+dy*si:.2f} lat {-dx*si+dy*co:+.2f} rel heading {np.degrees(agents.heading[n,i]-ego.heading[i]):+.1f} v ego {ego.velocity[i]:.2f} track v {np.hypot(agents.vx[n,i], agents.vy[n,i]):.2f}")
        for k in range(max(0, i-12), i+1, 2):
            dx, dy = agents.x[n, k] - ego.x[k], agents.y[n, k] - ego.y[k]; co, si = np.cos(ego.heading[k]), np.sin(ego.heading[k])
            print(f"   {k} ego v={ego.velocity[k]:.2f} a={ego.acceleration[k]:+.2f} track ahead {dx*co+dy*si:.2f} lat {-dx*si+dy*co:+.2f} v {np.hypot(agents.vx[n,k], agents.vy[n,k]):.2f} | {reps[k] if k < len(reps) else ''}")
    return c
agg.compute_collisions = spy
res = score_closed_loop(h)
print(sid, mode.value, round(100*res.score,2), {k: round(v,3) for k, v in res.metrics.items() if v < 1})
