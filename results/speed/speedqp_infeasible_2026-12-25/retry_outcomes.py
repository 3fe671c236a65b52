"""Outcomes of the speed QP's first solves and iteration-cap retries (before the LP check): counts by status and
whether a retry was accepted (a solution within 1e-2), and the solve time of each.
Usage: PYTHONPATH=<tree> python retry_outcomes.py <opt_step_timing.py arguments>"""
import runpy, sys, collections, numpy as np
import gcpgp_opt.opt.speed_plan as spm
C = collections.Counter(); T = collections.defaultdict(float)
def sr(qp, prob):
    r1 = qp.solve(prob); T["first"] += r1.solve_time_ms
    if r1.status.name == "MAX_ITER":
        r2 = qp.solve(prob, tolerance_scale=spm._RETRY_TOLERANCE_SCALE); T["retry"] += r2.solve_time_ms
        C[("retry", r2.status.name, bool(r2.status.has_solution and r2.max_violation <= 1e-2))] += 1
        return r2
    C[("first", r1.status.name)] += 1
    return r1
spm._solve_retry = sr
sys.argv = ["opt_step_timing.py"] + sys.argv[1:]
try:
    runpy.run_path("benchmarks/opt_step_timing.py", run_name="__main__")
finally:
    print(C); print({k: round(v) for k, v in T.items()})
