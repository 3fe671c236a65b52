"""Comfort signals and bounds (devkit Savitzky-Golay settings), analytic signals just inside / outside."""

import numpy as np
import pytest
from handbuilt import ego_states
from scipy.signal import savgol_filter

from gcpgp_opt.metrics.comfort import (
    COMFORT_BOUNDS,
    ComfortInputError,
    comfort_signals,
    comfort_signals_from_arrays,
    comfort_within_bounds,
    is_comfortable,
    savgol_operator,
)
from gcpgp_opt.types import VehicleParameters

P = VehicleParameters()
D = P.rear_axle_to_center


def _flags(t, heading=0.0, acc=0.0, lat=0.0, yaw_rate=0.0):
    ego = ego_states(t, 0.0, 0.0, heading, 10.0, acc, lat, yaw_rate)
    sig = comfort_signals(ego, P)
    return sig, comfort_within_bounds(sig)


T150 = np.arange(150) * 0.1


@pytest.mark.parametrize(("acc", "ok"), [(2.39, True), (2.41, False), (-4.04, True), (-4.06, False)])
def test_lon_acceleration_bounds(acc: float, ok: bool) -> None:
    sig, flags = _flags(T150, acc=acc)
    np.testing.assert_allclose(sig["lon_acceleration"], acc, atol=1e-8)
    assert flags["lon_acceleration"] == ok
    assert bool(is_comfortable(sig)) == ok


@pytest.mark.parametrize(("lat", "ok"), [(4.88, True), (4.90, False), (-4.90, False)])
def test_lat_acceleration_bound(lat: float, ok: bool) -> None:
    _, flags = _flags(T150, lat=lat)
    assert flags["lat_acceleration"] == ok


@pytest.mark.parametrize(("jerk", "ok"), [(4.12, True), (4.14, False)])
def test_lon_jerk_bound(jerk: float, ok: bool) -> None:
    # 8 samples: the (clipped) windows span the whole series, so the interp-mode fit is exact for a ramp
    t = np.arange(8) * 0.1
    sig, flags = _flags(t, acc=-2.0 + jerk * t)
    np.testing.assert_allclose(sig["lon_acceleration"], -2.0 + jerk * t, atol=1e-8)
    np.testing.assert_allclose(sig["lon_jerk"], jerk, atol=1e-7)
    assert flags["lon_jerk"] == ok


def test_even_acceleration_window_artefact_is_reproduced() -> None:
    # SciPy's even window (8) fits half a sample off-centre inside the series but not at the interp edges;
    # the devkit inherits the step this leaves, so a long 4.12 m/s^3 ramp peaks above 4.13 m/s^3.
    t = np.arange(100) * 0.1
    sig, flags = _flags(t, acc=np.clip(4.12 * (t - 3.0), 0.0, 4.12 * 3.0))
    assert 4.13 < sig["lon_jerk"].max() < 4.16
    assert not flags["lon_jerk"]


@pytest.mark.parametrize(("jerk", "ok"), [(8.36, True), (8.38, False)])
def test_jerk_magnitude_bound(jerk: float, ok: bool) -> None:
    # lateral ramp: |a| = lateral acceleration (positive), so the magnitude jerk is the ramp slope
    t = np.arange(6) * 0.1
    sig, flags = _flags(t, lat=0.1 + jerk * t)
    np.testing.assert_allclose(sig["jerk"], jerk, atol=1e-7)
    assert flags["jerk"] == ok
    assert flags["lon_jerk"] and flags["lat_acceleration"]


@pytest.mark.parametrize(("rate", "ok"), [(0.94, True), (0.96, False)])
def test_yaw_rate_bound(rate: float, ok: bool) -> None:
    t = np.arange(40) * 0.1
    sig, flags = _flags(t, heading=np.angle(np.exp(1j * rate * t)))  # wrapped headings are unwrapped
    np.testing.assert_allclose(sig["yaw_rate"], rate, atol=1e-7)
    assert flags["yaw_rate"] == ok


@pytest.mark.parametrize(("alpha", "ok"), [(1.92, True), (1.94, False)])
def test_yaw_acceleration_bound(alpha: float, ok: bool) -> None:
    t = np.arange(5) * 0.1
    sig, flags = _flags(t, heading=0.5 * alpha * t**2)
    np.testing.assert_allclose(sig["yaw_acceleration"], alpha, atol=1e-6)
    assert flags["yaw_acceleration"] == ok
    assert flags["yaw_rate"]


def test_centre_acceleration_adds_d_omega_squared_on_x() -> None:
    omega = 0.5
    t = np.arange(30) * 0.1
    sig, _ = _flags(t, heading=omega * t, acc=0.3, yaw_rate=omega)
    np.testing.assert_allclose(sig["lon_acceleration"], 0.3 + D * omega**2, atol=1e-8)
    np.testing.assert_allclose(sig["lat_acceleration"], 0.0, atol=1e-12)


def test_matches_direct_scipy_calls_on_a_random_series() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(60) * 0.1
    acc = rng.normal(0, 1, 60)
    head = np.cumsum(rng.normal(0, 0.02, 60))
    sig = comfort_signals_from_arrays(t, head, acc, np.zeros(60), np.zeros(60), D)
    lon = np.round(savgol_filter(acc, 8, 2), 8)
    np.testing.assert_array_equal(sig["lon_acceleration"], lon)
    np.testing.assert_array_equal(sig["lon_jerk"], np.round(savgol_filter(lon, 15, 2, deriv=1, delta=0.1), 8))
    mag = np.round(savgol_filter(np.abs(acc), 8, 2), 8)
    np.testing.assert_array_equal(sig["jerk"], np.round(savgol_filter(mag, 15, 2, deriv=1, delta=0.1), 8))
    np.testing.assert_array_equal(sig["yaw_rate"], np.round(savgol_filter(head, 5, 2, deriv=1, delta=0.1), 8))
    np.testing.assert_array_equal(sig["yaw_acceleration"], np.round(savgol_filter(head, 5, 3, deriv=2, delta=0.1), 8))


def test_batch_equals_rows_and_short_series_raise() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(40) * 0.1
    acc = rng.normal(0, 1, (3, 40))
    head = np.cumsum(rng.normal(0, 0.05, (3, 40)), axis=-1)
    batch = comfort_signals_from_arrays(t, head, acc, np.zeros((3, 40)), np.zeros((3, 40)), D)
    assert is_comfortable(batch).shape == (3,)
    for b in range(3):
        row = comfort_signals_from_arrays(t, head[b], acc[b], np.zeros(40), np.zeros(40), D)
        for k in COMFORT_BOUNDS:
            np.testing.assert_array_equal(batch[k][b], row[k])
    with pytest.raises(ComfortInputError):
        comfort_signals_from_arrays(t[:3], head[0, :3], acc[0, :3], np.zeros(3), np.zeros(3), D)
    with pytest.raises(ComfortInputError):
        comfort_signals_from_arrays(np.zeros(10), np.zeros(10), np.zeros(10), np.zeros(10), np.zeros(10), D)


@pytest.mark.parametrize(
    ("n", "window", "order", "deriv"), [(41, 8, 2, 0), (41, 15, 2, 1), (5, 5, 3, 2), (150, 5, 2, 1)]
)
def test_savgol_operator_is_scipys_filter(n: int, window: int, order: int, deriv: int) -> None:
    """The cached matrix of the signal extraction equals SciPy's 'interp' filter, edges included."""
    y = np.random.default_rng(n + deriv).normal(scale=5.0, size=(6, n))
    expected = savgol_filter(y, window, order, deriv=deriv, delta=0.1, axis=-1)
    np.testing.assert_allclose(y @ savgol_operator(n, window, order, deriv, 0.1), expected, rtol=0, atol=1e-12)
    assert savgol_operator(n, window, order, deriv, 0.1) is savgol_operator(n, window, order, deriv, 0.1)
