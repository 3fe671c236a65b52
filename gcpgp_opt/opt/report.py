"""The typed step report of gcpgp-opt: what one planning step did, and its flat form for the benchmark."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

FALLBACK_STAGES = (
    "predictor",
    "path_qp",
    "speed_qp",
    "casadi",
    "ruckig",
    "ruckig_st",
    "final_check",
    "emergency_stop",
    "exception",
)
"""Stages that can fall back in a step (``fallback.<stage>`` of the flat report)."""
OCCASIONAL_FALLBACKS = ("predictor_unavailable", "safety_heading", "safety_limits")
"""Fallbacks named in a step report only when they fire: the configured predictor could not be built; the returned
plan headed against the route / broke the dynamic limits by ``safety.limit_factor`` (then braking)."""
VIOLATIONS = ("lon_accel", "jerk", "lat_accel", "curvature")
"""Executed-plan limits checked every step (``violations.<limit>`` of the flat report)."""
ORIGINS = ("learned", "rule_based", "emergency")
"""Where the returned plan comes from (``origin.<origin>`` of the flat report, exactly one 1.0 per step): a GC-PGP
mode, a rule-based (PDM-style) proposal, or an emergency stop / braking trajectory; a kept previous plan counts as
the origin of the plan it continues, back to the fresh candidate it started as."""


@dataclass(frozen=True)
class SelectionSummary:
    """What the step selected and returned.

    Attributes:
        kind: the smoothed candidate's :class:`~gcpgp_opt.opt.candidates.CandidateKind` value.
        score: [-] its score.
        kept_previous: the selector kept the previous plan.
        tail_used: the returned plan carries the learned tail.
        tail_driven: the tail plan is driven as well.
        tail_kind: the kind of the candidate standing for the tail (-1: no tail).
        init_replanned: the initial state was taken from the measurement (the vehicle did not follow the plan).
        num_candidates: [-] candidates scored; num_objects: [-] objects forecast.
    """

    kind: int
    score: float
    kept_previous: bool
    tail_used: bool
    tail_driven: bool
    tail_kind: int
    init_replanned: bool
    num_candidates: int
    num_objects: int

    def __post_init__(self) -> None:
        if self.num_candidates < 1 or self.num_objects < 0:
            raise ValueError("SelectionSummary needs at least one candidate and a non-negative object count")


@dataclass(frozen=True)
class StepReport:
    """One planning step.

    Attributes:
        fallbacks: the stages of :data:`FALLBACK_STAGES` (and those of :data:`OCCASIONAL_FALLBACKS` that fired)
            that fell back this step (True = fell back).
        violations: per limit of :data:`VIOLATIONS`, True when the returned plan breaks it; None when a braking
            trajectory was returned (after an exception or a safety gate; it is not checked).
        time_ms: [ms] per timed stage and ``total``; empty after an exception.
        selected: the selection; None after an exception.
        origin: the returned plan's origin, one of :data:`ORIGINS` (``emergency`` after an exception); None
            before the first step.
    """

    fallbacks: Mapping[str, bool]
    violations: Mapping[str, bool] | None = None
    time_ms: Mapping[str, float] = field(default_factory=dict)
    selected: SelectionSummary | None = None
    origin: str | None = None

    def __post_init__(self) -> None:
        unknown = set(self.fallbacks) - {*FALLBACK_STAGES, *OCCASIONAL_FALLBACKS}
        if unknown or not set(FALLBACK_STAGES) <= set(self.fallbacks):
            raise ValueError(f"StepReport.fallbacks must name every stage of FALLBACK_STAGES: {sorted(self.fallbacks)}")
        if self.violations is not None and set(self.violations) != set(VIOLATIONS):
            raise ValueError("StepReport.violations must name every limit of VIOLATIONS")
        if any(not math.isfinite(v) or v < 0 for v in self.time_ms.values()):
            raise ValueError("StepReport.time_ms must be finite and >= 0")
        if self.origin is not None and self.origin not in ORIGINS:
            raise ValueError(f"StepReport.origin must be one of {ORIGINS} or None, got {self.origin!r}")

    @classmethod
    def exception(cls) -> StepReport:
        """The report of a step that raised and braked (``fallback.exception`` and ``fallback.emergency_stop``)."""
        fb = dict.fromkeys(FALLBACK_STAGES, False)
        fb["exception"] = fb["emergency_stop"] = True
        return cls(fb, origin="emergency")

    def as_flat_dict(self) -> dict[str, float]:
        """``fallback.<stage>``, ``violations.<limit>`` (1.0 / 0.0), ``time_ms.<stage>``, ``selected.kind`` /
        ``score`` / ``kept_previous``, ``num_candidates``, ``num_objects``, ``init.replanned``, ``tail.used`` /
        ``driven`` / ``kind``, ``origin.<origin>`` (1.0 for the step's origin, 0.0 for the others): what the
        benchmark sums and reports per step."""
        out = {f"fallback.{k}": float(v) for k, v in self.fallbacks.items()}
        if self.origin is not None:
            out.update({f"origin.{o}": float(o == self.origin) for o in ORIGINS})
        if self.violations is not None:
            out.update({f"violations.{k}": float(self.violations[k]) for k in VIOLATIONS})
        out.update({f"time_ms.{k}": float(v) for k, v in self.time_ms.items()})
        s = self.selected
        if s is not None:
            out.update(
                {
                    "selected.kind": float(s.kind),
                    "selected.score": float(s.score),
                    "selected.kept_previous": float(s.kept_previous),
                    "num_candidates": float(s.num_candidates),
                    "num_objects": float(s.num_objects),
                    "init.replanned": float(s.init_replanned),
                    "tail.used": float(s.tail_used),
                    "tail.driven": float(s.tail_driven),
                    "tail.kind": float(s.tail_kind),
                }
            )
        return out
