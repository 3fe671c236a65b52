"""Planner API, shaped like nuPlan's ``AbstractPlanner``.

A planner is built once per scenario, gets :meth:`AbstractPlanner.initialize` with the map, route and mission
goal, and is then called every 0.1 s with a :class:`PlannerInput` (iteration, the last 2 s of ego and agent
states, current traffic lights). It returns a :class:`~gcpgp_opt.types.Trajectory` of at least 8 s at 0.1 s
whose first sample is the current time (rear axle, map frame).

The simulator calls :meth:`AbstractPlanner.compute_trajectory`, which times the call and returns the
runtime beside the trajectory. Planners may report per-stage timings and fallback counters through
:meth:`AbstractPlanner.step_report` (returned values, never shared mutable state).
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass, field

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.maps.route import Route
from gcpgp_opt.types import (
    AgentTracks,
    EgoStates,
    MissionGoal,
    TrafficLightStatus,
    Trajectory,
    VehicleParameters,
)

MIN_HORIZON_S = 8.0
"""[s] minimum planned horizon (nuPlan competition rule)."""


@dataclass(frozen=True)
class PlannerInitialization:
    """What a planner gets once per scenario.

    Attributes:
        map: lane graph.
        route: mission route (roadblocks, lane path, on-route lane set).
        mission_goal: goal pose.
        ego_params: ego geometry.
        dt: [s] simulation step.
    """

    map: LaneGraph
    route: Route
    mission_goal: MissionGoal
    ego_params: VehicleParameters = field(default_factory=VehicleParameters)
    dt: float = 0.1


@dataclass(frozen=True)
class PlannerInput:
    """What a planner gets every step.

    Attributes:
        iteration: scenario iteration index (0-based).
        time_s: [s] time of the current iteration (iteration * dt).
        ego_history: (H+1,) ego states, oldest first, the **last is the current state**; ``time_s`` absolute.
        agent_history: (N, H+1) observed objects over the same samples (``valid`` marks presence).
        traffic_lights: connector id -> status at the current iteration.
    """

    iteration: int
    time_s: float
    ego_history: EgoStates
    agent_history: AgentTracks
    traffic_lights: dict[str, TrafficLightStatus]

    def __post_init__(self) -> None:
        if self.agent_history.num_steps != len(self.ego_history):
            raise ValueError("agent and ego histories must have the same number of samples")

    @property
    def ego_state(self) -> EgoStates:
        """(1,) the current ego state."""
        return self.ego_history.index(-1)

    @property
    def red_lights(self) -> frozenset[str]:
        return frozenset(k for k, v in self.traffic_lights.items() if v == TrafficLightStatus.RED)


class AbstractPlanner(abc.ABC):
    """Base class of every planner."""

    #: registry name (set by subclasses)
    name: str = "abstract"
    #: True only for oracles that read the scenario (log replay)
    requires_scenario: bool = False

    @abc.abstractmethod
    def initialize(self, initialization: PlannerInitialization) -> None:
        """Called once before the first step."""

    @abc.abstractmethod
    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        """Plan from the current input; must return >= 8 s at 0.1 s starting at the current time."""

    def compute_trajectory(self, current_input: PlannerInput) -> tuple[Trajectory, float]:
        """Run :meth:`compute_planner_trajectory` and return (trajectory, runtime [s])."""
        t0 = time.perf_counter()
        traj = self.compute_planner_trajectory(current_input)
        return traj, time.perf_counter() - t0

    def step_report(self) -> dict[str, float]:
        """Per-step extras of the last call: stage timings ``time_ms.<stage>`` and counters (may be empty)."""
        return {}
