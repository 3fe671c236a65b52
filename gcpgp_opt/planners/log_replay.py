"""Log-replay oracle: plans the expert's recorded future (nuPlan's ``LogFuturePlanner``).

It reads the scenario (``requires_scenario = True``), so it is a reference, not a legitimate planner. At
iteration i it returns the expert rear-axle states of time indices ``k .. k + horizon`` (k = the iteration's
index on the scenario time axis) with their recorded longitudinal velocity and acceleration; the scenario
holds ``num_future`` (8 s) expert samples beyond the last iteration, so the full horizon always exists.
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
        if steps < 1 or steps > scenario.num_future:
            raise ValueError(
                f"horizon_s must give 1..{scenario.num_future} steps of {scenario.dt} s, got {horizon_s} s"
            )
        self._scenario = scenario
        self._steps = steps

    def initialize(self, initialization: PlannerInitialization) -> None:
        """Nothing to prepare: the future is read from the scenario."""

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        sc = self._scenario
        if not 0 <= current_input.iteration < sc.num_iterations:
            raise ValueError(f"iteration {current_input.iteration} outside the scenario (0..{sc.num_iterations - 1})")
        k = sc.index_of_iteration(current_input.iteration)
        sl = slice(k, k + self._steps + 1)
        ego = sc.ego
        t = ego.time_s[sl]
        return Trajectory(
            time_s=np.asarray(t - t[0], np.float64),
            x=ego.x[sl].copy(),
            y=ego.y[sl].copy(),
            heading=ego.heading[sl].copy(),
            velocity=ego.velocity[sl].copy(),
            acceleration=ego.acceleration[sl].copy(),
        )


__all__ = ["LogReplayPlanner"]
