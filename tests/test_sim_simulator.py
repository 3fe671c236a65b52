"""Simulation loop: open loop == expert, closed-loop log replay tracks the expert, failure handling, history
buffer, determinism, simulator errors, log-replay planner."""

from __future__ import annotations

import numpy as np
import pytest
from test_sim_fixtures import curved_scenario, straight_scenario

from gcpgp_opt.planners.base import AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.planners.log_replay import LogReplayPlanner
from gcpgp_opt.sim.history import SimulationHistory, SimulationMode
from gcpgp_opt.sim.observation import LogReplayObservation
from gcpgp_opt.sim.simulator import braking_trajectory, check_trajectory, simulate
from gcpgp_opt.types import AgentType, EgoStates, Trajectory

EGO_FIELDS = tuple(EgoStates.__dataclass_fields__)


class RecordingPlanner(AbstractPlanner):
    """Log replay that records its inputs and can misbehave at chosen iterations."""

    name = "recording"

    def __init__(self, scenario, bad: dict[int, str] | None = None) -> None:  # type: ignore[no-untyped-def]
        self.inner = LogReplayPlanner(scenario=scenario)
        self.bad = bad or {}
        self.inputs: list[PlannerInput] = []
        self.init: PlannerInitialization | None = None

    def initialize(self, initialization: PlannerInitialization) -> None:
        self.init = initialization

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        self.inputs.append(current_input)
        traj = self.inner.compute_planner_trajectory(current_input)
        kind = self.bad.get(current_input.iteration)
        if kind == "raise":
            raise RuntimeError("boom\nsecond line")
        if kind == "nan":
            x = traj.x.copy()
            x[5] = np.nan
            return Trajectory(traj.time_s, x, traj.y, traj.heading, traj.velocity, traj.acceleration)
        if kind == "short":
            return Trajectory(
                *(getattr(traj, f)[:41] for f in ("time_s", "x", "y", "heading", "velocity", "acceleration"))
            )
        if kind == "offset":
            return Trajectory(traj.time_s + 0.1, traj.x, traj.y, traj.heading, traj.velocity, traj.acceleration)
        if kind == "none":
            return None  # type: ignore[return-value]
        return traj

    def step_report(self) -> dict[str, float]:
        return {"time_ms.total": 1.0, "calls": float(len(self.inputs))}


def test_open_loop_reproduces_expert_exactly() -> None:
    sc = curved_scenario()
    hist = simulate(sc, LogReplayPlanner(scenario=sc), SimulationMode.OPEN_LOOP)
    assert hist.error is None and not hist.failures
    assert hist.num_iterations == sc.num_iterations
    expert = sc.expert_states()
    for f in EGO_FIELDS:
        assert np.array_equal(getattr(hist.ego, f), getattr(expert, f)), f
    assert len(hist.trajectories) == sc.num_iterations
    assert hist.runtimes_s.shape == (sc.num_iterations,)


def test_closed_loop_log_replay_tracks_expert() -> None:
    sc = curved_scenario()
    hist = simulate(sc, LogReplayPlanner(scenario=sc), SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert hist.error is None and not hist.failures
    expert = sc.expert_states()
    err = np.hypot(hist.ego.x - expert.x, hist.ego.y - expert.y)
    assert err.max() < 0.5
    assert err[1:].max() > 0.0  # really simulated
    assert np.abs(hist.ego.velocity - expert.velocity).max() < 0.3
    assert np.allclose(hist.ego.time_s, np.arange(sc.num_iterations) * sc.dt)
    # the simulated states carry the bicycle's zero lateral acceleration (devkit quirk), the first the log's
    assert np.all(hist.ego.lateral_acceleration[1:] == 0.0)
    assert hist.ego.lateral_acceleration[0] == sc.expert_states().lateral_acceleration[0]


def test_history_buffer_and_planner_initialization() -> None:
    sc = straight_scenario(num_iterations=30)
    planner = RecordingPlanner(sc)
    hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert planner.init is not None and planner.init.map is sc.map and planner.init.route is sc.route
    assert planner.init.dt == sc.dt
    assert len(planner.inputs) == 30
    k0 = sc.num_history
    first = planner.inputs[0]
    assert len(first.ego_history) == 21
    assert first.agent_history.num_steps == 21
    assert first.time_s == 0.0 and first.iteration == 0
    for f in EGO_FIELDS:
        assert np.array_equal(getattr(first.ego_history, f), getattr(sc.ego, f)[k0 - 20 : k0 + 1])
    later = planner.inputs[25]
    assert later.time_s == pytest.approx(2.5)
    # the last history sample is the current (simulated) state, the oldest is 2 s back
    assert later.ego_state.x[0] == hist.ego.x[25]
    assert later.ego_history.x[-2] == hist.ego.x[24]
    assert later.ego_history.time_s[0] == pytest.approx(0.5)
    with pytest.raises(ValueError):  # read-only views
        later.ego_history.x[0] = 0.0
    assert [r["calls"] for r in hist.step_reports] == list(range(1, 31))


@pytest.mark.parametrize("kind", ["raise", "nan", "short", "offset", "none"])
def test_planner_failures_are_recorded_and_run_completes(kind: str) -> None:
    sc = straight_scenario(num_iterations=40)
    bad = {5: kind, 6: kind, 20: kind}
    hist = simulate(sc, RecordingPlanner(sc, bad), SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert hist.error is None
    assert [i for i, _ in hist.failures] == [5, 6, 20]
    assert all("\n" not in reason and reason for _, reason in hist.failures)
    assert hist.failed
    assert hist.num_iterations == 40
    for traj in hist.trajectories:
        assert check_trajectory(traj) is None  # the executed fallbacks are valid plans
    # the fallback at 5 is the plan of iteration 4 shifted by one step, at 6 shifted by two
    prev = hist.trajectories[4]
    expect = prev.interpolate(np.array([0.1, 0.2, 1.0]))
    got = hist.trajectories[5].interpolate(np.array([0.0, 0.1, 0.9]))
    np.testing.assert_allclose(got.x, expect.x)
    got6 = hist.trajectories[6].interpolate(np.array([0.0, 0.8]))
    np.testing.assert_allclose(got6.x, prev.interpolate(np.array([0.2, 1.0])).x)
    # tracking continues smoothly through the failures
    err = np.hypot(hist.ego.x - sc.expert_states().x, hist.ego.y - sc.expert_states().y)
    assert err.max() < 0.5


def test_failure_at_first_iteration_brakes_straight() -> None:
    sc = straight_scenario(num_iterations=30)
    hist = simulate(sc, RecordingPlanner(sc, {0: "raise"}), SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert hist.failures[0][0] == 0 and "RuntimeError: boom second line" in hist.failures[0][1]
    fb = hist.trajectories[0]
    assert fb.velocity[0] == pytest.approx(sc.expert_states().velocity[0])
    assert np.all(np.diff(fb.velocity) <= 0) and fb.velocity[-1] == 0.0
    assert np.allclose(fb.y, fb.y[0])


def test_always_failing_planner_stops_the_ego() -> None:
    class Broken(AbstractPlanner):
        def initialize(self, initialization: PlannerInitialization) -> None:
            raise ValueError("no map")

        def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
            raise ValueError("nothing")

    sc = straight_scenario(num_iterations=80)
    hist = simulate(sc, Broken(), SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert hist.error is None
    assert hist.failures[0] == (0, "initialize raised ValueError: no map")
    assert len(hist.failures) == 81
    assert hist.ego.velocity[-1] < 0.5


def test_determinism() -> None:
    sc = curved_scenario(num_iterations=60)
    a = simulate(sc, LogReplayPlanner(scenario=sc), SimulationMode.CLOSED_LOOP_NONREACTIVE)
    b = simulate(sc, LogReplayPlanner(scenario=sc), SimulationMode.CLOSED_LOOP_NONREACTIVE)
    for f in EGO_FIELDS:
        assert np.array_equal(getattr(a.ego, f), getattr(b.ego, f))
    for ta, tb in zip(a.trajectories, b.trajectories, strict=True):
        assert np.array_equal(ta.x, tb.x)


def test_max_iterations_and_agents_recorded() -> None:
    rows = [
        {"id": 7, "x": np.linspace(130, 200, 251), "y": 0.0, "heading": 0.0, "vx": 7.0, "length": 4.5, "width": 2.0},
        {"id": 9, "x": 150.0, "y": 4.0, "type": AgentType.PEDESTRIAN, "length": 0.6, "width": 0.6},
    ]
    sc = straight_scenario(num_iterations=150, agents_rows=rows)
    hist = simulate(sc, LogReplayPlanner(scenario=sc), SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=12)
    assert hist.num_iterations == 12 and hist.agents.num_steps == 12
    assert hist.traffic_lights.status.shape[1] == 12
    k0 = sc.num_history
    assert np.array_equal(hist.agents.x, sc.agents.x[:, k0 : k0 + 12])
    with pytest.raises(ValueError):
        simulate(sc, LogReplayPlanner(scenario=sc), SimulationMode.OPEN_LOOP, max_iterations=0)


def test_simulator_errors_are_returned_not_raised() -> None:
    sc = straight_scenario(num_iterations=20)

    class BrokenObservation(LogReplayObservation):
        def update(self, iteration: int, ego_state: EgoStates) -> None:
            if iteration == 3:
                raise KeyError("track table corrupt")

    hist = simulate(
        sc, LogReplayPlanner(scenario=sc), SimulationMode.CLOSED_LOOP_NONREACTIVE, observation=BrokenObservation(sc)
    )
    assert isinstance(hist, SimulationHistory)
    assert hist.error is not None and "track table corrupt" in hist.error and hist.failed
    bad = simulate(None, LogReplayPlanner(scenario=sc), SimulationMode.OPEN_LOOP)  # type: ignore[arg-type]
    assert bad.error is not None and "Scenario" in bad.error


def test_log_replay_planner() -> None:
    sc = curved_scenario(num_iterations=20)
    planner = LogReplayPlanner(scenario=sc)
    assert planner.requires_scenario and planner.name == "log-replay"
    hist = simulate(sc, planner, SimulationMode.OPEN_LOOP)
    last = hist.trajectories[-1]
    assert last.duration_s == pytest.approx(8.0)
    k = sc.index_of_iteration(19)
    np.testing.assert_array_equal(last.x, sc.ego.x[k : k + 81])
    np.testing.assert_array_equal(last.velocity, sc.ego.velocity[k : k + 81])
    assert last.time_s[0] == 0.0
    with pytest.raises(ValueError):
        LogReplayPlanner(scenario=sc, horizon_s=0.0)
    # a horizon beyond the recorded future continues the last recorded state at constant speed and heading
    longer = LogReplayPlanner(scenario=sc, horizon_s=9.0)
    hist9 = simulate(sc, longer, SimulationMode.OPEN_LOOP)
    plan = hist9.trajectories[-1]
    assert plan.duration_s == pytest.approx(9.0)
    np.testing.assert_array_equal(plan.x[:81], sc.ego.x[k : k + 81])
    rec = len(sc.ego) - k  # samples of the plan that are recorded
    step = np.hypot(np.diff(plan.x[rec - 1 :]), np.diff(plan.y[rec - 1 :]))
    np.testing.assert_allclose(step, max(sc.ego.velocity[-1], 0.0) * sc.dt, atol=1e-9)
    np.testing.assert_allclose(plan.heading[rec - 1 :], sc.ego.heading[-1])
    with pytest.raises(TypeError):
        LogReplayPlanner(scenario=None)  # type: ignore[arg-type]


def test_braking_trajectory_and_checks() -> None:
    b = braking_trajectory(1.0, 2.0, np.pi / 2, 6.0)
    assert check_trajectory(b) is None
    assert b.x == pytest.approx(np.full(81, 1.0))
    assert b.y[-1] == pytest.approx(2.0 + 36.0 / 6.0)
    assert check_trajectory("nope") is not None
    almost = Trajectory(b.time_s * (8.0 - 1e-7) / 8.0, b.x, b.y, b.heading, b.velocity, b.acceleration)
    assert check_trajectory(almost) is None  # within the 1e-6 s tolerance
    too_short = Trajectory(b.time_s * (8.0 - 1e-5) / 8.0, b.x, b.y, b.heading, b.velocity, b.acceleration)
    assert "shorter" in str(check_trajectory(too_short))


def test_planner_sees_current_traffic_lights() -> None:
    from test_sim_fixtures import time_axis
    from test_sim_idm_agents import _intersection_scenario

    from gcpgp_opt.types import TrafficLightStatus

    t = time_axis(150)
    status = np.where(t < 2.0, TrafficLightStatus.GREEN, TrafficLightStatus.RED)
    sc = _intersection_scenario(status, []).with_iterations(40)
    planner = RecordingPlanner(sc)
    simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert planner.inputs[19].traffic_lights == {"straight": TrafficLightStatus.GREEN, "left": TrafficLightStatus.GREEN}
    assert planner.inputs[20].red_lights == frozenset({"straight", "left"})


# ------------------------------------------------------------------ initial ego state (devkit)
def _on_curve_scenario(num_iterations: int = 30):  # type: ignore[no-untyped-def]
    from test_sim_fixtures import curved_graph, expert_along, make_scenario, time_axis

    t = time_axis(num_iterations)
    g = curved_graph()
    ego = expert_along(g, ["a", "b", "c"], 120.0, np.full(len(t), 8.0), t)  # 20 m into the 40 m radius arc
    return make_scenario(g, ego, ["a", "b", "c"], num_iterations=num_iterations)


def test_closed_loop_starts_with_zero_steering_and_yaw_rate_like_the_devkit() -> None:
    from gcpgp_opt.sim.bicycle import BicycleState
    from gcpgp_opt.sim.controller import TwoStageController

    sc = _on_curve_scenario()
    k0 = sc.num_history
    log0 = sc.ego.index(k0)
    assert abs(float(log0.steering_angle[0])) > 0.03 and abs(float(log0.yaw_rate[0])) > 0.1  # the log turns
    planner = RecordingPlanner(sc)
    hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert hist.error is None and not hist.failures
    # devkit: get_ego_state_for_lidarpc_token_from_db builds the state with tire_steering_angle = 0 and
    # EgoState.build_from_rear_axle's angular_vel = angular_accel = 0; the two-stage controller starts from it
    first = planner.inputs[0].ego_history.index(-1)
    for ego0 in (hist.ego.index(0), first):
        assert float(ego0.steering_angle[0]) == 0.0 and float(ego0.yaw_rate[0]) == 0.0
        for f in ("x", "y", "heading", "velocity", "lateral_velocity", "acceleration", "lateral_acceleration"):
            assert np.array_equal(getattr(ego0, f), getattr(log0, f)), f
    # the past log states given to the planner are the log's
    np.testing.assert_array_equal(
        planner.inputs[0].ego_history.steering_angle[:-1], sc.ego.steering_angle[k0 - 20 : k0]
    )
    # the first propagated state is the controller's step from that state
    start = BicycleState.from_ego_states(log0)
    start = BicycleState.from_arrays(
        **{f: getattr(start, f) for f in ("x", "y", "heading", "velocity", "acceleration")}
    )
    nxt = TwoStageController().step(start, hist.trajectories[0], 0.0, sc.dt)
    assert hist.ego.steering_angle[1] == pytest.approx(float(nxt.steering_angle[0]), abs=1e-12)
    assert hist.ego.yaw_rate[1] == pytest.approx(float(nxt.yaw_rate[0]), abs=1e-12)
    assert hist.ego.x[1] == pytest.approx(float(nxt.x[0]), abs=1e-12)


def test_closed_loop_can_start_from_the_logged_steering() -> None:
    sc = _on_curve_scenario()
    log0 = sc.ego.index(sc.num_history)
    hist = simulate(
        sc, LogReplayPlanner(scenario=sc), SimulationMode.CLOSED_LOOP_NONREACTIVE, initial_steering_from_log=True
    )
    assert hist.error is None
    assert hist.ego.steering_angle[0] == log0.steering_angle[0] and hist.ego.yaw_rate[0] == log0.yaw_rate[0]
    devkit = simulate(sc, LogReplayPlanner(scenario=sc), SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert not np.array_equal(hist.ego.steering_angle[:5], devkit.ego.steering_angle[:5])
    # open loop records the log unchanged either way
    ol = simulate(sc, LogReplayPlanner(scenario=sc), SimulationMode.OPEN_LOOP)
    assert ol.ego.steering_angle[0] == log0.steering_angle[0]
