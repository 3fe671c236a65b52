"""``gcpgp-opt benchmark``: run planners closed / open loop on a scenario suite and score them.

    gcpgp-opt benchmark --suite synthetic-intersections --num-scenarios 100 --seed 0 \\
        --mode closed-loop-nonreactive --planners idm,pdm-closed,log-replay --out runs/bench [--workers 2]

Writes ``OUT/summary.json``, ``OUT/timings.json``, ``OUT/scenarios.csv`` (``docs/results_schema.md``) and, with
``--render K``, GIFs under ``OUT/renders/``; prints the paper-style table and the timing lines.

The whole request is checked before the first scenario runs (planner configs and checkpoints loaded, the output
directory created and writable, bounds); a bad one is one line on stderr, exit 2, nothing overwritten. Every
finished scenario is appended to ``OUT/results.jsonl``; Ctrl-C stops with one line saying how many are saved
(exit 130), SIGTERM likewise (exit 143), and ``--resume`` continues the run. ``OUT`` must be new or empty unless
``--overwrite`` (a previous run, or a folder of other files, which are kept) or ``--resume``.

Scale-out: ``--workers N`` runs N local processes; ``--dask-scheduler ADDRESS`` runs on a Dask cluster someone
else started, ``--dask-scheduler local:N`` on a ``LocalCluster`` of N one-thread worker processes that the command
starts on 127.0.0.1 and closes at the end, also on an error, Ctrl-C or SIGTERM
(:mod:`gcpgp_opt.benchmark.cluster`). All give the same ``scenarios.csv``.

Lost workers: a ``--workers`` pool that loses a worker process is restarted (a warning line) and its unfinished
scenarios run again; Dask reruns the tasks of a dead worker. A run that cannot go on (the pool keeps losing
workers, the Dask cluster has had no worker for ``--dask-worker-timeout`` seconds, ``KilledWorker``) stops with one
line saying how many scenarios are saved, exit 3; ``--resume`` continues it.

Exit status: 0 done, 2 bad request (nothing run or overwritten), 3 workers lost (partial, resumable),
130 Ctrl-C / 143 SIGTERM (partial, resumable).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

MODES = ("open-loop", "closed-loop-nonreactive", "closed-loop-reactive")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--suite", default="synthetic-intersections", help="synthetic suite name")
    parser.add_argument(
        "--num-scenarios", type=int, default=100, help="number of scenarios (default 100, at most 100000)"
    )
    parser.add_argument("--seed", type=int, default=0, help="suite seed (default 0)")
    parser.add_argument("--mode", default="closed-loop-nonreactive", choices=MODES)
    parser.add_argument("--planners", default="idm,pdm-closed,log-replay", help="comma-separated registry names")
    parser.add_argument("--out", required=True, help="output directory (new or empty unless --overwrite / --resume)")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a previous run in --out, or write into a non-empty folder (its other files are kept)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the interrupted run in --out (same options; only the missing scenarios run)",
    )
    parser.add_argument(
        "--scenario-dir",
        nargs="+",
        default=None,
        metavar="PATH",
        help="CommonRoad files or directories instead of --suite (recorded egos, balanced over files and types)",
    )
    parser.add_argument(
        "--split",
        default="all",
        choices=("all", "dev", "eval"),
        help="with --scenario-dir: the dev or eval part of the recorded files (split by file name; default all)",
    )
    parser.add_argument("--raw-tracks", action="store_true", help="with --scenario-dir: do not smooth recorded tracks")
    parser.add_argument(
        "--strict", action="store_true", help="with --scenario-dir: abort on an unreadable file instead of skipping it"
    )
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (default 1 = serial)")
    parser.add_argument(
        "--dask-scheduler",
        default=None,
        metavar="ADDRESS|local:N",
        help="run on a Dask cluster: the scheduler at ADDRESS (e.g. tcp://host:8786), or local:N, a LocalCluster "
        "of N one-thread worker processes started here and closed at the end (also on an error or Ctrl-C); the "
        "same scenarios.csv as serial or --workers",
    )
    parser.add_argument(
        "--dask-worker-timeout",
        type=float,
        default=60.0,
        metavar="SECONDS",
        help="with --dask-scheduler: fail the run (finished scenarios kept) once the cluster has had no worker, or "
        "the scheduler has not answered, for this long (default 60)",
    )
    parser.add_argument("--render", type=int, default=0, metavar="K", help="write GIFs of the first K scenarios")
    parser.add_argument("--max-iterations", type=int, default=None, help="simulate at most N iterations (>= 4)")
    parser.add_argument("--cache-dir", default=None, help="scenario cache directory of the suite loader")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--planner-config",
        action="append",
        default=[],
        metavar="NAME=YAML",
        help="configuration file of planner NAME (e.g. gcpgp-opt=configs/gcpgp_opt.yaml); repeatable",
    )
    parser.add_argument(
        "--allow-predictor-fallback",
        action="store_true",
        help="gcpgp-opt: if its predictor checkpoint cannot be loaded, run on rule-based proposals only "
        "(noted in summary.json and the table) instead of refusing the run",
    )


def _planner_options(
    items: list[str], planners: tuple[str, ...], allow_predictor_fallback: bool = False
) -> dict[str, dict[str, object]]:
    """``NAME=YAML`` items -> {name: {"config": path}} (the file itself is checked by the runner) and
    ``--allow-predictor-fallback`` -> ``{"gcpgp-opt": {"allow_predictor_fallback": True}}``."""
    from gcpgp_opt.errors import UserError

    out: dict[str, dict[str, object]] = {}
    for item in items:
        name, sep, path = item.partition("=")
        name, path = name.strip(), path.strip()
        if not sep or not name or not path:
            raise UserError(f"--planner-config expects NAME=YAML, got {item!r}")
        if name not in planners:
            raise UserError(f"--planner-config names {name!r}, which is not in --planners {','.join(planners)}")
        if name in out:
            raise UserError(f"--planner-config {name} is given twice")
        out[name] = {"config": str(Path(path))}
    if allow_predictor_fallback:
        if "gcpgp-opt" not in planners:
            raise UserError(
                f"--allow-predictor-fallback applies to gcpgp-opt, which is not in --planners {','.join(planners)}"
            )
        out.setdefault("gcpgp-opt", {})["allow_predictor_fallback"] = True
    return out


EXIT_WORKERS_LOST = 3
"""Exit status of a run stopped because its workers were lost (finished scenarios saved; ``--resume``)."""


@contextlib.contextmanager
def sigterm_stops_the_run() -> Iterator[None]:
    """While inside: SIGTERM raises :class:`gcpgp_opt.benchmark.runner.Terminated` in the main thread, so the run
    stops as on Ctrl-C (workers stopped, finished scenarios saved, partial summary). A second SIGTERM while it
    stops is ignored (SIGKILL still ends it at once). Outside the main thread nothing is changed."""
    from gcpgp_opt.benchmark.runner import Terminated

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise Terminated(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


NOTHING_SAVED = "gcpgp-opt benchmark: {how} before the first scenario ran; nothing was saved"
"""The line of a run stopped before its output was set up (``how``: ``interrupted`` for Ctrl-C)."""


def run(args: argparse.Namespace) -> int:
    try:  # Ctrl-C while the benchmark's modules load (about a second): the same line as before the first scenario
        from gcpgp_opt.benchmark.report import format_table, format_timings, summarize
        from gcpgp_opt.benchmark.runner import (
            BenchmarkConfig,
            BenchmarkFailed,
            BenchmarkInterrupted,
            run_benchmark,
            stopped_how,
        )
        from gcpgp_opt.errors import UserError
    except KeyboardInterrupt:
        print(NOTHING_SAVED.format(how="interrupted"), file=sys.stderr)
        return 128 + signal.SIGINT

    planners = tuple(p.strip() for p in args.planners.split(",") if p.strip())
    try:
        config = BenchmarkConfig(
            planners=planners,
            mode=args.mode,
            suite=args.suite,
            num_scenarios=args.num_scenarios,
            seed=args.seed,
            scenario_dir=tuple(Path(p) for p in args.scenario_dir or ()),
            split=args.split,
            raw_tracks=args.raw_tracks,
            strict=args.strict,
            workers=args.workers,
            dask_scheduler=args.dask_scheduler,
            dask_worker_timeout_s=args.dask_worker_timeout,
            render=args.render,
            max_iterations=args.max_iterations,
            cache_dir=Path(args.cache_dir) if args.cache_dir else None,
            progress=not args.no_progress,
            planner_options=_planner_options(args.planner_config, planners, args.allow_predictor_fallback),
        )
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    try:
        with sigterm_stops_the_run():
            run_ = run_benchmark(config, out_dir=args.out, resume=args.resume, overwrite=args.overwrite)
    except BenchmarkInterrupted as exc:
        print(f"gcpgp-opt benchmark: {exc} (summary.json marked partial); continue with --resume", file=sys.stderr)
        return 128 + exc.signum
    except BenchmarkFailed as exc:
        print(f"gcpgp-opt benchmark: error: {exc}", file=sys.stderr)
        return EXIT_WORKERS_LOST
    except KeyboardInterrupt as exc:  # before the run's output was set up
        signum = int(getattr(exc, "signum", signal.SIGINT))
        print(NOTHING_SAVED.format(how=stopped_how(signum)), file=sys.stderr)
        return 128 + signum
    summary, timings = summarize(run_)
    print(format_table(summary, timings))
    print(format_timings(timings))
    for note in summary["notes"]:
        print(f"note: {note}")
    if summary["errors"]:
        print(f"{len(summary['errors'])} failed planner x scenario run(s); see {Path(args.out) / 'summary.json'}")
    print(f"results written to {Path(args.out)}")
    return 0
