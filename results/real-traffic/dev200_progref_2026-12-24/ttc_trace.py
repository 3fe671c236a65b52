"""Where a closed-loop run breaks the TTC bound: per iteration the metric's TTC, the nearest agent ahead (id, gap
along the ego heading, ego / agent speed). Usage: ttc_trace.py '{over}' ID"""
import json, pickle, sys
from pathlib import Path
import numpy as np, torch
from gcpgp_opt.metrics.aggregate import score_closed_loop
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate
import gcpgp_opt.metrics.ttc as ttcmod
torch.set_num_threads(1)
over, sid = json.loads(sys.argv[1]), sys.argv[2]
sc = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
h = simulate(sc, build_planner("gcpgp-opt", **over), SimulationMode.CLOSED_LOOP_NONREACTIVE)
r = score_closed_loop(h)
print(sid, round(100 * r.score, 2), {k: v for k, v in r.extras.items() if "ttc" in k})
orig = ttcmod.compute_ttc
def spy(*a, **k):
    out = orig(*a, **k)
    ego, agents = a[0], a[2]
    for i in np.flatnonzero(out.ttc_s < 3.0):
        dx, dy = agents.x[:, i] - ego.x[i], agents.y[:, i] - ego.y[i]
        ahead = dx * np.cos(ego.heading[i]) + dy * np.sin(ego.heading[i])
        lat = -dx * np.sin(ego.heading[i]) + dy * np.cos(ego.heading[i])
        ok = agents.valid[:, i] & (ahead > 0) & (np.abs(lat) < 3.0)
        j = int(np.argmin(np.where(ok, ahead, np.inf))) if ok.any() else -1
        extra = f"nearest ahead #{j} gap {ahead[j]:.1f} lat {lat[j]:+.1f} v_agent {agents.speed[j, i]:.2f}" if j >= 0 else ""
        print(f"  it {i}: ttc {out.ttc_s[i]:.2f} s, ego v {ego.speed[i]:.2f} {extra}")
    return out
ttcmod.compute_ttc = spy
import gcpgp_opt.metrics.aggregate as agg
for name in dir(agg):
    if getattr(agg, name) is orig:
        setattr(agg, name, spy)
score_closed_loop(h)
