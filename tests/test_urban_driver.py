"""Urban Driver: parameter counts, features (shapes, masks, radius, traffic lights, route lanes, errors),
network (determinism, batching, padding invariance), loss / overfit, checkpoints, planner and fallbacks."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.planners.base import PlannerInitialization, PlannerInput
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.predict.checkpoint import CheckpointError, CheckpointMeta
from gcpgp_opt.predict.urban_driver import checkpoint as udk
from gcpgp_opt.predict.urban_driver import config as udc
from gcpgp_opt.predict.urban_driver import features as udf
from gcpgp_opt.predict.urban_driver import loss as udl
from gcpgp_opt.predict.urban_driver import model as udm
from gcpgp_opt.predict.urban_driver import planner as udp
from gcpgp_opt.predict.urban_driver import train as udt
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.sim.simulator import check_trajectory
from gcpgp_opt.types import AgentTracks, EgoStates, TrafficLightStatus

TINY = udc.UrbanDriverConfig(embedding_dim=32, mlp_hidden=64, num_heads=4)
FCFG = udc.UrbanDriverFeatureConfig()


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _feats(scenario: Scenario, iteration: int, config: udc.UrbanDriverFeatureConfig = FCFG) -> udf.UrbanDriverFeatures:
    return udf.features_from_scenario(scenario, iteration, config)


def planner_input(scenario: Scenario, iteration: int, ego: EgoStates | None = None) -> PlannerInput:
    k = scenario.index_of_iteration(iteration)
    sl = slice(k - scenario.num_history, k + 1)
    hist = scenario.ego.slice(sl) if ego is None else ego
    agents = AgentTracks(
        track_id=scenario.agents.track_id,
        agent_type=scenario.agents.agent_type,
        **{
            f: getattr(scenario.agents, f)[:, sl] for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")
        },
    )
    return PlannerInput(iteration, iteration * 0.1, hist, agents, scenario.traffic_lights.at(k))


def _layer(f: udf.UrbanDriverFeatures, t: udc.PolylineType) -> tuple[np.ndarray, np.ndarray]:
    sl = f.map_types == int(t)
    return f.map[0, sl], f.map_valid[0, sl]


# ------------------------------------------------------------------ parameter counts
@pytest.mark.parametrize(
    ("name", "target"), [("urban-driver", 2_222_384), ("urban-driver-520k", 520_000), ("urban-driver-150k", 150_000)]
)
def test_preset_parameter_counts(name: str, target: int) -> None:
    cfg = udc.PRESETS[name]
    n = udm.count_parameters(udm.build_model(cfg))
    print(f"{name}: {n:,} parameters (d={cfg.embedding_dim}, h={cfg.mlp_hidden})")
    assert n == cfg.expected_parameters
    assert abs(n - target) <= 0.1 * target
    if name == "urban-driver":
        assert n == 2_222_384  # the devkit's count at its defaults


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="num_heads"):
        udc.UrbanDriverConfig(embedding_dim=30, num_heads=8)
    with pytest.raises(ValueError, match="num_future_poses"):
        udc.UrbanDriverConfig(num_future_poses=12)
    with pytest.raises(ValueError, match="past_num_poses"):
        udc.UrbanDriverFeatureConfig(past_num_poses=20)
    with pytest.raises(ValueError):
        udt.UrbanDriverTrainConfig(xy_loss="huber")


# ------------------------------------------------------------------ features
def test_feature_shapes_and_layout(small_scenario: Scenario) -> None:
    f = _feats(small_scenario, 0)
    assert f.ego.shape == (1, 20, 8) and f.agents.shape == (1, 30, 20, 8) and f.map.shape == (1, 160, 20, 8)
    assert f.num_polylines == 191
    types = f.polyline_types()
    assert types[0] == udc.PolylineType.EGO and np.all(types[1:31] == udc.PolylineType.VEHICLE)
    assert list(np.bincount(f.map_types, minlength=11)[[4, 5, 6, 7, 8, 9]]) == [30, 30, 30, 20, 20, 30]


def test_ego_polyline_newest_first(small_scenario: Scenario) -> None:
    f = _feats(small_scenario, 5)
    # ego drives +x at 8 m/s: frames at 0, -0.4, -0.8, -1.1, -1.5 s
    assert f.ego_valid[0].tolist() == [True] * 5 + [False] * 15
    assert np.allclose(f.ego[0, :5, 0], -8.0 * np.array([0.0, 0.4, 0.8, 1.1, 1.5]), atol=1e-4)
    assert np.allclose(f.ego[0, :5, 1:], 0.0, atol=1e-5)
    assert np.all(f.ego[0, 5:] == 0.0)


def test_agents_vehicles_only_with_kinematics(small_scenario: Scenario) -> None:
    f = _feats(small_scenario, 0)
    valid_agents = f.agents_valid[0].any(-1)
    assert valid_agents.tolist() == [True] + [False] * 29  # the cone (STATIC) is not a VEHICLE polyline
    a = f.agents[0, 0]
    # vehicle at x = 25 + 6 t, y = 3.5; ego at x = 10 + 8 t: at iteration 0 (t index 20 of the axis)
    t0 = float(small_scenario.ego.time_s[20] - small_scenario.ego.time_s[0])
    assert a[0, 0] == pytest.approx(25 + 6 * t0 - (10 + 8 * t0), abs=1e-4)
    assert a[0, 1] == pytest.approx(3.5, abs=1e-5)
    assert np.allclose(a[:5, 3], 6.0) and np.allclose(a[:5, 4], 0.0, atol=1e-6)  # ego-frame velocity
    assert np.allclose(a[:5, 6], 4.5) and np.allclose(a[:5, 7], 1.9)
    assert np.all(a[5:] == 0.0) and f.agents_valid[0, 0].tolist() == [True] * 5 + [False] * 15


def _ego_x(scenario: Scenario, iteration: int) -> float:
    return float(scenario.ego.x[scenario.index_of_iteration(iteration)])  # 26 + 0.8 * iteration


def test_map_elements_inside_radius_and_clipped(small_scenario: Scenario) -> None:
    f = _feats(small_scenario, 0)  # ego at x = 26, y = 0, heading 0
    pts = f.map[0][f.map_valid[0]]
    assert np.hypot(pts[:, 0], pts[:, 1]).max() <= FCFG.map_radius_m + FCFG.densify_step_m + 1e-4
    lanes, lv = _layer(f, udc.PolylineType.LANE)
    assert np.all(lv.all(-1) | ~lv.any(-1))  # a selected element has all 20 points
    # A0, B0 (x 0..50), A1, B1, R (start at x = 50, 24 m ahead); not A2/B2 (44 m), S (starts 35.4 m away), Z
    assert lv.any(-1).sum() == 5
    # nearest first: A0 (ego lane, y = 0, contains the ego) first, B0 (3.5 m) second
    assert np.allclose(lanes[0, :, 1], 0.0, atol=1e-6) and np.allclose(lanes[1, :, 1], 3.5, atol=1e-6)
    assert lanes[0, 0, 0] == pytest.approx(-26.0, abs=1e-4) and lanes[0, -1, 0] == pytest.approx(24.0, abs=1e-4)
    assert np.allclose(np.diff(lanes[0, :, 0]), 50.0 / 19, atol=1e-4)  # 20 points evenly by arc length
    # clipping: at the last iteration (ego x = 49.2) A2 (x 70 .. 120) is cut at the radius (+ one step)
    g = _feats(small_scenario, small_scenario.num_iterations - 1)
    gl, gv = _layer(g, udc.PolylineType.LANE)
    a2 = np.flatnonzero(gv.any(-1) & np.isclose(gl[:, 0, 1], 0.0, atol=1e-6) & np.isclose(gl[:, 0, 0], 20.8, atol=1e-3))
    assert len(a2) == 1
    assert 35.0 - 1e-4 <= gl[a2[0], -1, 0] <= 35.0 + FCFG.densify_step_m + 1e-4


@pytest.mark.parametrize(("radius", "present"), [(23.0, False), (24.0, True)])
def test_stop_line_radius_threshold(small_scenario: Scenario, radius: float, present: bool) -> None:
    # the stop polygon spans x = 49.5 .. 50 around y = 0; the ego (x = 26) is 23.5 m from it
    f = _feats(small_scenario, 0, dataclasses.replace(FCFG, map_radius_m=radius))
    pts, v = _layer(f, udc.PolylineType.STOP_LINE)
    assert v.any(-1).sum() == int(present)
    if present:
        assert np.isclose(pts[0, :, 0].min(), 23.5, atol=0.6)


@pytest.mark.parametrize(("radius", "present"), [(45.0, False), (47.0, True)])
def test_crosswalk_radius_threshold(small_scenario: Scenario, radius: float, present: bool) -> None:
    # the crosswalk spans x = 72 .. 75: 46 m ahead of the ego at iteration 0
    f = _feats(small_scenario, 0, dataclasses.replace(FCFG, map_radius_m=radius))
    _, v = _layer(f, udc.PolylineType.CROSSWALK)
    assert v.any(-1).sum() == int(present)


@pytest.mark.parametrize(("iteration", "status"), [(5, TrafficLightStatus.RED), (25, TrafficLightStatus.GREEN)])
def test_traffic_light_one_hot(small_scenario: Scenario, iteration: int, status: TrafficLightStatus) -> None:
    f = _feats(small_scenario, iteration)  # red for the first second, then green (A1 and R signalised)
    lanes, lv = _layer(f, udc.PolylineType.LANE)
    sel = lanes[lv.any(-1)]
    onehot = sel[:, 0, 2:6]
    assert np.all(onehot.sum(-1) == 1.0) and np.all(sel[..., 6:] == 0.0)
    start_x = sel[:, 0, 0] + _ego_x(small_scenario, iteration)
    at_junction = np.isclose(start_x, 50.0, atol=1e-3)
    signalised = at_junction & np.isclose(sel[:, 0, 1], 0.0, atol=1e-3)  # A1 and R start at (50, 0); B1 at y 3.5
    assert signalised.sum() == 2
    assert np.all(onehot[signalised].argmax(-1) == int(status))
    # lanes without a signal (A0, B0, B1, ...) are UNKNOWN, as in the devkit
    assert np.all(onehot[~signalised].argmax(-1) == int(TrafficLightStatus.UNKNOWN))


def test_route_lanes(small_scenario: Scenario) -> None:
    f = _feats(small_scenario, 25)  # ego at x = 46: A0 B0 A1 B1 R A2 B2 S within 35 m
    route, rv = _layer(f, udc.PolylineType.ROUTE_LANES)
    _, lv = _layer(f, udc.PolylineType.LANE)
    assert lv.any(-1).sum() == 8
    # route roadblocks in -> cs -> out: A0, B0, A1, B1, A2, B2 (not the right turn R nor S)
    assert rv.any(-1).sum() == 6
    assert np.all(route[rv][:, 2:] == 0.0)  # route lanes carry xy only
    ys = route[rv][:, 1]
    assert np.all(np.isclose(ys, 0.0, atol=1e-5) | np.isclose(ys, 3.5, atol=1e-5))


def test_target_from_expert_future(small_scenario: Scenario) -> None:
    f = _feats(small_scenario, 0)  # 29 more iterations + 21 future samples: 5.0 s recorded -> poses 0.5 .. 5 s
    assert f.target_valid[0].tolist() == [True] * 10 + [False] * 6
    assert np.allclose(f.target[0, :10, 0], 8.0 * 0.5 * np.arange(1, 11), atol=1e-4)
    assert np.allclose(f.target[0, :, 1:], 0.0, atol=1e-5) and np.all(f.target[0, 10:] == 0.0)
    # near the end of the scenario the 8 s future is not fully recorded (20 future samples = 2 s)
    g = _feats(small_scenario, small_scenario.num_iterations - 1)
    assert g.target_valid[0].sum() == 4 and not g.target_valid[0, 4:].any()
    assert np.all(g.target[0, 4:] == 0.0)


def test_feature_errors(small_scenario: Scenario, small_lane_graph: LaneGraph) -> None:
    inp = planner_input(small_scenario, 3)
    far = EgoStates.from_kinematics(
        inp.ego_history.time_s, inp.ego_history.x, inp.ego_history.y + 500.0, inp.ego_history.heading, np.full(21, 8.0)
    )
    with pytest.raises(udf.UrbanDriverFeatureError, match="no lane within 35 m"):
        udf.build_features(small_lane_graph, small_scenario.route, far, inp.agent_history, {}, FCFG)
    with pytest.raises(udf.UrbanDriverFeatureError, match="empty"):
        udf.build_features(
            small_lane_graph, small_scenario.route, inp.ego_history.slice(slice(0, 0)), inp.agent_history, {}, FCFG
        )
    with pytest.raises(udf.UrbanDriverFeatureError, match="time axis"):
        udf.build_features(
            small_lane_graph, small_scenario.route, inp.ego_history.slice(slice(1, None)), inp.agent_history, {}, FCFG
        )
    other = LaneGraph(lanes=dict(small_lane_graph.lanes), map_id="other")
    cache = udf.MapPolylineCache.build(other, FCFG.densify_step_m)
    with pytest.raises(udf.UrbanDriverFeatureError, match="does not belong"):
        udf.build_features(small_lane_graph, small_scenario.route, inp.ego_history, inp.agent_history, {}, FCFG, cache)


def test_features_concatenate_select_and_save(small_scenario: Scenario, tmp_path: Path) -> None:
    a, b = _feats(small_scenario, 0), _feats(small_scenario, 10)
    ab = udf.UrbanDriverFeatures.concatenate([a, b])
    assert ab.batch_size == 2 and np.array_equal(ab.select([1]).map, b.map)
    ab.save(tmp_path / "f.npz")
    back = udf.UrbanDriverFeatures.load(tmp_path / "f.npz")
    assert all(np.array_equal(getattr(back, f.name), getattr(ab, f.name)) for f in dataclasses.fields(ab))


def test_build_dataset_cache(small_scenario: Scenario, tmp_path: Path) -> None:
    d1, info = udt.build_dataset([small_scenario], FCFG, every=10, cache_dir=tmp_path)
    assert d1.batch_size == 3 and info.num_samples == 3 and not info.skipped
    assert len(list(tmp_path.glob("ud-*.npz"))) == 1
    d2, _ = udt.build_dataset([small_scenario], FCFG, every=10, cache_dir=tmp_path)
    assert np.array_equal(d1.map, d2.map) and np.array_equal(d1.target, d2.target)


# ------------------------------------------------------------------ network
def test_init_is_seeded_and_leaves_global_rng_alone(small_scenario: Scenario) -> None:
    state = torch.random.get_rng_state()
    m1 = udm.init_model(TINY, torch.Generator().manual_seed(3))
    m2 = udm.init_model(TINY, torch.Generator().manual_seed(3))
    m3 = udm.init_model(TINY, torch.Generator().manual_seed(4))
    assert torch.equal(torch.random.get_rng_state(), state)
    b = _feats(small_scenario, 0).to_torch()
    with torch.no_grad():
        o1, o2, o3 = m1.eval()(b), m2.eval()(b), m3.eval()(b)
    assert o1.shape == (1, 16, 3) and torch.equal(o1, o2) and not torch.equal(o1, o3)


def test_batched_forward_equals_single_and_ignores_padding(small_scenario: Scenario) -> None:
    model = udm.init_model(TINY, torch.Generator().manual_seed(0)).eval()
    a, b = _feats(small_scenario, 0), _feats(small_scenario, 12)
    ab = udf.UrbanDriverFeatures.concatenate([a, b])
    with torch.no_grad():
        out = model(ab.to_torch())
        oa, ob = model(a.to_torch()), model(b.to_torch())
        assert torch.allclose(out[0], oa[0], atol=1e-5) and torch.allclose(out[1], ob[0], atol=1e-5)
        # garbage in invalid slots must not change anything
        noisy = dataclasses.replace(
            a,
            agents=np.where(a.agents_valid[..., None], a.agents, np.float32(1e3)).astype(np.float32),
            map=np.where(a.map_valid[..., None], a.map, np.float32(-7e2)).astype(np.float32),
        )
        assert torch.allclose(model(noisy.to_torch()), oa, atol=1e-5)
        # ... while a valid agent does
        moved = a.agents.copy()
        moved[0, 0, :5, 1] += 2.0
        assert not torch.allclose(model(dataclasses.replace(a, agents=moved).to_torch()), oa, atol=1e-4)


def test_loss_masks_invalid_targets(small_scenario: Scenario) -> None:
    b = _feats(small_scenario, small_scenario.num_iterations - 1).to_torch()  # 4 of 16 targets valid
    pred = b.target.clone()
    pred[:, 4:] += 100.0  # errors only at invalid poses
    res = udl.imitation_loss(pred, b)
    assert float(res["loss"]) == pytest.approx(0.0, abs=1e-6) and float(res["fde"]) == pytest.approx(0.0, abs=1e-5)
    pred[:, 0, 0] += 2.0
    res = udl.imitation_loss(pred, b, xy_loss="l1")
    assert float(res["xy"]) == pytest.approx(2.0 / 2 / 4, rel=1e-5)  # mean over x, y and the 4 valid poses
    # heading error is wrapped: 2 pi - 0.1 counts as 0.1
    pred2 = b.target.clone()
    pred2[:, :4, 2] += 2 * np.pi - 0.1
    assert float(udl.imitation_loss(pred2, b)["heading"]) == pytest.approx(0.1, abs=1e-4)


def test_tiny_overfit_and_deterministic_fit(small_scenario: Scenario, tmp_path: Path) -> None:
    data, _ = udt.build_dataset([small_scenario], FCFG, every=10)
    cfg = udt.UrbanDriverTrainConfig(max_steps=120, batch_size=3, lr=3e-3, eval_every=60, agent_dropout=0.0)
    model = udm.init_model(TINY, torch.Generator().manual_seed(0))
    before = udt.evaluate(model, data)["ade"]
    res = udt.fit(model, FCFG, data, data, cfg, tmp_path / "a", CheckpointMeta(variant="tiny"), log=lambda _: None)
    assert res.steps == 120 and (tmp_path / "a" / "model.pt").is_file() and (tmp_path / "a" / "metrics.csv").is_file()
    print(f"overfit: val ADE {before:.2f} m -> {res.best_val_ade:.2f} m")
    assert res.best_val_ade < 0.2 * before
    # same seed, same data -> identical weights
    cfg2 = dataclasses.replace(cfg, max_steps=5, eval_every=5, agent_dropout=0.3)
    ws = []
    for run in ("b", "c"):
        m = udm.init_model(TINY, torch.Generator().manual_seed(0))
        udt.fit(m, FCFG, data, None, cfg2, tmp_path / run, CheckpointMeta(), log=lambda _: None)
        ws.append(torch.cat([p.detach().flatten() for p in m.parameters()]))
    assert torch.equal(ws[0], ws[1])


# ------------------------------------------------------------------ checkpoints
@pytest.fixture(scope="module")
def ckpt_150k(tmp_path_factory: pytest.TempPathFactory) -> Path:
    model = udm.init_model(udc.PRESETS["urban-driver-150k"], torch.Generator().manual_seed(0))
    path = tmp_path_factory.mktemp("ud") / "model.pt"
    udk.save_checkpoint(path, model, FCFG, CheckpointMeta(variant="urban-driver-150k", data_seed=1000))
    return path


def test_checkpoint_round_trip_and_float16(small_scenario: Scenario, tmp_path: Path, ckpt_150k: Path) -> None:
    ck = udk.load_checkpoint(ckpt_150k, expected_model_config=udc.PRESETS["urban-driver-150k"])
    assert ck.meta.data_seed == 1000 and ck.meta.num_parameters == 150_128 and ck.feature_config == FCFG
    ref = udm.init_model(udc.PRESETS["urban-driver-150k"], torch.Generator().manual_seed(0)).eval()
    b = _feats(small_scenario, 0).to_torch()
    with torch.no_grad():
        assert torch.equal(ck.model(b), ref(b))
    half = udk.save_checkpoint(tmp_path / "h.pt", ref, FCFG, CheckpointMeta(), storage_dtype="float16")
    assert half.stat().st_size < 0.6 * ckpt_150k.stat().st_size
    hk = udk.load_checkpoint(half)
    assert all(p.dtype == torch.float32 for p in hk.model.parameters())
    with torch.no_grad():
        assert torch.allclose(hk.model(b), ref(b), atol=0.05, rtol=0.01)


def test_checkpoint_mismatch_errors(tmp_path: Path, ckpt_150k: Path) -> None:
    with pytest.raises(CheckpointError, match="model config mismatch in embedding_dim, mlp_hidden"):
        udk.load_checkpoint(ckpt_150k, expected_model_config=udc.PRESETS["urban-driver"])
    with pytest.raises(CheckpointError, match="feature config mismatch in map_radius_m"):
        udk.load_checkpoint(ckpt_150k, expected_feature_config=dataclasses.replace(FCFG, map_radius_m=50.0))
    payload = torch.load(ckpt_150k, weights_only=True)
    payload["feature_version"] = "urban-driver-features-v0-old"
    torch.save(payload, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match="feature version"):
        udk.load_checkpoint(tmp_path / "old.pt")
    payload["format"] = "gcpgp-opt-pgp-checkpoint-v1"
    torch.save(payload, tmp_path / "pgp.pt")
    with pytest.raises(CheckpointError, match="not a gcpgp-opt-urban-driver"):
        udk.load_checkpoint(tmp_path / "pgp.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        udk.load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(FileNotFoundError):
        udk.load_checkpoint(tmp_path / "missing.pt")
    with pytest.raises(CheckpointError):  # the registry factory checks the preset
        udp.make_urban_driver(checkpoint=str(ckpt_150k))


# ------------------------------------------------------------------ planner
def _init(s: Scenario) -> PlannerInitialization:
    return PlannerInitialization(s.map, s.route, s.mission_goal, s.ego_params)


def test_planner_output_is_valid_trajectory(small_scenario: Scenario, ckpt_150k: Path) -> None:
    planner = build_planner("urban-driver-150k", checkpoint=str(ckpt_150k), seed=0)
    assert isinstance(planner, udp.UrbanDriverPlanner) and planner.name == "urban-driver-150k"
    planner.initialize(_init(small_scenario))
    inp = planner_input(small_scenario, 4)
    traj = planner.compute_planner_trajectory(inp)
    assert check_trajectory(traj) is None and traj.duration_s >= 8.0 - 1e-9
    assert np.allclose(np.diff(traj.time_s), 0.1)
    ego = inp.ego_state
    assert (traj.x[0], traj.y[0], traj.heading[0]) == pytest.approx((ego.x[0], ego.y[0], ego.heading[0]))
    rep = planner.step_report()
    assert rep["fallback.features"] == 0.0 and rep["fallback.model"] == 0.0
    assert rep["time_ms.features"] > 0 and rep["time_ms.model"] > 0
    # the model's waypoints are what the trajectory passes through (0.5 s -> index 5)
    pred = planner.predict(planner.features(inp))
    xy = udp.ego_to_map(pred[:, :2], float(ego.x[0]), float(ego.y[0]), float(ego.heading[0]))
    assert np.allclose(np.stack([traj.x[5::5][:16], traj.y[5::5][:16]], -1), xy, atol=1e-6)
    # deterministic
    traj2 = planner.compute_planner_trajectory(inp)
    assert np.array_equal(traj.x, traj2.x)


def test_planner_feature_fallback(small_scenario: Scenario, ckpt_150k: Path) -> None:
    planner = udp.make_urban_driver_150k(checkpoint=str(ckpt_150k))
    planner.initialize(_init(small_scenario))
    inp = planner_input(small_scenario, 3)
    h = inp.ego_history
    far = EgoStates.from_kinematics(h.time_s, h.x, h.y + 500.0, h.heading, np.full(len(h), 8.0))
    traj = planner.compute_planner_trajectory(dataclasses.replace(inp, ego_history=far))
    rep = planner.step_report()
    assert rep["fallback.features"] == 1.0 and rep["fallback.model"] == 0.0
    assert check_trajectory(traj) is None and traj.velocity[-1] == 0.0 and traj.y[0] == pytest.approx(far.y[-1])


def test_planner_model_fallback(small_scenario: Scenario, ckpt_150k: Path) -> None:
    planner = udp.make_urban_driver_150k(checkpoint=str(ckpt_150k))
    with torch.no_grad():
        last = planner.model.head[-1]
        assert isinstance(last, torch.nn.Linear)
        last.bias.fill_(float("nan"))
    planner.initialize(_init(small_scenario))
    inp = planner_input(small_scenario, 3)
    traj = planner.compute_planner_trajectory(inp)
    rep = planner.step_report()
    assert rep["fallback.model"] == 1.0 and rep["fallback.features"] == 0.0
    # braking along the route lane (A0, y = 0) from the current pose
    assert check_trajectory(traj) is None and np.allclose(traj.y, 0.0, atol=1e-6)
    assert np.all(np.diff(traj.velocity) <= 1e-12) and traj.velocity[-1] == 0.0


def test_planner_requires_initialize(small_scenario: Scenario, ckpt_150k: Path) -> None:
    planner = udp.make_urban_driver_150k(checkpoint=str(ckpt_150k))
    with pytest.raises(RuntimeError, match="initialize"):
        planner.compute_planner_trajectory(planner_input(small_scenario, 0))


@pytest.mark.parametrize("name", sorted(udc.PRESETS))
def test_committed_checkpoints_load_and_plan(name: str, small_scenario: Scenario) -> None:
    path = udp.CHECKPOINT_DIR / name / "model.pt"
    if not path.is_file():
        pytest.skip(f"{path} not trained")
    assert path.stat().st_size < 10 * 2**20
    planner = build_planner(name)  # default checkpoint path, preset config checked
    assert all(p.dtype == torch.float32 for p in planner.model.parameters())  # type: ignore[attr-defined]
    ck = udk.load_checkpoint(path)
    assert ck.meta.data_seed != 0 and ck.meta.num_parameters == udc.PRESETS[name].expected_parameters
    planner.initialize(_init(small_scenario))
    traj = planner.compute_planner_trajectory(planner_input(small_scenario, 2))
    assert check_trajectory(traj) is None and planner.step_report()["fallback.model"] == 0.0
