"""``gcpgp-opt scenarios`` and ``gcpgp-opt render``: exit 0 on success, 2 with a one-line message on bad input."""

from __future__ import annotations

import shutil
import sys
import types
from pathlib import Path
from typing import Any

import pytest

from gcpgp_opt.cli import main
from gcpgp_opt.scenarios.io import load_scenario, save_scenario
from gcpgp_opt.scenarios.scenario import Scenario, ScenarioType


def _one_line_error(capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    lines = [ln for ln in err.splitlines() if ln.strip() and "it/s" not in ln and "%|" not in ln]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------------------------------- synthetic suite
@pytest.fixture
def fake_suite(monkeypatch: pytest.MonkeyPatch, small_scenario: Scenario) -> dict[str, Any]:
    """A stand-in for gcpgp_opt.scenarios.suite recording its call (the real module belongs to another owner)."""
    calls: dict[str, Any] = {}
    mod = types.ModuleType("gcpgp_opt.scenarios.suite")

    def generate_suite(suite: str, num: int, seed: int, out_dir: Path, workers: int, progress: bool = False) -> list:
        if suite != "synthetic-intersections":
            raise ValueError(f"unknown suite {suite!r}")
        calls.update(suite=suite, num=num, seed=seed, out_dir=Path(out_dir), workers=workers, progress=progress)
        return [small_scenario] * num

    def type_counts(scenarios: list) -> dict:
        out: dict = {}
        for s in scenarios:
            out[s.scenario_type] = out.get(s.scenario_type, 0) + 1
        return out

    mod.generate_suite = generate_suite  # type: ignore[attr-defined]
    mod.type_counts = type_counts  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "gcpgp_opt.scenarios.suite", mod)
    return calls


def test_suite_prints_type_table(fake_suite: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        [
            "scenarios",
            "--suite",
            "synthetic-intersections",
            "--num",
            "4",
            "--seed",
            "3",
            "--out",
            str(tmp_path),
            "--workers",
            "2",
        ]
    )
    assert rc == 0
    assert fake_suite == dict(
        suite="synthetic-intersections", num=4, seed=3, out_dir=tmp_path, workers=2, progress=True
    )
    rows = {ln.split()[0]: ln.split()[1:] for ln in capsys.readouterr().out.splitlines() if ln.strip()}
    assert rows[ScenarioType.TRAVERSING_INTERSECTION.value] == ["4"]
    assert rows["total"] == ["4"]


def test_suite_bad_input_exit_2(fake_suite: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios", "--suite", "synthetic-intersections", "--num", "4"]) == 2
    _one_line_error(capsys, "--out")
    assert main(["scenarios", "--suite", "synthetic-intersections", "--num", "0", "--out", str(tmp_path)]) == 2
    _one_line_error(capsys, "--num")
    assert main(["scenarios", "--suite", "no-such-suite", "--out", str(tmp_path)]) == 2
    _one_line_error(capsys, "no-such-suite")


def test_scenarios_needs_a_source(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:  # argparse: exactly one of --suite / --scenario-dir
        main(["scenarios"])
    assert exc.value.code == 2


# ------------------------------------------------------------------------------------------- CommonRoad
@pytest.mark.shared_data
def test_scenario_dir_table_and_out(shared_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "cr"
    src.mkdir()
    for name in ("NGSIM_Peachtree_2.xml", "USA_Lanker-1_4_T-1.xml"):  # 11 candidates and none
        shutil.copy(shared_data_dir / name, src / name)
    out = tmp_path / "out"
    assert main(["scenarios", "--scenario-dir", str(src), "--out", str(out), "--max-per-file", "2"]) == 0
    text = capsys.readouterr().out
    assert "NGSIM_Peachtree_2.xml" in text and "USA_Lanker-1_4_T-1.xml" in text
    total = next(ln for ln in text.splitlines() if ln.startswith("total")).split()
    assert total[2:4] == ["11", "11"] and total[4] == "100.0%"
    files = sorted(out.glob("*.npz"))
    assert len(files) == 2
    s = load_scenario(files[0])
    assert s.source == "commonroad:NGSIM_Peachtree_2.xml" and s.scenario_type is not ScenarioType.RECORDED  # tagged


def test_scenario_dir_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios", "--scenario-dir", str(tmp_path / "missing")]) == 2
    _one_line_error(capsys, "missing")
    assert main(["scenarios", "--scenario-dir", str(tmp_path)]) == 2  # no xml files
    _one_line_error(capsys, "no CommonRoad")
    (tmp_path / "bad.xml").write_text("<commonRoad><lanelet")
    assert main(["scenarios", "--scenario-dir", str(tmp_path)]) == 2  # its only file is unreadable: named, exit 2
    out = capsys.readouterr()
    assert "bad.xml" in out.out and "no readable CommonRoad file" in out.err


# ------------------------------------------------------------------------------------------- render
def test_render_npz(small_scenario: Scenario, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    npz = save_scenario(small_scenario, tmp_path / "s.npz")
    png = tmp_path / "scene.png"
    assert main(["render", str(npz), "--out", str(png), "--k", "25"]) == 0
    assert png.stat().st_size > 5000
    assert "small_0" in capsys.readouterr().out


def test_render_bad_inputs(small_scenario: Scenario, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    assert main(["render", str(bad), "--out", str(tmp_path / "x.png")]) == 2
    _one_line_error(capsys, "bad.npz")
    assert main(["render", str(tmp_path / "nope.npz"), "--out", str(tmp_path / "x.png")]) == 2
    _one_line_error(capsys, "nope.npz")
    npz = save_scenario(small_scenario, tmp_path / "s.npz")
    assert main(["render", str(npz), "--out", str(tmp_path / "x.png"), "--k", "9999"]) == 2
    _one_line_error(capsys, "--k 9999")
    assert main(["render", str(npz), "--out", str(tmp_path / "x.jpg")]) == 2
    _one_line_error(capsys, ".png")
    assert main(["render", "commonroad:", "--out", str(tmp_path / "x.png")]) == 2
    _one_line_error(capsys, "commonroad:")
    assert main(["render", f"commonroad:{tmp_path / 'nope.xml'}", "--out", str(tmp_path / "x.png")]) == 2
    _one_line_error(capsys, "nope.xml")


@pytest.mark.shared_data
def test_render_commonroad_spec(shared_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    xml = shared_data_dir / "NGSIM_Peachtree_2.xml"
    png = tmp_path / "cr.png"
    assert main(["render", f"commonroad:{xml}", "--out", str(png), "--whole-map"]) == 0
    assert png.stat().st_size > 5000
    from gcpgp_opt.scenarios.commonroad import ego_candidates

    oid = ego_candidates(xml)[-1]
    assert main(["render", f"commonroad:{xml}#{oid}", "--out", str(png)]) == 0
    assert f"NGSIM_Peachtree_2_{oid}" in capsys.readouterr().out
    assert main(["render", f"commonroad:{xml}#abc", "--out", str(png)]) == 2
    _one_line_error(capsys, "abc")
    assert main(["render", f"commonroad:{xml}#999999", "--out", str(png)]) == 2
    _one_line_error(capsys, "999999", "NGSIM_Peachtree_2.xml")
