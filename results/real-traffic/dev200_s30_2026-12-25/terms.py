"""Gates and cost terms of the best-scored candidates at chosen steps of one dev ego (NR).
Usage: PYTHONPATH=<tree> python terms.py ID STEP[,STEP...] ['{"dotted.key": v}' [TOP]]"""
import sys, pickle, os, json
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, torch; torch.set_num_threads(1)
from pathlib import Path
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
sid = sys.argv[1]; its = [int(x) for x in sys.argv[2].split(",")]; over = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
pl = build_planner("gcpgp-opt", **over)
orig = pl.compute_planner_trajectory
it = [0]
def wrap(inp):
    t = orig(inp)
    if it[0] in its:
        c, sc, se = pl.last_candidates, pl.last_scores, pl.last_selection
        order = np.argsort(-sc.score)[:int(sys.argv[4]) if len(sys.argv) > 4 else 8]
        print(f"=== it {it[0]} sel {se.index} v={inp.ego_state.velocity[0]:.2f}")
        for j in order:
            tt = " ".join(f"{k[:5]}={v[j]:.2f}" for k, v in sc.terms.items())
            gg = " ".join(f"{k[:5]}={v[j]:.1f}" for k, v in sc.gates.items() if v[j] < 1)
            print(f" {'*' if j==se.index else ' '}{j:2d} k{int(c.kind[j])} vt{c.target_speed_mps[j]:5.1f} p={c.probability[j]:.3f} v1={c.velocity[j,10]:.2f} v3={c.velocity[j,30]:.2f} prog={sc.progress_m[j]:.1f} sc={sc.score[j]:.4f} | {tt} | {gg}")
    it[0] += 1
    return t
pl.compute_planner_trajectory = wrap
h = simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
