"""Log-replay oracle: plans the expert's recorded future (nuPlan's ``LogFuturePlanner``).

It reads the scenario (``requires_scenario = True``), so it is a reference, not a legitimate planner. At
iteration i it returns the expert rear-axle states of time indices ``k .. k + horizon`` (k = the iteration's
index on the scenario time axis) with their recorded longitudinal velocity and acceleration. Synthetic
scenarios hold ``num_future`` = 80 expert samples (8 s) beyond the last iteration, so the whole horizon is
recorded. Recorded scenes (CommonRoad) may hold less: past the last recorded sample the plan continues the
last recorded state at constant speed and heading (zero acceleration), so the plan still spans ``horizon_s``.
"""

from __future__ import annotations

import numpy as np

from gcpgp_opt.planners.base import MIN_HORIZON_S, AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import Trajectory


class LogReplayPlanner(AbstractPlanner):
    """Replays the expert future from the log.

    Args:
        scenario: the scenario being simulated (the benchmark passes it as ``scenario=``).
        horizon_s: [s] planned horizon (>= ``MIN_HORIZON_S``; at most the scenario's future).
    """

    name = "log-replay"
    requires_scenario = True

    def __init__(self, scenario: Scenario, horizon_s: float = MIN_HORIZON_S) -> None:
        if not isinstance(scenario, Scenario):
            raise TypeError(f"LogReplayPlanner needs a Scenario, got {type(scenario).__name__}")
        steps = int(round(horizon_s / scenario.dt))
        if steps < 1:
            raise ValueError(f"horizon_s must give at least one step of {scenario.dt} s, got {horizon_s} s")
        self._scenario = scenario
        self._steps = steps

    def initialize(self, initialization: PlannerInitialization) -> None:
        """Nothing to prepare: the future is read from the scenario."""

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        sc = self._scenario
        if not 0 <= current_input.iteration < sc.num_iterations:
            raise ValueError(f"iteration {current_input.iteration} outside the scenario (0..{sc.num_iterations - 1})")
        k = sc.index_of_iteration(current_input.iteration)
        ego = sc.ego
        end = min(k + self._steps + 1, len(ego))
        sl = slice(k, end)
        t = np.asarray(ego.time_s[sl] - ego.time_s[k], np.float64)
        x, y, h = ego.x[sl].copy(), ego.y[sl].copy(), ego.heading[sl].copy()
        v, a = ego.velocity[sl].copy(), ego.acceleration[sl].copy()
        missing = k + self._steps + 1 - end
        if missing > 0:  # recorded future ends early: constant speed and heading beyond the log
            dt_ext = sc.dt * np.arange(1, missing + 1)
            speed = max(float(v[-1]), 0.0)
            t = np.concatenate([t, t[-1] + dt_ext])
            x = np.concatenate([x, x[-1] + speed * dt_ext * np.cos(h[-1])])
            y = np.concatenate([y, y[-1] + speed * dt_ext * np.sin(h[-1])])
            h = np.concatenate([h, np.full(missing, h[-1])])
            v = np.concatenate([v, np.full(missing, speed)])
            a = np.concatenate([a, np.zeros(missing)])
        return Trajectory(time_s=t, x=x, y=y, heading=h, velocity=v, acceleration=a)


__all__ = ["LogReplayPlanner"]
