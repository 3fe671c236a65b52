"""Capture the hard speed-QP solves (n = 81 knots: not OPTIMAL at first try, or over 300 ADMM iterations) of
benchmarks/opt_step_timing.py, warm as in the planner, to the pickle $CAPTURE_OUT; prints the iteration percentiles
of every OPTIMAL solve. Usage: CAPTURE_OUT=F PYTHONPATH=<tree> python capture.py <opt_step_timing.py arguments>"""
import os, runpy, sys, collections, pickle, numpy as np
import solvers.piecewise_jerk as pj
CAP = []; ITS = []
orig = pj.PiecewiseJerkQP.solve
def solve(self, q, lo, hi, tolerance_scale=1.0):
    r = orig(self, q, lo, hi, tolerance_scale)
    if self.n == 81:
        ITS.append((r.iterations, r.status.name))
        if (r.status.name != "OPTIMAL" or r.iterations > 300) and tolerance_scale == 1.0:
            CAP.append(dict(n=self.n, delta=self.delta, w_x=self.w_x, w_dx=self.w_dx, w_ddx=self.w_ddx, w_dddx=self.w_dddx,
                            soft=self.soft_upper, scale=self.scale, settings=self.osqp_settings, q=q, lo=lo, hi=hi, status=r.status.name, it=r.iterations))
    return r
pj.PiecewiseJerkQP.solve = solve
sys.argv = ["opt_step_timing.py"] + sys.argv[1:]
try:
    runpy.run_path("benchmarks/opt_step_timing.py", run_name="__main__")
finally:
    pickle.dump(CAP, open(os.environ["CAPTURE_OUT"], "wb"))
    it = np.array([a for a, s in ITS if s == "OPTIMAL"])
    print("OPTIMAL n", it.size, "pcts 50/90/95/99/max", np.percentile(it, [50, 90, 95, 99]), it.max())
    print(collections.Counter(s for _, s in ITS)); print("captured", len(CAP))
