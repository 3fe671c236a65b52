import sys, pickle, os
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, torch; torch.set_num_threads(1)
from pathlib import Path
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
sid = sys.argv[1]
over = {} if len(sys.argv) < 3 else __import__("json").loads(sys.argv[2])
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
pl = build_planner("gcpgp-opt", **over)
orig = pl.compute_planner_trajectory
rows = []
def wrap(inp):
    t = orig(inp)
    c, sc, se = pl.last_candidates, pl.last_scores, pl.last_selection
    i = se.index
    order = np.argsort(-sc.score)[:4]
    desc = " | ".join(f"k{int(c.kind[j])} vt{c.target_speed_mps[j]:.1f} off{c.offset_m[j]:+.0f} v2={c.velocity[j,20]:.2f} sc{sc.score[j]:.3f} pr{sc.terms['progress'][j]:.2f} ttc{sc.terms['ttc'][j]:.2f} cf{sc.terms['comfort'][j]:.2f} g{sc.gate[j]:.1f}" for j in order)
    rep = pl.step_report()
    fb = ",".join(k.split(".",1)[1] for k, v in rep.items() if k.startswith(("fallback.", "violations.")) and v)
    rows.append(f"[{fb}] sel k{int(c.kind[i])} vt{c.target_speed_mps[i]:.1f} cand v1={c.velocity[i,10]:.2f} v2={c.velocity[i,20]:.2f}; out v1={t.velocity[10]:.2f} v2={t.velocity[20]:.2f} a0={t.acceleration[0]:.2f} || {desc}")
    return t
pl.compute_planner_trajectory = wrap
h = simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
for i in range(0, len(rows), int(sys.argv[3]) if len(sys.argv) > 3 else 3):
    print(i, f"v={h.ego.velocity[i]:.2f}", rows[i])
