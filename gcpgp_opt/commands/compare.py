"""``gcpgp-opt compare``: is run B really better than run A? Paired bootstrap over their common scenarios.

    gcpgp-opt compare runs/before runs/after [--planner gcpgp-opt] [--max-flips 20] [--json OUT.json]
    gcpgp-opt compare runs/a runs/b --planner-a pdm-closed --planner-b gcpgp-opt

Reads both runs' ``scenarios.csv``, pairs the scenarios by ``scenario_id`` and prints per planner the mean
score difference B - A (x100) with its 95 % percentile-bootstrap interval (10 000 resamples, seed 0), the
verdict ("B better" / "A better" / "tie"), the W / L / T counts (B higher / lower / equal) and the scenarios
whose score changed, largest change first, with the metrics that changed (``gcpgp_opt.benchmark.compare``).
``--json`` writes the full comparison (every flipped scenario) to a new file; it never overwrites.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_a", metavar="RUN_A", help="benchmark output directory of the baseline (A)")
    parser.add_argument("run_b", metavar="RUN_B", help="benchmark output directory to compare (B)")
    parser.add_argument("--planner", default=None, help="compare only this planner (default: all common ones)")
    parser.add_argument("--planner-a", default=None, metavar="X", help="planner X of run A ...")
    parser.add_argument("--planner-b", default=None, metavar="Y", help="... against planner Y of run B")
    parser.add_argument("--max-flips", type=int, default=20, help="flipped scenarios printed per planner (20)")
    parser.add_argument("--json", default=None, metavar="OUT.json", help="write the comparison to a new file")


def _value(v: float) -> str:
    return f"{v:.3g}" if math.isfinite(v) else "nan"


def run(args: argparse.Namespace) -> int:
    from gcpgp_opt.benchmark.compare import CompareError, compare_runs, format_difference, verdict

    if args.max_flips < 0:
        raise CompareError(f"--max-flips must be >= 0, got {args.max_flips}")
    out = Path(args.json) if args.json else None
    if out is not None and out.exists():
        raise CompareError(f"--json {out} already exists; refusing to overwrite it")
    res = compare_runs(args.run_a, args.run_b, args.planner, planner_a=args.planner_a, planner_b=args.planner_b)
    conf = res.method["confidence"] * 100
    print(f"A: {res.run_a} ({res.num_scenarios_a} scenarios{', ' + res.mode_a if res.mode_a else ''})")
    print(f"B: {res.run_b} ({res.num_scenarios_b} scenarios{', ' + res.mode_b if res.mode_b else ''})")
    print(f"{res.num_common} scenarios in both; dropped {len(res.dropped_a)} only in A, {len(res.dropped_b)} only in B")
    for note in res.environment_notes:
        print(f"note: {note} (the same code can plan differently in another numerical environment)")
    for p in res.planners:
        d = p.difference
        print(
            f"{p.label}: {d.num_scenarios} paired scenarios, B - A = {format_difference(d)}"
            f" (x100, {conf:g} % CI) {verdict(d, 'B better', 'A better')}"
            f"; W {d.wins} / L {d.losses} / T {d.ties} (B higher / lower / equal)"
        )
        if not p.flips:
            continue
        shown = p.flips[: args.max_flips]
        print(
            f"  {len(p.flips)} flipped scenario(s), largest |delta| first"
            + (f" (showing {len(shown)})" if len(shown) < len(p.flips) else "")
            + ":"
        )
        for f in shown:
            changed = ", ".join(f"{m.metric} {_value(m.value_a)} -> {_value(m.value_b)}" for m in f.changed_metrics)
            counters = ", ".join(f"{m.metric} {_value(m.value_a)} -> {_value(m.value_b)}" for m in f.changed_counters)
            print(
                f"    {f.scenario_id} ({f.scenario_type}): {f.score_a * 100:.1f} -> {f.score_b * 100:.1f}"
                f" ({f.delta * 100:+.1f}); {changed or 'no metric changed'}"
                + (f"; counters: {counters}" if counters else "")
            )
    if out is not None:
        try:
            with out.open("x") as fh:
                fh.write(json.dumps(res.to_dict(), indent=2, allow_nan=False) + "\n")
        except FileExistsError as exc:
            raise CompareError(f"--json {out} already exists; refusing to overwrite it") from exc
        print(f"comparison written to {out}")
    return 0
