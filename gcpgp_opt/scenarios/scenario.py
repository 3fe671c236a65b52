"""The Scenario: map, agent tracks, ego expert, route, goal, traffic lights, on one 10 Hz time axis.

Time axis (``T = num_history + num_iterations + num_future + 1`` samples at ``dt``):

* index ``k = num_history`` is scenario iteration 0 (t = 0 s); ``k < num_history`` is the history given to
  the planner at iteration 0 (2 s);
* iterations run 0 .. ``num_iterations - 1`` (15 s at 10 Hz = 150);
* ``num_future`` samples (8 s) of expert future lie beyond the last iteration so open-loop metrics can score
  the plan made at the last iteration.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.maps.route import Route
from gcpgp_opt.types import AgentTracks, EgoStates, MissionGoal, TrafficLights, VehicleParameters

NUM_HISTORY = 20  # 2 s at 10 Hz
NUM_ITERATIONS = 150  # 15 s at 10 Hz
NUM_FUTURE = 80  # 8 s at 10 Hz


class ScenarioType(str, enum.Enum):
    """nuPlan-like scenario types (the first four form the paper's intersection split)."""

    TRAVERSING_INTERSECTION = "traversing_intersection"
    STARTING_UNPROTECTED_NONCROSS_TURN = "starting_unprotected_noncross_turn"
    STARTING_PROTECTED_CROSS_TURN = "starting_protected_cross_turn"
    STARTING_RIGHT_TURN = "starting_right_turn"
    FOLLOWING_LANE = "following_lane"
    STATIONARY_AT_RED_LIGHT = "stationary_at_red_light"
    CHANGING_LANE = "changing_lane"
    # recorded egos (:mod:`gcpgp_opt.scenarios.real_traffic` tags them from what the ego does)
    STARTING_LEFT_TURN = "starting_left_turn"
    MERGING = "merging"
    STARTING_FROM_STANDSTILL = "starting_from_standstill"
    STOP_AND_GO = "stop_and_go"
    STATIONARY_IN_TRAFFIC = "stationary_in_traffic"
    FOLLOWING_LANE_WITH_LEAD = "following_lane_with_lead"
    RECORDED = "recorded"  # real-traffic scenes without a type label


INTERSECTION_TYPES = (
    ScenarioType.TRAVERSING_INTERSECTION,
    ScenarioType.STARTING_UNPROTECTED_NONCROSS_TURN,
    ScenarioType.STARTING_PROTECTED_CROSS_TURN,
    ScenarioType.STARTING_RIGHT_TURN,
)


@dataclass(frozen=True)
class Scenario:
    """One benchmark scenario.

    Attributes:
        scenario_id: unique id (stable for a given suite, seed and index).
        scenario_type: :class:`ScenarioType` value.
        source: "synthetic" or "commonroad:<file name>".
        map: the lane graph.
        agents: (N, T) tracks of the other objects.
        ego: (T,) expert ego states (rear axle); ``ego.time_s`` is relative to iteration 0, finite and strictly
            increasing (checked).
        ego_params: ego geometry.
        route: mission route (roadblocks, lane path, on-route lanes).
        mission_goal: goal pose.
        traffic_lights: (L, T) connector signal states.
        dt: [s] time step.
        num_history / num_iterations / num_future: time-axis layout (module docstring).
        metadata: free-form JSON-serialisable extras (generator seed, driver style, recorded ego id ...).
    """

    scenario_id: str
    scenario_type: ScenarioType
    source: str
    map: LaneGraph
    agents: AgentTracks
    ego: EgoStates
    ego_params: VehicleParameters
    route: Route
    mission_goal: MissionGoal
    traffic_lights: TrafficLights
    dt: float = 0.1
    num_history: int = NUM_HISTORY
    num_iterations: int = NUM_ITERATIONS
    num_future: int = NUM_FUTURE
    metadata: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = self.num_steps
        if len(self.ego) != t:
            raise ValueError(f"scenario {self.scenario_id}: ego has {len(self.ego)} samples, expected {t}")
        ts = np.asarray(self.ego.time_s, np.float64)
        if not np.all(np.isfinite(ts)) or np.any(np.diff(ts) <= 0):
            k = int(np.argmax(~np.isfinite(ts))) if not np.all(np.isfinite(ts)) else int(np.argmax(np.diff(ts) <= 0))
            nxt = f"{ts[k + 1]:.10g} s" if k + 1 < ts.size else "none"
            raise ValueError(
                f"scenario {self.scenario_id}: ego.time_s must be finite and strictly increasing "
                f"(sample {k}: {ts[k]:.10g} s, next {nxt})"
            )
        if self.agents.num_steps != t:
            raise ValueError(f"scenario {self.scenario_id}: agents have {self.agents.num_steps} samples, expected {t}")
        if self.traffic_lights.status.shape[1] != t:
            raise ValueError(f"scenario {self.scenario_id}: traffic lights have wrong time length")
        if not (self.dt > 0 and np.isfinite(self.dt)):
            raise ValueError("dt must be positive")
        if self.num_iterations < 2:
            raise ValueError("a scenario needs at least 2 iterations")
        missing = [lid for lid in self.route.lane_ids if lid not in self.map.lanes]
        if missing:
            raise ValueError(f"scenario {self.scenario_id}: route lanes not in map: {missing[:3]}")

    @property
    def num_steps(self) -> int:
        """Total samples T on the time axis."""
        return self.num_history + self.num_iterations + self.num_future + 1

    def index_of_iteration(self, iteration: int) -> int:
        """Time index k of a scenario iteration."""
        return self.num_history + iteration

    @property
    def duration_s(self) -> float:
        return (self.num_iterations - 1) * self.dt

    def expert_states(self) -> EgoStates:
        """Expert ego states over the scenario iterations only."""
        k0 = self.num_history
        return self.ego.slice(slice(k0, k0 + self.num_iterations))

    def with_iterations(self, num_iterations: int) -> Scenario:
        """Same scenario with a shorter simulated duration (future samples beyond are dropped)."""
        if not 2 <= num_iterations <= self.num_iterations:
            raise ValueError(f"num_iterations must be in [2, {self.num_iterations}]")
        t = self.num_history + num_iterations + self.num_future + 1
        sl = slice(0, t)
        agents = AgentTracks(
            track_id=self.agents.track_id,
            agent_type=self.agents.agent_type,
            **{
                f: getattr(self.agents, f)[:, sl] for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")
            },
        )
        tl = TrafficLights(lane_ids=self.traffic_lights.lane_ids, status=self.traffic_lights.status[:, sl])
        from dataclasses import replace

        return replace(self, agents=agents, ego=self.ego.slice(sl), traffic_lights=tl, num_iterations=num_iterations)
