"""gcpgp-opt configuration: the shipped YAML loads, unknown keys / bad ranges / inconsistent limits are errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from gcpgp_opt.config import ConfigError, load_config
from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH, GCPGPOptConfig, load_opt_config
from gcpgp_opt.opt.planner import GCPGPOptPlanner, make_gcpgp_opt


def _write(tmp_path: Path, data: dict) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _shipped() -> dict:
    return yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())


def test_shipped_yaml_loads_and_matches_every_section() -> None:
    cfg = load_opt_config()
    assert isinstance(cfg, GCPGPOptConfig)
    assert cfg.num_steps == 80
    assert set(_shipped()) == {f for f in GCPGPOptConfig.__dataclass_fields__}
    assert cfg.casadi.enabled is False
    assert cfg.gates.collision_margin_m == pytest.approx(0.3)
    rk = cfg.ruckig_limits()
    assert rk["a_min"] >= cfg.limits.a_min_mps2 and rk["j_max"] <= cfg.limits.j_max_mps3


def test_every_number_in_the_yaml_has_a_unit_comment() -> None:
    for line in DEFAULT_CONFIG_PATH.read_text().splitlines():
        body = line.split("#")[0]
        if ":" in body and any(c.isdigit() for c in body.split(":", 1)[1]):
            assert "#" in line, f"no unit comment: {line!r}"


def test_unknown_key_is_a_config_error(tmp_path: Path) -> None:
    data = _shipped()
    data["gates"]["colision_margin_m"] = 0.3
    with pytest.raises(ConfigError, match="colision_margin_m"):
        load_config(GCPGPOptConfig, _write(tmp_path, data))


def test_unknown_top_level_section(tmp_path: Path) -> None:
    data = _shipped()
    data["planner"] = {}
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(GCPGPOptConfig, _write(tmp_path, data))


@pytest.mark.parametrize(
    ("section", "key", "value", "match"),
    [
        ("gates", "collision_margin_m", -0.1, "collision_margin_m"),
        ("cost", "progress_min_m", 0.0, "progress_min_m"),
        ("limits", "a_min_mps2", 1.0, "a_min_mps2"),
        ("selector", "hysteresis", 1.5, "hysteresis"),
        ("path_qp", "ds_options_m", [2.0, 1.0], "increasing"),
        ("ruckig", "knot_times_s", [1.0, 1.0, 2.0], "strictly increasing"),
        ("candidates", "speed_fractions", [0.0, 1.0], "speed_fractions"),
        ("gates", "collision_margin_m", "wide", "expected a number"),
        ("forecast", "mode", "telepathy", "lane_following"),
        ("limits", "emergency_a_min_mps2", -3.0, "emergency_a_min_mps2"),
        ("limits", "emergency_j_max_mps3", 1.0, "emergency_j_max_mps3"),
        ("forecast", "lane_max_lateral_m", 0.0, "lane_max_lateral_m"),
        ("initial_state", "reference", "tracked", "reference"),
    ],
)
def test_range_and_type_errors(tmp_path: Path, section: str, key: str, value: object, match: str) -> None:
    data = _shipped()
    data[section][key] = value
    with pytest.raises(ConfigError, match=match):
        load_config(GCPGPOptConfig, _write(tmp_path, data))


def test_qp_bounds_outside_the_executed_limits_are_rejected(tmp_path: Path) -> None:
    data = _shipped()
    data["speed_qp"]["j_max_mps3"] = 3.9  # x 1.1 slack = 4.29 > limits.j_max 4.0 ... capped, so still fine
    load_config(GCPGPOptConfig, _write(tmp_path, data))
    assert load_config(GCPGPOptConfig, _write(tmp_path, data)).ruckig_limits()["j_max"] == 4.0
    data["speed_qp"]["a_min_mps2"] = -4.5  # below limits.a_min_mps2 = -4.0
    with pytest.raises(ConfigError, match="within limits"):
        load_config(GCPGPOptConfig, _write(tmp_path, data))
    data["speed_qp"]["a_min_mps2"] = -3.0
    data["speed_qp"]["a_lat_max_mps2"] = 4.5  # above limits.lat_accel_max_mps2 = 4.0
    with pytest.raises(ConfigError, match="a_lat_max_mps2"):
        load_config(GCPGPOptConfig, _write(tmp_path, data))


def test_horizon_must_cover_8_s(tmp_path: Path) -> None:
    data = _shipped()
    data["horizon_s"] = 6.0
    with pytest.raises(ConfigError, match="8 s"):
        load_config(GCPGPOptConfig, _write(tmp_path, data))


def test_overrides_dotted_and_nested() -> None:
    cfg = load_opt_config(overrides={"casadi.enabled": True, "gates": {"collision_margin_m": 0.5}})
    assert cfg.casadi.enabled and cfg.gates.collision_margin_m == 0.5
    assert cfg.gates.margin_horizon_s == load_opt_config().gates.margin_horizon_s  # untouched siblings kept
    with pytest.raises(ConfigError, match="unknown key"):
        load_opt_config(overrides={"gates.nope": 1.0})


def test_factory_accepts_overrides_and_paths(tmp_path: Path) -> None:
    p = make_gcpgp_opt(**{"predictor.enabled": False})
    assert isinstance(p, GCPGPOptPlanner) and p.config.predictor.enabled is False
    data = _shipped()
    data["selector"]["hysteresis"] = 0.1
    q = make_gcpgp_opt(config=str(_write(tmp_path, data)))
    assert q.config.selector.hysteresis == 0.1
    with pytest.raises(ConfigError, match="not found"):
        make_gcpgp_opt(config_path=str(tmp_path / "missing.yaml"))


def test_parse_overrides_reads_yaml_values_and_rejects_malformed_items() -> None:
    from gcpgp_opt.opt.config import parse_overrides

    ov = parse_overrides(["tail.enabled=false", "tail.start_s=2.5", "cost.progress_reference=best"])
    assert ov == {"tail.enabled": False, "tail.start_s": 2.5, "cost.progress_reference": "best"}
    cfg = load_opt_config(overrides=ov)
    assert cfg.tail.enabled is False and cfg.tail.start_s == 2.5
    for bad in ("tail.enabled", "=1"):
        with pytest.raises(ConfigError, match="KEY=VALUE"):
            parse_overrides([bad])


def test_code_defaults_are_the_shipped_yaml() -> None:
    """One source of truth: GCPGPOptConfig() is the planner configs/gcpgp_opt.yaml describes (the YAML documents
    and may override the code defaults, never silently differ from them)."""
    assert GCPGPOptConfig() == load_opt_config()
