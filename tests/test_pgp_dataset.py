"""PGP dataset: scenario sampling, npz cache round trip / rebuild, flips, seeded loaders."""

from __future__ import annotations

import dataclasses
import importlib.util
import json

import numpy as np
import pytest
import torch

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.maps.route import route_from_lane_path
from gcpgp_opt.predict import dataset as ds
from gcpgp_opt.predict.batch import PGPBatch, PGPSample
from gcpgp_opt.predict.dataset import (
    CacheError,
    PGPDataset,
    RandomFlip,
    build_or_load_cache,
    load_shard,
    make_loader,
    sample_iterations,
)
from gcpgp_opt.predict.features import FeatureConfig, sample_from_scenario
from gcpgp_opt.scenarios.scenario import Scenario, ScenarioType
from gcpgp_opt.types import AgentTracks, EgoStates, MissionGoal, TrafficLights, VehicleParameters

CFG = FeatureConfig()
NUM_IT = 30


def make_scenario(sid: str, lateral: float = 0.0, speed: float = 8.0, seed: int = 0) -> Scenario:
    lanes = {
        "a": lane_from_centerline("a", straight((0, 0), (300, 0)), 3.5, roadblock_id="r1", left_neighbor="b"),
        "b": lane_from_centerline("b", straight((0, 3.5), (300, 3.5)), 3.5, roadblock_id="r1", right_neighbor="a"),
    }
    g = LaneGraph(lanes=link_lanes(lanes), map_id=f"map-{sid}")
    t_len = 20 + NUM_IT + 80 + 1
    t = (np.arange(t_len) - 20) * 0.1
    ego = EgoStates.from_kinematics(
        t, 20 + speed * (t + 2.0), np.full(t_len, lateral), np.zeros(t_len), np.full(t_len, speed)
    )
    rng = np.random.default_rng(seed)
    n = 3
    x0 = rng.uniform(30, 80, n)
    ones = np.ones((n, t_len))
    agents = AgentTracks(
        track_id=np.arange(n, dtype=np.int64),
        agent_type=np.array([0, 0, 1], np.int64),
        x=x0[:, None] + 5.0 * (t + 2.0)[None],
        y=np.array([0.0, 3.5, 6.0])[:, None] * ones,
        heading=0 * ones,
        vx=5.0 * ones,
        vy=0 * ones,
        length=4.5 * ones,
        width=2 * ones,
        valid=np.ones((n, t_len), bool),
    )
    return Scenario(
        scenario_id=sid,
        scenario_type=ScenarioType.FOLLOWING_LANE,
        source="synthetic",
        map=g,
        agents=agents,
        ego=ego,
        ego_params=VehicleParameters(),
        route=route_from_lane_path(g, ["a"]),
        mission_goal=MissionGoal(290.0, 0.0),
        traffic_lights=TrafficLights.none(t_len),
        num_iterations=NUM_IT,
    )


def assert_same(a: PGPSample, b: PGPSample) -> None:
    for f in dataclasses.fields(PGPSample):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


@pytest.fixture(scope="module")
def scenarios() -> list[Scenario]:
    return [make_scenario("s0", seed=0), make_scenario("s1", lateral=1.0, seed=1)]


def test_sample_iterations_and_in_memory_dataset(scenarios):
    assert sample_iterations(scenarios[0], 10) == [0, 10, 20]
    assert len(sample_iterations(scenarios[0], 7)) == 5
    with pytest.raises(ValueError):
        sample_iterations(scenarios[0], 0)
    d = PGPDataset(scenarios, CFG, every=10)
    assert len(d) == 6 and not d.skipped
    assert_same(d[4], sample_from_scenario(scenarios[1], 10, CFG))
    assert_same(d[-1], d[5])
    with pytest.raises(IndexError):
        d[6]
    s = d[0]
    assert s.future_valid.all() and s.evf_gt[:, -1].sum() == 1
    assert {s.node_lane_ids[i] for i in np.flatnonzero(s.node_on_route)} == {"a", "b"}  # same roadblock


def test_feature_errors_are_skipped_and_counted(tmp_path, scenarios):
    far = make_scenario("far", lateral=40.0)  # nodes in the extent but > 10 m from the ego
    d = PGPDataset([scenarios[0], far], CFG, every=10)
    assert len(d) == 3
    assert [(sid, it) for sid, it, _ in d.skipped] == [("far", 0), ("far", 10), ("far", 20)]
    assert all("no lane within" in r for _, _, r in d.skipped)
    dc = PGPDataset([scenarios[0], far], CFG, every=10, cache_dir=tmp_path)
    assert len(dc) == 3 and len(dc.skipped) == 3


def test_cache_round_trip_and_reuse(tmp_path, scenarios, monkeypatch):
    mem = PGPDataset(scenarios, CFG, every=10)
    path = build_or_load_cache(scenarios, CFG, tmp_path)
    manifest = json.loads((path / "manifest.json").read_text())
    assert manifest["feature_version"] == CFG.feature_version and manifest["num_samples"] == 6
    cached = PGPDataset.from_cache(path)
    assert len(cached) == 6 and cached.config == CFG
    for i in range(6):
        assert_same(cached[i], mem[i])
    # reuse: no rebuild (any shard build would raise), order of scenarios irrelevant
    monkeypatch.setattr(ds, "_build_shard", lambda *_: (_ for _ in ()).throw(AssertionError("rebuilt")))
    assert build_or_load_cache(scenarios[::-1], CFG, tmp_path) == path
    d = PGPDataset(scenarios, CFG, every=10, cache_dir=tmp_path)
    assert d.cache_path == path and len(d) == 6
    assert not any(p.name.startswith(f"{path.name}.tmp") for p in tmp_path.iterdir())


def test_cache_key_depends_on_config_and_scenarios(tmp_path, scenarios):
    p1 = build_or_load_cache(scenarios, CFG, tmp_path)
    p2 = build_or_load_cache(scenarios, FeatureConfig(use_red_light=False), tmp_path)
    p3 = build_or_load_cache(scenarios[:1], CFG, tmp_path)
    p4 = build_or_load_cache(scenarios, CFG, tmp_path, every=15)
    assert len({p1, p2, p3, p4}) == 4
    assert PGPDataset.from_cache(p2)[0].node_feats.shape[2] == 7
    # same id, different content -> different key
    changed = [make_scenario("s0", speed=9.0), scenarios[1]]
    assert build_or_load_cache(changed, CFG, tmp_path) != p1
    with pytest.raises(ValueError, match="unique"):
        build_or_load_cache([scenarios[0], scenarios[0]], CFG, tmp_path)


@pytest.mark.parametrize("damage", ["truncate", "flip_byte", "manifest", "missing_shard"])
def test_corrupt_cache_is_rebuilt(tmp_path, scenarios, damage):
    path = build_or_load_cache(scenarios, CFG, tmp_path)
    shard = sorted(path.glob("shard-*.npz"))[0]
    good = load_shard(shard)
    if damage == "truncate":
        shard.write_bytes(shard.read_bytes()[:100])
    elif damage == "flip_byte":
        raw = bytearray(shard.read_bytes())
        raw[len(raw) // 2] ^= 0xFF
        shard.write_bytes(bytes(raw))
    elif damage == "manifest":
        (path / "manifest.json").write_text("{not json")
    else:
        shard.unlink()
    if damage in ("truncate", "manifest", "missing_shard"):
        with pytest.raises(CacheError):
            PGPDataset.from_cache(path)[0]
    assert build_or_load_cache(scenarios, CFG, tmp_path) == path
    again = load_shard(shard)
    assert len(again) == len(good)
    for a, b in zip(again, good, strict=True):
        assert_same(a, b)


def test_load_shard_rejects_garbage(tmp_path):
    p = tmp_path / "x.npz"
    p.write_bytes(b"garbage")
    with pytest.raises(CacheError):
        load_shard(p)
    np.savez(p, count=np.asarray(1))
    with pytest.raises(CacheError):
        load_shard(p)


def test_parallel_build_matches_serial(tmp_path, scenarios):
    p1 = build_or_load_cache(scenarios, CFG, tmp_path / "serial")
    p2 = build_or_load_cache(scenarios, CFG, tmp_path / "parallel", workers=2)
    a, b = PGPDataset.from_cache(p1), PGPDataset.from_cache(p2)
    assert len(a) == len(b) == 6
    for i in range(6):
        assert_same(a[i], b[i])


def test_random_flip_is_seeded_and_applied(scenarios):
    flip = RandomFlip(p=0.5, seed=3)
    decisions = [flip.flips(i, 0) for i in range(2000)]
    assert decisions == [RandomFlip(p=0.5, seed=3).flips(i, 0) for i in range(2000)]
    assert 0.45 < np.mean(decisions) < 0.55
    assert decisions != [flip.flips(i, 1) for i in range(2000)]
    with pytest.raises(ValueError):
        RandomFlip(p=1.5)
    d = PGPDataset(scenarios, CFG, every=10, transform=RandomFlip(p=1.0))
    raw, flipped = d.raw(1), d[1]
    np.testing.assert_array_equal(flipped.node_feats[..., 1], -raw.node_feats[..., 1])
    np.testing.assert_array_equal(flipped.agent_feats[..., 1], -raw.agent_feats[..., 1])
    assert_same(PGPDataset(scenarios, CFG, every=10, transform=RandomFlip(p=0.0))[1], raw)


def test_make_loader_is_seeded_and_collates(scenarios):
    d = PGPDataset(scenarios, CFG, every=10)

    def order(seed: int) -> list[float]:
        loader = make_loader(d, 2, True, seed)
        return [float(x) for b in loader for x in b.node_feats[:, 0, 0, 0] + b.agent_feats[:, 0, -1, 0]]

    assert order(7) == order(7)
    assert len(set(order(7))) == 6  # the probe tells the samples apart
    assert any(order(7) != order(s) for s in (8, 9, 10))
    batches = list(make_loader(d, 4, False, 0))
    assert [b.batch_size for b in batches] == [4, 2]
    b = batches[0]
    assert isinstance(b, PGPBatch) and b.s_next.dtype == torch.int64
    n = b.num_nodes
    assert int(b.s_next.max()) < 2 * n and bool(b.edge_on_route[:, :, -1].all())


def _generated_scenarios() -> list[Scenario]:
    """Two procedural scenarios: via the suite API when it exists, else the scenario generator directly."""
    if importlib.util.find_spec("gcpgp_opt.scenarios.suite") is not None:
        suite = importlib.import_module("gcpgp_opt.scenarios.suite")
        names = getattr(suite, "SUITES", None)
        if names:
            name = next(iter(names))
            return [suite.generate_scenario(name, 0, i) for i in range(2)]
    synthetic = importlib.import_module("gcpgp_opt.scenarios.synthetic")
    return [
        synthetic.generate(ScenarioType.TRAVERSING_INTERSECTION, np.random.SeedSequence(0), "gen-junction"),
        synthetic.generate(ScenarioType.FOLLOWING_LANE, np.random.SeedSequence(1), "gen-road"),
    ]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_end_to_end_generated_scenarios(tmp_path):
    scs = _generated_scenarios()
    d = PGPDataset(scs, CFG, every=50, cache_dir=tmp_path, transform=RandomFlip(p=0.5, seed=0))
    assert len(d) + len(d.skipped) == sum(len(sample_iterations(s, 50)) for s in scs)
    assert len(d) >= 4
    batch = next(iter(make_loader(d, 4, True, 0)))
    assert batch.batch_size == 4
    assert torch.isfinite(batch.node_feats).all() and torch.isfinite(batch.agent_feats).all()
    torch.testing.assert_close(batch.init_node_on_route.sum(1), torch.ones(4))
    transitions = with_edge = 0
    for i in range(len(d)):
        s = d[i]
        n = len(s.node_lane_ids)
        seq = s.node_seq_gt[s.node_seq_gt < n]
        assert s.future_valid.all() and s.evf_gt[:, -1].sum() == 1 and np.all(s.node_seq_gt < 2 * n)
        assert np.all(s.node_on_route[seq])  # GT traversal restricted to route nodes
        transitions += len(seq) - 1
        with_edge += int(s.evf_gt[:, :-1].sum())
    assert transitions > 0 and with_edge >= 0.9 * transitions  # the expert moves along graph edges
