"""Kinematic bicycle: analytic cases, lags, clipping, the lateral-acceleration quirk, batching."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcpgp_opt.sim.bicycle import BicycleState, KinematicBicycle
from gcpgp_opt.types import EgoStates, VehicleParameters

L = VehicleParameters().wheel_base


def _state(**kw: float) -> BicycleState:
    base = {"x": 0.0, "y": 0.0, "heading": 0.0, "velocity": 0.0}
    base.update(kw)
    return BicycleState.from_arrays(**base)


def test_straight_line_constant_speed() -> None:
    bike = KinematicBicycle()
    s = _state(x=1.0, y=2.0, heading=0.3, velocity=7.0)
    for _ in range(50):
        s = bike.propagate(s, 0.0, 0.0, 0.1)
    assert s.x[0] == pytest.approx(1.0 + 35.0 * np.cos(0.3), abs=1e-9)
    assert s.y[0] == pytest.approx(2.0 + 35.0 * np.sin(0.3), abs=1e-9)
    assert s.heading[0] == pytest.approx(0.3)
    assert s.velocity[0] == pytest.approx(7.0)
    assert s.yaw_rate[0] == 0.0


@pytest.mark.parametrize("delta", [0.05, 0.2, -0.4])
def test_constant_steering_traces_circle_of_radius_l_over_tan_delta(delta: float) -> None:
    bike = KinematicBicycle()
    v, dt = 5.0, 0.01
    s = _state(velocity=v, steering_angle=delta)
    pts = []
    for _ in range(2000):
        s = bike.propagate(s, 0.0, 0.0, dt)
        pts.append((s.x[0], s.y[0]))
        assert s.steering_angle[0] == pytest.approx(delta)
    p = np.array(pts)
    # algebraic circle fit
    a = np.c_[2 * p, np.ones(len(p))]
    sol, *_ = np.linalg.lstsq(a, (p**2).sum(1), rcond=None)
    radius = np.sqrt(sol[2] + sol[0] ** 2 + sol[1] ** 2)
    expected = L / np.tan(abs(delta))
    assert radius == pytest.approx(expected, rel=2e-3)
    assert s.yaw_rate[0] == pytest.approx(v * np.tan(delta) / L)


def test_acceleration_lag_is_first_order_with_tau_0_2() -> None:
    bike = KinematicBicycle()
    dt = 0.1
    s = _state(velocity=3.0)
    alpha = dt / (dt + 0.2)
    v_expected = 3.0
    for k in range(1, 30):
        s = bike.propagate(s, 2.0, 0.0, dt)
        a_k = 2.0 * (1.0 - (1.0 - alpha) ** k)
        assert s.acceleration[0] == pytest.approx(a_k)
        v_expected += a_k * dt
        assert s.velocity[0] == pytest.approx(v_expected)
    assert s.acceleration[0] == pytest.approx(2.0, abs=1e-4)


def test_steering_lag_with_tau_0_05_and_clip() -> None:
    bike = KinematicBicycle()
    dt = 0.1
    alpha = dt / (dt + 0.05)
    s = _state(velocity=1.0)
    s1 = bike.propagate(s, 0.0, 0.3, dt)
    assert s1.steering_angle[0] == pytest.approx(alpha * dt * 0.3)
    # heading uses the steering angle *before* the step
    assert s1.heading[0] == 0.0
    s2 = bike.propagate(s1, 0.0, 0.3, dt)
    assert s2.heading[0] == pytest.approx(1.0 * np.tan(s1.steering_angle[0]) / L * dt)
    # clip at +-pi/3
    s3 = _state(velocity=1.0, steering_angle=1.0)
    for _ in range(20):
        s3 = bike.propagate(s3, 0.0, 5.0, dt)
    assert s3.steering_angle[0] == pytest.approx(np.pi / 3)
    s4 = bike.propagate(_state(steering_angle=-1.04), 0.0, -5.0, dt)
    assert s4.steering_angle[0] == pytest.approx(-np.pi / 3)


def test_heading_is_wrapped() -> None:
    bike = KinematicBicycle()
    s = _state(heading=np.pi - 0.01, velocity=10.0, steering_angle=0.5)
    s = bike.propagate(s, 0.0, 0.0, 0.1)
    assert -np.pi <= s.heading[0] < np.pi
    assert s.heading[0] < 0


def test_to_ego_states_has_zero_lateral_acceleration_quirk() -> None:
    bike = KinematicBicycle()
    s = bike.propagate(_state(velocity=10.0, steering_angle=0.2), 1.0, 0.1, 0.1)
    ego = s.to_ego_states(0.1)
    assert isinstance(ego, EgoStates)
    assert ego.lateral_acceleration[0] == 0.0 and ego.lateral_velocity[0] == 0.0
    assert ego.yaw_rate[0] != 0.0
    back = BicycleState.from_ego_states(ego)
    for f in ("x", "y", "heading", "velocity", "acceleration", "steering_angle", "yaw_rate"):
        assert np.array_equal(getattr(back, f), getattr(s, f))


def test_validation() -> None:
    with pytest.raises(ValueError, match="shape"):
        BicycleState(*(np.zeros(2),) * 6, np.zeros(3))
    with pytest.raises(ValueError, match="non-finite"):
        BicycleState.from_arrays(x=np.nan, y=0.0, heading=0.0, velocity=0.0)
    with pytest.raises(ValueError):
        KinematicBicycle(max_steering_angle=2.0)
    with pytest.raises(ValueError):
        KinematicBicycle().propagate(_state(), 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="broadcast"):
        BicycleState.from_arrays(x=[0.0, 1.0], y=0.0, heading=0.0, velocity=0.0).broadcast_to(3)


finite = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(
            finite,
            finite,
            st.floats(-3.1, 3.1),
            st.floats(0, 30),
            st.floats(-4, 3),
            st.floats(-1, 1),
            st.floats(-5, 5),
            st.floats(-1, 1),
        ),
        min_size=1,
        max_size=6,
    )
)
def test_batched_equals_per_element(rows: list[tuple[float, ...]]) -> None:
    bike = KinematicBicycle()
    arr = np.array(rows)
    batch = BicycleState.from_arrays(
        x=arr[:, 0],
        y=arr[:, 1],
        heading=arr[:, 2],
        velocity=arr[:, 3],
        acceleration=arr[:, 4],
        steering_angle=arr[:, 5],
    )
    out = bike.propagate(batch, arr[:, 6], arr[:, 7], 0.1)
    for i in range(len(rows)):
        single = bike.propagate(batch.index(i), arr[i, 6], arr[i, 7], 0.1)
        for f in ("x", "y", "heading", "velocity", "acceleration", "steering_angle", "yaw_rate"):
            assert getattr(single, f)[0] == getattr(out, f)[i]


def test_hand_computed_step_uses_previous_speed_heading_and_steering() -> None:
    """devkit ``propagate_state``: lags first, then Euler with the *previous* v, heading and steering angle;
    v integrates the lagged acceleration; yaw rate from the *new* v and steering; stored accel = lagged."""
    bike = KinematicBicycle()
    s = BicycleState.from_arrays(
        x=1.0, y=2.0, heading=0.3, velocity=4.0, acceleration=1.0, steering_angle=0.1, yaw_rate=0.0
    )
    n = bike.propagate(s, 3.0, -0.6, 0.1)
    a_lag = 1.0 + 0.1 / 0.3 * (3.0 - 1.0)  # 1.6667
    d_new = 0.1 + 0.1 / 0.15 * (0.1 * -0.6)  # 0.06
    assert n.acceleration[0] == pytest.approx(a_lag)
    assert n.velocity[0] == pytest.approx(4.0 + 0.1 * a_lag)
    assert n.x[0] == pytest.approx(1.0 + 4.0 * np.cos(0.3) * 0.1)
    assert n.y[0] == pytest.approx(2.0 + 4.0 * np.sin(0.3) * 0.1)
    assert n.heading[0] == pytest.approx(0.3 + 4.0 * np.tan(0.1) / L * 0.1)
    assert n.steering_angle[0] == pytest.approx(d_new)
    assert n.yaw_rate[0] == pytest.approx((4.0 + 0.1 * a_lag) * np.tan(d_new) / L)
