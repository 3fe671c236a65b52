"""The path curvature every metre (speed_plan._station_limits) in the first smoothing call of a dev ego, and the
centre-acceleration term d * max(omega^2 + sign(omega) alpha) that lowers a_max. Usage: kappa_probe.py ID"""
import pickle, sys
from pathlib import Path
import numpy as np, torch
from gcpgp_opt.opt import speed_plan
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate
torch.set_num_threads(1)
sc = pickle.loads(Path(f"/tmp/d13/dev/{sys.argv[1]}.bin").read_bytes())
cls = [getattr(speed_plan, n) for n in dir(speed_plan) if isinstance(getattr(speed_plan, n), type) and hasattr(getattr(speed_plan, n), "_station_limits")][0]
orig = cls._station_limits
done = [0]
def f(self, frame, path, s0, v0, s_ref, arc):
    ps, kappa, vs = orig(self, frame, path, s0, v0, s_ref, arc)
    if done[0] < 1:
        k = np.abs(kappa); j = int(np.argmax(k[:60]))
        print("kappa first 60 m (every 2 m)", np.round(kappa[:60:2], 4).tolist())
        print(f"max |kappa| in 60 m {k[j]:.4f} at {ps[j]-s0:.0f} m; ref curvature there", end=" ")
        _, _, _, kr = frame.ref.frenet_to_cartesian(ps, 0 * ps, 0 * ps, 0 * ps)
        print(np.round(kr[max(j-3,0):j+4], 4).tolist())
    done[0] += 1
    return ps, kappa, vs
cls._station_limits = f
pl = build_planner("gcpgp-opt")
orig_c = pl.compute_planner_trajectory
n = [0]
def hook(*a, **k):
    if n[0] > 0:
        raise SystemExit
    n[0] += 1
    return orig_c(*a, **k)
pl.compute_planner_trajectory = hook
try:
    simulate(sc, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
except SystemExit:
    pass
