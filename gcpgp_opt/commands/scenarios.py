"""``gcpgp-opt scenarios``: generate a synthetic suite, or read CommonRoad recordings, and summarise them.

Synthetic::

    gcpgp-opt scenarios --suite synthetic-intersections --num 50 --seed 0 --out DIR [--workers N]

writes the suite to DIR (:func:`gcpgp_opt.scenarios.suite.generate_suite`) and prints the scenario types.

Recorded traffic::

    gcpgp-opt scenarios --scenario-dir DIR [--out DIR] [--min-history 2.0] [--min-future 4.0] [--max-per-file N]

reads every CommonRoad ``*.xml`` of DIR (or one file), prints per-file and total ego candidates and the share
with a route found, and with ``--out`` writes each scenario as ``<scenario_id>.npz`` (:func:`save_scenario`).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Mapping
from pathlib import Path

from gcpgp_opt.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--suite", help="synthetic suite name, e.g. synthetic-intersections")
    src.add_argument("--scenario-dir", type=Path, help="folder of CommonRoad .xml files (or one file)")
    parser.add_argument("--num", type=int, default=50, help="number of synthetic scenarios (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (suite generation / --max-per-file choice)")
    parser.add_argument("--out", type=Path, help="output folder for the scenario .npz files")
    parser.add_argument("--workers", type=int, default=1, help="parallel workers for suite generation (default 1)")
    parser.add_argument("--min-history", type=float, default=2.0, help="[s] recorded history an ego needs (2.0)")
    parser.add_argument("--min-future", type=float, default=4.0, help="[s] recorded future an ego needs (4.0)")
    parser.add_argument("--max-per-file", type=int, default=None, help="keep at most N scenarios per file (random)")


def _print_types(counts: Mapping[str, int] | Mapping[object, int]) -> None:
    rows = [(str(getattr(k, "value", k)), int(v)) for k, v in counts.items()]
    width = max([len("type"), *(len(r[0]) for r in rows)])
    print(f"{'type':<{width}}  count")
    for name, n in sorted(rows):
        print(f"{name:<{width}}  {n:5d}")
    print(f"{'total':<{width}}  {sum(n for _, n in rows):5d}")


def _run_suite(args: argparse.Namespace) -> int:
    if args.out is None:
        raise UserError("--suite needs --out DIR (where the scenarios are written)")
    if args.num < 1:
        raise UserError(f"--num must be >= 1, got {args.num}")
    if args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    from gcpgp_opt.scenarios.suite import generate_suite, type_counts

    t0 = time.perf_counter()
    scenarios = generate_suite(args.suite, args.num, args.seed, args.out, args.workers, progress=True)
    print(
        f"wrote {len(scenarios)} scenarios of suite {args.suite!r} (seed {args.seed}) to {args.out} "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    _print_types(type_counts(scenarios))
    return 0


def _run_commonroad(args: argparse.Namespace) -> int:
    from gcpgp_opt.scenarios.commonroad import load_commonroad_scenarios
    from gcpgp_opt.scenarios.io import save_scenario
    from gcpgp_opt.scenarios.suite import type_counts

    if not args.scenario_dir.exists():
        raise UserError(f"{args.scenario_dir}: no such file or directory")
    if args.max_per_file is not None and args.max_per_file < 1:
        raise UserError(f"--max-per-file must be >= 1, got {args.max_per_file}")
    t0 = time.perf_counter()
    scenarios, report = load_commonroad_scenarios(
        args.scenario_dir,
        min_history_s=args.min_history,
        min_future_s=args.min_future,
        max_per_file=args.max_per_file,
        seed=args.seed,
        progress=True,
    )
    elapsed = time.perf_counter() - t0
    for path, reason in report.failed:
        print(f"skipped unreadable file {path}: {reason}")
    if not report.files:
        raise UserError(f"{args.scenario_dir}: no readable CommonRoad file ({len(report.failed)} skipped)")
    width = max([len("file"), *(len(f.file) for f in report.files)])
    print(f"{'file':<{width}}  objects  candidates  routed   share  skipped")
    for f in report.files:
        share = f"{f.num_routed / f.num_candidates:6.1%}" if f.num_candidates else "     -"
        skipped = ", ".join(f"{k}: {v}" for k, v in f.skipped) or "-"
        print(f"{f.file:<{width}}  {f.num_obstacles:7d}  {f.num_candidates:10d}  {f.num_routed:6d}  {share}  {skipped}")
    total_share = f"{report.route_share:6.1%}" if report.num_candidates else "     -"
    n_obj = sum(f.num_obstacles for f in report.files)
    print(
        f"{'total':<{width}}  {n_obj:7d}  {report.num_candidates:10d}  {report.num_routed:6d}  {total_share}  "
        + (", ".join(f"{k}: {v}" for k, v in sorted(report.skipped.items())) or "-")
    )
    print(
        f"read {len(report.files)} files in {elapsed:.2f} s; {len(scenarios)} scenarios "
        f"(min history {args.min_history:g} s, min future {args.min_future:g} s)"
    )
    _print_types(type_counts(scenarios))
    if args.out is not None:
        from gcpgp_opt.progress import progress_bar

        for s in progress_bar(scenarios, desc="writing", unit="scenario"):
            save_scenario(s, Path(args.out) / f"{s.scenario_id}.npz")
        print(f"wrote {len(scenarios)} scenarios to {args.out}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.suite is not None:
        return _run_suite(args)
    return _run_commonroad(args)
