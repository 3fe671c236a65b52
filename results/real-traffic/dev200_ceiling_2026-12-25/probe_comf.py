"""The six comfort signals of one dev ego's closed-loop run: which bound fails, each signal's largest |value| and
its first 8 samples, and the driven acceleration / speed. Usage: PYTHONPATH=<tree> python probe_comf.py ID [PLANNER]"""
import sys, pickle, os, json
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, torch; torch.set_num_threads(1)
from pathlib import Path
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.metrics.comfort import comfort_signals, comfort_within_bounds, COMFORT_BOUNDS
sid = sys.argv[1]; name = sys.argv[2] if len(sys.argv) > 2 else "gcpgp-opt"
over = {} if len(sys.argv) < 4 else json.loads(sys.argv[3])
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
kw = dict(over); 
if name == "log-replay": kw["scenario"] = s
pl = build_planner(name, **kw)
h = simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
sig = comfort_signals(h.ego, s.ego_params)
ok = comfort_within_bounds(sig)
print(name, sid, {k: bool(v) for k, v in ok.items() if not v})
for k in COMFORT_BOUNDS:
    v = sig[k]; i = int(np.argmax(np.abs(v)))
    print(f"  {k:22s} bounds {COMFORT_BOUNDS[k]} max|.|={abs(v[i]):.2f} at {i}; first 8: {np.round(v[:8],2)}")
print("  ego a:", np.round(h.ego.acceleration[:12], 2))
print("  ego v:", np.round(h.ego.velocity[:12], 2))
