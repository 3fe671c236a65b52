"""At-fault collisions of gcpgp-opt in one scenario of synthetic-intersections (first 8 of SEED): the track, the
iteration and its pose; the selected kind, fallbacks and plan speeds. Usage: PYTHONPATH=<tree> python collision_trace.py INDEX SEED"""
import sys, os, json
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, torch; torch.set_num_threads(1)
from gcpgp_opt.scenarios.suite import load_suite
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.metrics.aggregate import score_closed_loop
idx, seed = int(sys.argv[1]), int(sys.argv[2])
over = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
s = load_suite("synthetic-intersections", 8, seed)[idx]
pl = build_planner("gcpgp-opt", **over)
reps = []
orig = pl.compute_planner_trajectory
def wrap(inp):
    t = orig(inp); r = pl.step_report()
    reps.append((int(r.get("selected.kind", -1)), ",".join(k.split(".",1)[1] for k, v in r.items() if k.startswith("fallback.") and v), round(float(t.velocity[0]),2), round(float(t.velocity[10]),2)))
    return t
pl.compute_planner_trajectory = wrap
h = simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
res = score_closed_loop(h)
print(s.scenario_id, s.scenario_type, round(100*res.score,2), {k: round(v,3) for k, v in res.metrics.items() if v < 1}, res.extras.get("min_ttc_s"))
ex = res.extras
print({k: v for k, v in ex.items() if "coll" in k.lower()})
for i in range(0, len(reps), 5): print(i, f"v={h.ego.velocity[i]:.2f}", reps[i])
import gcpgp_opt.metrics.aggregate as agg
orig_cc = agg.compute_collisions
def spy(ego, params, agents, single_lane, corners):
    c = orig_cc(ego, params, agents, single_lane, corners)
    for n in np.flatnonzero(c.at_fault):
        i = int(c.first_index[n]); dx, dy = agents.x[n, i] - ego.x[i], agents.y[n, i] - ego.y[i]
        co, si = np.cos(ego.heading[i]), np.sin(ego.heading[i])
        print(f"AT FAULT track {int(agents.track_id[n])} type {c.collision_type[n]} at iteration {i}: ahead {dx*co+dy*si:.2f} lat {-dx*si+dy*co:+.2f} rel heading {np.degrees(agents.heading[n,i]-ego.heading[i]):+.1f} v ego {ego.velocity[i]:.2f} track v {np.hypot(agents.vx[n,i], agents.vy[n,i]):.2f}")
    return c
agg.compute_collisions = spy
score_closed_loop(h)
for i in range(40, 90, 2): print(i, f"v={h.ego.velocity[i]:.2f}", reps[i])
