import os, sys, pickle, collections
os.environ["OMP_NUM_THREADS"] = "1"
from pathlib import Path
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.planners.registry import build_planner
import gcpgp_opt.planners.cr_reactive as CR
sid, n = sys.argv[1], int(sys.argv[2])
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
s = s.with_iterations(min(n, s.num_iterations))
real = CR.starts_in_collision
c = collections.Counter()
def check(planner):
    pre = real(planner)
    res = planner.plan()
    c[(pre, res is None)] += 1
    return False  # let _plan call plan() itself as before
CR.starts_in_collision = check
simulate(s, build_planner("cr-reactive"), SimulationMode.CLOSED_LOOP_NONREACTIVE)
print(sid, "(precheck, plan None) counts:", dict(c), flush=True)
