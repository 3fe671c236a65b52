"""The closed-/open-loop simulation loop (nuPlan protocol, ``nuplan_benchmark.md`` §3.1).

Decomposition (style anchors §2): planner -> tracker -> motion model -> observation -> history.

1. History buffer: the last 2 s (21 samples) of ego and agent states. At iteration 0 the ego and the agents
   of the past samples come from the log, the current agents from the observation; afterwards each new sample
   is the propagated ego and the observation.
2. ``planner.initialize(PlannerInitialization(map, route, mission_goal, ego_params, dt))`` once.
3. For every iteration i = 0 .. I-1: build ``PlannerInput(i, i dt, ego_history, agent_history, lights)``,
   call ``planner.compute_trajectory`` (timed), check the result, record (ego, observation, trajectory,
   runtime, step report); if another iteration follows, propagate the ego (open loop: the next expert log
   state; closed loop: :class:`~gcpgp_opt.sim.controller.TwoStageController`) and the observation.

I = ``scenario.num_iterations`` (or ``max_iterations``): the planner is called at every recorded iteration and
no propagation follows the last one (nuPlan counts N frames and records N - 1 samples; a scenario here stores
the recorded iterations directly).

Initial ego state (closed loop): the log state of iteration 0 with steering angle 0 and yaw rate 0, as in the
devkit, whose ``TwoStageController`` starts from ``scenario.initial_ego_state`` =
``get_ego_state_for_lidarpc_token_from_db`` (``nuplan/database/nuplan_db/nuplan_scenario_queries.py``:
``EgoState.build_from_rear_axle(..., tire_steering_angle=0.0)`` with the default ``angular_vel = 0`` and
``angular_accel = 0``; position, heading, velocity and acceleration come from the log). That state is what the
planner sees as its current state at iteration 0 and what is recorded as sample 0; the kinematic bicycle then
steers up from 0, and the first propagated state's yaw acceleration (the comfort metric's backward difference
of the yaw rate) is its yaw rate / dt, as the devkit's ``(next angular velocity - 0) / dt``. The past states
given to the planner stay the log's. ``initial_steering_from_log=True`` keeps the log's steering angle and yaw
rate instead (the behaviour before this was aligned with the devkit). Open loop records the log unchanged.

Failure handling: a planner that raises, returns a non-Trajectory, non-finite values, a horizon shorter than
``MIN_HORIZON_S`` (1e-6 s tolerance) or a first sample not at t = 0 gets ``(iteration, reason)`` appended to
``failures`` and a safe fallback is executed: the previous valid plan shifted to the current time (extended by
a straight braking tail to 8 s), or, without one (or with less than the tracker's 1 s look-ahead left), a
straight braking trajectory from the current state. The run always completes; the benchmark scores a scenario
with failures 0. An exception of the simulator itself (a malformed scenario) returns a
:class:`SimulationHistory` with ``error`` set instead of raising.
"""

from __future__ import annotations

import time

import numpy as np

from gcpgp_opt.planners.base import MIN_HORIZON_S, AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.sim.bicycle import BicycleState
from gcpgp_opt.sim.controller import TwoStageController
from gcpgp_opt.sim.history import SimulationHistory, SimulationMode
from gcpgp_opt.sim.observation import AbstractObservation, IDMAgentsObservation, LogReplayObservation
from gcpgp_opt.types import AgentTracks, EgoStates, TrafficLights, Trajectory

HISTORY_S = 2.0
"""[s] history given to the planner (21 samples at 10 Hz including the current one)."""

HORIZON_TOLERANCE_S = 1e-6
"""[s] tolerance on the minimum horizon and on the first time stamp."""

FALLBACK_DECELERATION = 3.0
"""[m/s^2] deceleration of the straight braking fallback."""

_EGO_FIELDS = tuple(EgoStates.__dataclass_fields__)
_AGENT_FIELDS = ("x", "y", "heading", "vx", "vy", "length", "width", "valid")


def check_trajectory(traj: object) -> str | None:
    """None if ``traj`` is an acceptable plan, else a one-line reason."""
    if not isinstance(traj, Trajectory):
        return f"planner returned {type(traj).__name__}, not a Trajectory"
    if not traj.is_finite():
        return "trajectory has non-finite values"
    if abs(float(traj.time_s[0])) > HORIZON_TOLERANCE_S:
        return f"trajectory starts at t = {float(traj.time_s[0]):.3f} s, not at 0"
    if traj.duration_s < MIN_HORIZON_S - HORIZON_TOLERANCE_S:
        return f"trajectory horizon {traj.duration_s:.2f} s is shorter than {MIN_HORIZON_S} s"
    return None


def braking_trajectory(
    x: float,
    y: float,
    heading: float,
    velocity: float,
    horizon_s: float = MIN_HORIZON_S,
    dt: float = 0.1,
    deceleration: float = FALLBACK_DECELERATION,
) -> Trajectory:
    """Straight-line braking along ``heading`` from speed ``velocity`` [m/s] to a stop, ``horizon_s`` long."""
    n = int(round(horizon_s / dt))
    t = np.arange(n + 1, dtype=np.float64) * dt
    v0 = max(float(velocity), 0.0)
    t_stop = v0 / deceleration
    tc = np.minimum(t, t_stop)
    s = v0 * tc - 0.5 * deceleration * tc**2
    v = np.maximum(v0 - deceleration * t, 0.0)
    a = np.where(t < t_stop, -deceleration, 0.0)
    return Trajectory(
        time_s=t,
        x=x + s * np.cos(heading),
        y=y + s * np.sin(heading),
        heading=np.full(n + 1, float(heading)),
        velocity=v,
        acceleration=a,
    )


def _shifted_fallback(prev: Trajectory, shift_s: float, dt: float, min_remaining_s: float) -> Trajectory | None:
    """``prev`` re-timed to start ``shift_s`` later, extended by a braking tail to 8 s (None if too short)."""
    remaining = float(prev.time_s[-1]) - shift_s
    if remaining < min_remaining_s:
        return None
    n = int(np.floor(remaining / dt + 1e-9))
    part = prev.interpolate(shift_s + np.arange(n + 1) * dt)
    t = part.time_s - shift_s
    if t[-1] >= MIN_HORIZON_S - HORIZON_TOLERANCE_S:
        return Trajectory(t, part.x, part.y, part.heading, part.velocity, part.acceleration)
    tail = braking_trajectory(
        float(part.x[-1]),
        float(part.y[-1]),
        float(part.heading[-1]),
        float(part.velocity[-1]),
        horizon_s=MIN_HORIZON_S - float(t[-1]),
        dt=dt,
    )
    return Trajectory(
        time_s=np.concatenate([t, t[-1] + tail.time_s[1:]]),
        x=np.concatenate([part.x, tail.x[1:]]),
        y=np.concatenate([part.y, tail.y[1:]]),
        heading=np.concatenate([part.heading, tail.heading[1:]]),
        velocity=np.concatenate([part.velocity, tail.velocity[1:]]),
        acceleration=np.concatenate([part.acceleration, tail.acceleration[1:]]),
    )


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


def make_observation(scenario: Scenario, mode: SimulationMode) -> AbstractObservation:
    """Log replay for open loop and non-reactive closed loop, IDM agents for reactive closed loop."""
    if mode == SimulationMode.CLOSED_LOOP_REACTIVE:
        return IDMAgentsObservation(scenario)
    return LogReplayObservation(scenario)


def _empty_history(
    scenario: Scenario, mode: SimulationMode, error: str, failures: list[tuple[int, str]]
) -> SimulationHistory:
    z = np.zeros(0)
    ego = EgoStates(**{f: z.copy() for f in _EGO_FIELDS})
    return SimulationHistory(
        scenario=scenario,
        mode=mode,
        ego=ego,
        agents=AgentTracks.empty(0),
        traffic_lights=TrafficLights.none(0),
        trajectories=[],
        runtimes_s=z.copy(),
        failures=list(failures),
        step_reports=[],
        error=error,
    )


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def simulate(
    scenario: Scenario,
    planner: AbstractPlanner,
    mode: SimulationMode,
    *,
    max_iterations: int | None = None,
    controller: TwoStageController | None = None,
    observation: AbstractObservation | None = None,
    initial_steering_from_log: bool = False,
) -> SimulationHistory:
    """Simulate one scenario with one planner (see the module docstring).

    Args:
        scenario: the scenario.
        planner: a fresh planner (``initialize`` is called here).
        mode: open loop, closed loop non-reactive or reactive.
        max_iterations: simulate only the first ``max_iterations`` iterations (None = all).
        controller: ego controller for closed loop (nuPlan's LQR + bicycle defaults when None).
        observation: override of the agent observation (default from ``mode``).
        initial_steering_from_log: closed loop only: start from the log's steering angle and yaw rate instead
            of the devkit's 0 / 0 (module docstring).

    Returns:
        The :class:`SimulationHistory`; ``error`` is set (and the arrays are empty) when the scenario itself
        could not be simulated.

    Raises:
        ValueError: ``max_iterations`` < 1 (a caller bug, not a scenario problem).
    """
    if max_iterations is not None and max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    mode = SimulationMode(mode)
    failures: list[tuple[int, str]] = []
    try:
        return _simulate(
            scenario, planner, mode, max_iterations, controller, observation, failures, initial_steering_from_log
        )
    except Exception as exc:  # the simulator (not the planner) failed: never crash the caller
        return _empty_history(scenario, mode, f"simulation error: {_one_line(exc)}", failures)


def _simulate(
    scenario: Scenario,
    planner: AbstractPlanner,
    mode: SimulationMode,
    max_iterations: int | None,
    controller: TwoStageController | None,
    observation: AbstractObservation | None,
    failures: list[tuple[int, str]],
    initial_steering_from_log: bool = False,
) -> SimulationHistory:
    if not isinstance(scenario, Scenario):
        raise TypeError(f"expected a Scenario, got {type(scenario).__name__}")
    dt = scenario.dt
    k0 = scenario.num_history
    n_iter = scenario.num_iterations if max_iterations is None else min(scenario.num_iterations, max_iterations)
    n_past = min(int(round(HISTORY_S / dt)), k0)
    closed_loop = mode != SimulationMode.OPEN_LOOP
    if closed_loop and controller is None:
        controller = TwoStageController()
    obs = observation if observation is not None else make_observation(scenario, mode)
    obs.reset()
    ego_buf, agent_buf = _buffers(scenario, n_past, n_iter, closed_loop and not initial_steering_from_log)
    _write_obs(agent_buf, n_past, obs.observe(0), scenario.agents)
    _initialize(planner, scenario, failures)

    initial = EgoStates(**{f: ego_buf[f][n_past : n_past + 1].copy() for f in _EGO_FIELDS})
    state = BicycleState.from_ego_states(initial) if closed_loop else None
    tracker_lookahead = (
        controller.tracker.params.tracking_horizon * controller.tracker.params.discretization_time_s
        if controller is not None
        else 1.0
    )
    trajectories: list[Trajectory] = []
    runtimes = np.zeros(n_iter)
    reports: list[dict[str, float]] = []
    last_valid: tuple[int, Trajectory] | None = None

    for i in range(n_iter):
        col = n_past + i
        traj_out, runtime, reason = _plan(planner, _planner_input(scenario, ego_buf, agent_buf, i, n_past))
        if reason is None:
            assert isinstance(traj_out, Trajectory)
            traj = traj_out
            last_valid = (i, traj)
        else:
            failures.append((i, reason))
            traj = _fallback(last_valid, i, ego_buf, col, dt, tracker_lookahead)
        trajectories.append(traj)
        runtimes[i] = runtime
        reports.append(_step_report(planner))
        if i == n_iter - 1:
            break
        # ---- propagate ego and observation
        current = EgoStates(**{f: ego_buf[f][col : col + 1].copy() for f in _EGO_FIELDS})
        if closed_loop:
            assert controller is not None and state is not None
            state = controller.step(state, traj, 0.0, dt)
            nxt = state.to_ego_states((i + 1) * dt)
            for f in _EGO_FIELDS:
                ego_buf[f][col + 1] = getattr(nxt, f)[0]
        else:
            for f in _EGO_FIELDS:
                ego_buf[f][col + 1] = getattr(scenario.ego, f)[k0 + i + 1]
        obs.update(i, current)
        _write_obs(agent_buf, col + 1, obs.observe(i + 1), scenario.agents)

    ego, agents, lights = _recorded(scenario, ego_buf, agent_buf, slice(n_past, n_past + n_iter), closed_loop)
    return SimulationHistory(
        scenario=scenario,
        mode=mode,
        ego=ego,
        agents=agents,
        traffic_lights=lights,
        trajectories=trajectories,
        runtimes_s=runtimes,
        failures=failures,
        step_reports=reports,
    )


def _buffers(
    scenario: Scenario, n_past: int, n_iter: int, zero_steering: bool
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Ego (W,) and agent (N, W) buffers over columns 0 .. W - 1 = n_past + n_iter - 1 (column n_past + i =
    iteration i), filled with the log's history up to iteration 0 (the ego's iteration-0 state included; the
    agents' is the first observation). ``zero_steering``: the devkit's initial ego state (module docstring)."""
    width = n_past + n_iter
    k0 = scenario.num_history
    log_ego = scenario.ego
    ego_buf = {f: np.empty(width) for f in _EGO_FIELDS}
    for f in _EGO_FIELDS:
        ego_buf[f][: n_past + 1] = getattr(log_ego, f)[k0 - n_past : k0 + 1]
    if zero_steering:
        ego_buf["steering_angle"][n_past] = 0.0
        ego_buf["yaw_rate"][n_past] = 0.0
    log_agents = scenario.agents
    n_agents = log_agents.num_agents
    agent_buf = {f: np.zeros((n_agents, width), bool if f == "valid" else np.float64) for f in _AGENT_FIELDS}
    for f in _AGENT_FIELDS:
        agent_buf[f][:, :n_past] = getattr(log_agents, f)[:, k0 - n_past : k0]
    return ego_buf, agent_buf


def _initialize(planner: AbstractPlanner, scenario: Scenario, failures: list[tuple[int, str]]) -> None:
    """Planner initialisation (planner problems are failures, not simulator errors)."""
    try:
        planner.initialize(
            PlannerInitialization(
                map=scenario.map,
                route=scenario.route,
                mission_goal=scenario.mission_goal,
                ego_params=scenario.ego_params,
                dt=scenario.dt,
            )
        )
    except Exception as exc:
        failures.append((0, f"initialize raised {_one_line(exc)}"))


def _planner_input(
    scenario: Scenario, ego_buf: dict[str, np.ndarray], agent_buf: dict[str, np.ndarray], i: int, n_past: int
) -> PlannerInput:
    """The planner's input at iteration i: read-only views of the last ``n_past`` + 1 buffer columns."""
    col = n_past + i
    sl = slice(col - n_past, col + 1)
    log_agents = scenario.agents
    ego_hist = EgoStates(**{f: _readonly(ego_buf[f][sl]) for f in _EGO_FIELDS})
    agent_hist = AgentTracks(
        track_id=log_agents.track_id,
        agent_type=log_agents.agent_type,
        **{f: _readonly(agent_buf[f][:, sl]) for f in _AGENT_FIELDS},
    )
    return PlannerInput(
        iteration=i,
        time_s=i * scenario.dt,
        ego_history=ego_hist,
        agent_history=agent_hist,
        traffic_lights=scenario.traffic_lights.at(scenario.num_history + i),
    )


def _plan(planner: AbstractPlanner, inp: PlannerInput) -> tuple[Trajectory | None, float, str | None]:
    """(the planner's trajectory, [s] its runtime, why it is unusable or None): timed, exceptions caught."""
    t0 = time.perf_counter()
    reason: str | None
    try:
        traj_out, runtime = planner.compute_trajectory(inp)
        reason = check_trajectory(traj_out)
    except Exception as exc:
        traj_out, runtime = None, time.perf_counter() - t0
        reason = f"planner raised {_one_line(exc)}"
    return traj_out, runtime, reason


def _step_report(planner: AbstractPlanner) -> dict[str, float]:
    """The planner's step report as floats ({} when it raises)."""
    try:
        rep = planner.step_report()
        return {str(key): float(val) for key, val in dict(rep).items()}
    except Exception:
        return {}


def _recorded(
    scenario: Scenario,
    ego_buf: dict[str, np.ndarray],
    agent_buf: dict[str, np.ndarray],
    rec: slice,
    closed_loop: bool,
) -> tuple[EgoStates, AgentTracks, TrafficLights]:
    """The simulated iterations ``rec`` of the buffers (copies); closed-loop ego times on the iteration grid."""
    ego = EgoStates(**{f: ego_buf[f][rec].copy() for f in _EGO_FIELDS})
    n_iter = rec.stop - rec.start
    if closed_loop:
        ego = EgoStates(**{**{f: getattr(ego, f) for f in _EGO_FIELDS}, "time_s": np.arange(n_iter) * scenario.dt})
    log_agents = scenario.agents
    agents = AgentTracks(
        track_id=log_agents.track_id.copy(),
        agent_type=log_agents.agent_type.copy(),
        **{f: agent_buf[f][:, rec].copy() for f in _AGENT_FIELDS},
    )
    k0 = scenario.num_history
    lights = TrafficLights(
        lane_ids=scenario.traffic_lights.lane_ids, status=scenario.traffic_lights.status[:, k0 : k0 + n_iter].copy()
    )
    return ego, agents, lights


def _write_obs(agent_buf: dict[str, np.ndarray], col: int, tracks: AgentTracks, log_agents: AgentTracks) -> None:
    """Write one observed sample (N, 1) into buffer column ``col`` (tracks share the log's agent order)."""
    if tracks.num_agents != log_agents.num_agents or not np.array_equal(tracks.track_id, log_agents.track_id):
        raise ValueError("observation must report the scenario's tracks in the scenario's order")
    for f in _AGENT_FIELDS:
        agent_buf[f][:, col] = getattr(tracks, f)[:, 0]


def _fallback(
    last_valid: tuple[int, Trajectory] | None,
    i: int,
    ego_buf: dict[str, np.ndarray],
    col: int,
    dt: float,
    min_remaining_s: float,
) -> Trajectory:
    if last_valid is not None:
        j, prev = last_valid
        shifted = _shifted_fallback(prev, (i - j) * dt, dt, min_remaining_s)
        if shifted is not None:
            return shifted
    return braking_trajectory(
        float(ego_buf["x"][col]),
        float(ego_buf["y"][col]),
        float(ego_buf["heading"][col]),
        float(ego_buf["velocity"][col]),
        dt=dt,
    )


__all__ = ["braking_trajectory", "check_trajectory", "make_observation", "simulate"]
