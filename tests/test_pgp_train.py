"""PGP training: overfitting a few real samples, fit/resume determinism, checkpoints, the train command."""

from __future__ import annotations

import csv
import sys
import types
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from gcpgp_opt.predict.batch import PGPBatch
from gcpgp_opt.predict.checkpoint import CheckpointError, CheckpointMeta, load_checkpoint, save_checkpoint
from gcpgp_opt.predict.features import FeatureConfig, MapNodeCache, collate, sample_from_scenario
from gcpgp_opt.predict.losses import LossWeights, total_loss
from gcpgp_opt.predict.model import PGPConfig, PGPModel
from gcpgp_opt.predict.train import TrainConfig, TrainData, evaluate, fit
from gcpgp_opt.scenarios.scenario import Scenario

FCFG = FeatureConfig()


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def real_batch(small_scenario: Scenario) -> PGPBatch:
    cache = MapNodeCache()
    return collate([sample_from_scenario(small_scenario, it, FCFG, cache) for it in (0, 4, 8, 12)])


def test_overfit_a_few_samples(real_batch: PGPBatch) -> None:
    torch.manual_seed(0)
    model = PGPModel(PGPConfig(num_samples=100))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(80):
        res = total_loss(model(real_batch, generator=gen), real_batch)
        opt.zero_grad()
        res["loss"].backward()
        opt.step()
        losses.append(float(res["loss"].detach()))
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    print(f"overfit: loss {first:.3f} -> {last:.3f}")
    assert last < 0.5 * first


def test_teacher_forcing_uses_gt_sequence(real_batch: PGPBatch) -> None:
    model = PGPModel(PGPConfig(num_samples=20))
    out = model(real_batch, generator=torch.Generator().manual_seed(0), teacher_forcing=True)
    assert torch.equal(out.traversals, real_batch.node_seq_gt[:, None, :].expand(-1, 20, -1))
    assert torch.isfinite(total_loss(out, real_batch, LossWeights(aggregation="mean"))["loss"])


def _fit(out: Path, batch: PGPBatch, epochs: int, resume: bool = False) -> list[dict[str, float]]:
    torch.manual_seed(0)
    model = PGPModel(PGPConfig(num_samples=30))
    halves = [
        PGPBatch(**{k: v[:2] for k, v in batch.__dict__.items()}),
        PGPBatch(**{k: v[2:] for k, v in batch.__dict__.items()}),
    ]

    def train_batches(epoch: int) -> list[PGPBatch]:
        return halves if epoch % 2 == 0 else halves[::-1]

    cfg = TrainConfig(epochs=epochs, batch_size=2, lr=2e-3, lr_step_epochs=2, val_num_samples=30)
    res = fit(
        model,
        FCFG,
        TrainData(train_batches, lambda: [batch]),
        cfg,
        out,
        CheckpointMeta(variant="pgp", data_seed=3),
        resume=resume,
        log=lambda s: None,
    )
    return [dict(r.val) for r in res.history]


def test_fit_writes_outputs_and_resume_is_exact(real_batch: PGPBatch, tmp_path: Path) -> None:
    straight = _fit(tmp_path / "a", real_batch, 3)
    _fit(tmp_path / "b", real_batch, 2)
    resumed = _fit(tmp_path / "b", real_batch, 3, resume=True)
    assert len(resumed) == 3 and resumed == straight
    a = load_checkpoint(tmp_path / "a" / "last.pt")
    b = load_checkpoint(tmp_path / "b" / "last.pt")
    for k, v in a.model.state_dict().items():
        assert torch.equal(v, b.model.state_dict()[k]), k
    best = load_checkpoint(tmp_path / "a" / "model.pt")
    assert best.train_state is None and best.meta.data_seed == 3 and best.meta.git_commit
    assert best.meta.metrics["val_min_ade_5"] == pytest.approx(min(r["min_ade_5"] for r in straight))
    rows = list(csv.DictReader((tmp_path / "a" / "metrics.csv").open()))
    assert [r["epoch"] for r in rows] == ["1", "2", "3"]
    assert {"val_min_ade_5", "val_min_ade_10", "val_miss_rate_5", "val_miss_rate_10", "val_bc"} <= set(rows[0])
    assert (tmp_path / "a" / "model.pt").stat().st_size < 5e6


def test_checkpoint_round_trip_and_mismatches(real_batch: PGPBatch, tmp_path: Path) -> None:
    model = PGPModel(PGPConfig(num_samples=50, route_conditioning="soft"))
    path = save_checkpoint(tmp_path / "m.pt", model, FCFG, CheckpointMeta(variant="soft-mask", epochs=2))
    ck = load_checkpoint(path, expected_model_config=model.config, expected_feature_config=FCFG)
    assert ck.meta.num_parameters == 150_531 and ck.meta.epochs == 2
    g1, g2 = torch.Generator().manual_seed(4), torch.Generator().manual_seed(4)
    model.eval()
    with torch.no_grad():
        assert torch.equal(model(real_batch, generator=g1).modes, ck.model(real_batch, generator=g2).modes)
    with pytest.raises(CheckpointError, match="num_samples"):
        load_checkpoint(path, expected_model_config=PGPConfig(route_conditioning="soft"))
    with pytest.raises(CheckpointError, match="use_route_feature"):
        load_checkpoint(path, expected_feature_config=replace(FCFG, use_route_feature=True))
    payload = torch.load(path, weights_only=True)
    payload["feature_version"] = "pgp-features-v0-000000000000"
    torch.save(payload, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match="feature version"):
        load_checkpoint(tmp_path / "old.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "none.pt")
    with pytest.raises(CheckpointError, match="node features"):
        save_checkpoint(tmp_path / "x.pt", model, replace(FCFG, use_route_feature=True), CheckpointMeta())


def test_evaluate_metrics_are_consistent(real_batch: PGPBatch) -> None:
    model = PGPModel(PGPConfig(num_samples=50))
    m = evaluate(model, [real_batch])
    assert m["count"] == 4
    assert m["min_ade_10"] <= m["min_ade_5"] + 1e-6
    assert m["miss_rate_10"] <= m["miss_rate_5"]
    assert m["bc"] > 0
    assert model.training  # restored


@pytest.fixture
def fake_suite(small_scenario: Scenario, monkeypatch: pytest.MonkeyPatch) -> None:
    """``load_suite(suite, num, seed)`` gives ``num`` copies of ``small_scenario`` (generator ``synth-test``)."""

    def load_suite(suite: str, num: int, seed: int, cache_dir=None, workers=1, progress=False):  # type: ignore[no-untyped-def]
        return [replace(small_scenario, scenario_id=f"s{i}") for i in range(num)]

    fake = types.ModuleType("gcpgp_opt.scenarios.suite")
    fake.load_suite = load_suite  # type: ignore[attr-defined]
    fake.GENERATOR_VERSION = "synth-test"  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "gcpgp_opt.scenarios.suite", fake)


@pytest.mark.usefixtures("fake_suite")
def test_train_command_end_to_end(tmp_path: Path) -> None:
    from gcpgp_opt.cli import main
    from gcpgp_opt.predict.dataset import split_scenarios

    out = tmp_path / "ck"
    argv = [
        "train",
        "--variant",
        "node-features",
        "--num-scenarios",
        "3",
        "--seed",
        "1000",
        "--epochs",
        "1",
        "--out",
        str(out),
        "--train-num-samples",
        "20",
        "--cache-dir",
        str(tmp_path / "cache"),
        "--batch-size",
        "4",
        "--no-progress",
        "--val-fraction",
        "0.34",
    ]
    assert main(argv) == 0
    ck = load_checkpoint(out / "model.pt")
    assert ck.feature_config.use_route_feature and ck.model_config.node_feat_size == 9
    assert "--variant node-features" in ck.meta.command and ck.meta.num_scenarios == 3
    assert ck.meta.suite_version == "synth-test" and ck.meta.data_seed == 1000
    assert main([*argv[:-2], "--val-fraction", "0.34", "--epochs", "2", "--resume"]) == 0
    assert load_checkpoint(out / "last.pt").meta.epochs == 2
    assert main(["train", "--variant", "pgp", "--num-scenarios", "0", "--out", str(out)]) == 2
    tr, va = split_scenarios(10, 0.2, 0)
    assert len(va) == 2 and sorted(tr + va) == list(range(10))


def test_warm_start_preserves_the_function(real_batch: PGPBatch) -> None:
    from gcpgp_opt.predict.train import warm_start

    torch.manual_seed(0)
    src = PGPModel(PGPConfig(num_samples=40)).eval()
    # node-features: one more input column (zero-initialised) -> same outputs on the 8 shared features
    wide = PGPModel(PGPConfig(num_samples=40, node_feat_size=9)).eval()
    assert warm_start(wide, src) == ["encoder.node.emb.weight"]
    extra = torch.cat([real_batch.node_feats, torch.ones_like(real_batch.node_feats[..., :1])], dim=-1)
    wide_batch = PGPBatch(**{**real_batch.__dict__, "node_feats": extra})
    with torch.no_grad():
        a = src(real_batch, generator=torch.Generator().manual_seed(1))
        b = wide(wide_batch, generator=torch.Generator().manual_seed(1))
    assert torch.allclose(a.modes, b.modes, atol=1e-5)
    soft = PGPModel(PGPConfig(num_samples=40, route_conditioning="soft"))
    assert warm_start(soft, src) == ["policy.soft_beta"]
    assert float(soft.policy.soft_beta.detach()) == 1.0  # type: ignore[union-attr]


@pytest.mark.usefixtures("fake_suite")
def test_train_command_adds_recorded_dev_egos_and_never_reads_eval_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcpgp_opt.cli import main
    from gcpgp_opt.scenarios.real_traffic import split_of
    from tests.test_commonroad import write_synthetic_commonroad

    recorded = tmp_path / "recorded"
    recorded.mkdir()
    assert split_of("ZAM_Synthetic-1.xml") == split_of("ZAM_Dev-1.xml") == "dev"
    assert split_of("ZAM_Synthetic-2.xml") == "eval"
    write_synthetic_commonroad(recorded / "ZAM_Synthetic-1.xml")
    write_synthetic_commonroad(recorded / "ZAM_Dev-1.xml")
    (recorded / "ZAM_Synthetic-2.xml").write_text("not xml: an eval file must not even be opened")
    out = tmp_path / "ck"
    argv = ["train", "--variant", "pgp", "--num-scenarios", "2", "--epochs", "1", "--out", str(out)]
    argv += ["--train-num-samples", "20", "--cache-dir", str(tmp_path / "cache"), "--batch-size", "4"]
    argv += ["--no-progress", "--val-fraction", "0.5", "--commonroad-train", str(recorded)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "recorded traffic (dev files only): 2 files, 2 egos (1 train / 1 val), 0 files unreadable" in printed
    ck = load_checkpoint(out / "model.pt")
    assert ck.meta.suite == "synthetic-diverse+commonroad-dev" and ck.meta.num_scenarios == 4
    assert f"--commonroad-train {recorded}" in ck.meta.command
    with (out / "metrics.csv").open() as fh:
        row = next(csv.DictReader(fh))
    assert float(row["val_commonroad_dev_count"]) > 0 and float(row["val_commonroad_dev_min_ade_5"]) > 0

    only_eval = tmp_path / "only-eval"
    only_eval.mkdir()
    write_synthetic_commonroad(only_eval / "ZAM_Synthetic-2.xml")
    assert main([*argv[:-1], str(only_eval), "--out", str(tmp_path / "ck2")]) == 2
    assert "no usable recorded ego in a dev file" in capsys.readouterr().err
