"""Say when a score difference is real: paired bootstrap over scenarios, and run-vs-run comparisons.

Method (used by ``summary.json`` ``comparisons``, the printed table and ``gcpgp-opt compare``):

* The two planners (or runs) are **paired by scenario**: per scenario ``d_i = a_i - b_i`` of the scenario
  scores (fractions in [0, 1]). The reported difference is the mean of ``d``.
* Its confidence interval is a **percentile bootstrap over scenarios**: ``num_resamples`` (default 10 000)
  resamples of the scenario indices, drawn with replacement by ``numpy.random.default_rng(seed)`` with the
  fixed seed 0, each giving the mean of the resampled ``d``; the interval is the ``(1 - confidence) / 2`` and
  ``(1 + confidence) / 2`` quantiles (default 95 %: 2.5 % and 97.5 %) of those means (``numpy.quantile``,
  linear interpolation). Resampling whole scenarios keeps the pairing (both planners' scores of a scenario
  move together), so scenario difficulty cancels out.
* The difference is called real (``excludes_zero``) when the whole interval lies on one side of 0 by more
  than :data:`TIE_TOLERANCE` (so floating-point noise in otherwise equal scores never counts as a difference);
  otherwise it is a tie at that confidence.
* ``wins`` / ``losses`` / ``ties`` count the scenarios with ``a > b`` / ``a < b`` / ``|a - b| <= 1e-9``.

Everything is deterministic for the same inputs (fixed seed, fixed chunking of the resamples).

:func:`compare_runs` reads two saved run directories (their ``scenarios.csv``, ``docs/results_schema.md``),
pairs the scenarios by ``scenario_id`` and returns, per compared planner, the paired difference **B - A** and
the scenarios whose score changed ("flips") with the metrics that changed, most score-relevant first.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcpgp_opt.errors import UserError

TIE_TOLERANCE = 1e-9
"""Per-scenario score differences with ``|a - b| <=`` this count as ties (scores are fractions in [0, 1])."""

METRIC_TOLERANCE = 1e-6
"""A metric "changed" between two runs when its per-scenario values differ by more than this."""

NUM_RESAMPLES = 10_000
SEED = 0
CONFIDENCE = 0.95

_CHUNK_ELEMENTS = 1 << 21  # resampled indices drawn at once (bounds memory to ~16 MiB per chunk)


class CompareError(UserError):
    """Bad input to a comparison (lengths, non-finite scores, missing planner / run file): one line."""


@dataclass(frozen=True)
class PairedDifference:
    """Paired difference ``a - b`` of per-scenario scores with its percentile-bootstrap interval.

    Attributes:
        mean: mean over scenarios of ``a_i - b_i`` (score fraction; the printed tables show it x100).
        ci_low, ci_high: bootstrap percentile interval of that mean (module docstring).
        num_scenarios: paired scenarios.
        excludes_zero: the interval lies entirely above ``+TIE_TOLERANCE`` or below ``-TIE_TOLERANCE``.
        wins, losses, ties: scenarios with ``a > b``, ``a < b``, ``|a - b| <= TIE_TOLERANCE``.
    """

    mean: float
    ci_low: float
    ci_high: float
    num_scenarios: int
    excludes_zero: bool
    wins: int
    losses: int
    ties: int

    def __post_init__(self) -> None:
        if self.wins + self.losses + self.ties != self.num_scenarios:
            raise ValueError("PairedDifference: wins + losses + ties must equal num_scenarios")
        if not self.ci_low <= self.ci_high:
            raise ValueError("PairedDifference: ci_low must be <= ci_high")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict of the fields."""
        return asdict(self)


def method_description(
    num_resamples: int = NUM_RESAMPLES, seed: int = SEED, confidence: float = CONFIDENCE
) -> dict[str, Any]:
    """The ``method`` block written next to every set of paired differences."""
    return {
        "name": "paired percentile bootstrap over scenarios",
        "statistic": "mean over scenarios of score(A) - score(B)",
        "num_resamples": int(num_resamples),
        "seed": int(seed),
        "rng": "numpy.random.default_rng(seed), scenario indices resampled with replacement",
        "confidence": float(confidence),
        "tie_tolerance": TIE_TOLERANCE,
    }


def _as_scores(values: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1:
        raise CompareError(f"paired_bootstrap: {name} must be 1-D per-scenario scores, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CompareError(f"paired_bootstrap: {name} has {int(np.sum(~np.isfinite(arr)))} non-finite score(s)")
    return arr


def paired_bootstrap(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    *,
    num_resamples: int = NUM_RESAMPLES,
    seed: int = SEED,
    confidence: float = CONFIDENCE,
) -> PairedDifference:
    """Mean of ``a - b`` over scenarios and its percentile-bootstrap interval (module docstring).

    Args:
        a, b: (S,) per-scenario scores, paired by position (same scenario at the same index), finite, S >= 1.
        num_resamples: bootstrap resamples (>= 1).
        seed: seed of ``numpy.random.default_rng``.
        confidence: interval coverage in (0, 1).
    """
    xa, xb = _as_scores(a, "a"), _as_scores(b, "b")
    if xa.shape != xb.shape:
        raise CompareError(f"paired_bootstrap: a has {xa.size} scores, b has {xb.size}; they must be paired")
    if xa.size < 1:
        raise CompareError("paired_bootstrap: needs at least 1 paired scenario")
    if int(num_resamples) < 1:
        raise CompareError(f"paired_bootstrap: num_resamples must be >= 1, got {num_resamples}")
    if not 0.0 < float(confidence) < 1.0:
        raise CompareError(f"paired_bootstrap: confidence must be in (0, 1), got {confidence}")
    d = xa - xb
    n = d.size
    rng = np.random.default_rng(seed)
    rows = max(1, _CHUNK_ELEMENTS // n)
    means = np.empty(int(num_resamples), np.float64)
    for start in range(0, means.size, rows):
        stop = min(means.size, start + rows)
        idx = rng.integers(0, n, size=(stop - start, n))
        means[start:stop] = d[idx].mean(axis=1)
    alpha = 1.0 - float(confidence)
    lo, hi = np.quantile(means, [alpha / 2.0, 1.0 - alpha / 2.0])
    mean = float(d.mean())
    # the quantiles of a constant set of means can round one ulp away from the mean; keep lo <= mean <= hi
    lo, hi = float(min(lo, mean, hi)), float(max(hi, mean, lo))
    return PairedDifference(
        mean=mean,
        ci_low=lo,
        ci_high=hi,
        num_scenarios=int(n),
        excludes_zero=bool(lo > TIE_TOLERANCE or hi < -TIE_TOLERANCE),
        wins=int(np.sum(d > TIE_TOLERANCE)),
        losses=int(np.sum(d < -TIE_TOLERANCE)),
        ties=int(np.sum(np.abs(d) <= TIE_TOLERANCE)),
    )


def pair_key(a: str, b: str) -> str:
    """Key of the pair (A, B) in a comparisons block: ``"A vs B"`` (difference A - B)."""
    return f"{a} vs {b}"


def comparisons_block(
    scores_by_planner: Mapping[str, Sequence[float]],
    *,
    num_resamples: int = NUM_RESAMPLES,
    seed: int = SEED,
    confidence: float = CONFIDENCE,
) -> dict[str, Any]:
    """``{"method": {...}, "pairs": {"A vs B": PairedDifference fields}}`` for every pair A before B.

    Args:
        scores_by_planner: planner -> (S,) per-scenario scores, all in the same scenario order; the mapping's
            order is the planner order (the ``--planners`` order), and each pair's difference is A - B.
    """
    names = list(scores_by_planner)
    pairs: dict[str, Any] = {}
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            diff = paired_bootstrap(
                scores_by_planner[a],
                scores_by_planner[b],
                num_resamples=num_resamples,
                seed=seed,
                confidence=confidence,
            )
            pairs[pair_key(a, b)] = diff.to_dict()
    return {"method": method_description(num_resamples, seed, confidence), "pairs": pairs}


def verdict(diff: PairedDifference | Mapping[str, Any], better_if_positive: str, better_if_negative: str) -> str:
    """``better_if_positive`` / ``better_if_negative`` when the interval excludes 0, else ``"tie"``."""
    d = diff.to_dict() if isinstance(diff, PairedDifference) else diff
    if not d["excludes_zero"]:
        return "tie"
    return better_if_positive if d["mean"] > 0 else better_if_negative


def format_difference(diff: PairedDifference | Mapping[str, Any], scale: float = 100.0) -> str:
    """``+1.23 [-0.40, +2.91]``: the mean and the interval, x ``scale``."""
    d = diff.to_dict() if isinstance(diff, PairedDifference) else diff
    return f"{d['mean'] * scale:+.2f} [{d['ci_low'] * scale:+.2f}, {d['ci_high'] * scale:+.2f}]"


# ------------------------------------------------------------------------------------------- saved runs
@dataclass(frozen=True)
class MetricChange:
    """One metric (or step counter) of one scenario that differs between run A and run B.

    Attributes:
        metric: the ``scenarios.csv`` metric name.
        value_a, value_b: its values (``nan`` = not computable).
        impact: [score fraction] how much the scenario score moves when only this metric changes: the larger
            of ``|score(A with this metric of B) - score(A)|`` and ``|score(B) - score(B with this metric of
            A)|`` under the mode's aggregation (nuPlan CLS or OLS); 0 for a metric that does not enter the
            score (metres, counters); ``nan`` when it cannot be evaluated.
    """

    metric: str
    value_a: float
    value_b: float
    impact: float


@dataclass(frozen=True)
class FlippedScenario:
    """A scenario whose score differs between the two runs by more than :data:`TIE_TOLERANCE`.

    Attributes:
        scenario_id, scenario_type: identification (type of run A).
        score_a, score_b: scenario scores [fraction]; ``delta = score_b - score_a``.
        changed_metrics: metrics with ``|value_b - value_a| > METRIC_TOLERANCE`` (or only one side computable),
            largest impact first, then largest ``|change|``, then name.
        changed_counters: ``fallback.*`` / ``violations.*`` step counters that differ (absent = 0), by name.
    """

    scenario_id: str
    scenario_type: str
    score_a: float
    score_b: float
    changed_metrics: tuple[MetricChange, ...]
    changed_counters: tuple[MetricChange, ...] = ()

    @property
    def delta(self) -> float:
        return self.score_b - self.score_a


@dataclass(frozen=True)
class PlannerComparison:
    """Planner ``planner_a`` of run A against ``planner_b`` of run B on their common scenarios.

    Attributes:
        difference: paired difference **B - A** (``wins`` = scenarios where B scores higher).
        flips: every flipped scenario, largest ``|score_b - score_a|`` first (ties by scenario_id).
    """

    planner_a: str
    planner_b: str
    difference: PairedDifference
    flips: tuple[FlippedScenario, ...]

    @property
    def label(self) -> str:
        return self.planner_a if self.planner_a == self.planner_b else f"{self.planner_a} (A) vs {self.planner_b} (B)"


@dataclass(frozen=True)
class RunComparison:
    """Two saved runs paired by ``scenario_id``.

    Attributes:
        run_a, run_b: the run directories; mode_a / mode_b: their ``summary.json`` modes (None without one).
        num_scenarios_a, num_scenarios_b: scenarios of each run (of the compared planners).
        num_common: scenarios present in both (the paired ones).
        dropped_a, dropped_b: scenario ids only in run A / only in run B (not compared), in file order.
        planners: one comparison per compared planner (pair).
        method: :func:`method_description` of the bootstrap.
        environment_notes: :func:`environment_notes` of the two runs' ``run.json`` (the same commit can score
            differently in another numerical environment, so a difference between environments is not only the
            change under test).
    """

    run_a: str
    run_b: str
    mode_a: str | None
    mode_b: str | None
    num_scenarios_a: int
    num_scenarios_b: int
    num_common: int
    dropped_a: tuple[str, ...]
    dropped_b: tuple[str, ...]
    planners: tuple[PlannerComparison, ...]
    method: dict[str, Any]
    environment_notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON document of ``gcpgp-opt compare --json`` (``docs/results_schema.md``); NaN -> None."""
        return json_safe(
            {
                "run_a": self.run_a,
                "run_b": self.run_b,
                "mode_a": self.mode_a,
                "mode_b": self.mode_b,
                "num_scenarios_a": self.num_scenarios_a,
                "num_scenarios_b": self.num_scenarios_b,
                "num_common": self.num_common,
                "dropped_a": list(self.dropped_a),
                "dropped_b": list(self.dropped_b),
                "method": {**self.method, "statistic": "mean over scenarios of score(run B) - score(run A)"},
                "environment_notes": list(self.environment_notes),
                "planners": [
                    {
                        "planner_a": p.planner_a,
                        "planner_b": p.planner_b,
                        "difference": p.difference.to_dict(),
                        "verdict": verdict(p.difference, "B better", "A better"),
                        "num_flips": len(p.flips),
                        "flips": [
                            {
                                "scenario_id": f.scenario_id,
                                "scenario_type": f.scenario_type,
                                "score_a": f.score_a,
                                "score_b": f.score_b,
                                "delta": f.delta,
                                "changed_metrics": [asdict(m) for m in f.changed_metrics],
                                "changed_counters": [asdict(m) for m in f.changed_counters],
                            }
                            for f in p.flips
                        ],
                    }
                    for p in self.planners
                ],
            }
        )


def json_safe(obj: Any) -> Any:
    """NaN / inf -> None (strict JSON); tuples -> lists; numpy scalars -> Python numbers."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return json_safe(obj.item())
    return obj


@dataclass(frozen=True)
class _ScenarioRow:
    scenario_type: str
    values: dict[str, float]  # metric -> value, "score" included


@dataclass(frozen=True)
class _SavedRun:
    path: Path
    mode: str | None
    planners: dict[str, dict[str, _ScenarioRow]]  # planner -> scenario_id -> row, in file order
    environments: list[dict[str, str]] | None  # run.json "environments" (None: not recorded)


def _environments(path: Path) -> list[dict[str, str]] | None:
    """The ``environments`` of a run's ``run.json`` (None when the file or the key is missing or unreadable)."""
    try:
        envs = json.loads((path / "run.json").read_text()).get("environments")
    except (OSError, json.JSONDecodeError, AttributeError):
        return None
    if not isinstance(envs, list) or not envs or not all(isinstance(e, dict) for e in envs):
        return None
    return [{str(k): str(v) for k, v in e.items()} for e in envs]


def environment_notes(a: list[dict[str, str]] | None, b: list[dict[str, str]] | None) -> tuple[str, ...]:
    """What the two runs' software environments say about comparing them: one note per run that does not record
    its environment or ran in several, and one listing every entry that differs between the environments of
    their last parts (``key A -> B``); empty when both ran in the same environment."""
    notes = []
    for label, envs in (("A", a), ("B", b)):
        if envs is None:
            notes.append(f"run {label} does not record its environment")
        elif len(envs) > 1:
            notes.append(f"run {label} ran in {len(envs)} environments")
    if a is not None and b is not None:
        ea, eb = a[-1], b[-1]
        diff = [f"{k} {ea.get(k, 'missing')} -> {eb.get(k, 'missing')}" for k in {**ea, **eb} if ea.get(k) != eb.get(k)]
        if diff:
            notes.append("environments differ: " + ", ".join(diff))
    return tuple(notes)


_CSV_COLUMNS = ("planner", "scenario_id", "scenario_type", "metric", "value")
_COUNTER_PREFIXES = ("fallback.", "violations.")


def _read_run(run_dir: str | os.PathLike[str], label: str) -> _SavedRun:
    path = Path(run_dir)
    csv_path = path / "scenarios.csv"
    if not csv_path.is_file():
        raise CompareError(f"run {label} {path}: no scenarios.csv (not a gcpgp-opt benchmark output directory)")
    mode: str | None = None
    if (path / "summary.json").is_file():
        try:
            mode = json.loads((path / "summary.json").read_text()).get("mode")
        except (json.JSONDecodeError, AttributeError) as exc:
            raise CompareError(f"run {label} {path}: unreadable summary.json ({exc})") from exc
    planners: dict[str, dict[str, _ScenarioRow]] = {}
    with csv_path.open(newline="") as fh:
        reader = csv.reader(fh)
        header = tuple(next(reader, ()))
        if header != _CSV_COLUMNS:
            raise CompareError(f"run {label} {csv_path}: header {list(header)} is not {list(_CSV_COLUMNS)}")
        for line, row in enumerate(reader, start=2):
            if len(row) != len(_CSV_COLUMNS):
                raise CompareError(f"run {label} {csv_path}:{line}: expected 5 columns, got {len(row)}")
            planner, sid, stype, metric, value = row
            try:
                v = float(value)
            except ValueError as exc:
                raise CompareError(f"run {label} {csv_path}:{line}: value {value!r} is not a number") from exc
            rows = planners.setdefault(planner, {})
            if sid not in rows:
                rows[sid] = _ScenarioRow(stype, {})
            elif metric in rows[sid].values:
                raise CompareError(f"run {label} {csv_path}:{line}: duplicate {planner} / {sid} / {metric}")
            rows[sid].values[metric] = v
    for planner, rows in planners.items():
        for sid, r in rows.items():
            if "score" not in r.values or not math.isfinite(r.values["score"]):
                raise CompareError(f"run {label} {csv_path}: {planner} / {sid} has no finite score row")
    return _SavedRun(path, mode, planners, _environments(path))


def _closed_loop_scorer() -> Callable[[Mapping[str, float]], float]:
    from gcpgp_opt.metrics.aggregate import closed_loop_score

    return closed_loop_score


def _open_loop_score(m: Mapping[str, float]) -> float:
    """OLS of the open-loop sub-scores (the formula of ``gcpgp_opt.metrics.open_loop.compute_open_loop``)."""
    return m["miss_rate"] * (m["ade"] + m["fde"] + 2.0 * m["ahe"] + 2.0 * m["fhe"]) / 6.0


_OPEN_LOOP_SCORE_NAMES = frozenset(("ade", "fde", "ahe", "fhe", "miss_rate"))


def _impact(metric: str, va: Mapping[str, float], vb: Mapping[str, float]) -> float:
    """:attr:`MetricChange.impact` of ``metric`` between the metric sets ``va`` (run A) and ``vb`` (run B)."""
    if metric == "ols":  # the open-loop scenario score itself, kept as a metric row
        return abs(vb[metric] - va[metric])
    names: frozenset[str]
    from gcpgp_opt.metrics.aggregate import CLOSED_LOOP_KEYS

    if metric in CLOSED_LOOP_KEYS:
        names, scorer = frozenset(CLOSED_LOOP_KEYS), _closed_loop_scorer()
    elif metric in _OPEN_LOOP_SCORE_NAMES:
        names, scorer = _OPEN_LOOP_SCORE_NAMES, _open_loop_score
    else:
        return 0.0
    if not all(k in va and k in vb for k in names):
        return float("nan")
    base_a = {k: va[k] for k in names}
    base_b = {k: vb[k] for k in names}
    if not all(math.isfinite(v) for v in (*base_a.values(), *base_b.values())):
        return float("nan")
    one_a = scorer({**base_a, metric: base_b[metric]}) - scorer(base_a)
    one_b = scorer(base_b) - scorer({**base_b, metric: base_a[metric]})
    return float(max(abs(one_a), abs(one_b)))


def _differs(x: float, y: float, tol: float) -> bool:
    fx, fy = math.isfinite(x), math.isfinite(y)
    if fx != fy:
        return True
    return fx and abs(x - y) > tol


def _flip(sid: str, ra: _ScenarioRow, rb: _ScenarioRow) -> FlippedScenario:
    va, vb = ra.values, rb.values
    metrics: list[MetricChange] = []
    counters: list[MetricChange] = []
    for key in sorted(set(va) | set(vb)):
        if key == "score":
            continue
        if key.startswith(_COUNTER_PREFIXES):
            x, y = va.get(key, 0.0), vb.get(key, 0.0)
            if _differs(x, y, METRIC_TOLERANCE):
                counters.append(MetricChange(key, x, y, 0.0))
            continue
        x, y = va.get(key, float("nan")), vb.get(key, float("nan"))
        if _differs(x, y, METRIC_TOLERANCE):
            metrics.append(MetricChange(key, x, y, _impact(key, va, vb)))

    def order(m: MetricChange) -> tuple[float, float, str]:
        impact = m.impact if math.isfinite(m.impact) else 0.0
        change = abs(m.value_b - m.value_a)
        return (-impact, -(change if math.isfinite(change) else math.inf), m.metric)

    return FlippedScenario(
        scenario_id=sid,
        scenario_type=ra.scenario_type,
        score_a=va["score"],
        score_b=vb["score"],
        changed_metrics=tuple(sorted(metrics, key=order)),
        changed_counters=tuple(counters),
    )


def _planner_pairs(
    run_a: _SavedRun, run_b: _SavedRun, planner: str | None, planner_a: str | None, planner_b: str | None
) -> list[tuple[str, str]]:
    def need(run: _SavedRun, label: str, name: str) -> None:
        if name not in run.planners:
            raise CompareError(
                f"planner {name!r} is not in run {label} {run.path} (it has {', '.join(run.planners) or 'none'})"
            )

    if (planner_a is None) != (planner_b is None):
        raise CompareError("--planner-a and --planner-b go together: give both (or use --planner)")
    if planner_a is not None and planner_b is not None:
        if planner is not None:
            raise CompareError("give either --planner or --planner-a/--planner-b, not both")
        need(run_a, "A", planner_a)
        need(run_b, "B", planner_b)
        return [(planner_a, planner_b)]
    if planner is not None:
        need(run_a, "A", planner)
        need(run_b, "B", planner)
        return [(planner, planner)]
    common = [p for p in run_a.planners if p in run_b.planners]
    if not common:
        raise CompareError(
            f"runs {run_a.path} and {run_b.path} have no planner in common "
            f"(A: {', '.join(run_a.planners)}; B: {', '.join(run_b.planners)}); use --planner-a/--planner-b"
        )
    return [(p, p) for p in common]


def compare_runs(
    summary_a_dir: str | os.PathLike[str],
    summary_b_dir: str | os.PathLike[str],
    planner: str | None = None,
    *,
    planner_a: str | None = None,
    planner_b: str | None = None,
    num_resamples: int = NUM_RESAMPLES,
    seed: int = SEED,
    confidence: float = CONFIDENCE,
) -> RunComparison:
    """Run B against run A, per planner, on the scenarios both runs contain (paired by ``scenario_id``).

    Args:
        summary_a_dir, summary_b_dir: benchmark output directories (their ``scenarios.csv`` is read; the
            ``summary.json`` mode, if present, must not mix open loop with closed loop).
        planner: compare only this planner (it must be in both runs). Default: every planner of run A that
            is also in run B, in run A's order.
        planner_a, planner_b: instead, planner ``planner_a`` of run A against ``planner_b`` of run B (both or
            neither; the two directories may be the same run).
        num_resamples, seed, confidence: bootstrap settings (module docstring).
    """
    run_a = _read_run(summary_a_dir, "A")
    run_b = _read_run(summary_b_dir, "B")
    if run_a.mode and run_b.mode and (run_a.mode == "open-loop") != (run_b.mode == "open-loop"):
        raise CompareError(f"run A is {run_a.mode} and run B is {run_b.mode}: open- and closed-loop scores differ")
    pairs = _planner_pairs(run_a, run_b, planner, planner_a, planner_b)
    ids_a: dict[str, None] = {}
    ids_b: dict[str, None] = {}
    for pa, pb in pairs:
        ids_a.update(dict.fromkeys(run_a.planners[pa]))
        ids_b.update(dict.fromkeys(run_b.planners[pb]))
    comparisons: list[PlannerComparison] = []
    common_all: set[str] = set()
    for pa, pb in pairs:
        rows_a, rows_b = run_a.planners[pa], run_b.planners[pb]
        common = [sid for sid in rows_a if sid in rows_b]
        if not common:
            raise CompareError(f"{pa} (run A) and {pb} (run B) share no scenario_id")
        common_all.update(common)
        sa = np.array([rows_a[s].values["score"] for s in common])
        sb = np.array([rows_b[s].values["score"] for s in common])
        diff = paired_bootstrap(sb, sa, num_resamples=num_resamples, seed=seed, confidence=confidence)
        flips = [
            _flip(s, rows_a[s], rows_b[s])
            for s in common
            if abs(rows_b[s].values["score"] - rows_a[s].values["score"]) > TIE_TOLERANCE
        ]
        flips.sort(key=lambda f: (-abs(f.delta), f.scenario_id))
        comparisons.append(PlannerComparison(pa, pb, diff, tuple(flips)))
    return RunComparison(
        run_a=str(run_a.path),
        run_b=str(run_b.path),
        mode_a=run_a.mode,
        mode_b=run_b.mode,
        num_scenarios_a=len(ids_a),
        num_scenarios_b=len(ids_b),
        num_common=len(common_all),
        dropped_a=tuple(s for s in ids_a if s not in ids_b),
        dropped_b=tuple(s for s in ids_b if s not in ids_a),
        planners=tuple(comparisons),
        method=method_description(num_resamples, seed, confidence),
        environment_notes=environment_notes(run_a.environments, run_b.environments),
    )
