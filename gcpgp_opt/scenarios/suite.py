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

**The cache owns only what it wrote.** A cache directory (``load_suite``'s ``cache_dir``) additionally holds
:data:`CACHE_MARKER` (written when :func:`load_suite` creates the cache or adopts an empty directory) and
:data:`CACHE_LOCK`. :func:`load_suite` uses a directory that is absent, empty, marked, or the default cache
location; any other non-empty directory (a folder of the user's own ``.npz`` files, a ``gcpgp-opt scenarios
--out`` folder) is refused with a one-line :class:`SuiteCacheError` and left untouched. Inside a marked cache
only files named ``<scenario_id>.npz`` of the suite (and the cache's own manifest / marker / temp files) are
ever replaced or removed. Every entry is written atomically (temp file + rename) and the manifest last, so a
crash leaves either the old or the new entry. Processes sharing a cache serialise on an exclusive ``flock`` of
:data:`CACHE_LOCK` for the whole check / repair / read, so two runs never delete or half-read each other's
entries. A stale manifest with the same generator version, format, suite and seed (another ``num``) keeps the
entries it lists; any other stale or unreadable manifest regenerates every entry.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import re
import tempfile
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.progress import progress_bar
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
CACHE_MARKER = ".gcpgp-opt-cache"
"""Marks a directory as a scenario cache written by :func:`load_suite` (only such a directory is ever changed)."""
CACHE_LOCK = ".gcpgp-opt-cache.lock"
"""``flock``-ed by every :func:`load_suite` / :func:`clear_cache` on the cache (processes sharing it serialise)."""
_OWN_PREFIX = ".gcpgp-opt-cache"  # marker, lock and the marker's temp files


class SuiteCacheError(ValueError):
    """A cache directory that is not ours (or not a directory): refused, nothing in it is changed."""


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

    def results() -> Iterator[Scenario]:
        if workers <= 1 or len(tasks) <= 1:
            for t in tasks:
                yield _worker(t)
        else:
            ctx = mp.get_context("spawn")
            with ctx.Pool(processes=workers) as pool:
                yield from pool.imap(_worker, tasks, chunksize=max(1, min(8, len(tasks) // (4 * workers))))

    it: Iterable[Scenario] = results()
    if progress:
        it = progress_bar(it, total=len(tasks), desc=desc, unit="scn")
    return list(it)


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


_ENTRY_PREFIXES = "|".join(sorted({*_PREFIX.values(), "sx"}))
_ENTRY = re.compile(rf"^(?:{_ENTRY_PREFIXES})-s\d+-\d+\.npz$")  # <scenario_id>.npz of any suite
_TEMP = re.compile(r"^tmp\w+(?:\.npz\.tmp|\.json\.tmp)$")  # save_scenario / _write_manifest temp files


def _is_ours(name: str) -> bool:
    """A file name the cache may replace or remove: an entry of some suite, the manifest, marker, lock, temp."""
    return bool(_ENTRY.match(name) or _TEMP.match(name)) or name == MANIFEST or name.startswith(_OWN_PREFIX)


def _claim(cache: Path, default: bool) -> None:
    """Refuse ``cache`` unless it is absent, empty, marked as a cache or the default location (read-only checks).

    Raises:
        SuiteCacheError: not a directory, unreadable, or a non-empty directory that is not a cache.
    """
    if not cache.exists():
        return
    if not cache.is_dir():
        raise SuiteCacheError(f"cache directory {cache} exists and is not a directory")
    if default or (cache / CACHE_MARKER).is_file():
        return
    try:
        others = sorted(p.name for p in cache.iterdir() if not p.name.startswith(_OWN_PREFIX))
    except OSError as exc:
        raise SuiteCacheError(f"cache directory {cache} cannot be read ({exc.strerror or exc})") from exc
    if others:
        hint = " (a `gcpgp-opt scenarios --out` folder is not a cache)" if MANIFEST in others else ""
        raise SuiteCacheError(
            f"{cache} is not a gcpgp-opt scenario cache (no {CACHE_MARKER} file) and is not empty ({len(others)} "
            f"entries, e.g. {others[0]}){hint}; nothing was changed: choose a new or empty cache directory"
        )


@contextlib.contextmanager
def _locked(cache: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` of ``cache/CACHE_LOCK`` (no cross-process lock where ``fcntl`` is missing)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    fd = os.open(cache / CACHE_LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _mark(cache: Path) -> None:
    if (cache / CACHE_MARKER).is_file():
        return
    fd, tmp = tempfile.mkstemp(dir=cache, prefix=CACHE_MARKER + ".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump({"written_by": "gcpgp_opt.scenarios.suite.load_suite", "purpose": "scenario cache"}, fh)
    os.replace(tmp, cache / CACHE_MARKER)


def _cache_path(suite: str, num: int, seed: int, cache_dir: str | Path | None) -> tuple[Path, bool]:
    if cache_dir is None:
        return default_cache_dir(suite, int(num), int(seed)), True
    if str(cache_dir) == "":
        raise SuiteCacheError("the cache directory must not be an empty path")
    return Path(cache_dir), False


def load_suite(
    suite: str,
    num: int,
    seed: int,
    cache_dir: str | Path | None = None,
    workers: int = 1,
    progress: bool = False,
) -> list[Scenario]:
    """The scenarios of :func:`generate_suite`, from the cache when it is valid.

    The cache (``cache_dir`` or :func:`default_cache_dir`) must be absent, empty, a cache written by this
    function (:data:`CACHE_MARKER`) or the default location; see the module docstring. Its entries are used
    when its manifest matches the generator version, format version, suite and seed (entries it does not list
    are generated); scenario files that are missing or fail to load (:class:`ScenarioFormatError`) are
    regenerated and rewritten. A missing, unreadable or incompatible manifest regenerates every entry. Entries
    of other scenario counts or seeds are removed; nothing else in the directory is touched.

    Raises:
        SuiteCacheError: ``cache_dir`` is not a directory or a non-empty directory that is not a cache.
        ValueError: unknown suite, negative seed or num.
    """
    _check_suite(suite)
    _check_seed_index(seed)
    if not isinstance(num, (int, np.integer)) or num < 0:
        raise ValueError(f"num must be a non-negative integer, got {num!r}")
    cache, default = _cache_path(suite, num, seed, cache_dir)
    _claim(cache, default)
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SuiteCacheError(f"cache directory {cache} cannot be created ({exc.strerror or exc})") from exc
    with _locked(cache):
        _mark(cache)
        return _load_locked(cache, suite, int(num), int(seed), workers, progress)


def _load_locked(cache: Path, suite: str, num: int, seed: int, workers: int, progress: bool) -> list[Scenario]:
    ids = [scenario_id(suite, seed, i) for i in range(num)]
    man = _read_manifest(cache)
    same_source = man is not None and (
        man.get("generator_version") == GENERATOR_VERSION
        and man.get("format_version") == SCENARIO_FORMAT_VERSION
        and man.get("suite") == suite
        and man.get("seed") == seed
    )
    listed_ids = man.get("scenario_ids") if man is not None and same_source else None
    listed = set(listed_ids) if isinstance(listed_ids, list) else set()
    fresh = same_source and man is not None and man.get("num") == num and listed_ids == ids
    if not fresh:
        # the entries change: no manifest until they are consistent again (a crash then rebuilds, never trusts)
        (cache / MANIFEST).unlink(missing_ok=True)
    loaded: list[Scenario | None] = []
    bad: list[int] = []
    for i, sid in enumerate(progress_bar(ids, desc=f"load {suite}", unit="scn") if progress else ids):
        if sid not in listed:
            loaded.append(None)
            bad.append(i)
            continue
        try:
            scen = load_scenario(cache / f"{sid}.npz")
            if scen.scenario_id != sid:
                raise ScenarioFormatError(f"{sid}.npz holds scenario {scen.scenario_id}")
            loaded.append(scen)
        except ScenarioFormatError:
            loaded.append(None)
            bad.append(i)
    if bad:
        desc = f"rebuild {suite}" if fresh else suite
        regen = _generate_indices(suite, seed, bad, cache, workers, progress, desc)
        for i, scen in zip(bad, regen, strict=True):
            loaded[i] = scen
    scenarios = [s for s in loaded if s is not None]
    if not fresh:
        keep = {f"{sid}.npz" for sid in ids}
        for f in cache.iterdir():
            if f.is_file() and (_ENTRY.match(f.name) or _TEMP.match(f.name)) and f.name not in keep:
                f.unlink(missing_ok=True)
        _write_manifest(cache, suite, seed, num, scenarios)
    return scenarios


def clear_cache(suite: str, num: int, seed: int, cache_dir: str | Path | None = None) -> None:
    """Delete a suite cache: its own files, then the directory if nothing else is left (no error if absent).

    Raises:
        SuiteCacheError: ``cache_dir`` is a non-empty directory that is not a cache (nothing is deleted).
    """
    cache, default = _cache_path(suite, num, seed, cache_dir)
    if not cache.exists():
        return
    _claim(cache, default)
    with _locked(cache):
        for f in cache.iterdir():
            if f.is_file() and _is_ours(f.name) and f.name != CACHE_LOCK:
                f.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        (cache / CACHE_LOCK).unlink()
        cache.rmdir()
