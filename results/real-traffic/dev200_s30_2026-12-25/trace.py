"""One dev ego closed loop NR: ego vs recorded speed / acceleration, the nearest lead of each, the selected candidate and
the returned plan's speeds every STRIDE steps. Usage: PYTHONPATH=<tree> python trace.py ID ['{"dotted.key": v}' [STRIDE]]"""
import sys, pickle, os, json
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, torch; torch.set_num_threads(1)
from pathlib import Path
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
sid = sys.argv[1]; over = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
pl = build_planner("gcpgp-opt", **over)
orig = pl.compute_planner_trajectory
rows = []
def wrap(inp):
    t = orig(inp)
    c, sc, se = pl.last_candidates, pl.last_scores, pl.last_selection
    i = se.index
    rows.append(f"sel k{int(c.kind[i])} vt{c.target_speed_mps[i]:.1f} off{c.offset_m[i]:+.1f} plan v1={t.velocity[10]:.2f} v3={t.velocity[min(30,len(t.velocity)-1)]:.2f} a0={t.acceleration[0]:+.2f} maxpr={sc.terms['progress'].max():.2f} selpr={sc.terms['progress'][i]:.2f}")
    return t
pl.compute_planner_trajectory = wrap
h = simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
t0 = int(np.argmin(np.abs(s.ego.time_s)))
print(sid, s.scenario_type, "n_ego", len(h.ego.velocity), "t0", t0, "expert len", len(s.ego.velocity))
def lead(i, ex, ey, eh):
    A = s.agents; j = t0 + i
    best = None
    for n in range(A.x.shape[0]):
        if not A.valid[n, j]: continue
        dx, dy = A.x[n, j]-ex, A.y[n, j]-ey
        lon = dx*np.cos(eh)+dy*np.sin(eh); lat = -dx*np.sin(eh)+dy*np.cos(eh)
        if 0 < lon < 60 and abs(lat) < 2.0 and (best is None or lon < best[0]):
            best = (lon, float(np.hypot(A.vx[n, j], A.vy[n, j])), lat)
    return "lead none" if best is None else f"lead d={best[0]:5.1f} v={best[1]:5.2f} lat={best[2]:+.1f}"
for i in range(0, len(rows), int(sys.argv[3]) if len(sys.argv) > 3 else 3):
    e = t0 + i
    print(f"{i:3d} v={h.ego.velocity[i]:5.2f} a={h.ego.acceleration[i]:+.2f} | exp v={s.ego.velocity[e]:5.2f} a={s.ego.acceleration[e]:+.2f} | {lead(i, h.ego.x[i], h.ego.y[i], h.ego.heading[i])} exp:{lead(i, s.ego.x[e], s.ego.y[e], s.ego.heading[e])[5:]} | {rows[i]}")
