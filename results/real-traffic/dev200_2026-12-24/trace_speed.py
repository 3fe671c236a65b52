import sys, json, pickle, os
from pathlib import Path
import numpy as np
import torch; torch.set_num_threads(1)
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import simulate, SimulationMode
import gcpgp_opt.opt.planner as P
sid = sys.argv[1]; over = json.loads(sys.argv[2]) if len(sys.argv)>2 else {}
s = pickle.loads(Path(f"/tmp/d13/{os.environ.get('SPLIT','dev')}/{sid}.bin").read_bytes())
p = build_planner(os.environ.get("PL","gcpgp-opt"), **over)
h = simulate(s, p, SimulationMode.CLOSED_LOOP_NONREACTIVE)
e=h.ego
for i,tr in enumerate(h.trajectories[:int(os.environ.get("N","20"))]):
    print(i, "ego v %.2f a %.2f"%(e.speed[i], e.acceleration[i]), "plan v", np.round(tr.velocity[[0,1,2,5,10,20,30]],2).tolist(), "a", np.round(tr.acceleration[[0,1,2,5,10]],2).tolist())
