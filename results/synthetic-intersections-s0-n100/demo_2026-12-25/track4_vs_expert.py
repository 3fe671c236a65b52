"""Track 4 of si-s0-00001 (the car gcpgp-opt grazes) against the recorded ego: its speed and pose relative to the\nexpert every 4 iterations. Usage: PYTHONPATH=<tree> python track4_vs_expert.py"""
import numpy as np
from gcpgp_opt.scenarios.suite import load_suite
s = load_suite("synthetic-intersections", 8, 0)[1]
a = s.agents
n = int(np.flatnonzero(a.track_id == 4)[0])
h = s.num_history
for i in range(30, 90, 4):
    k = h + i
    ex, ey, eh = s.ego.x[k], s.ego.y[k], s.ego.heading[k]
    dx, dy = a.x[n, k] - ex, a.y[n, k] - ey
    c, si = np.cos(eh), np.sin(eh)
    print(i, f"track4 valid {a.valid[n,k]} v {np.hypot(a.vx[n,k], a.vy[n,k]):.2f} rel-to-expert ahead {dx*c+dy*si:.1f} lat {-dx*si+dy*c:+.1f} | expert v {s.ego.velocity[k]:.2f}")
