"""Benchmark of the PGP planning step and of training throughput (one CPU thread).

::

    python benchmarks/model_timing.py [--checkpoint checkpoints/pgp/model.pt] [--suite synthetic-diverse]
        [--num-scenarios 4] [--seed 0] [--steps 30] [--train-steps 6] [--batch-size 32]

Planning step: the ``gcpgp`` planner (hard mask, K = 1000) on ``--steps`` planner inputs taken from the
suite's expert logs (map-node cache warm, as in simulation after the first step); prints the median and
90th percentile of ``time_ms.features`` / ``time_ms.model`` (forward incl. sampling and clustering) /
``time_ms.postprocess`` (mode -> Trajectory) / total, and of the clustering alone (k-means + Ward on the
1000 samples). Training: ``--train-steps`` optimiser steps on batches of ``--batch-size`` samples with
K = ``--train-num-samples`` (first step excluded as warm-up); prints samples/s.

Without ``--checkpoint`` (or when the committed ``checkpoints/pgp/model.pt`` is missing) a randomly
initialised model is used, which is said in the output (a trained policy samples fewer distinct traversals,
so the traversal attention is usually cheaper).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np
import torch

from gcpgp_opt.planners.base import PlannerInitialization, PlannerInput
from gcpgp_opt.predict.clustering import cluster_modes
from gcpgp_opt.predict.features import FeatureConfig, FeatureError, MapNodeCache, collate, sample_from_scenario
from gcpgp_opt.predict.losses import total_loss
from gcpgp_opt.predict.model import PGPConfig, PGPModel, count_parameters
from gcpgp_opt.predict.planners import CHECKPOINT_DIR, PGPPlanner
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import AgentTracks


def planner_input(scenario: Scenario, iteration: int) -> PlannerInput:
    """The input an open-loop simulation gives at ``iteration`` (2 s of logged history)."""
    k = scenario.index_of_iteration(iteration)
    sl = slice(max(0, k - scenario.num_history), k + 1)
    fields = ("x", "y", "heading", "vx", "vy", "length", "width", "valid")
    agents = AgentTracks(
        track_id=scenario.agents.track_id,
        agent_type=scenario.agents.agent_type,
        **{f: getattr(scenario.agents, f)[:, sl] for f in fields},
    )
    return PlannerInput(
        iteration, iteration * scenario.dt, scenario.ego.slice(sl), agents, scenario.traffic_lights.at(k)
    )


def _stats(name: str, values: Sequence[float]) -> str:
    v = np.asarray(values, float)
    return f"{name:<22} median {np.median(v):8.2f} ms   p90 {np.percentile(v, 90):8.2f} ms   (n={len(v)})"


def _load_model(checkpoint: str | None) -> tuple[PGPModel, FeatureConfig]:
    """The model (``checkpoint``, else the committed pgp one, else random weights) and its feature config."""
    from gcpgp_opt.predict.checkpoint import load_checkpoint

    ck_path = checkpoint or (CHECKPOINT_DIR / "pgp" / "model.pt")
    try:
        ck = load_checkpoint(ck_path)
        model, fcfg, which = ck.model, ck.feature_config, f"checkpoint {ck_path}"
    except FileNotFoundError:
        if checkpoint:
            raise
        torch.manual_seed(0)
        fcfg = FeatureConfig()
        model, which = PGPModel(PGPConfig(node_feat_size=fcfg.num_node_features)).eval(), "random weights"
    print(f"model: {which}, {count_parameters(model)} parameters, K = {model.config.num_samples}, 1 thread")
    return model, fcfg


def _time_planning(model: PGPModel, fcfg: FeatureConfig, scenarios: Sequence[Scenario], steps: int) -> None:
    """The planning step: ``gcpgp`` steps spread over the scenarios, and the clustering alone."""
    per_sc = max(1, int(np.ceil(steps / len(scenarios))))
    feats, mdl, post, total, clus = [], [], [], [], []
    for sc in scenarios:
        planner = PGPPlanner(model, fcfg, name="gcpgp", route_conditioning="hard", seed=0)
        planner.initialize(PlannerInitialization(sc.map, sc.route, sc.mission_goal, sc.ego_params, sc.dt))
        its = np.linspace(0, sc.num_iterations - 1, per_sc + 1).astype(int)
        planner.compute_planner_trajectory(planner_input(sc, int(its[0])))  # builds the map-node cache
        for it in its[1:]:
            inp = planner_input(sc, int(it))
            t0 = time.perf_counter()
            planner.compute_planner_trajectory(inp)
            total.append(1e3 * (time.perf_counter() - t0))
            rep = planner.step_report()
            feats.append(rep["time_ms.features"])
            mdl.append(rep["time_ms.model"])
            post.append(rep["time_ms.postprocess"])
            if rep["fallback.features"] or rep["fallback.model"]:
                print(f"  (fallback at {sc.scenario_id} iteration {it})")
        clus += _time_clustering(model, planner, sc, int(its[-1]))
    print("planning step (gcpgp, K = 1000):")
    for name, vals in (
        ("features", feats),
        ("model (incl. cluster)", mdl),
        ("  clustering alone", clus),
        ("postprocess", post),
        ("total step", total),
    ):
        print("  " + _stats(name, vals))


def _time_clustering(model: PGPModel, planner: PGPPlanner, sc: Scenario, iteration: int) -> list[float]:
    """[ms] three timings of the clustering alone on the samples of one forward at ``iteration`` (none when the
    features cannot be built there)."""
    clus: list[float] = []
    with torch.no_grad():
        try:
            batch = planner._features(planner_input(sc, iteration))
        except FeatureError:
            return clus
        out = model(batch, generator=torch.Generator().manual_seed(0), route_conditioning="hard", return_samples=True)
        assert out.samples is not None
        for _ in range(3):
            t0 = time.perf_counter()
            cluster_modes(out.samples, model.config.num_modes, torch.Generator().manual_seed(0))
            clus.append(1e3 * (time.perf_counter() - t0))
    return clus


def _time_training(
    model: PGPModel, fcfg: FeatureConfig, scenarios: Sequence[Scenario], args: argparse.Namespace
) -> None:
    """Training throughput: ``args.train_steps`` optimiser steps (+1 warm-up) of a copy of ``model``."""
    cache = MapNodeCache(max_maps=2)
    samples = []
    for sc in scenarios:
        for it in range(0, sc.num_iterations, 10):
            try:
                samples.append(sample_from_scenario(sc, it, fcfg, cache))
            except FeatureError:
                pass
    rng = np.random.default_rng(0)
    train_model = PGPModel(model.config).train()
    train_model.load_state_dict(model.state_dict())
    opt = torch.optim.AdamW(train_model.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    times = []
    for step in range(args.train_steps + 1):
        idx = rng.choice(len(samples), size=min(args.batch_size, len(samples)), replace=False)
        batch = collate([samples[i] for i in idx])
        t0 = time.perf_counter()
        res = total_loss(train_model(batch, generator=gen, num_samples=args.train_num_samples), batch)
        opt.zero_grad()
        res["loss"].backward()
        torch.nn.utils.clip_grad_norm_(train_model.parameters(), 10.0)
        opt.step()
        if step:
            times.append(time.perf_counter() - t0)
    bs = min(args.batch_size, len(samples))
    print(
        f"training: batch {bs}, K = {args.train_num_samples}: median {1e3 * np.median(times):.0f} ms/step, "
        f"{bs / np.median(times):.1f} samples/s (1 thread, {len(samples)} samples from {len(scenarios)} scenarios)"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/model_timing.py", description=__doc__)
    parser.add_argument("--checkpoint", default=None, help="model checkpoint (default: committed pgp, else random)")
    parser.add_argument("--suite", default="synthetic-diverse")
    parser.add_argument("--num-scenarios", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=30, help="planning steps timed")
    parser.add_argument("--train-steps", type=int, default=6, help="training steps timed (+1 warm-up)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--train-num-samples", type=int, default=1000, help="K during the training steps")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from gcpgp_opt.scenarios.suite import load_suite

    model, fcfg = _load_model(args.checkpoint)
    scenarios = load_suite(args.suite, args.num_scenarios, args.seed)
    _time_planning(model, fcfg, scenarios, args.steps)
    _time_training(model, fcfg, scenarios, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
