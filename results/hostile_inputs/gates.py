"""The planner safety gates of issue #18 case 6 on the tests' toy road (two lanes along +x, 11 / 15 m/s)."""
import dataclasses, sys
import numpy as np
sys.path.insert(0, "tests")
from handbuilt import toy_scenario
from tests.test_opt_planner import NO_PRED, _input, _planner

keys = ("fallback.safety_heading", "fallback.safety_limits", "fallback.emergency_stop")
for speed in (30.0, 100.0):
    sc = toy_scenario(lead_gap_m=None, ego_speed=speed, speed_limit=11.0)
    p = _planner(sc, **NO_PRED)
    traj = p.compute_planner_trajectory(_input(sc))
    rep = p.step_report()
    print(f"ego {speed:g} m/s on an 11 m/s road:", {k: rep.get(k, 0.0) for k in keys},
          f"plan speed {traj.velocity[0]:.1f} -> {traj.velocity[-1]:.1f} m/s, monotone braking: {bool(np.all(np.diff(traj.velocity) <= 1e-9))}")
sc = toy_scenario(lead_gap_m=None, ego_speed=8.0)
q = _planner(sc, **NO_PRED)
q.compute_planner_trajectory(_input(sc, 0))
inp = _input(sc, 1)
rev = dataclasses.replace(inp.ego_history, heading=inp.ego_history.heading + np.pi)
traj = q.compute_planner_trajectory(dataclasses.replace(inp, ego_history=rev))
rep = q.step_report()
d = float(np.hypot(traj.x[-1] - traj.x[0], traj.y[-1] - traj.y[0]))
print("reversed-heading ego at 8 m/s:", {k: rep.get(k, 0.0) for k in keys}, f"plan length {d:.1f} m (was 40 m the wrong way)")
