"""Open-loop accuracy of PGP checkpoints on recorded traffic and on the synthetic suite.

For each checkpoint: minADE5 / minADE10 / MR5 / MR10 (2 m) / minFDE1 over every ``--every``-th iteration of
the recorded egos of one split (futures shorter than 8 s count over their valid steps) and of a synthetic
suite, with and without GC-PGP's hard route mask at inference (``gcpgp`` / ``pgp``). Prints one table and
writes it as JSON (``--out``, refused if it exists).

    python benchmarks/predictor_open_loop.py --checkpoints checkpoints/pgp/model.pt checkpoints/pgp-real/model.pt \\
        --scenario-dir ../shared/data/commonroad ../shared/data/commonroad-highway --split eval \\
        --suite synthetic-intersections --num-scenarios 100 --seed 0 --out results/predictor/eval.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch


def _loader(scenarios, fcfg, every):  # type: ignore[no-untyped-def]
    from gcpgp_opt.predict.dataset import PGPDataset, make_loader

    ds = PGPDataset(scenarios, fcfg, every=every)
    return lambda: make_loader(ds, 32, shuffle=False, seed=0), len(ds)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoints", nargs="+", type=Path, required=True)
    ap.add_argument("--scenario-dir", nargs="+", type=Path, required=True)
    ap.add_argument("--split", choices=["dev", "eval"], required=True)
    ap.add_argument("--suite", default="synthetic-intersections")
    ap.add_argument("--num-scenarios", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if args.out.exists():
        raise SystemExit(f"{args.out}: exists; choose another --out")
    torch.set_num_threads(1)
    from gcpgp_opt.predict.checkpoint import load_checkpoint
    from gcpgp_opt.predict.train import evaluate
    from gcpgp_opt.scenarios.commonroad import load_commonroad_scenarios
    from gcpgp_opt.scenarios.suite import load_suite

    cks = {str(p): load_checkpoint(p) for p in args.checkpoints}
    fcfg = next(iter(cks.values())).feature_config
    recorded, _ = load_commonroad_scenarios(args.scenario_dir, split=args.split)
    sets = {
        f"recorded-{args.split}": _loader(recorded, fcfg, args.every),
        f"{args.suite}-s{args.seed}": _loader(load_suite(args.suite, args.num_scenarios, args.seed), fcfg, args.every),
    }
    rows = []
    for path, ck in cks.items():
        for name, (batches, n) in sets.items():
            for mask in ("none", "hard"):
                t0 = time.perf_counter()
                m = evaluate(ck.model, batches(), route_conditioning=mask)
                rows.append({"checkpoint": path, "data": name, "samples": n, "route_mask": mask, **m})
                print(
                    f"{path:40s} {name:28s} mask={mask:4s} n={n:5d} minADE5 {m['min_ade_5']:.3f} "
                    f"minADE10 {m['min_ade_10']:.3f} MR5 {m['miss_rate_5']:.3f} MR10 {m['miss_rate_10']:.3f} "
                    f"minFDE1 {m['min_fde_1']:.3f} ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps({"command": vars(args) | {"checkpoints": list(cks)}, "rows": rows}, default=str, indent=1)
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
