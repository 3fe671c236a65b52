"""Which track breaks the TTC bound in a closed-loop run: for every track, the metric's TTC with that track alone;
printed for the tracks under 0.95 s with their pose relative to the ego's rear axle at the first and last such
iteration. Usage: PYTHONPATH=<tree> python ttc_culprit.py '{"dotted.key": value}' ID (reads /tmp/d13/dev/ID.bin)"""
import dataclasses, json, pickle, sys
from pathlib import Path
import numpy as np, torch
import gcpgp_opt.metrics.aggregate as agg
import gcpgp_opt.metrics.ttc as ttcmod
from gcpgp_opt.metrics.aggregate import score_closed_loop
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate

torch.set_num_threads(1)
over, sid = json.loads(sys.argv[1]), sys.argv[2]
sc = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
hist = simulate(sc, build_planner("gcpgp-opt", **over), SimulationMode.CLOSED_LOOP_NONREACTIVE)
res = score_closed_loop(hist)
print(sid, round(100 * res.score, 2), "min TTC", res.extras.get("min_ttc_s"))
orig = ttcmod.compute_ttc


def one_track(coll, n):
    keep = dict(first_index=coll.first_index[n : n + 1], collision_type=coll.collision_type[n : n + 1],
                at_fault=coll.at_fault[n : n + 1], energy=coll.energy[n : n + 1], collided=coll.collided[:, n : n + 1])
    return dataclasses.replace(coll, **keep, at_fault_frame=np.zeros_like(coll.at_fault_frame))


def spy(ego, params, agents, single_lane, in_inter, coll):
    out = orig(ego, params, agents, single_lane, in_inter, coll)
    for n in range(agents.num_agents):
        sub = type(agents)(**{f.name: getattr(agents, f.name)[n : n + 1] for f in dataclasses.fields(agents)})
        bad = np.flatnonzero(orig(ego, params, sub, single_lane, in_inter, one_track(coll, n)).ttc_s < 0.95)
        for i in sorted({int(bad[0]), int(bad[-1])}) if bad.size else ():
            dx, dy = sub.x[0, i] - ego.x[i], sub.y[0, i] - ego.y[i]
            c, s = np.cos(ego.heading[i]), np.sin(ego.heading[i])
            print(f"  track {int(sub.track_id[0])} iterations {bad[0]}..{bad[-1]} at {i}: ahead {dx * c + dy * s:.1f} m "
                  f"lateral {-dx * s + dy * c:+.2f} m, heading {np.degrees(sub.heading[0, i] - ego.heading[i]):+.1f} deg, "
                  f"v ego {ego.velocity[i]:.2f} / track {np.hypot(sub.vx[0, i], sub.vy[0, i]):.2f} m/s, length {sub.length[0, i]:.1f} m")
    return out


agg.compute_ttc = spy
score_closed_loop(hist)
