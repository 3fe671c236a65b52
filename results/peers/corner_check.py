"""Curvature of an ego's route centreline and which (s, d) samples its extended reference's curvilinear frame
rejects. Usage (peers venv): corner_check.py ID (a dev ego in /tmp/d13/dev/ID.bin)."""
import os, sys, pickle
import numpy as np, warnings; warnings.simplefilter("ignore")
from gcpgp_opt.planners.cr_reactive import CRReactivePlanner
from gcpgp_opt.planners.base import PlannerInitialization
sid = sys.argv[1]
sc = pickle.load(open(f"/tmp/d13/dev/{sid}.bin", "rb"))
from gcpgp_opt.planners.centerline import route_centerline
k = sc.num_history
e = sc.ego
x, y, h = float(e.x[k]), float(e.y[k]), float(e.heading[k])
ref = route_centerline(sc.map, sc.route, (x, y), h, window_roadblocks=30, step=0.5)
p = ref.points
d = np.diff(p, axis=0); hd = np.unwrap(np.arctan2(d[:,1], d[:,0])); ds = np.hypot(*d.T)
kap = np.diff(hd) / ds[1:]
i = np.argsort(-np.abs(kap))[:5]
s = np.concatenate([[0], np.cumsum(ds)])
se = s[np.argmin(np.hypot(p[:,0]-x, p[:,1]-y))]
print("len", round(s[-1],1), "ego s", round(se,1), "max |kappa|", np.round(np.abs(kap[i]),3), "at s", np.round(s[i+1],1))
print("lanes", ref.lane_ids if hasattr(ref,'lane_ids') else [a for a in dir(ref) if not a.startswith('_')])
from commonroad_rp.utility.utils_coordinate_system import create_coordinate_system
from gcpgp_opt.planners.cr_peer import extended_path
with np.errstate(all="ignore"):
    co = create_coordinate_system(extended_path(p, 250, 25, 0.5))
ref2 = np.asarray(co.ccosys.reference_path()) if hasattr(co,'ccosys') else None
print(type(co), [a for a in dir(co) if not a.startswith('_')][:30])
kap2 = np.asarray(co.ref_curv)
rp = np.asarray(co.ref_path) if hasattr(co, 'ref_path') else None
print("smoothed max |kappa|", np.round(np.sort(np.abs(kap2))[-5:], 3))
s0, d0 = co.convert_to_curvilinear_coords(x + 1.4*np.cos(h), y + 1.4*np.sin(h))
print("ego curvilinear", s0, d0)
bad = []
for ds_ in np.arange(-5, 120, 2.5):
    for dd in (-3, -1.5, 0, 1.5, 3):
        try: co.convert_to_cartesian_coords(s0 + ds_, dd)
        except Exception as ex: bad.append((round(float(ds_),1), dd))
print("bad (ds, d)", bad[:40])
