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


def test_a_predictor_mapping_is_the_config_section_and_anything_without_predict_modes_is_refused() -> None:
    p = make_gcpgp_opt(predictor={"checkpoint": "pgp", "max_modes": 3})
    assert p.config.predictor.checkpoint == "pgp" and p.config.predictor.max_modes == 3
    assert p._injected_predictor is None
    with pytest.raises(TypeError, match="predictor must have predict_modes"):
        make_gcpgp_opt(predictor=object())
    with pytest.raises(ConfigError, match="unknown key"):
        make_gcpgp_opt(predictor={"checkpoints": "pgp"})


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


def test_a_range_error_names_the_file_and_the_dotted_key(tmp_path: Path) -> None:
    data = _shipped()
    data["cost"]["weights"]["ttc"] = -1
    p = _write(tmp_path, data)
    with pytest.raises(ConfigError) as exc:
        load_config(GCPGPOptConfig, p)
    assert str(exc.value) == f"{p}: cost.weights.ttc: must be >= 0 (got -1)"


def _bounded_fields() -> list[tuple[str, str, float, bool]]:
    """(dotted key, bound kind, bound, is an element of a tuple) of every declarative range of the config."""
    import dataclasses
    import typing

    import annotated_types as at

    out: list[tuple[str, str, float, bool]] = []

    def walk(cls: type, prefix: str) -> None:
        hints = typing.get_type_hints(cls, include_extras=True)
        for f in dataclasses.fields(cls):
            tp, key = hints[f.name], prefix + f.name
            if dataclasses.is_dataclass(tp):
                walk(tp, key + ".")  # type: ignore[arg-type]
                continue
            element = typing.get_origin(typing.get_args(tp)[0] if typing.get_origin(tp) is typing.Annotated else tp)
            if element is tuple:  # tuple[Annotated[float, ...], ...], maybe itself Annotated (min_length)
                inner = typing.get_args(tp)[0] if typing.get_origin(tp) is typing.Annotated else tp
                tp = typing.get_args(inner)[0]
            for m in getattr(tp, "__metadata__", ()):
                for kind in ("gt", "ge", "lt", "le"):
                    for c in getattr(m, "metadata", [m]):
                        if isinstance(c, getattr(at, kind.capitalize())):
                            out.append((key, kind, float(getattr(c, kind)), element is tuple))

    walk(GCPGPOptConfig, "")
    return out


BOUNDED = _bounded_fields()


def test_the_declared_ranges_are_found() -> None:
    keys = {k for k, *_ in BOUNDED}
    assert len(keys) > 90 and {"cost.weights.ttc", "selector.rollout_steps", "candidates.speed_fractions"} <= keys


@pytest.mark.parametrize(("key", "kind", "bound", "element"), BOUNDED, ids=[f"{k}-{o}" for k, o, *_ in BOUNDED])
def test_both_sides_of_every_declared_range(key: str, kind: str, bound: float, element: bool) -> None:
    """Just outside the range is a one-line error naming the key and the bound; the bound itself (inclusive) or
    just inside it (exclusive) passes the field's own check (a check across fields may still refuse it)."""
    default = _get(GCPGPOptConfig(), key)
    is_int = type(default[0] if element else default) is int  # type: ignore[index]
    step = 1 if is_int else 1e-6
    sign = 1 if kind in ("gt", "ge") else -1  # the inside of the range lies on this side of the bound
    bound_v = int(bound) if is_int else bound
    inside = bound_v if kind in ("ge", "le") else bound_v + sign * step
    outside = bound_v - sign * step if kind in ("ge", "le") else bound_v
    wrap = (lambda v: [v]) if element else (lambda v: v)
    shown = f"{key}[0]" if element else key
    with pytest.raises(ConfigError) as exc:
        load_opt_config(overrides={key: wrap(outside)})
    op = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}[kind]
    assert f"{shown}: must be {op} " in str(exc.value) and "\n" not in str(exc.value)
    try:
        load_opt_config(overrides={key: wrap(inside)})
    except ConfigError as e:
        assert f"{shown}: must be" not in str(e), str(e)


def _get(cfg: object, key: str) -> object:
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def test_every_number_rejects_inf_and_nan() -> None:
    import dataclasses
    import math

    def numbers(obj: object, prefix: str) -> list[str]:
        out = []
        for f in dataclasses.fields(obj):  # type: ignore[arg-type]
            v = getattr(obj, f.name)
            if dataclasses.is_dataclass(v):
                out += numbers(v, f"{prefix}{f.name}.")
            elif isinstance(v, float):
                out.append(prefix + f.name)
        return out

    keys = numbers(GCPGPOptConfig(), "")
    assert len(keys) > 100
    for key in keys:
        for bad in (math.inf, -math.inf, math.nan):
            with pytest.raises(ConfigError, match=f"{key}: must be finite"):
                load_opt_config(overrides={key: bad})


def test_types_are_strict_in_files() -> None:
    for key, value, match in [
        ("predictor.enabled", 1, "predictor.enabled: expected true/false, got 1"),
        ("predictor.enabled", "yes", "expected true/false"),
        ("predictor.max_modes", 2.0, "predictor.max_modes: expected an integer, got 2.0"),
        ("gates.collision_margin_m", "0.3", "expected a number, got '0.3'"),
        ("candidates.lateral_offsets_m", 1.0, "candidates.lateral_offsets_m: expected a list"),
        ("candidates.lateral_offsets_m", [], "expected at least 1 item"),
        ("cost", 3, "cost: expected a mapping, got 3"),
    ]:
        with pytest.raises(ConfigError, match=match):
            load_opt_config(overrides={key: value})
    cfg = load_opt_config(overrides={"gates.collision_margin_m": 1, "candidates.lateral_offsets_m": [0, 1]})
    assert type(cfg.gates.collision_margin_m) is float and cfg.candidates.lateral_offsets_m == (0.0, 1.0)


def test_all_unknown_keys_of_a_section_are_named_in_one_line() -> None:
    with pytest.raises(ConfigError, match=r"gates: unknown key\(s\) a, b$"):
        load_opt_config(overrides={"gates.a": 1, "gates.b": 2})


def test_constructing_a_section_validates_it() -> None:
    from gcpgp_opt.opt.config import CostWeights, ForecastConfig, LimitsConfig, SelectorConfig

    with pytest.raises(ValueError, match="ttc"):
        CostWeights(ttc=-1.0)
    with pytest.raises(ValueError, match="rollout_steps"):
        SelectorConfig(rollout_steps=4)
    with pytest.raises(ValueError, match="emergency_a_min_mps2"):
        LimitsConfig(emergency_a_min_mps2=-3.0)  # across fields (__post_init__)
    with pytest.raises(ValueError, match="must not all be 0"):
        CostWeights(0, 0, 0, 0, 0, 0, 0)
    with pytest.raises(ValueError, match="mode"):
        ForecastConfig(mode="telepathy")  # type: ignore[arg-type]
    assert CostWeights(ttc=0.0).ttc == 0.0 and SelectorConfig(rollout_steps=5).rollout_steps == 5


def test_forecast_modes_are_the_config_choices() -> None:
    import typing

    from gcpgp_opt.planners.forecast import FORECAST_MODES, ForecastMode

    assert typing.get_args(ForecastMode) == FORECAST_MODES == ("constant_velocity", "lane_following")
