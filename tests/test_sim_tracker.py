"""LQR tracker + two-stage controller: devkit-formulation oracle, closed-loop tracking cases, batching."""

from __future__ import annotations

import numpy as np
import pytest

from gcpgp_opt.sim.bicycle import BicycleState
from gcpgp_opt.sim.controller import TwoStageController
from gcpgp_opt.sim.tracker import LQRTracker, LQRTrackerParameters, TrackerInputError
from gcpgp_opt.types import Trajectory, VehicleParameters, wrap_angle

L = VehicleParameters().wheel_base


# ---------------------------------------------------------------------------------------------- oracle
def _oracle_track(
    p: LQRTrackerParameters, x0: np.ndarray, t: np.ndarray, rx: np.ndarray, ry: np.ndarray, rh: np.ndarray, now: float
) -> tuple[float, float]:
    """Straight transcription of the devkit formulation (explicit design matrices, pinv, matrix recursion).

    x0 = (x, y, heading, v, steering). Reference already on a 0.1 s grid starting at t[0]: every pose is used,
    the last one included (the devkit appends the end sample when it lies on the grid).
    """
    dt = p.discretization_time_s
    n_h = p.tracking_horizon
    poses = np.stack([rx, ry, np.unwrap(rh)], axis=-1)
    times = t
    xy_d = np.diff(poses[:, :2], axis=0)
    h_d = wrap_angle(np.diff(poses[:, 2]))
    heading_prof = poses[:-1, 2]
    nd = len(heading_prof)
    a = np.zeros((2 * nd, nd))
    for k, h in enumerate(heading_prof):
        a[2 * k : 2 * k + 2, 0] = [np.cos(h) * dt, np.sin(h) * dt]
        if k > 0:
            a[2 * k : 2 * k + 2, 1 : 1 + k] = np.array([[np.cos(h) * dt**2], [np.sin(h) * dt**2]])
    band = np.zeros((nd - 2, nd - 1))
    for i in range(nd - 2):
        band[i, i], band[i, i + 1] = -1.0, 1.0
    r = np.block([np.zeros((nd - 2, 1)), band])
    sol = np.linalg.pinv(a.T @ a + p.jerk_penalty * r.T @ r) @ a.T @ xy_d.flatten()
    vel = np.cumsum(np.append(sol[0], sol[1:] * dt))
    ac = np.tri(nd)
    ac[:, 0] = vel * dt
    for i, v in enumerate(vel):
        if i:
            ac[i, 1:] *= v * dt**2
    q = p.curvature_rate_penalty * np.eye(nd)
    q[0, 0] = 1e-10
    csol = np.linalg.pinv(ac.T @ ac + q) @ ac.T @ h_d
    curv = np.cumsum(np.append(csol[0], csol[1:] * dt))
    v_ref = np.interp(now + n_h * dt, times[:-1], vel)
    kappa = np.interp(now + np.arange(n_h) * dt, times[:-1], curv)
    # initial errors
    ref_x, ref_y = np.interp(now, t, rx), np.interp(now, t, ry)
    ref_h = np.interp(now, t, np.unwrap(rh))
    ex, ey = x0[0] - ref_x, x0[1] - ref_y
    lat = -ex * np.sin(ref_h) + ey * np.cos(ref_h)
    he = float(wrap_angle(x0[2] - ref_h))
    v0, steer = x0[3], x0[4]
    if v_ref <= p.stopping_velocity and v0 <= p.stopping_velocity:
        return -p.stopping_proportional_gain * (v0 - v_ref), 0.0
    b_lon = n_h * dt
    bm = np.array([[b_lon]])
    qm_lon = np.array([[p.q_longitudinal]])
    acc = float((-np.linalg.inv(bm.T @ qm_lon @ bm + p.r_longitudinal) @ bm.T @ qm_lon @ [v0 - v_ref])[0])
    vprof = np.cumsum(np.append(v0, np.full(n_h, acc) * dt))[:n_h]
    big_a, big_b, g = np.eye(3), np.zeros((3, 1)), np.zeros(3)
    in_m = np.zeros((3, 1))
    in_m[2] = dt
    for v, kap in zip(vprof, kappa, strict=True):
        phi = np.eye(3)
        phi[0, 1] = v * dt
        phi[1, 2] = v * dt / L
        gk = np.zeros(3)
        gk[1] = -v * kap * dt
        big_a = phi @ big_a
        big_b = phi @ big_b + in_m
        g = phi @ g + gk
    err = big_a @ np.array([lat, he, steer]) + g
    err[1] = wrap_angle(err[1])
    err[2] = wrap_angle(err[2])
    qm = np.diag(p.q_lateral)
    u = -np.linalg.inv(big_b.T @ qm @ big_b + p.r_lateral) @ big_b.T @ qm @ err
    return acc, float(u[0])


def _random_reference(rng: np.random.Generator, k: int = 81) -> tuple[np.ndarray, ...]:
    t = np.arange(k) * 0.1
    v = np.clip(6.0 + np.cumsum(rng.normal(0, 0.3, k)) * 0.1, 0.0, None)
    kappa = 0.02 * np.sin(0.4 * t + rng.uniform(0, 6))
    h = rng.uniform(-3, 3) + np.cumsum(v * kappa * 0.1)
    x = rng.uniform(-10, 10) + np.cumsum(v * np.cos(h) * 0.1)
    y = rng.uniform(-10, 10) + np.cumsum(v * np.sin(h) * 0.1)
    return t, x, y, wrap_angle(h)


@pytest.mark.parametrize("seed", range(6))
def test_matches_devkit_formulation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t, x, y, h = _random_reference(rng)
    p = LQRTrackerParameters()
    tracker = LQRTracker(p)
    now = float(rng.choice([0.0, 0.3, 2.0]))
    x0 = np.array(
        [
            np.interp(now, t, x) + rng.normal(0, 0.5),
            np.interp(now, t, y) + rng.normal(0, 0.5),
            float(np.interp(now, t, np.unwrap(h))) + rng.normal(0, 0.1),
            rng.uniform(0, 10),
            rng.normal(0, 0.1),
        ]
    )
    state = BicycleState.from_arrays(x=x0[0], y=x0[1], heading=wrap_angle(x0[2]), velocity=x0[3], steering_angle=x0[4])
    a, u = tracker.track(state, t, x[None], y[None], h[None], now)
    a_ref, u_ref = _oracle_track(p, x0, t, x, y, h, now)
    assert a[0] == pytest.approx(a_ref, rel=1e-6, abs=1e-8)
    assert u[0] == pytest.approx(u_ref, rel=1e-6, abs=1e-8)


def test_longitudinal_gain_on_straight_reference() -> None:
    t = np.arange(81) * 0.1
    x = 10.0 * t
    tracker = LQRTracker()
    state = BicycleState.from_arrays(x=0.0, y=0.0, heading=0.0, velocity=6.0)
    a, u = tracker.track(state, t, x[None], np.zeros((1, 81)), np.zeros((1, 81)), 0.0)
    # a = -(B q / (B q B + r)) (v0 - v_ref), B = 1 s, q = 10, r = 1
    assert a[0] == pytest.approx(-(10.0 / 11.0) * (6.0 - 10.0), rel=1e-6)
    assert u[0] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(
    ("v0", "v_ref", "stopping"), [(0.15, 0.0, True), (0.25, 0.0, False), (0.1, 0.19, True), (0.1, 0.3, False)]
)
def test_stopping_controller_threshold(v0: float, v_ref: float, stopping: bool) -> None:
    t = np.arange(81) * 0.1
    x = v_ref * t
    tracker = LQRTracker()
    state = BicycleState.from_arrays(x=0.0, y=0.2, heading=0.05, velocity=v0)
    a, u = tracker.track(state, t, x[None], np.zeros((1, 81)), np.zeros((1, 81)), 0.0)
    if stopping:
        assert a[0] == pytest.approx(-0.5 * (v0 - v_ref), rel=1e-4, abs=1e-6)
        assert u[0] == 0.0
    else:
        assert a[0] == pytest.approx(-(10.0 / 11.0) * (v0 - v_ref), rel=1e-4, abs=1e-6)
        assert u[0] != 0.0


def _circle(radius: float, speed: float, k: int) -> tuple[np.ndarray, ...]:
    t = np.arange(k) * 0.1
    ang = speed * t / radius
    return t, radius * np.cos(ang), radius * np.sin(ang), wrap_angle(ang + np.pi / 2)


def test_follows_circle_r30_at_8mps() -> None:
    radius, speed = 30.0, 8.0
    t, x, y, h = _circle(radius, speed, 401)
    ctrl = TwoStageController()
    init = BicycleState.from_arrays(x=radius + 0.5, y=0.0, heading=np.pi / 2, velocity=speed)
    roll = ctrl.simulate_batch(init, t, x[None], y[None], h[None], 300)
    lat = np.hypot(roll.x, roll.y)[0] - radius
    settled = slice(50, None)  # after 5 s
    assert np.abs(lat[settled]).max() < 0.3
    assert np.abs(roll.velocity[0, settled] - speed).max() < 0.3
    assert np.abs(lat[:5]).max() > 0.3  # the start offset is really corrected, not absent


def test_closed_loop_replanning_on_circle() -> None:
    """Re-planned every step from the ego's own position (as in the simulator) the ego stays on the circle."""
    radius, speed = 30.0, 8.0
    ctrl = TwoStageController()
    delta = np.arctan(L / radius)
    s = BicycleState.from_arrays(x=radius, y=0.0, heading=np.pi / 2, velocity=speed, steering_angle=delta)
    lat = []
    tt = np.arange(81) * 0.1
    for _ in range(200):
        a0 = np.arctan2(s.y[0], s.x[0])
        ang = a0 + speed * tt / radius
        traj = Trajectory(
            tt, radius * np.cos(ang), radius * np.sin(ang), ang + np.pi / 2, np.full(81, speed), np.zeros(81)
        )
        s = ctrl.step(s, traj, 0.0, 0.1)
        lat.append(np.hypot(s.x[0], s.y[0]) - radius)
    assert np.abs(lat[30:]).max() < 0.3
    assert abs(s.velocity[0] - speed) < 0.3


def _stop_plan(x: float, v: float, x_stop: float) -> Trajectory:
    """Constant-deceleration plan from (x, v) to a stop at x_stop (re-planned every step)."""
    tt = np.arange(81) * 0.1
    d = x_stop - x
    if d <= 0.01 or v <= 0.01:
        return Trajectory(tt, np.full(81, x), np.zeros(81), np.zeros(81), np.zeros(81), np.zeros(81))
    decel = v * v / (2.0 * d)
    tc = np.minimum(tt, v / decel)
    return Trajectory(
        tt,
        x + v * tc - 0.5 * decel * tc**2,
        np.zeros(81),
        np.zeros(81),
        np.maximum(v - decel * tt, 0.0),
        np.where(tt < v / decel, -decel, 0.0),
    )


@pytest.mark.parametrize(
    ("v0", "x_stop", "bound"),
    [(5.0, 30.0, 0.5), (8.0, 60.0, 0.5), (3.0, 10.0, 0.5), (8.0, 30.0, 0.8)],
)
def test_stops_at_a_point_with_replanning(v0: float, x_stop: float, bound: float) -> None:
    """Closed loop with a planner re-planning a constant-deceleration stop at ``x_stop`` every 0.1 s.

    The devkit LQR has no position term, so the overshoot grows with the deceleration: < 0.5 m up to
    ~0.5 m/s^2, ~0.73 m at 1.07 m/s^2 (8 m/s over 30 m).
    """
    ctrl = TwoStageController()
    s = BicycleState.from_arrays(x=0.0, y=0.0, heading=0.0, velocity=v0)
    xs = []
    for _ in range(300):
        s = ctrl.step(s, _stop_plan(float(s.x[0]), float(s.velocity[0]), x_stop), 0.0, 0.1)
        xs.append(s.x[0])
    assert abs(s.x[0] - x_stop) < bound
    assert max(xs) - x_stop < bound
    assert abs(s.velocity[0]) < 0.2


def test_fixed_reference_stop_has_no_position_feedback() -> None:
    """Without re-planning the devkit LQR tracks speed only: it stops, without reversing, ~2 m past the point.

    (Characterises the tracker: the longitudinal LQR has no position error term, and the stopping controller
    creeps at a = -0.5 v below 0.2 m/s.)
    """
    t = np.arange(151) * 0.1
    x = np.where(t < 4.0, 8.0 * t - t**2, 16.0)
    ctrl = TwoStageController()
    init = BicycleState.from_arrays(x=0.0, y=0.0, heading=0.0, velocity=8.0)
    roll = ctrl.simulate_batch(init, t, x[None], np.zeros((1, 151)), np.zeros((1, 151)), 140)
    assert abs(roll.velocity[0, -1]) < 0.2
    assert np.all(np.diff(roll.x[0]) >= -1e-9)  # never reverses
    assert 0.0 < roll.x[0, -1] - 16.0 < 2.5


def test_batched_equals_per_element_and_step() -> None:
    rng = np.random.default_rng(3)
    refs = [_random_reference(rng, 41) for _ in range(4)]
    t = refs[0][0]
    rx = np.stack([r[1] for r in refs])
    ry = np.stack([r[2] for r in refs])
    rh = np.stack([r[3] for r in refs])
    init = BicycleState.from_arrays(x=rx[:, 0] + 0.3, y=ry[:, 0], heading=rh[:, 0], velocity=5.0)
    ctrl = TwoStageController()
    batch = ctrl.simulate_batch(init, t, rx, ry, rh, 30)
    assert batch.x.shape == (4, 31)
    for i in range(4):
        single = ctrl.simulate_batch(init.index(i), t, rx[i : i + 1], ry[i : i + 1], rh[i : i + 1], 30)
        for f in ("x", "y", "heading", "velocity", "acceleration", "steering_angle", "yaw_rate"):
            np.testing.assert_allclose(getattr(single, f)[0], getattr(batch, f)[i], rtol=1e-10, atol=1e-10)
        # step() with the same (fixed) trajectory gives the same states
        traj = Trajectory(t, rx[i], ry[i], rh[i], np.zeros(41), np.zeros(41))
        s = init.index(i)
        for j in range(30):
            s = ctrl.step(s, traj, now_s=j * 0.1, dt=0.1)
        assert s.x[0] == pytest.approx(batch.x[i, -1], abs=1e-9)
        assert s.heading[0] == pytest.approx(batch.heading[i, -1], abs=1e-9)
    # a single initial state is shared by all references
    shared = ctrl.simulate_batch(init.index(0), t, rx, ry, rh, 5)
    assert shared.x.shape == (4, 6) and np.all(shared.x[:, 0] == init.x[0])


def test_rollout_equals_the_step_by_step_loop_exactly() -> None:
    """simulate_batch (all control times interpolated at once, bare-array steps) gives bit for bit the states
    of the plain loop of track_with_profiles + propagate, with a start that is not on the reference grid."""
    rng = np.random.default_rng(11)
    refs = [_random_reference(rng, 81) for _ in range(7)]
    t = refs[0][0] + 0.037
    rx, ry, rh = (np.stack([r[k] for r in refs]) for k in (1, 2, 3))
    init = BicycleState.from_arrays(
        x=rx[:, 0] + 0.4,
        y=ry[:, 0] - 0.2,
        heading=rh[:, 0] + 0.05,
        velocity=rng.uniform(0.0, 12.0, 7),
        acceleration=0.5,
        steering_angle=0.02,
    )
    ctrl = TwoStageController()
    roll = ctrl.simulate_batch(init, t, rx, ry, rh, 40, 0.1)
    profiles = ctrl.tracker.fit_reference(t, rx, ry, rh)
    s = init
    for i in range(40):
        accel, rate = ctrl.tracker.track_with_profiles(s, profiles, float(t[0]) + i * 0.1)
        s = ctrl.bicycle.propagate(s, accel, rate, 0.1)
        for f in ("x", "y", "heading", "velocity", "acceleration", "steering_angle", "yaw_rate"):
            assert np.array_equal(getattr(roll, f)[:, i + 1], getattr(s, f)), (f, i)


def test_rollout_raises_on_a_non_finite_state() -> None:
    t = np.arange(41) * 0.1
    x = np.stack([5.0 * t, 5.0 * t])
    zeros = np.zeros_like(x)
    init = BicycleState.from_arrays(x=[0.0, 0.0], y=0.0, heading=0.0, velocity=[5.0, 1e308])
    with np.errstate(all="ignore"), pytest.raises(ValueError, match="non-finite"):
        TwoStageController().simulate_batch(init, t, x, zeros, zeros, 10)


def test_reference_resampling_of_coarse_trajectories() -> None:
    """A 0.5 s-sampled straight reference gives the same commands as the 0.1 s one."""
    fine = np.arange(81) * 0.1
    coarse = np.arange(17) * 0.5
    tracker = LQRTracker()
    s = BicycleState.from_arrays(x=0.0, y=0.3, heading=0.0, velocity=4.0)
    a1, u1 = tracker.track(s, fine, (5 * fine)[None], np.zeros((1, 81)), np.zeros((1, 81)), 0.0)
    a2, u2 = tracker.track(s, coarse, (5 * coarse)[None], np.zeros((1, 17)), np.zeros((1, 17)), 0.0)
    assert a1[0] == pytest.approx(a2[0], rel=1e-6)
    assert u1[0] == pytest.approx(u2[0], rel=1e-6)


def test_bad_references_raise() -> None:
    tracker = LQRTracker()
    s = BicycleState.from_arrays(x=0.0, y=0.0, heading=0.0, velocity=1.0)
    t = np.arange(5) * 0.1
    with pytest.raises(TrackerInputError, match="non-finite"):
        tracker.track(s, t, np.array([[0, 1, np.nan, 3, 4.0]]), np.zeros((1, 5)), np.zeros((1, 5)), 0.0)
    with pytest.raises(TrackerInputError, match="shape|must be"):
        tracker.track(s, t, np.zeros((1, 4)), np.zeros((1, 5)), np.zeros((1, 5)), 0.0)
    with pytest.raises(TrackerInputError, match="spans"):
        tracker.track(s, np.array([0.0, 0.05]), np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), 0.0)
    with pytest.raises(TrackerInputError, match="increasing"):
        tracker.track(s, np.array([0.0, 0.2, 0.1]), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), 0.0)
    with pytest.raises(ValueError):
        LQRTrackerParameters(tracking_horizon=0)
    with pytest.raises(ValueError):
        LQRTrackerParameters(q_lateral=(1.0, -1.0, 0.0))


# ---------------------------------------------------------------------------------------------- devkit pins
def test_hand_computed_single_step_straight_offset() -> None:
    """Straight 5 m/s reference along +x, ego 0.5 m left of it, heading 0, steering 0 (devkit defaults).

    The fit is exact (v = 5, kappa = 0), so a = 0. With v constant the rollout gives
    b_steer = N dt = 1, b_head = v dt^2 / L * sum_k k = 2.25 / L, b_lat = v^2 dt^3 / L * sum_k k (k - 1) / 2
    = 3 / L, z = (0.5, 0, 0), and u = -q1 b_lat 0.5 / (q1 b_lat^2 + q2 b_head^2 + q3 b_steer^2 + r).
    """
    t = np.arange(81) * 0.1
    s = BicycleState.from_arrays(x=0.0, y=0.5, heading=0.0, velocity=5.0)
    a, u = LQRTracker().track(s, t, (5.0 * t)[None], np.zeros((1, 81)), np.zeros((1, 81)), 0.0)
    b_lat, b_head = 3.0 / 3.089, 2.25 / 3.089
    u_hand = -(b_lat * 0.5) / (b_lat**2 + 10.0 * b_head**2 + 0.0 + 1.0)
    assert u_hand == pytest.approx(-0.0669901, abs=1e-6)
    assert a[0] == pytest.approx(0.0, abs=1e-9)
    assert u[0] == pytest.approx(u_hand, rel=1e-9)
    # motion model: x/y/heading with the previous speed / heading / steering, steering gets 2/3 of dt u
    plan = Trajectory(t, 5.0 * t, np.zeros(81), np.zeros(81), np.full(81, 5.0), np.zeros(81))
    nxt = TwoStageController().step(s, plan)
    assert nxt.x[0] == pytest.approx(0.5)
    assert nxt.y[0] == pytest.approx(0.5)
    assert nxt.heading[0] == 0.0
    assert nxt.steering_angle[0] == pytest.approx(0.1 / 0.15 * 0.1 * u_hand, rel=1e-9)
    assert nxt.yaw_rate[0] == pytest.approx(5.0 * np.tan(nxt.steering_angle[0]) / 3.089, rel=1e-12)


def test_reference_grid_includes_an_aligned_end_sample() -> None:
    """As the devkit: arange(start, end, dt) in microseconds plus the end when it lies on the grid."""
    tracker = LQRTracker()
    t = np.arange(81) * 0.1  # 8.0 s: 81 poses, 80 fitted samples
    x = np.where(t < 7.95, 5.0 * t, 5.0 * 7.9 + 1.0)  # the last 0.1 s moves 1 m (10 m/s)
    prof = tracker.fit_reference(t, x, np.zeros(81), np.zeros(81))
    assert prof.grid_time_s.shape == (80,)
    assert prof.velocity[0, -1] > 6.0  # the last displacement is fitted (excluding it gives 5.0)
    t2 = np.append(np.arange(80) * 0.1, 7.95)  # 7.95 s: the end is not on the grid -> 80 poses, 79 samples
    prof2 = tracker.fit_reference(t2, 5.0 * t2, np.zeros(81), np.zeros(81))
    assert prof2.grid_time_s.shape == (79,)
    assert tracker.fit_reference([0.0, 0.1], [0.0, 0.5], [0.0, 0.0], [0.0, 0.0]).velocity[0, 0] == pytest.approx(5.0)


def _junction_turn(radius: float, speed: float, clothoid: float, dt: float = 0.1) -> tuple[np.ndarray, ...]:
    """Recorded path at constant speed: 25 m straight, clothoid in, arc, clothoid out (90 deg left), straight."""
    pre, post = 25.0, 8.0 * speed + 60.0
    arc = np.pi / 2 * radius - clothoid
    ds = 0.01
    s = np.arange(0.0, pre + 2 * clothoid + arc + post, ds)
    a, b = pre, pre + clothoid
    c, d = b + arc, b + arc + clothoid
    kappa = np.interp(s, [0.0, a, b, c, d, s[-1]], [0.0, 0.0, 1 / radius, 1 / radius, 0.0, 0.0])
    h = np.concatenate([[0.0], np.cumsum(kappa[:-1] * ds)])
    x = np.concatenate([[0.0], np.cumsum(np.cos(h[:-1]) * ds)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(h[:-1]) * ds)])
    t = np.arange(0.0, s[-1] / speed, dt)
    st = speed * t
    return t, np.interp(st, s, x), np.interp(st, s, y), np.interp(st, s, h)


def _log_replay_lateral_error(radius: float, speed: float, clothoid: float) -> np.ndarray:
    """Signed lateral error to the recorded pose, replanning the recorded 8 s future every 0.1 s (log replay)."""
    t, x, y, h = _junction_turn(radius, speed, clothoid)
    ctrl = TwoStageController()
    s = BicycleState.from_arrays(x=x[0], y=y[0], heading=h[0], velocity=speed)
    lat = []
    for k in range(len(t) - 81):
        sl = slice(k, k + 81)
        traj = Trajectory(t[sl] - t[k], x[sl], y[sl], h[sl], np.full(81, speed), np.zeros(81))
        s = ctrl.step(s, traj, 0.0, 0.1)
        ex, ey = s.x[0] - x[k + 1], s.y[0] - y[k + 1]
        lat.append(-ex * np.sin(h[k + 1]) + ey * np.cos(h[k + 1]))
    return np.array(lat)


@pytest.mark.parametrize(
    ("radius", "speed", "clothoid", "lo", "hi"),
    [(12.0, 6.0, 5.0, 0.70, 0.78), (20.0, 5.0, 10.0, 0.31, 0.38), (8.0, 5.0, 5.0, 0.79, 0.87)],
)
def test_junction_turn_log_replay_lateral_error_is_devkit_like(
    radius: float, speed: float, clothoid: float, lo: float, hi: float
) -> None:
    """Characterises the devkit LQR (verified against a literal transcription of nuplan-devkit): in a replanned
    log replay of a 90 deg junction turn the ego swings outwards on entry and inwards on exit, 0.3-0.9 m here,
    then settles back on the path. Values pinned: a change in the tracker or motion model moves them."""
    lat = _log_replay_lateral_error(radius, speed, clothoid)
    assert lo < np.abs(lat).max() < hi
    # left turn: first to the right (outside) on entry, then to the left (inside) on exit
    assert lat.min() < -0.2 and lat.max() > 0.1
    assert int(np.argmin(lat)) < int(np.argmax(lat))
    assert np.abs(lat[-20:]).max() < 0.05  # settled on the straight after the turn
