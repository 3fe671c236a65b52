"""Replay the hard speed-QP problems captured by capture.py (cold start, fresh OSQP object each) under OSQP setting
variants: statuses against an exact LP feasibility check (HiGHS), total ADMM iterations, and how far each variant's
solution of a feasible problem moves from the shipped settings' one (max |delta z|).
Usage: PYTHONPATH=<tree> python replay.py CAPTURE.pkl"""

import collections
import pickle
import sys
import time
import warnings

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

import solvers.piecewise_jerk as pj

warnings.simplefilter("ignore")
CAP = pickle.load(open(sys.argv[1], "rb"))


def build(c, scale=None, **ov):
    s = dict(c["settings"])
    s.update(ov)
    return pj.PiecewiseJerkQP(n=c["n"], delta=c["delta"], w_x=c["w_x"], w_dx=c["w_dx"], w_ddx=c["w_ddx"],
                              w_dddx=c["w_dddx"], soft_upper=c["soft"], scale=scale or c["scale"], osqp_settings=s)


def lp_feasible(qp, lo, hi):
    a = qp._A.tocsr()
    eq = np.isclose(lo, hi)
    up, dn = np.isfinite(hi) & ~eq, np.isfinite(lo) & ~eq
    r = linprog(np.zeros(a.shape[1]), A_ub=sp.vstack([a[up], -a[dn]]), b_ub=np.concatenate([hi[up], -lo[dn]]),
                A_eq=a[eq], b_eq=lo[eq], bounds=(None, None), method="highs")
    return r.status == 0


feas = [lp_feasible(build(c), c["lo"], c["hi"]) for c in CAP]
print(len(CAP), "captured;", "as captured (warm):", collections.Counter((c["status"], f) for c, f in zip(CAP, feas)))
ref = [build(c).solve(c["q"], c["lo"], c["hi"]) for c in CAP]
for scale, ov in [(None, {}), ((1, 1, 1), {}), ((1, 3, 10), {}), (None, dict(rho=1.0)), (None, dict(rho=0.01)),
                  (None, dict(scaling=25)), (None, dict(alpha=1.8)), (None, dict(sigma=1e-4)),
                  (None, dict(eps_prim_inf=1e-4)), (None, dict(eps_prim_inf=1e-3)), (None, dict(eps_prim_inf=1e-2))]:
    cnt, its, dx, t0 = collections.Counter(), 0, [], time.perf_counter()
    for c, r0, f in zip(CAP, ref, feas):
        qo, qn = build(c), build(c, scale, **ov)
        r = qn.solve(c["q"] * qo._z_scale / qn._z_scale, c["lo"], c["hi"])
        cnt[("feasible" if f else "infeasible", r.status.name)] += 1
        its += r.iterations
        if f and r.status.has_solution and r0.status.has_solution:
            dx.append(np.max(np.abs(r.x - r0.x)))
    print(scale, ov, dict(cnt), "iterations", its, f"max|ds| median {np.median(dx):.4f} max {np.max(dx):.3f}",
          f"{time.perf_counter() - t0:.1f} s")
