"""What a closed-/open-loop simulation records: the input of every metric."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import AgentTracks, EgoStates, FloatArray, TrafficLights, Trajectory


class SimulationMode(str, enum.Enum):
    OPEN_LOOP = "open-loop"
    CLOSED_LOOP_NONREACTIVE = "closed-loop-nonreactive"
    CLOSED_LOOP_REACTIVE = "closed-loop-reactive"


@dataclass(frozen=True)
class SimulationHistory:
    """The record of one simulated scenario (I = number of iterations actually run).

    Attributes:
        scenario: the scenario (map, route, expert, log agents).
        mode: simulation mode.
        ego: (I,) ego states actually driven (rear axle); in open loop the expert log. ``time_s`` relative
            to iteration 0.
        agents: (N, I) objects as observed at each iteration (log replay, or IDM agents in reactive mode; an
            agent absent at an iteration has ``valid = False``).
        traffic_lights: (L, I) statuses per iteration.
        trajectories: I planned trajectories (map frame, ``time_s`` relative to their planning time); a
            failed step holds the fallback trajectory that was executed.
        runtimes_s: (I,) [s] planner wall time per iteration.
        failures: list of (iteration, one-line reason) for planner failures (exception, NaN, too short).
        step_reports: per-iteration planner extras (timings, fallback counters).
        error: None, or a one-line reason the scenario could not be simulated (then it scores 0).
    """

    scenario: Scenario
    mode: SimulationMode
    ego: EgoStates
    agents: AgentTracks
    traffic_lights: TrafficLights
    trajectories: list[Trajectory]
    runtimes_s: FloatArray
    failures: list[tuple[int, str]] = field(default_factory=list)
    step_reports: list[dict[str, float]] = field(default_factory=list)
    error: str | None = None

    def __post_init__(self) -> None:
        i = len(self.ego)
        if self.error is None:
            if self.agents.num_steps != i or self.traffic_lights.status.shape[1] != i:
                raise ValueError("agents / traffic lights must have one sample per iteration")
            if len(self.trajectories) != i or self.runtimes_s.shape != (i,):
                raise ValueError("one trajectory and one runtime per iteration")

    @property
    def num_iterations(self) -> int:
        return len(self.ego)

    @property
    def dt(self) -> float:
        return self.scenario.dt

    @property
    def failed(self) -> bool:
        """True if the planner failed at any step or the scenario could not be simulated."""
        return bool(self.failures) or self.error is not None

    def runtime_ms(self) -> FloatArray:
        return np.asarray(self.runtimes_s) * 1e3
