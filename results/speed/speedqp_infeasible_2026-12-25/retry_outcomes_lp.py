"""The same with the LP check (from 2026-12-25): solves by tolerance scale and status, LP answers, and times.
Usage: PYTHONPATH=<tree> python retry_outcomes_lp.py <opt_step_timing.py arguments>"""
import runpy, sys, collections, time
import gcpgp_opt.opt.speed_plan as spm
from solvers.speed_qp import SpeedQP
C = collections.Counter(); T = collections.defaultdict(float)
of = SpeedQP.is_feasible
def isf(self, prob):
    t0 = time.perf_counter(); r = of(self, prob); T["lp"] += 1e3*(time.perf_counter()-t0); C[("lp", r)] += 1; return r
SpeedQP.is_feasible = isf
osol = SpeedQP.solve
def sol(self, prob, tolerance_scale=1.0):
    r = osol(self, prob, tolerance_scale); T["qp"] += r.solve_time_ms; C[(tolerance_scale, r.status.name)] += 1; return r
SpeedQP.solve = sol
sys.argv = ["opt_step_timing.py"] + sys.argv[1:]
try:
    runpy.run_path("benchmarks/opt_step_timing.py", run_name="__main__")
finally:
    print(C); print({k: round(v) for k, v in T.items()})
