"""Progress reporting: a tqdm bar on a terminal, plain periodic lines elsewhere (CI, logs, ``| tee``).

tqdm redraws its bar with carriage returns, which a log file keeps as hundreds of fragments; when standard
error is not a terminal, :func:`progress_bar` prints one line every :data:`LOG_INTERVAL_S` seconds instead
(and one at the end).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

T = TypeVar("T")
LOG_INTERVAL_S = 30.0
"""[s] interval of the plain progress lines written when standard error is not a terminal."""


def _plain(iterable: Iterable[T], total: int | None, desc: str, unit: str) -> Iterator[T]:
    t0 = last = time.monotonic()
    n = 0
    for n, item in enumerate(iterable, start=1):
        yield item
        now = time.monotonic()
        if now - last >= LOG_INTERVAL_S:
            last = now
            of = f"/{total}" if total is not None else ""
            print(f"{desc}: {n}{of} {unit} ({now - t0:.0f} s)", file=sys.stderr, flush=True)
    if n:
        print(f"{desc}: {n} {unit} done in {time.monotonic() - t0:.1f} s", file=sys.stderr, flush=True)


def progress_bar(
    iterable: Iterable[T], total: int | None = None, desc: str = "", unit: str = "it", **kwargs: Any
) -> Iterable[T]:
    """``iterable`` wrapped in a tqdm bar when standard error is a terminal, else in plain periodic lines."""
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    if sys.stderr.isatty():
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, **kwargs)
    return _plain(iterable, total, desc, unit)
