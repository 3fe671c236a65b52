"""Every N steps: selection, top candidates and the returned plan's speeds. Usage: cand.py '{over}' N ID"""
import json, pickle, sys
from pathlib import Path
import numpy as np, torch
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate
torch.set_num_threads(1)
over, every, sid = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
sc = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
pl = build_planner("gcpgp-opt", **over)
orig = pl.compute_planner_trajectory
step = [0]
def hook(*a, **k):
    out = orig(*a, **k)
    if step[0] % every == 0:
        sel, s, c = pl.last_selection, pl.last_scores, pl.last_candidates
        print(f"step {step[0]} sel={sel.index} kept={sel.kept_previous} {sel.reason[:90]}")
        for j in np.argsort(-s.score)[:6]:
            g = {n: float(v[j]) for n, v in s.gates.items() if v[j] < 1}
            t = {n: round(float(v[j]), 3) for n, v in s.terms.items() if v[j] > 1e-3}
            ti = lambda ts: int(np.searchsorted(c.time_s, ts))
            print(f"  #{j} k{c.kind[j]} sc={s.score[j]:.3f} off={c.offset_m[j]:.1f} vt={c.target_speed_mps[j]:.1f} prog={s.progress_m[j]:.1f} v1/2/4/8={[round(float(c.velocity[j, min(ti(x), c.velocity.shape[1]-1)]), 2) for x in (1, 2, 4, 8)]} g={g} t={t}")
        v = getattr(out, "velocity", None)
        if v is not None:
            print("  plan v[0:30:5]", np.round(np.asarray(v)[0:30:5], 2).tolist())
    step[0] += 1
    return out
pl.compute_planner_trajectory = hook
simulate(sc, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
