"""One dev ego, closed loop non-reactive: score, progress ratio, comfort, fallback and violation counters. Usage
(dev cache of ../dev60_2026-12-23/cache_split.py): PYTHONPATH=<tree> python probe_one.py ID ['{"dotted.key": v}' [PLANNER]]"""
import sys, json, pickle, os
os.environ.setdefault("OMP_NUM_THREADS", "1")
import torch; torch.set_num_threads(1)
from pathlib import Path
from gcpgp_opt.benchmark.runner import run_planner_on_scenario
from gcpgp_opt.sim.simulator import SimulationMode
sid = sys.argv[1]; over = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
name = sys.argv[3] if len(sys.argv) > 3 else "gcpgp-opt"
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
r = run_planner_on_scenario(s, name, SimulationMode("closed-loop-nonreactive"), planner_options=over)
print(sid, sys.argv[2] if len(sys.argv) > 2 else "{}", f"score={100*r.score:.2f} prog={r.metrics['ego_progress_along_expert_route']:.3f} comf={r.metrics['ego_is_comfortable']}", {k: v for k, v in r.fallbacks.items() if v}, {k: v for k, v in r.violations.items() if v})
