"""Generation-speed benchmark of the synthetic suites.

``python benchmarks/suite_generation.py --num 1000 --workers 2`` prints scenarios/s, total wall time and the
regeneration statistics (attempts per scenario, rejection reasons), plus the CPU time of the main process and
its workers and the load average before / after (wall time on a shared machine depends on the other jobs; the
CPU time much less).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from collections.abc import Sequence

from gcpgp_opt.scenarios.suite import GENERATOR_VERSION, SUITES, generate_suite, type_counts


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/suite_generation.py", description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="synthetic-intersections", choices=sorted(SUITES))
    parser.add_argument("--num", type=int, default=200, help="scenarios to generate")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--save", action="store_true", help="also write the npz files + manifest (temp dir)")
    parser.add_argument("--progress", action="store_true")
    args = parser.parse_args(argv)
    if args.num < 1 or args.workers < 1:
        print("suite_generation: --num and --workers must be >= 1", file=sys.stderr)
        return 2
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    c0 = _cpu_s()
    if args.save:
        with tempfile.TemporaryDirectory() as tmp:
            scens = generate_suite(
                args.suite, args.num, args.seed, out_dir=tmp, workers=args.workers, progress=args.progress
            )
    else:
        scens = generate_suite(args.suite, args.num, args.seed, workers=args.workers, progress=args.progress)
    wall = time.perf_counter() - t0
    cpu = _cpu_s() - c0
    attempts = [int(s.metadata.get("attempts", 1)) for s in scens]  # type: ignore[call-overload]
    reasons: dict[str, int] = {}
    for s in scens:
        for k, v in dict(s.metadata.get("rejections", {})).items():  # type: ignore[call-overload]
            reasons[k] = reasons.get(k, 0) + int(v)
    print(f"suite {args.suite} seed {args.seed} generator {GENERATOR_VERSION}: {len(scens)} scenarios")
    print(f"wall time {wall:.2f} s with {args.workers} worker(s): {len(scens) / wall:.2f} scenarios/s")
    print(
        f"attempts per scenario: mean {sum(attempts) / len(attempts):.2f}, max {max(attempts)}; "
        f"regenerated (rejected attempts): {sum(attempts) - len(attempts)}"
    )
    print("rejections:", json.dumps(dict(sorted(reasons.items(), key=lambda kv: -kv[1]))))
    print("type counts:", json.dumps(type_counts(scens)))
    print(
        f"cpu time {cpu:.1f} s (main process + workers; {cpu / len(scens) * 1e3:.0f} ms per scenario); "
        f"1-min load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after"
    )
    return 0


def _cpu_s() -> float:
    """[s] user + system CPU time of this process and of its terminated children (the pool workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


if __name__ == "__main__":
    raise SystemExit(main())
