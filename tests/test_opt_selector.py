"""gcpgp-opt selector (ties, hysteresis, emergency) and candidate generation."""

from __future__ import annotations

import numpy as np
import pytest

from gcpgp_opt.opt.candidates import (
    CandidateError,
    CandidateKind,
    CandidateSet,
    centerline_mode_candidates,
    emergency_candidate,
    headings_from_xy,
    predictor_candidates,
    previous_plan_candidate,
)
from gcpgp_opt.opt.config import SelectorConfig
from gcpgp_opt.opt.cost import CandidateScores
from gcpgp_opt.opt.selector import select_candidate
from gcpgp_opt.planners.centerline import RoutePath
from gcpgp_opt.types import Trajectory

K_PREV, K_RULE, K_EMERG = int(CandidateKind.PREVIOUS), int(CandidateKind.RULE_BASED), int(CandidateKind.EMERGENCY)
T_GRID = np.arange(81, dtype=np.float64) * 0.1


def _scores(score: list[float], ttc: list[float] | None = None) -> CandidateScores:
    s = np.asarray(score, float)
    t = np.full(s.shape, np.inf) if ttc is None else np.asarray(ttc, float)
    return CandidateScores(
        score=s,
        cost=1 - s,
        gate=(s > 0).astype(float),
        gates={},
        terms={},
        progress_m=np.zeros_like(s),
        time_to_collision_s=t,
    )


def test_tie_prefers_the_previous_plan() -> None:
    kinds = np.array([K_RULE, K_PREV, K_RULE, K_EMERG])
    sel = select_candidate(_scores([0.8, 0.8, 0.8, 0.1]), kinds, 5.0, SelectorConfig(hysteresis=0.0))
    assert sel.index == 1 and sel.kept_previous and not sel.emergency


def test_hysteresis_both_sides() -> None:
    kinds = np.array([K_PREV, K_RULE, K_EMERG])
    cfg = SelectorConfig(hysteresis=0.05)
    assert select_candidate(_scores([0.80, 0.849, 0.1]), kinds, 5.0, cfg).index == 0  # within 0.05: keep
    assert select_candidate(_scores([0.80, 0.851, 0.1]), kinds, 5.0, cfg).index == 1  # clearly better: switch
    assert select_candidate(_scores([0.0, 0.01, 0.1]), kinds, 5.0, cfg).index == 2  # gated previous never kept


def test_emergency_when_everything_is_gated_or_a_collision_is_imminent() -> None:
    kinds = np.array([K_RULE, K_RULE, K_EMERG])
    sel = select_candidate(_scores([0.0, 0.0, 0.0]), kinds, 5.0, SelectorConfig())
    assert sel.emergency and sel.index == 2
    cfg = SelectorConfig(emergency_ttc_s=2.0, emergency_max_speed_mps=5.0)
    imminent = _scores([0.9, 0.5, 0.2], ttc=[1.9, np.inf, np.inf])
    assert select_candidate(imminent, kinds, 4.9, cfg).emergency
    assert not select_candidate(imminent, kinds, 5.1, cfg).emergency  # too fast for PDM's brake rule
    later = _scores([0.9, 0.5, 0.2], ttc=[2.1, np.inf, np.inf])
    assert not select_candidate(later, kinds, 4.9, cfg).emergency
    none = select_candidate(_scores([0.0, 0.0]), np.array([K_RULE, K_RULE]), 1.0, cfg)
    assert none.emergency and none.index == -1


def test_headings_hold_when_stopped() -> None:
    x = np.array([[0.0, 1.0, 2.0, 2.0, 2.0], [0.0, 0.0, 0.0, 0.0, 0.0]])
    y = np.array([[0.0, 0.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0, 0.0]])
    h = headings_from_xy(x, y, np.array([0.3, 0.7]))
    assert h[0, 0] == 0.0 and h[0, 1] == pytest.approx(np.pi / 4) and h[0, 4] == pytest.approx(np.pi / 4)
    assert np.allclose(h[1], 0.7)


def test_predictor_candidates_interpolate_and_extrapolate() -> None:
    times = np.arange(1, 17) * 0.5
    modes = np.stack([np.stack([10.0 * times, np.zeros(16)], -1), np.stack([5.0 * times, np.zeros(16)], -1)])
    c = predictor_candidates(modes, np.array([0.7, 0.3]), times, (0.0, 0.0, 0.0), 10.0, T_GRID)
    assert c.num == 2 and np.all(c.kind == int(CandidateKind.PREDICTOR))
    assert c.x[0, 5] == pytest.approx(5.0) and c.x[0, 80] == pytest.approx(80.0)
    assert c.velocity[1, 40] == pytest.approx(5.0)
    assert c.x[0, 0] == 0.0 and c.velocity[0, 0] == 10.0
    with pytest.raises(CandidateError):
        predictor_candidates(modes[:, :3], np.array([0.5, 0.5]), times, (0, 0, 0), 1.0, T_GRID)
    bad = modes.copy()
    bad[0, 3, 0] = np.nan
    with pytest.raises(CandidateError, match="non-finite"):
        predictor_candidates(bad, np.array([0.5, 0.5]), times, (0, 0, 0), 1.0, T_GRID)


def test_centerline_mode_candidates_keep_the_mode_travel_on_the_centreline() -> None:
    path = RoutePath(points=np.stack([np.linspace(0, 200, 401), np.zeros(401)], -1))
    times = np.arange(1, 17) * 0.5
    # a mode weaving +-1 m around the centreline at 8 m/s along x, and a stopping one
    weave = np.stack([10.0 + 8.0 * times, np.sin(times)], -1)
    stop = np.stack([10.0 + np.minimum(4.0 * times, 6.0), np.zeros(16)], -1)
    modes = predictor_candidates(np.stack([weave, stop]), np.array([0.6, 0.4]), times, (10.0, 0.3, 0.0), 8.0, T_GRID)
    c = centerline_mode_candidates(modes, path, (10.0, 0.3))
    assert c.num == 2 and np.all(c.kind == int(CandidateKind.PREDICTOR))
    assert np.allclose(c.probability, [0.6, 0.4]) and np.allclose(c.offset_m, 0.0)
    assert np.allclose(c.y, 0.0) and np.allclose(c.heading, 0.0)  # on the centreline, no lateral jitter
    travel = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(modes.x[0]), np.diff(modes.y[0])))])
    assert np.allclose(c.x[0], 10.0 + travel)  # the mode's own travel from the ego's station
    assert c.x[0, 40] > 10.0 + 8.0 * 4.0  # the weave is longer than its x progress
    assert c.x[1, -1] == pytest.approx(16.0, abs=0.05)  # the stopping mode stops where it does (6 m on)
    assert np.array_equal(c.velocity, modes.velocity)
    assert centerline_mode_candidates(CandidateSet.empty(T_GRID), path, (0.0, 0.0)).num == 0


def test_previous_plan_shift_and_blend() -> None:
    t = np.arange(81, dtype=np.float64) * 0.1
    prev = Trajectory(t, 10.0 * t, np.zeros(81), np.zeros(81), np.full(81, 10.0), np.zeros(81))
    c = previous_plan_candidate(prev, 0.1, (1.0 + 0.4, 0.2, 0.0), T_GRID, 2.0, 0.5)
    assert c.num == 1 and c.kind[0] == int(CandidateKind.PREVIOUS)
    assert c.x[0, 0] == pytest.approx(1.4) and c.y[0, 0] == pytest.approx(0.2)  # starts at the ego
    assert c.x[0, 30] == pytest.approx(10.0 * 3.1) and c.y[0, 30] == pytest.approx(0.0)  # offset decayed
    assert c.x[0, 80] == pytest.approx(81.0)  # beyond the old horizon: constant velocity
    assert previous_plan_candidate(prev, 9.0, (0, 0, 0), T_GRID, 2.0, 0.5).num == 0


def test_emergency_candidate_stops_along_the_centreline() -> None:
    path = RoutePath(points=np.stack([np.linspace(0, 200, 401), np.zeros(401)], -1))
    c = emergency_candidate(path, (10.0, 0.5, 0.0), 10.0, 4.0, T_GRID, 0.1)
    assert c.velocity[0, 0] == 10.0 and c.velocity[0, -1] == 0.0
    assert np.all(np.diff(c.velocity[0]) <= 1e-12)
    assert c.x[0, -1] == pytest.approx(10.0 + 100.0 / 8.0)  # v^2 / 2a
    assert c.y[0, -1] == pytest.approx(0.5)  # keeps its lateral offset
    both = CandidateSet.concatenate([c, c])
    assert both.num == 2 and both.trajectory(1).duration_s == pytest.approx(8.0)


def test_yield_proposal_is_a_rule_based_comfortable_stop() -> None:
    path = RoutePath(points=np.stack([np.linspace(0, 200, 401), np.zeros(401)], -1))
    c = emergency_candidate(path, (10.0, 0.5, 0.0), 8.0, 2.0, T_GRID, 0.1, kind=CandidateKind.RULE_BASED)
    assert int(c.kind[0]) == int(CandidateKind.RULE_BASED)
    assert c.target_speed_mps[0] == 0.0 and c.offset_m[0] == pytest.approx(0.5)
    assert c.x[0, -1] == pytest.approx(10.0 + 64.0 / 4.0)  # v^2 / 2a
    assert c.velocity[0, 40] == 0.0  # at rest after 4 s
