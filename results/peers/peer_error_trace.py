"""cr-reactive closed loop NR on dev egos, printing the first traceback of each exception kind the peer raised
and each ego's fallback counts. Usage (peers venv): peer_error_trace.py ID [ID ...]."""
import os, sys, pickle, traceback, collections
for v in ("OMP_NUM_THREADS","OPENBLAS_NUM_THREADS","MKL_NUM_THREADS"): os.environ[v]="1"
import warnings; warnings.simplefilter("ignore")
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
import gcpgp_opt.planners.cr_reactive as CR
from commonroad_rp.reactive_planner import ReactivePlanner
seen = set()
def wrap(f, name):
    def g(*a, **k):
        try:
            return f(*a, **k)
        except Exception as e:
            key = name + type(e).__name__
            if key not in seen:
                seen.add(key); print("EXC in", name); traceback.print_exc(limit=-6)
            raise
    return g
ReactivePlanner.plan = wrap(ReactivePlanner.plan, "plan")
CR.CRReactivePlanner._peer = wrap(CR.CRReactivePlanner._peer, "_peer")
for sid in sys.argv[1:]:
    sc = pickle.load(open(f"/tmp/d13/dev/{sid}.bin", "rb"))
    h = simulate(sc, CR.CRReactivePlanner(), SimulationMode.CLOSED_LOOP_NONREACTIVE)
    c = collections.Counter()
    for r in h.step_reports:
        for k, v in r.items():
            if k.startswith("fallback") and v: c[k] += v
    print(sid, len(h.step_reports), dict(c), flush=True)
