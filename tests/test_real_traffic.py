"""Real-traffic suite: track smoothing, the dev / eval split, recorded scenario types, resampling limits."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.comfort import comfort_signals_from_arrays
from gcpgp_opt.scenarios.real_traffic import (
    LEAD_RANGE_M,
    MOVING_MPS,
    STOPPED_MPS,
    classify_recorded,
    split_of,
)
from gcpgp_opt.scenarios.scenario import ScenarioType
from gcpgp_opt.scenarios.track_filter import TrackSmoothing, smooth_track
from gcpgp_opt.types import AgentTracks, AgentType

T = np.arange(80) * 0.1


# ------------------------------------------------------------------------------------------------ smoothing
def test_smoothing_keeps_a_straight_constant_speed_track() -> None:
    x, y = 3.0 + 12.0 * T, -2.0 + 5.0 * T
    sm = smooth_track(T, x, y, np.zeros_like(T), TrackSmoothing())
    assert sm is not None
    np.testing.assert_allclose(sm.x, x, atol=1e-6)
    np.testing.assert_allclose(sm.y, y, atol=1e-6)
    np.testing.assert_allclose(sm.speed, 13.0, atol=1e-5)
    np.testing.assert_allclose(sm.heading, np.arctan2(5.0, 12.0), atol=1e-6)
    np.testing.assert_allclose(sm.acceleration, 0.0, atol=1e-4)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), noise=st.floats(0.02, 0.15))
def test_smoothing_removes_position_noise_jerk_and_stays_close(seed: int, noise: float) -> None:
    """Noisy positions on a 20 m radius curve at 8 m/s: the smoothed track stays within a few noise levels of
    the true path and its longitudinal jerk is far below the raw finite-difference jerk."""
    rng = np.random.default_rng(seed)
    ang = 8.0 * T / 20.0
    tx, ty = 20.0 * np.sin(ang), 20.0 * (1 - np.cos(ang))
    x, y = tx + rng.normal(0, noise, T.shape), ty + rng.normal(0, noise, T.shape)
    sm = smooth_track(T, x, y, ang, TrackSmoothing())
    assert sm is not None
    err = np.hypot(sm.x - tx, sm.y - ty)
    assert float(np.sqrt(np.mean(err**2))) < 0.8 * noise + 0.01  # raw: sqrt(2) * noise; 1 cm for curve and ends
    inner = slice(5, -5)  # spline ends are less constrained
    np.testing.assert_allclose(sm.speed[inner], 8.0, atol=1.0)
    raw_jerk = np.abs(np.diff(np.hypot(np.diff(x), np.diff(y)) / 0.1, n=2) / 0.01)
    jerk = np.abs(np.gradient(sm.acceleration, T))
    assert jerk[inner].max() < 0.1 * raw_jerk.max()


def test_smoothing_makes_a_noisy_recording_comfortable() -> None:
    """The devkit's longitudinal jerk of a jittery constant-speed recording: raw (finite differences) fails the
    bound, smoothed passes."""
    rng = np.random.default_rng(0)
    x, y = 10.0 * T + rng.normal(0, 0.05, T.shape), rng.normal(0, 0.05, T.shape)
    zeros = np.zeros_like(T)
    raw_v = np.hypot(np.gradient(x, T), np.gradient(y, T))
    raw = comfort_signals_from_arrays(T, zeros, np.gradient(raw_v, T), zeros, zeros, 1.461)
    sm = smooth_track(T, x, y, zeros, TrackSmoothing())
    assert sm is not None
    smooth = comfort_signals_from_arrays(T, sm.heading, sm.acceleration, zeros, zeros, 1.461)
    assert np.abs(raw["lon_jerk"]).max() > 4.13
    assert np.abs(smooth["lon_jerk"]).max() < 4.13


def test_smoothing_holds_the_heading_of_a_stopped_vehicle() -> None:
    # drives east at 5 m/s for 3 s, then stands still with position jitter: the heading stays east
    rng = np.random.default_rng(1)
    x = np.where(T < 3.0, 5.0 * T, 15.0) + np.where(T >= 3.0, rng.normal(0, 0.03, T.shape), 0.0)
    y = np.where(T >= 3.0, rng.normal(0, 0.03, T.shape), 0.0)
    sm = smooth_track(T, x, y, np.zeros_like(T), TrackSmoothing())
    assert sm is not None
    stopped = sm.speed < TrackSmoothing().min_speed_mps
    assert stopped[-20:].all()
    np.testing.assert_allclose(sm.heading[stopped], sm.heading[~stopped][-1])
    # a track that never moves keeps the circular mean of its recorded heading (here across the +-pi seam)
    still = smooth_track(T, rng.normal(0, 0.02, T.shape), rng.normal(0, 0.02, T.shape),
                         np.full(T.shape, np.pi - 0.01), TrackSmoothing())  # fmt: skip
    assert still is not None
    np.testing.assert_allclose(np.abs(still.heading), np.pi - 0.01, atol=1e-9)


def test_smoothing_edge_cases() -> None:
    assert smooth_track(T[:4], T[:4], T[:4], T[:4], TrackSmoothing()) is None  # too short for a spline
    assert smooth_track(T, T, T, T, TrackSmoothing(lam=0.0)) is None  # lam 0: no smoothing
    with pytest.raises(ValueError, match="strictly increasing"):
        smooth_track(np.r_[T[:5], T[4:]], np.r_[T[:5], T[4:]], np.r_[T[:5], T[4:]], np.r_[T[:5], T[4:]],
                     TrackSmoothing())  # fmt: skip
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="lam"):
            TrackSmoothing(lam=bad)
    with pytest.raises(ValueError, match="min_speed"):
        TrackSmoothing(min_speed_mps=0.0)


# ------------------------------------------------------------------------------------------------ split
def test_split_is_by_file_name_and_deterministic() -> None:
    names = [f"NGSIM_US101_{i}.xml" for i in range(29)]
    parts = [split_of(n) for n in names]
    assert set(parts) == {"dev", "eval"}
    assert parts == [split_of(n) for n in names]
    assert split_of("/some/dir/NGSIM_US101_3.xml") == split_of("NGSIM_US101_3.xml") == split_of("x\\NGSIM_US101_3.xml")


# ------------------------------------------------------------------------------------------------ types
def _graph() -> LaneGraph:
    """Two parallel eastbound lanes a (right) / b (left) into a junction connector c (turning left, north),
    and a single-lane ramp r feeding lane a."""
    a = lane_from_centerline("a", straight((0, 0), (100, 0)), 3.5, left_neighbor="b", roadblock_id="rb_ab",
                             successors=("c",))  # fmt: skip
    b = lane_from_centerline("b", straight((0, 3.5), (100, 3.5)), 3.5, right_neighbor="a", roadblock_id="rb_ab")
    arc = np.stack([100 + 10 * np.sin(np.linspace(0, np.pi / 2, 12)), 10 - 10 * np.cos(np.linspace(0, np.pi / 2, 12))],
                   axis=1)  # fmt: skip
    c = lane_from_centerline("c", arc, 3.5, roadblock_id="rb_c", is_connector=True)
    r = lane_from_centerline("r", straight((-50, -10), (0, 0)), 3.5, roadblock_id="rb_r", successors=("a",))
    return LaneGraph(lanes=link_lanes({"a": a, "b": b, "c": c, "r": r}))


def _agents(lead_at: float | None) -> AgentTracks:
    ag = AgentTracks.empty(10)
    if lead_at is None:
        return ag
    one = np.ones((1, 10))
    return AgentTracks(track_id=np.array([1]), agent_type=np.array([int(AgentType.VEHICLE)]), x=lead_at * one,
                       y=0.0 * one, heading=0.0 * one, vx=5 * one, vy=0 * one, length=4.5 * one, width=1.8 * one,
                       valid=np.ones((1, 10), bool))  # fmt: skip


def _classify(lanes: list[str | None], heading: np.ndarray | None = None, speed: np.ndarray | None = None,
              lead_at: float | None = None) -> ScenarioType:  # fmt: skip
    n = len(lanes)
    h = np.zeros(n) if heading is None else heading
    v = np.full(n, 8.0) if speed is None else speed
    return classify_recorded(_graph(), lanes, h, v, _agents(lead_at), 0, (10.0, 0.0))


def test_junction_types_by_heading_change() -> None:
    assert _classify(["a", "c"], heading=np.array([0.0, 1.2])) is ScenarioType.STARTING_LEFT_TURN
    assert _classify(["a", "c"], heading=np.array([0.0, -1.2])) is ScenarioType.STARTING_RIGHT_TURN
    assert _classify(["a", "c"], heading=np.array([0.0, 0.5])) is ScenarioType.TRAVERSING_INTERSECTION


def test_merge_and_lane_change() -> None:
    assert _classify(["r", "a"]) is ScenarioType.MERGING
    assert _classify(["a", "a", "b"]) is ScenarioType.CHANGING_LANE
    assert _classify(["a", None, "a"]) is not ScenarioType.CHANGING_LANE


def test_speed_types_on_both_sides_of_the_thresholds() -> None:
    lanes: list[str | None] = ["a"] * 5
    go = np.array([0.0, 1.0, 2.0, MOVING_MPS + 0.1, 5.0])
    assert _classify(lanes, speed=go) is ScenarioType.STARTING_FROM_STANDSTILL
    assert _classify(lanes, speed=go + STOPPED_MPS) is not ScenarioType.STARTING_FROM_STANDSTILL
    stop = np.array([6.0, 3.0, STOPPED_MPS - 0.1, 2.0, 6.0])
    assert _classify(lanes, speed=stop) is ScenarioType.STOP_AND_GO
    assert _classify(lanes, speed=stop + 0.2) is not ScenarioType.STOP_AND_GO
    assert _classify(lanes, speed=np.full(5, MOVING_MPS - 0.1)) is ScenarioType.STATIONARY_IN_TRAFFIC


def test_lead_vehicle_range() -> None:
    lanes: list[str | None] = ["a"] * 5
    assert _classify(lanes, lead_at=10.0 + LEAD_RANGE_M - 1) is ScenarioType.FOLLOWING_LANE_WITH_LEAD
    assert _classify(lanes, lead_at=10.0 + LEAD_RANGE_M + 1) is ScenarioType.FOLLOWING_LANE
    assert _classify(lanes, lead_at=5.0) is ScenarioType.FOLLOWING_LANE  # behind the ego
    assert _classify(lanes) is ScenarioType.FOLLOWING_LANE


# ------------------------------------------------------------------------------------------------ files
def _with_dt(src: Path, dst: Path, dt: str) -> Path:
    text = src.read_text()
    dst.write_text(text.replace('timeStepSize="0.1"', f'timeStepSize="{dt}"', 1))
    return dst


def test_recording_steps_resampled_or_refused(tmp_path: Path) -> None:
    from gcpgp_opt.scenarios.commonroad import CommonRoadError, load_commonroad_scenario
    from tests.test_commonroad import write_synthetic_commonroad

    src = write_synthetic_commonroad(tmp_path / "ZAM_Synthetic-1.xml")
    base = load_commonroad_scenario(src, smoothing=None)
    coarse = load_commonroad_scenario(_with_dt(src, tmp_path / "coarse.xml", "0.2"), smoothing=None)
    # the same states 0.2 s apart: the ego drives 10 m/s -> 5 m/s over twice the time on the 0.1 s grid
    assert coarse.dt == base.dt == 0.1 and coarse.num_steps > base.num_steps
    np.testing.assert_allclose(np.diff(coarse.ego.x[:20]), 0.5, atol=1e-9)  # linear interpolation
    for bad in ("0.7", "0", "-0.1", "0.005"):
        with pytest.raises(CommonRoadError, match="cannot be resampled") as exc:
            load_commonroad_scenario(_with_dt(src, tmp_path / f"bad{bad}.xml", bad))
        assert f"bad{bad}.xml" in str(exc.value) and "\n" not in str(exc.value)


def test_scenario_records_split_and_smoothing(tmp_path: Path) -> None:
    from gcpgp_opt.scenarios.commonroad import load_commonroad_scenario, load_commonroad_scenarios
    from tests.test_commonroad import write_synthetic_commonroad

    src = write_synthetic_commonroad(tmp_path / "ZAM_Synthetic-1.xml")
    s = load_commonroad_scenario(src)
    assert s.metadata["split"] == split_of(src.name)
    assert s.metadata["track_smoothing"] == "smoothing_spline_lam0.1"
    assert load_commonroad_scenario(src, smoothing=None).metadata["track_smoothing"] == "none"
    other = "dev" if split_of(src.name) == "eval" else "eval"
    assert load_commonroad_scenarios(tmp_path, split=other)[0] == []
    assert len(load_commonroad_scenarios(tmp_path, split=split_of(src.name))[0]) == 1
    with pytest.raises(ValueError, match="split"):
        load_commonroad_scenarios(tmp_path, split="test")
    assert replace(s, metadata={}).scenario_type is s.scenario_type


@pytest.mark.shared_data
def test_shared_split_sizes(shared_data_dir: Path) -> None:
    """Both shared directories: every file in exactly one part; at least 300 eval egos in all."""
    from gcpgp_opt.scenarios.commonroad import load_commonroad_scenarios

    dirs = [shared_data_dir, shared_data_dir.parent / "commonroad-highway"]
    dirs = [d for d in dirs if d.is_dir()]
    scs, report = load_commonroad_scenarios(dirs, split="eval")
    assert not report.failed
    assert all(s.metadata["split"] == "eval" for s in scs)
    if len(dirs) == 2:
        assert len(scs) >= 300


def test_drivable_area_has_shoulders_and_junction_interiors(tmp_path: Path) -> None:
    """The synthetic T junction: 0.8 m beyond the outer lane edge is shoulder (drivable), 1.3 m is not; the inside
    of the right-turn connector's curve, 1.2 m from any lanelet, is junction interior (drivable)."""
    import shapely

    from gcpgp_opt.scenarios.commonroad import load_commonroad_map
    from tests.test_commonroad import write_synthetic_commonroad

    g = load_commonroad_map(write_synthetic_commonroad(tmp_path / "ZAM_Synthetic-1.xml"))
    lanes_only = shapely.union_all([ln.polygon for ln in g.lanes.values()] + list(g.intersections))

    def drivable(x: float, y: float) -> bool:
        return bool(g.drivable_area.covers(shapely.Point(x, y)))

    assert drivable(25.0, -1.75 - 0.8) and not lanes_only.covers(shapely.Point(25.0, -2.55))
    assert not drivable(25.0, -1.75 - 1.3)
    assert drivable(55.0, -5.0) and lanes_only.distance(shapely.Point(55.0, -5.0)) > 1.0


@pytest.mark.shared_data
def test_benchmark_names_files_without_a_usable_ego(tmp_path: Path, shared_data_dir: Path) -> None:
    """One usable file, one whose vehicles are all too short (USA_Lanker-1_4: no candidate) and one unreadable:
    the usable one is run, the other two are named in the run's notes (and the broken one in the dataset)."""
    import shutil

    from gcpgp_opt.benchmark.runner import BenchmarkConfig, load_scenarios

    for name in ("NGSIM_Peachtree_2.xml", "USA_Lanker-1_4_T-1.xml"):
        shutil.copy(shared_data_dir / name, tmp_path / name)
    (tmp_path / "broken.xml").write_text("<commonRoad><lanelet")
    cfg = BenchmarkConfig(planners=("idm",), scenario_dir=tmp_path, num_scenarios=3)
    scenarios, notes, dataset = load_scenarios(cfg)
    assert {s.metadata["file"] for s in scenarios} == {"NGSIM_Peachtree_2.xml"}
    assert any("USA_Lanker-1_4_T-1.xml: no usable ego" in n for n in notes)
    assert any("broken.xml" in n for n in notes) and dataset["files_failed"][0]["path"].endswith("broken.xml")
