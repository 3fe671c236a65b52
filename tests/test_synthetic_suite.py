"""Suite API: determinism, ids, type shares, save/load, multiprocessing, cache manifest and rebuilds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcpgp_opt.scenarios import suite as suite_mod
from gcpgp_opt.scenarios.io import load_scenario, save_scenario
from gcpgp_opt.scenarios.scenario import INTERSECTION_TYPES, ScenarioType
from gcpgp_opt.scenarios.suite import (
    GENERATOR_VERSION,
    SUITES,
    generate_scenario,
    generate_suite,
    load_suite,
    type_counts,
)
from gcpgp_opt.types import AgentTracks, EgoStates


def _same(a, b) -> bool:
    if a.scenario_id != b.scenario_id or a.scenario_type != b.scenario_type:
        return False
    for f in EgoStates.__dataclass_fields__:
        if not np.array_equal(getattr(a.ego, f), getattr(b.ego, f)):
            return False
    for f in AgentTracks.__dataclass_fields__:
        if not np.array_equal(getattr(a.agents, f), getattr(b.agents, f)):
            return False
    if not np.array_equal(a.traffic_lights.status, b.traffic_lights.status):
        return False
    if a.route.lane_ids != b.route.lane_ids or a.mission_goal != b.mission_goal:
        return False
    if list(a.map.lanes) != list(b.map.lanes):
        return False
    return all(np.array_equal(a.map.lanes[k].centerline, b.map.lanes[k].centerline) for k in a.map.lanes)


def test_suites_and_unknown_name():
    assert SUITES["synthetic-intersections"] == INTERSECTION_TYPES
    assert set(SUITES["synthetic-diverse"]) >= set(INTERSECTION_TYPES) | {
        ScenarioType.FOLLOWING_LANE,
        ScenarioType.STATIONARY_AT_RED_LIGHT,
        ScenarioType.CHANGING_LANE,
    }
    with pytest.raises(ValueError, match="synthetic-intersections"):
        generate_scenario("nope", 0, 0)
    with pytest.raises(ValueError, match="known suites"):
        generate_suite("nope", 2, 0)
    with pytest.raises(ValueError):
        generate_scenario("synthetic-diverse", -1, 0)
    assert isinstance(GENERATOR_VERSION, str) and GENERATOR_VERSION


def test_determinism_ids_and_metadata():
    a = generate_scenario("synthetic-intersections", 0, 42)
    b = generate_scenario("synthetic-intersections", 0, 42)
    assert a.scenario_id == "si-s0-00042"
    assert _same(a, b)
    m = a.metadata
    for key in ("generator_version", "seed", "driver_style", "map_family", "attempts"):
        assert key in m
    assert m["generator_version"] == GENERATOR_VERSION and m["seed"] == 0 and m["index"] == 42
    c = generate_scenario("synthetic-intersections", 1, 42)
    assert c.scenario_id == "si-s1-00042" and not _same(a, c)
    assert not np.allclose(a.ego.x[:5], c.ego.x[:5]) or a.map.map_id != c.map.map_id


@pytest.mark.parametrize("index", [4, 5])  # following_lane (road), stationary_at_red_light (signals)
def test_save_load_round_trip(tmp_path, index):
    s = generate_scenario("synthetic-diverse", 3, index)
    assert s.scenario_type is SUITES["synthetic-diverse"][index]
    path = save_scenario(s, tmp_path / "x.npz")
    r = load_scenario(path)
    assert _same(s, r)
    assert r.metadata == json.loads(json.dumps(s.metadata))
    assert r.route.on_route_lane_ids == s.route.on_route_lane_ids
    assert r.traffic_lights.lane_ids == s.traffic_lights.lane_ids


def test_generate_suite_parallel_equals_serial_and_manifest(tmp_path):
    serial = generate_suite("synthetic-diverse", 7, 2, progress=False)
    par = generate_suite("synthetic-diverse", 7, 2, out_dir=tmp_path, workers=2, progress=False)
    assert [s.scenario_id for s in serial] == [f"sd-s2-{i:05d}" for i in range(7)]
    assert all(_same(a, b) for a, b in zip(serial, par, strict=True))
    assert type_counts(serial) == {t.value: 1 for t in SUITES["synthetic-diverse"]}
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["generator_version"] == GENERATOR_VERSION and man["suite"] == "synthetic-diverse"
    assert man["seed"] == 2 and man["num"] == 7 and man["scenario_ids"] == [s.scenario_id for s in serial]
    assert man["type_counts"] == type_counts(serial) and "format_version" in man
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == sorted(f"{s.scenario_id}.npz" for s in serial)


def test_type_shares_are_equal():
    counts = {}
    for i in range(8):
        t = suite_mod.scenario_type_of("synthetic-intersections", i).value
        counts[t] = counts.get(t, 0) + 1
    assert counts == {t.value: 2 for t in INTERSECTION_TYPES}


def test_load_suite_cache_use_and_rebuild(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    first = load_suite("synthetic-intersections", 3, 9, cache_dir=cache)
    calls: list[int] = []
    real = suite_mod.generate_scenario

    def counting(suite, seed, index):
        calls.append(index)
        return real(suite, seed, index)

    monkeypatch.setattr(suite_mod, "generate_scenario", counting)
    again = load_suite("synthetic-intersections", 3, 9, cache_dir=cache)
    assert calls == [] and all(_same(a, b) for a, b in zip(first, again, strict=True))
    # a corrupt file is regenerated (only that one), not trusted
    bad = cache / f"{first[1].scenario_id}.npz"
    bad.write_bytes(b"not a zip file")
    again = load_suite("synthetic-intersections", 3, 9, cache_dir=cache)
    assert calls == [1] and _same(again[1], first[1])
    assert load_scenario(bad).scenario_id == first[1].scenario_id
    # a missing file too
    calls.clear()
    (cache / f"{first[2].scenario_id}.npz").unlink()
    again = load_suite("synthetic-intersections", 3, 9, cache_dir=cache)
    assert calls == [2] and _same(again[2], first[2])
    # a stale manifest (other generator version) rebuilds everything
    calls.clear()
    man = json.loads((cache / "manifest.json").read_text())
    man["generator_version"] = "old"
    (cache / "manifest.json").write_text(json.dumps(man))
    again = load_suite("synthetic-intersections", 3, 9, cache_dir=cache)
    assert calls == [0, 1, 2] and all(_same(a, b) for a, b in zip(first, again, strict=True))
    assert json.loads((cache / "manifest.json").read_text())["generator_version"] == GENERATOR_VERSION
    # a corrupt manifest too
    calls.clear()
    (cache / "manifest.json").write_text("{broken")
    load_suite("synthetic-intersections", 3, 9, cache_dir=cache)
    assert calls == [0, 1, 2]


def test_default_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    d = suite_mod.default_cache_dir("synthetic-diverse", 10, 4)
    assert d == tmp_path / ".cache" / "gcpgp-opt" / "scenarios" / f"synthetic-diverse-s4-n10-{GENERATOR_VERSION}"
