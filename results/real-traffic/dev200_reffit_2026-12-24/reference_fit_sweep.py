"""Reference fits of one dev ego's route centreline under several curvature-rate bounds and deviation caps."""
import sys, pickle, numpy as np
from pathlib import Path
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from solvers.reference_path import ReferencePath
sid = sys.argv[1]
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes()).with_iterations(3)
pl = build_planner("gcpgp-opt")
simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
fr = pl._frame
r = fr.ref
print("smoothing", r.smoothing, "dev", r.fit_deviation_m, "max|k|", np.abs(r.curvature).max(), "max|dk|", np.abs(r.dcurvature).max(), "len", r.length)
pts = fr.centerline.points
seg = np.hypot(*np.diff(pts, axis=0).T)
print("vertices", len(pts), "seg min/med/max", seg.min().round(3), np.median(seg).round(3), seg.max().round(3))
for rate in [0.01, 0.003, 0.001, 0.0003]:
    for cap in [0.05, 0.1]:
        q = ReferencePath.from_polyline(pts, 0.5, 0.9*np.tan(0.5)/2.8, 0.5, rate, cap)
        # lateral-accel proxy at 18 m/s over 5 m windows
        print(f"rate {rate} cap {cap}: lam {q.smoothing:.3g} dev {q.fit_deviation_m:.3f} max|k| {np.abs(q.curvature).max():.4f} max|dk| {np.abs(q.dcurvature).max():.5f} k_std {q.curvature.std():.5f}")
