"""Which forecast object makes the planner's TTC term fail its candidates in the first STEPS steps of one dev ego
(each object scored alone). Usage: PYTHONPATH=<tree> python probe_ttcobj.py ID [STEPS]"""
import sys, pickle, os, json, dataclasses
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, torch; torch.set_num_threads(1)
from pathlib import Path
import gcpgp_opt.opt.cost as cost
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
sid = sys.argv[1]; steps = int(sys.argv[2]) if len(sys.argv) > 2 else 1
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
orig = cost.score_proposals
calls = [0]
def spy(rollout, forecast, context, cfg, ignore):
    out = orig(rollout, forecast, context, cfg, ignore)
    calls[0] += 1
    if calls[0] <= 2 * steps and out.ttc.min() < 1:
        o = forecast.track_id.shape[0]
        print(f"call {calls[0]}: ttc ok {int(out.ttc.sum())}/{out.ttc.size}")
        for n in range(o):
            sub = type(forecast)(**{f.name: (getattr(forecast, f.name)[n:n+1] if f.name != "time_s" else forecast.time_s) for f in dataclasses.fields(forecast)})
            r = orig(rollout, sub, context, cfg, ignore)
            if r.ttc.min() < 1:
                dx, dy = sub.x[0, 0] - rollout.x[0, 0], sub.y[0, 0] - rollout.y[0, 0]
                h = rollout.heading[0, 0]; c, si = np.cos(h), np.sin(h)
                print(f"  track {int(sub.track_id[0])} breaks {int((r.ttc<1).sum())}/{r.ttc.size}: ahead {dx*c+dy*si:.1f} lat {-dx*si+dy*c:+.2f} rel heading {np.degrees(sub.heading[0,0]-h):+.1f} speed {sub.speed[0]:.2f} (ego {rollout.velocity[0,0]:.2f}) L {sub.length[0]:.1f} W {sub.width[0]:.1f}; at 1 s ahead {(sub.x[0,10]-rollout.x[0,0])*c+(sub.y[0,10]-rollout.y[0,0])*si:.1f} lat {-(sub.x[0,10]-rollout.x[0,0])*si+(sub.y[0,10]-rollout.y[0,0])*c:+.2f}")
    return out
cost.score_proposals = spy
pl = build_planner("gcpgp-opt")
simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=steps) if "max_iterations" in simulate.__code__.co_varnames else simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
