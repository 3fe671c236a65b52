"""v and cumulative s every 0.5 s, gcpgp-opt (with overrides) and pdm-closed NR beside the recorded ego.
Usage: PYTHONPATH=<tree> python vtrace.py '{"k": v}' ID ..."""
import json, pickle, sys
from pathlib import Path
import numpy as np, torch
from gcpgp_opt.metrics.aggregate import score_closed_loop
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate
torch.set_num_threads(1)
over = json.loads(sys.argv[1])
for sid in sys.argv[2:]:
    sc = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
    rows = {}
    for name, kw in (("opt", over), ("pdm", {})):
        h = simulate(sc, build_planner("gcpgp-opt" if name == "opt" else "pdm-closed", **kw), SimulationMode.CLOSED_LOOP_NONREACTIVE)
        s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(np.stack([h.ego.x, h.ego.y], 1), axis=0), axis=1))])
        rows[name] = (h.ego.velocity, s, h.ego.acceleration)
        print(sid, name, round(100 * score_closed_loop(h).score, 2))
    e = sc.ego
    xy = np.stack([e.x, e.y], 1)[sc.num_history:]
    rows["exp"] = (e.velocity[sc.num_history:], np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]), e.acceleration[sc.num_history:])
    n = min(len(r[0]) for r in rows.values())
    for t in range(0, n, 5):
        print(f"  t={t/10:4.1f} " + " | ".join(f"{k} v={r[0][t]:5.2f} a={r[2][t]:+5.2f} s={r[1][t]:6.1f}" for k, r in rows.items()))
