import os, sys, time, collections
for v in ("OMP_NUM_THREADS","OPENBLAS_NUM_THREADS","MKL_NUM_THREADS"): os.environ[v]="1"
from gcpgp_opt.scenarios.suite import load_suite
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
import gcpgp_opt.planners.cr_reactive as CR
from commonroad_rp.reactive_planner import ReactivePlanner
n_iter = int(sys.argv[1]) if len(sys.argv) > 1 else 3
idx = int(sys.argv[2]) if len(sys.argv) > 2 else 0
sc = list(load_suite("synthetic-intersections", idx + 1, 12))[idx].with_iterations(n_iter)
stats = collections.Counter()
orig_chk = ReactivePlanner._check_collision_traj_sample
def chk(self, traj):
    stats["samples"] += 1
    t = time.perf_counter(); r = orig_chk(self, traj); stats["t"] += time.perf_counter() - t
    stats["coll"] += int(r)
    return r
ReactivePlanner._check_collision_traj_sample = chk
orig = CR.CRReactivePlanner._plan
def plan(self, scenario, ego, desired):
    stats.clear()
    t = time.perf_counter(); r = orig(self, scenario, ego, desired)
    b = self._scene.get("boundary")
    print("step", round(time.perf_counter()-t, 2), "s", r[1], "obs", len(scenario.obstacles), dict(stats), "bnd", b.size() if hasattr(b, "size") else "?", flush=True)
    return r
CR.CRReactivePlanner._plan = plan
t = time.perf_counter()
simulate(sc, build_planner("cr-reactive"), SimulationMode.CLOSED_LOOP_NONREACTIVE)
print("total", round(time.perf_counter() - t, 1))
