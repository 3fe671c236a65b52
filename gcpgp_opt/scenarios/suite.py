"""Named synthetic scenario suites: deterministic generation, on-disk cache with a manifest, loading.

A suite name plus a seed plus a count always yields the same scenarios: scenario ``index`` of suite
``name`` with seed ``seed`` is generated from ``numpy.random.SeedSequence(entropy=(seed, <suite code>),
spawn_key=(index,))`` (rejected attempts extend the spawn key, see :mod:`gcpgp_opt.scenarios.synthetic`),
its type is ``SUITES[name][index % len(SUITES[name])]`` (equal shares), and its id is
``<prefix>-s<seed>-<index:05d>`` (``si`` for synthetic-intersections, ``sd`` for synthetic-diverse).
Different seeds use different entropy, so training suites (other seeds) never repeat evaluation scenarios.

Suite directory layout (written by :func:`generate_suite`, read by :func:`load_suite`)::

    <dir>/<scenario_id>.npz     one scenario each (gcpgp_opt.scenarios.io format)
    <dir>/manifest.json         {generator_version, format_version, suite, seed, num, scenario_ids, type_counts}
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import tempfile
import zlib
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.scenarios import synthetic
from gcpgp_opt.scenarios.io import SCENARIO_FORMAT_VERSION, ScenarioFormatError, load_scenario, save_scenario
from gcpgp_opt.scenarios.scenario import INTERSECTION_TYPES, Scenario, ScenarioType

GENERATOR_VERSION: str = synthetic.GENERATOR_VERSION

SUITES: dict[str, tuple[ScenarioType, ...]] = {
    "synthetic-intersections": INTERSECTION_TYPES,
    "synthetic-diverse": (
        *INTERSECTION_TYPES,
        ScenarioType.FOLLOWING_LANE,
        ScenarioType.STATIONARY_AT_RED_LIGHT,
        ScenarioType.CHANGING_LANE,
    ),
}

_PREFIX = {"synthetic-intersections": "si", "synthetic-diverse": "sd"}
MANIFEST = "manifest.json"


def _check_suite(suite: str) -> tuple[ScenarioType, ...]:
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; known suites: {', '.join(SUITES)}")
    return SUITES[suite]


def _check_seed_index(seed: int, index: int | None = None) -> None:
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if index is not None and (not isinstance(index, (int, np.integer)) or index < 0):
        raise ValueError(f"index must be a non-negative integer, got {index!r}")


def scenario_type_of(suite: str, index: int) -> ScenarioType:
    """Type of scenario ``index`` of a suite (round robin over the suite's types: equal shares)."""
    types = _check_suite(suite)
    return types[index % len(types)]


def scenario_id(suite: str, seed: int, index: int) -> str:
    """Stable id, e.g. ``si-s0-00042``."""
    _check_suite(suite)
    return f"{_PREFIX.get(suite, 'sx')}-s{int(seed)}-{int(index):05d}"


def default_cache_dir(suite: str, num: int, seed: int) -> Path:
    """``~/.cache/gcpgp-opt/scenarios/<suite>-s<seed>-n<num>-<GENERATOR_VERSION>``."""
    return Path.home() / ".cache" / "gcpgp-opt" / "scenarios" / f"{suite}-s{seed}-n{num}-{GENERATOR_VERSION}"


def generate_scenario(suite: str, seed: int, index: int) -> Scenario:
    """Scenario ``index`` of ``suite`` for ``seed`` (deterministic).

    Raises:
        ValueError: unknown suite, negative seed or index.
    """
    _check_suite(suite)
    _check_seed_index(seed, index)
    code = zlib.crc32(suite.encode())
    ss = np.random.SeedSequence(entropy=(int(seed), code), spawn_key=(int(index),))
    return synthetic.generate(
        scenario_type_of(suite, index),
        ss,
        scenario_id(suite, seed, index),
        extra_meta={"suite": suite, "seed": int(seed), "index": int(index)},
    )


def type_counts(scenarios: Iterable[Scenario]) -> dict[str, int]:
    """Scenario type value -> count."""
    out: dict[str, int] = {}
    for s in scenarios:
        out[s.scenario_type.value] = out.get(s.scenario_type.value, 0) + 1
    return dict(sorted(out.items()))


def _portable(scen: Scenario) -> Scenario:
    """Same scenario with a fresh LaneGraph (drops spatial indices / prepared geometry before pickling)."""
    g = scen.map
    graph = LaneGraph(
        lanes=dict(g.lanes),
        stop_lines=g.stop_lines,
        crosswalks=g.crosswalks,
        intersections=g.intersections,
        extra_drivable=g.extra_drivable,
        map_id=g.map_id,
    )
    return replace(scen, map=graph)


def _worker(args: tuple[str, int, int, str | None]) -> Scenario:
    suite, seed, index, out_dir = args
    scen = generate_scenario(suite, seed, index)
    if out_dir is not None:
        save_scenario(scen, Path(out_dir) / f"{scen.scenario_id}.npz")
    return _portable(scen)


def _write_manifest(out_dir: Path, suite: str, seed: int, num: int, scenarios: list[Scenario]) -> None:
    manifest = {
        "generator_version": GENERATOR_VERSION,
        "format_version": SCENARIO_FORMAT_VERSION,
        "suite": suite,
        "seed": int(seed),
        "num": int(num),
        "scenario_ids": [s.scenario_id for s in scenarios],
        "type_counts": type_counts(scenarios),
    }
    fd, tmp = tempfile.mkstemp(dir=out_dir, suffix=".json.tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(manifest, fh, indent=1)
    os.replace(tmp, out_dir / MANIFEST)


def _generate_indices(
    suite: str, seed: int, indices: list[int], out_dir: Path | None, workers: int, progress: bool, desc: str
) -> list[Scenario]:
    tasks = [(suite, int(seed), i, None if out_dir is None else str(out_dir)) for i in indices]
    bar = tqdm(total=len(tasks), disable=not progress, desc=desc, unit="scn")
    out: list[Scenario] = []
    try:
        if workers <= 1 or len(tasks) <= 1:
            for t in tasks:
                out.append(_worker(t))
                bar.update(1)
        else:
            ctx = mp.get_context("spawn")
            with ctx.Pool(processes=workers) as pool:
                for scen in pool.imap(_worker, tasks, chunksize=max(1, min(8, len(tasks) // (4 * workers)))):
                    out.append(scen)
                    bar.update(1)
    finally:
        bar.close()
    return out


def generate_suite(
    suite: str,
    num: int,
    seed: int,
    out_dir: str | Path | None = None,
    workers: int = 1,
    progress: bool = True,
) -> list[Scenario]:
    """Generate scenarios 0 .. num-1 of a suite (same result for any ``workers``).

    With ``out_dir``, writes ``<out_dir>/<id>.npz`` and ``manifest.json``.

    Raises:
        ValueError: unknown suite, negative seed, num < 0 or workers < 1.
    """
    _check_suite(suite)
    _check_seed_index(seed)
    if not isinstance(num, (int, np.integer)) or num < 0:
        raise ValueError(f"num must be a non-negative integer, got {num!r}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out_path = None if out_dir is None else Path(out_dir)
    if out_path is not None:
        out_path.mkdir(parents=True, exist_ok=True)
    scenarios = _generate_indices(suite, seed, list(range(int(num))), out_path, workers, progress, suite)
    if out_path is not None:
        _write_manifest(out_path, suite, seed, int(num), scenarios)
    return scenarios


def _read_manifest(cache: Path) -> dict[str, object] | None:
    try:
        data = json.loads((cache / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def load_suite(
    suite: str,
    num: int,
    seed: int,
    cache_dir: str | Path | None = None,
    workers: int = 1,
    progress: bool = False,
) -> list[Scenario]:
    """The scenarios of :func:`generate_suite`, from the cache when it is valid.

    The cache (``cache_dir`` or :func:`default_cache_dir`) is used when its manifest matches the generator
    version, format version, suite, seed and num; scenario files that are missing or fail to load
    (:class:`ScenarioFormatError`) are regenerated and rewritten. A missing, unreadable or stale manifest
    rebuilds the whole cache.
    """
    _check_suite(suite)
    _check_seed_index(seed)
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir(suite, int(num), int(seed))
    ids = [scenario_id(suite, seed, i) for i in range(int(num))]
    man = _read_manifest(cache)
    fresh = man is not None and (
        man.get("generator_version") == GENERATOR_VERSION
        and man.get("format_version") == SCENARIO_FORMAT_VERSION
        and man.get("suite") == suite
        and man.get("seed") == int(seed)
        and man.get("num") == int(num)
        and man.get("scenario_ids") == ids
    )
    if not fresh:
        if cache.is_dir():
            for f in cache.glob("*.npz"):
                f.unlink()
            stale = cache / MANIFEST
            if stale.exists():
                stale.unlink()
        return generate_suite(suite, num, seed, out_dir=cache, workers=workers, progress=progress)
    loaded: list[Scenario | None] = []
    bad: list[int] = []
    for i, sid in enumerate(tqdm(ids, disable=not progress, desc=f"load {suite}", unit="scn")):
        try:
            scen = load_scenario(cache / f"{sid}.npz")
            if scen.scenario_id != sid:
                raise ScenarioFormatError(f"{sid}.npz holds scenario {scen.scenario_id}")
            loaded.append(scen)
        except ScenarioFormatError:
            loaded.append(None)
            bad.append(i)
    if bad:
        regen = _generate_indices(suite, seed, bad, cache, workers, progress, f"rebuild {suite}")
        for i, scen in zip(bad, regen, strict=True):
            loaded[i] = scen
    return [s for s in loaded if s is not None]


def clear_cache(suite: str, num: int, seed: int, cache_dir: str | Path | None = None) -> None:
    """Delete a suite cache directory (no error if absent)."""
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir(suite, int(num), int(seed))
    shutil.rmtree(cache, ignore_errors=True)
