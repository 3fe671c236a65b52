"""The three at-fault collisions of r_opt_324a38f (seed 12, reactive) with the command window on and off.
Usage: PYTHONPATH=<worktree> python r_collisions_window_check.py 9 29 37"""
import sys
import torch; torch.set_num_threads(1)
from gcpgp_opt.scenarios.suite import generate_scenario
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import simulate, SimulationMode
from gcpgp_opt.metrics.aggregate import score_closed_loop
for idx in [int(a) for a in sys.argv[1:]]:
    s = generate_scenario('synthetic-intersections', 12, idx)
    for win in (True, False):
        h = simulate(s, build_planner('gcpgp-opt', overrides={'speed_qp.command_window': win}), SimulationMode.CLOSED_LOOP_REACTIVE)
        r = score_closed_loop(h)
        print(s.scenario_id, 'window', win, round(100*r.score,1), {k: round(v,2) for k,v in r.metrics.items() if v < 1})
