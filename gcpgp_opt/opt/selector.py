"""Candidate selection: arg-max score with hysteresis towards the previous plan, plus PDM's emergency brake.

Rules, in order:

1. ``best`` = the highest score; ties go to the previous-plan candidate, then to the lowest index.
2. Hysteresis: the previous-plan candidate stays selected while its score is > 0 and at least
   ``best score − hysteresis`` (a new plan must be clearly better to replace the executed one).
3. Emergency: when the selected score is 0 (every candidate fails a gate), or when the selection collides at
   fault within ``emergency_ttc_s`` while the ego is not faster than ``emergency_max_speed_mps`` (PDM), the
   emergency-stop candidate is selected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcpgp_opt.opt.candidates import CandidateKind
from gcpgp_opt.opt.config import SelectorConfig
from gcpgp_opt.opt.cost import CandidateScores
from gcpgp_opt.types import IntArray

_TIE = 1e-12


@dataclass(frozen=True)
class Selection:
    """Outcome of one selection.

    Attributes:
        index: selected candidate (-1 only when an emergency was needed but no emergency candidate exists).
        best_index: the arg-max before hysteresis / emergency.
        score: score of the selected candidate (0 for index -1).
        kept_previous: the previous plan was kept by hysteresis or won outright.
        emergency: the emergency rule fired.
        reason: one-line explanation.
    """

    index: int
    best_index: int
    score: float
    kept_previous: bool
    emergency: bool
    reason: str


def select_candidate(scores: CandidateScores, kinds: IntArray, ego_speed: float, config: SelectorConfig) -> Selection:
    """Apply the module's rules to K scored candidates of the given kinds (K,)."""
    score = scores.score
    k = score.shape[0]
    if k == 0:
        return Selection(-1, -1, 0.0, False, True, "no candidates")
    prev = np.flatnonzero(kinds == int(CandidateKind.PREVIOUS))
    emerg = np.flatnonzero(kinds == int(CandidateKind.EMERGENCY))
    top = float(score.max())
    tied = np.flatnonzero(score >= top - _TIE)
    tied_prev = np.intersect1d(tied, prev)
    best = int(tied_prev[0]) if tied_prev.size else int(tied[0])
    chosen, kept, reason = best, bool(tied_prev.size), "best score"
    if prev.size and not kept:
        pi = int(prev[0])
        if score[pi] > 0 and score[pi] >= top - config.hysteresis:
            chosen, kept, reason = pi, True, "previous plan within hysteresis"
    emergency = False
    if score[chosen] <= 0.0:
        emergency, reason = True, "every candidate fails a gate"
    elif scores.time_to_collision_s[chosen] <= config.emergency_ttc_s and ego_speed <= config.emergency_max_speed_mps:
        emergency, reason = True, f"at-fault collision in {scores.time_to_collision_s[chosen]:.1f} s"
    if emergency:
        if emerg.size:
            e = int(emerg[0])
            return Selection(e, best, float(score[e]), False, True, reason)
        return Selection(-1, best, 0.0, False, True, reason + " (no emergency candidate)")
    return Selection(chosen, best, float(score[chosen]), kept, False, reason)
