"""Per step of one dev ego: where the executed plan breaks the lateral-acceleration / curvature limit."""
import os, sys, pickle
os.environ.setdefault("OMP_NUM_THREADS", "1")
from pathlib import Path
import numpy as np
import torch; torch.set_num_threads(1)
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from gcpgp_opt.opt.planner import executed_violations
sid = sys.argv[1]
s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
pl = build_planner("gcpgp-opt"); PL=[pl]
orig = pl._plan
def plan(ci):
    traj = orig(ci)
    rep = pl._report
    if rep.violations and any(rep.violations.values()):
        ex = pl._last_exec if hasattr(pl, "_last_exec") else None
        print("iter", ci.iteration, "viol", {k: v for k, v in rep.violations.items() if v}, "origin", rep.origin,
              "fb", {k: v for k, v in rep.fallbacks.items() if v}, "kind", rep.selected.kind, "tail", rep.selected.tail_used, "v", round(float(ci.ego_state.velocity[0]) if hasattr(ci.ego_state,"velocity") else -1,2))
    return traj
pl._plan = plan
# capture returned plans
import gcpgp_opt.opt.planner as P
ev = P.executed_violations
def ev2(plan, cfg, emergency=False):
    r = ev(plan, cfg, emergency)
    if r["lat_accel"] or r["curvature"]:
        lat = plan.velocity**2*np.abs(plan.curvature)
        i = int(np.argmax(lat))
        print(f"   lat max {lat[i]:.2f} at t={plan.t[i]:.1f} v={plan.velocity[i]:.2f} k={plan.curvature[i]:.4f}; max|k| {np.abs(plan.curvature).max():.4f}; v0 {plan.velocity[0]:.2f}")
        print("   lat[:: 5]", np.round(lat[::5], 2))
        print("   k[::5]", np.round(plan.curvature[::5], 4))
        fr = PL[0]._frame
        kr = fr.ref.interpolate(plan.s)[3]
        print("   kref[::5]", np.round(kr[::5], 4))
        print("   s[::5]", np.round(plan.s[::5], 1))
    return r
P.executed_violations = ev2
import gcpgp_opt.opt.path_plan as PP
from solvers.path_qp import PathQP
CALLS=[]
_solve = PathQP.solve
def solve(self, prob):
    r = _solve(self, prob); CALLS[-1].append((r.status.has_solution, float(np.max(np.abs(r.ddl + prob.kappa_ref) - prob.kappa_max)) if r.status.has_solution else -1, float(prob.kappa_max[0]), float(prob.kappa_max[3]), prob.init)); return r
PathQP.solve = solve
_pp = PP.PathPlanner.plan_path
def pp(self, *a, **k):
    CALLS.append([]); r = _pp(self, *a, **k); return r
PP.PathPlanner.plan_path = pp
_ev2 = ev2
def ev3(plan, cfg, emergency=False):
    r = _ev2(plan, cfg, emergency)
    if r["lat_accel"] or r["curvature"]:
        for c in CALLS[-3:]: print("   path attempts", [(ok, round(v,4), round(k0,4), round(k3,4), tuple(round(x,4) for x in ini)) for ok, v, k0, k3, ini in c])
    return r
P.executed_violations = ev3
import gcpgp_opt.opt.stages as ST
_compose = ST.compose
LAST=[]
def compose2(frame, path, s0, prof, arc):
    r = _compose(frame, path, s0, prof, arc); LAST.append((frame, path, r)); del LAST[:-3]; return r
ST.compose = compose2
_ev3 = P.executed_violations
def ev4(plan, cfg, emergency=False):
    r = _ev3(plan, cfg, emergency)
    if r["lat_accel"]:
        for fr, path, c in LAST:
            if c is plan or np.array_equal(c.x, plan.x):
                l, dl, ddl = path.sample(plan.s[:10])
                print("    FOUND s", np.round(plan.s[:10],2)); print("    l", np.round(l,3)); print("    dl", np.round(dl,4)); print("    ddl", np.round(ddl,4))
                print("    kr", np.round(fr.ref.interpolate(plan.s[:10])[3],4)); print("    k", np.round(plan.curvature[:10],4))
                print("    knots", np.round(path.s[:6],2), "qp", path.qp is not None)
                break
        else: print("    returned plan not among the last composed")
    return r
P.executed_violations = ev4
h = simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
