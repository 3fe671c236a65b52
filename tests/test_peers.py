"""CommonRoad peer planners (``cr-reactive``): the one-line error without the ``[peers]`` extra (any venv) and
the adapter on one tiny scenario (skipped unless commonroad-reactive-planner is installed: ``docs/peers.md``)."""

from __future__ import annotations

import importlib.util
from typing import Any

import pytest

from gcpgp_opt.planners.peers import PEERS_EXTRA, PeerMissing
from gcpgp_opt.planners.registry import available_planners, build_planner
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate
from tests.conftest import build_small_lane_graph, build_small_scenario

HAS_RP = importlib.util.find_spec("commonroad_rp") is not None
needs_rp = pytest.mark.skipif(
    not HAS_RP, reason="commonroad-reactive-planner not installed (the [peers] extra: scripts/setup_peers.sh)"
)


def test_cr_reactive_is_registered() -> None:
    assert "cr-reactive" in available_planners()


def test_missing_peer_is_one_line_naming_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.util.find_spec

    def find_spec(name: str, *args: Any, **kwargs: Any) -> Any:
        return None if name == "commonroad_rp" else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    with pytest.raises(PeerMissing) as err:
        build_planner("cr-reactive")
    msg = str(err.value)
    assert "\n" not in msg and PEERS_EXTRA in msg and "commonroad-reactive-planner" in msg
    assert isinstance(err.value, ValueError)  # a UserError: the CLI prints it as one line, exit 2


@needs_rp
def test_cr_reactive_tiny_scenario() -> None:
    sc = build_small_scenario(build_small_lane_graph())
    planner = build_planner("cr-reactive")
    hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=4)
    assert hist.error is None and hist.failures == []
    assert len(hist.step_reports) == 4
    for rep in hist.step_reports:
        assert {"fallback.no_solution", "fallback.peer_error", "time_ms.peer", "time_ms.scene"} <= set(rep)
    assert sum(r["fallback.no_solution"] + r["fallback.peer_error"] for r in hist.step_reports) == 0
    ego = hist.ego
    assert float(ego.x[-1]) > float(ego.x[0]) + 1.0  # it drives along the route (8 m/s at the start)


@needs_rp
def test_cr_reactive_no_solution_falls_back_and_counts() -> None:
    from gcpgp_opt.planners.cr_reactive import CRReactivePlanner

    sc = build_small_scenario(build_small_lane_graph())
    planner = CRReactivePlanner()
    planner._plan = lambda *a, **k: (None, "no_solution")  # type: ignore[method-assign]
    hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE, max_iterations=3)
    assert hist.failures == []
    reps = hist.step_reports
    assert [r["fallback.no_solution"] for r in reps] == [1.0, 1.0, 1.0]
    assert [r["fallback.stop"] for r in reps] == [1.0, 0.0, 0.0]  # no plan yet: a stop; then the shifted plan
    assert [r["fallback.shifted_plan"] for r in reps] == [0.0, 1.0, 1.0]
    assert float(hist.ego.velocity[-1]) < float(hist.ego.velocity[0])  # braking
