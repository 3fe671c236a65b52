"""Training data: samples from scenarios, an on-disk npz cache, flip augmentation, seeded loaders, the seeded
train / validation split by scenario (shared by the PGP and Urban Driver trainers).

Cache layout (``build_or_load_cache``)::

    <cache_dir>/pgp-<key>/manifest.json      format, feature version, key, per-scenario shard entries
    <cache_dir>/pgp-<key>/shard-<i>.npz      the samples of scenario i (numpy arrays only, no pickle)

``key`` hashes the feature version (:attr:`FeatureConfig.feature_version`), the sampling stride and every
scenario's id plus a cheap content fingerprint (expert ego track, agent / lane counts, route), so changing
the config, the feature code version or the scenario set gives a new cache. A cache whose manifest is
missing / unreadable / inconsistent, or whose shard is missing or fails its sha256 check, is rebuilt.
The cache is built in a temporary directory and renamed into place, so a crash never leaves a cache that
looks complete. Samples that raise :class:`~gcpgp_opt.predict.features.FeatureError` are skipped and
counted (manifest ``skipped``; ``PGPDataset.skipped``).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
from collections import OrderedDict
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from gcpgp_opt.predict.batch import PGPSample
from gcpgp_opt.predict.features import (
    FeatureConfig,
    FeatureError,
    MapNodeCache,
    collate,
    flip_sample,
    sample_from_scenario,
)
from gcpgp_opt.scenarios.scenario import Scenario

CACHE_FORMAT_VERSION = 1
_ARRAY_FIELDS = tuple(f.name for f in fields(PGPSample) if f.name != "node_lane_ids")


class CacheError(ValueError):
    """A cache directory is missing, stale or corrupt (``build_or_load_cache`` rebuilds it)."""


# ============================================================================ sampling
def sample_iterations(scenario: Scenario, every: int = 10) -> list[int]:
    """Iterations 0, every, 2*every, ... of a scenario (15 for the 150-iteration default)."""
    if every < 1:
        raise ValueError("every must be >= 1")
    return list(range(0, scenario.num_iterations, every))


def scenario_samples(
    scenario: Scenario, config: FeatureConfig, every: int = 10, node_cache: MapNodeCache | None = None
) -> tuple[list[PGPSample], list[int], list[tuple[int, str]]]:
    """(samples, their iterations, skipped (iteration, reason)) for one scenario."""
    cache = node_cache if node_cache is not None else MapNodeCache(max_maps=1)
    samples: list[PGPSample] = []
    its: list[int] = []
    skipped: list[tuple[int, str]] = []
    for it in sample_iterations(scenario, every):
        try:
            samples.append(sample_from_scenario(scenario, it, config, cache))
            its.append(it)
        except FeatureError as exc:
            skipped.append((it, str(exc)))
    return samples, its, skipped


def split_scenarios(num: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """(train indices, val indices): a seeded split by scenario (>= 1 val scenario when num >= 2)."""
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"--val-fraction must be in [0, 1), got {val_fraction}")
    order = np.random.default_rng([seed, 7]).permutation(num)
    n_val = 0 if val_fraction == 0 or num < 2 else max(1, int(math.ceil(val_fraction * num)))
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())


def scenario_fingerprint(scenario: Scenario) -> str:
    """Cheap content hash of a scenario (expert track, agent / lane counts, route)."""
    h = hashlib.sha1()
    h.update(scenario.scenario_id.encode())
    for arr in (scenario.ego.x, scenario.ego.y, scenario.ego.heading):
        h.update(np.ascontiguousarray(arr, np.float64).tobytes())
    h.update(f"{scenario.agents.num_agents}|{len(scenario.map.lanes)}|{scenario.map.map_id}".encode())
    h.update("|".join(scenario.route.lane_ids).encode())
    return h.hexdigest()[:16]


def cache_key(scenarios: Sequence[Scenario], config: FeatureConfig, every: int = 10) -> str:
    """Cache key of (feature version, stride, scenario ids + fingerprints) (order-independent)."""
    ids = sorted(f"{s.scenario_id}:{scenario_fingerprint(s)}" for s in scenarios)
    payload = json.dumps(
        {"format": CACHE_FORMAT_VERSION, "version": config.feature_version, "every": every, "scenarios": ids}
    )
    return hashlib.sha1(payload.encode()).hexdigest()[:16]


# ============================================================================ shards
def save_shard(path: str | os.PathLike[str], samples: Sequence[PGPSample]) -> None:
    """Write samples to one ``.npz`` (keys ``<i>.<field>``; lane ids as a unicode array), atomically."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {"count": np.asarray(len(samples), np.int64)}
    for i, s in enumerate(samples):
        for name in _ARRAY_FIELDS:
            arrays[f"{i}.{name}"] = np.ascontiguousarray(getattr(s, name))
        arrays[f"{i}.node_lane_ids"] = np.asarray(s.node_lane_ids, dtype=np.str_)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)  # type: ignore[arg-type]
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load_shard(path: str | os.PathLike[str]) -> list[PGPSample]:
    """Read a shard written by :func:`save_shard`.

    Raises:
        CacheError: unreadable file, missing keys or arrays that violate the sample contract.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            count = int(z["count"])
            out = []
            for i in range(count):
                kw: dict[str, Any] = {name: z[f"{i}.{name}"] for name in _ARRAY_FIELDS}
                kw["node_lane_ids"] = tuple(str(x) for x in z[f"{i}.node_lane_ids"])
                out.append(PGPSample(**kw))
            return out
    except (OSError, KeyError, ValueError, EOFError) as exc:
        raise CacheError(f"corrupt PGP cache shard {path}: {exc}") from exc


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _build_shard(args: tuple[Scenario, FeatureConfig, int, str]) -> dict[str, Any]:
    scenario, config, every, path = args
    samples, its, skipped = scenario_samples(scenario, config, every)
    save_shard(path, samples)
    return {
        "scenario_id": scenario.scenario_id,
        "shard": Path(path).name,
        "num_samples": len(samples),
        "iterations": its,
        "skipped": [[it, reason] for it, reason in skipped],
        "sha256": _sha256(Path(path)),
        "bytes": Path(path).stat().st_size,
    }


# ============================================================================ cache
def _read_manifest(path: Path, verify: bool) -> dict[str, Any]:
    """Parse and validate a cache directory's manifest (and, with ``verify``, its shards' hashes)."""
    mf = path / "manifest.json"
    try:
        manifest = json.loads(mf.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CacheError(f"unreadable PGP cache manifest {mf}: {exc}") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != CACHE_FORMAT_VERSION:
        raise CacheError(f"PGP cache {path}: unsupported format")
    entries = manifest.get("scenarios")
    if not isinstance(entries, list):
        raise CacheError(f"PGP cache {path}: manifest has no scenario list")
    for e in entries:
        shard = path / str(e.get("shard", ""))
        if not shard.is_file() or shard.stat().st_size != e.get("bytes"):
            raise CacheError(f"PGP cache {path}: shard {shard.name} missing or truncated")
        if verify and _sha256(shard) != e.get("sha256"):
            raise CacheError(f"PGP cache {path}: shard {shard.name} fails its checksum")
    return manifest


def build_or_load_cache(
    scenarios: Sequence[Scenario],
    config: FeatureConfig,
    cache_dir: str | os.PathLike[str],
    workers: int = 1,
    every: int = 10,
    verify: bool = True,
) -> Path:
    """Path of a valid sample cache for ``scenarios`` (built, or rebuilt when stale / corrupt).

    Args:
        scenarios: scenarios to sample (ids must be unique).
        config: feature parameters (their ``feature_version`` is part of the key).
        cache_dir: parent directory of cache folders.
        workers: processes building shards (1 = in process).
        every: iteration stride of the samples.
        verify: check every shard's sha256 when reusing a cache.
    """
    ids = [s.scenario_id for s in scenarios]
    if len(set(ids)) != len(ids):
        raise ValueError("scenario ids must be unique")
    if workers < 1:
        raise ValueError("workers must be >= 1")
    root = Path(cache_dir)
    root.mkdir(parents=True, exist_ok=True)
    key = cache_key(scenarios, config, every)
    final = root / f"pgp-{key}"
    if final.exists():
        try:
            manifest = _read_manifest(final, verify)
            if manifest.get("key") == key and manifest.get("feature_version") == config.feature_version:
                return final
        except CacheError:
            pass
        shutil.rmtree(final, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f"pgp-{key}.tmp-"))
    try:
        order = sorted(range(len(scenarios)), key=lambda i: ids[i])
        jobs = [(scenarios[i], config, every, str(tmp / f"shard-{k:05d}.npz")) for k, i in enumerate(order)]
        if workers == 1 or len(jobs) <= 1:
            entries = [_build_shard(j) for j in jobs]
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                entries = list(pool.map(_build_shard, jobs))
        manifest = {
            "format": CACHE_FORMAT_VERSION,
            "key": key,
            "feature_version": config.feature_version,
            "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in config.__dict__.items()},
            "every": every,
            "num_samples": sum(e["num_samples"] for e in entries),
            "num_skipped": sum(len(e["skipped"]) for e in entries),
            "scenarios": entries,
        }
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1))
        if final.exists():  # a concurrent builder finished first
            shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


# ============================================================================ augmentation
@dataclass(frozen=True)
class RandomFlip:
    """Horizontal-flip augmentation (PGP / GC-PGP ``random_flips``): mirror y with probability ``p``.

    The decision for a sample depends only on (seed, epoch, index), so it is reproducible whatever the
    loader order or worker count. Call :meth:`PGPDataset.set_epoch` each epoch to vary it.
    """

    p: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.p <= 1.0:
            raise ValueError(f"RandomFlip.p must be in [0, 1], got {self.p}")

    def flips(self, index: int, epoch: int = 0) -> bool:
        return bool(np.random.default_rng([self.seed, epoch, index]).random() < self.p)

    def __call__(self, sample: PGPSample, index: int, epoch: int = 0) -> PGPSample:
        return flip_sample(sample) if self.flips(index, epoch) else sample


Transform = Callable[[PGPSample, int, int], PGPSample]


# ============================================================================ dataset
class PGPDataset(Dataset[PGPSample]):
    """PGP samples of a set of scenarios (every ``every``-th iteration), from memory or an on-disk cache.

    Args:
        scenarios: the scenarios.
        config: feature parameters.
        every: iteration stride (10 -> 15 samples per 150-iteration scenario).
        cache_dir: if given, samples are cached there (:func:`build_or_load_cache`) and read lazily.
        workers: processes for building the cache.
        transform: optional ``(sample, index, epoch) -> sample`` (e.g. :class:`RandomFlip`).
    """

    def __init__(
        self,
        scenarios: Sequence[Scenario],
        config: FeatureConfig,
        every: int = 10,
        cache_dir: str | os.PathLike[str] | None = None,
        workers: int = 1,
        transform: Transform | None = None,
    ) -> None:
        self.config = config
        self.transform = transform
        self.epoch = 0
        self._samples: list[PGPSample] | None = None
        self._shards: list[Path] = []
        self._index: list[tuple[int, int]] = []
        self._loaded: OrderedDict[int, list[PGPSample]] = OrderedDict()
        self.skipped: list[tuple[str, int, str]] = []
        """(scenario id, iteration, reason) of samples that raised FeatureError."""
        self.cache_path: Path | None = None
        if cache_dir is None:
            self._samples = []
            cache = MapNodeCache(max_maps=2)
            for sc in scenarios:
                smp, _, skipped = scenario_samples(sc, config, every, cache)
                self._samples.extend(smp)
                self.skipped.extend((sc.scenario_id, it, r) for it, r in skipped)
        else:
            self.cache_path = build_or_load_cache(scenarios, config, cache_dir, workers=workers, every=every)
            self._init_from_cache(self.cache_path)

    @classmethod
    def from_cache(cls, path: str | os.PathLike[str], transform: Transform | None = None) -> PGPDataset:
        """Open an existing cache directory (no scenarios needed).

        Raises:
            CacheError: missing / corrupt cache.
        """
        self = cls.__new__(cls)
        self.transform = transform
        self.epoch = 0
        self._samples = None
        self._shards, self._index, self._loaded, self.skipped = [], [], OrderedDict(), []
        self.cache_path = Path(path)
        manifest = self._init_from_cache(self.cache_path)
        cfg: dict[str, Any] = dict(manifest["config"])
        cfg["extent"] = tuple(cfg["extent"])
        self.config = FeatureConfig(**cfg)
        if self.config.feature_version != manifest["feature_version"]:
            raise CacheError(f"PGP cache {path} was built by another feature code version")
        return self

    def _init_from_cache(self, path: Path) -> dict[str, Any]:
        manifest = _read_manifest(path, verify=False)
        for e in manifest["scenarios"]:
            k = len(self._shards)
            self._shards.append(path / e["shard"])
            self._index.extend((k, j) for j in range(int(e["num_samples"])))
            self.skipped.extend((e["scenario_id"], int(it), str(r)) for it, r in e["skipped"])
        return manifest

    def __len__(self) -> int:
        return len(self._samples) if self._samples is not None else len(self._index)

    def set_epoch(self, epoch: int) -> None:
        """Epoch passed to the transform (augmentation varies per epoch, reproducibly)."""
        self.epoch = int(epoch)

    def raw(self, index: int) -> PGPSample:
        """The sample without the transform."""
        if self._samples is not None:
            return self._samples[index]
        shard, j = self._index[index]
        if shard not in self._loaded:
            self._loaded[shard] = load_shard(self._shards[shard])
            while len(self._loaded) > 4:
                self._loaded.popitem(last=False)
        self._loaded.move_to_end(shard)
        return self._loaded[shard][j]

    def __getitem__(self, index: int) -> PGPSample:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        index = index % len(self)
        s = self.raw(index)
        return self.transform(s, index, self.epoch) if self.transform is not None else s


def make_loader(
    dataset: Dataset[PGPSample],
    batch_size: int,
    shuffle: bool,
    seed: int,
    num_workers: int = 0,
    drop_last: bool = False,
) -> DataLoader[Any]:
    """A DataLoader with a seeded ``torch.Generator`` (reproducible shuffling) and :func:`collate`."""
    if batch_size < 1:
        raise ValueError("batch_size must be >= 1")
    gen = torch.Generator()
    gen.manual_seed(int(seed))
    loader: DataLoader[Any] = DataLoader(
        dataset,  # type: ignore[arg-type]
        batch_size=batch_size,
        shuffle=shuffle,
        generator=gen,
        collate_fn=collate,
        num_workers=num_workers,
        drop_last=drop_last,
    )
    return loader


__all__ = [
    "CacheError",
    "PGPDataset",
    "RandomFlip",
    "build_or_load_cache",
    "cache_key",
    "load_shard",
    "make_loader",
    "sample_iterations",
    "save_shard",
    "scenario_samples",
]
