import sys, json, pickle, os
from pathlib import Path
import numpy as np
import torch; torch.set_num_threads(1)
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import simulate, SimulationMode
import gcpgp_opt.opt.path_plan as PP
sid=sys.argv[1]; N=int(sys.argv[2]); over=json.loads(sys.argv[3]) if len(sys.argv)>3 else {}
o=PP.PathPlanner.plan_path if hasattr(PP,'PathPlanner') else None
cls=[c for c in vars(PP).values() if isinstance(c,type) and hasattr(c,'plan_path')][0]
o=cls.plan_path; o_q=cls._path_qp; step=[0]
def pq(self, ds):
    q=o_q(self, ds)
    class W:
        def __init__(s,q): s.q=q; s.n=0
        def solve(s,prob):
            s.n+=1; r=s.q.solve(prob); REC.append((s.n, r.status.has_solution and r.max_violation<=0.01, float(np.max(prob.kappa_max)) if np.ndim(prob.kappa_max) else prob.kappa_max, ds)); return r
    return W(q)
REC=[]
def pp(self,*a,**k):
    REC.clear(); out=o(self,*a,**k)
    ok=[r for r in REC if r[1]]
    print("step",step[0],"attempt",ok[0][0] if ok else None,"of",len(REC),"ds",REC[0][3],"l0 %.2f dl0 %.3f speed %.1f"%(a[2][0],a[2][1],a[6]))
    step[0]+=1; return out
cls.plan_path=pp; cls._path_qp=pq
s = pickle.loads(Path(f"/tmp/d13/{os.environ.get('SPLIT','dev')}/{sid}.bin").read_bytes())
p=build_planner("gcpgp-opt", **over)
import gcpgp_opt.sim.simulator as SS
h = simulate(s, p, SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=N)
