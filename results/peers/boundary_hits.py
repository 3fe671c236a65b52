import os, sys, pickle, collections
os.environ["OMP_NUM_THREADS"] = "1"
import numpy as np
from pathlib import Path
import commonroad_dc.pycrcc as pycrcc
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.planners.registry import build_planner
import gcpgp_opt.planners.cr_reactive as CR
from commonroad_rp.reactive_planner import ReactivePlanner
sid = sys.argv[1]
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes()).with_iterations(2)
st = collections.Counter(); where = collections.Counter()
bnd_holder = {}
def chk(self, tr):
    hl, hw = 0.5 * self.vehicle_params.length, 0.5 * self.vehicle_params.width
    th = tr.cartesian.theta
    p1 = tr.cartesian.x + self.vehicle_params.wb_rear_axle * np.cos(th); p2 = tr.cartesian.y + self.vehicle_params.wb_rear_axle * np.sin(th)
    bnd = bnd_holder["b"]
    for i in range(len(p1)):
        r = pycrcc.RectOBB(hl, hw, th[i], p1[i], p2[i])
        if self._cc.time_slice(i).collide(r):
            b = bnd.collide(r)
            st["bnd" if b else "obs"] += 1
            if b:
                for sh in bnd.unpack():
                    if sh.collide(r):
                        where[(round(sh.center()[0], 1), round(sh.center()[1], 1), round(sh.r_x(), 2), round(sh.r_y(), 6), tuple(np.round(sh.local_x_axis(), 3)), "ego", round(p1[i], 2), round(p2[i], 2), round(th[i], 3))] += 1; break
            st[f"pose{min(i, 10)}"] += 1
            return True
    st["free"] += 1
    return False
ReactivePlanner._check_collision_traj_sample = chk
op = CR.CRReactivePlanner._peer
def peer(self, *a):
    p = op(self, *a); bnd_holder["b"] = self._scene["boundary"]; return p
CR.CRReactivePlanner._peer = peer
h = simulate(s, build_planner("cr-reactive"), SimulationMode.CLOSED_LOOP_NONREACTIVE)
e = s.ego
print("ego", float(e.x[0]), float(e.y[0]), float(e.heading[0]))
print(dict(st)); print(where.most_common(8))
