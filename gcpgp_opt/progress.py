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


class ProgressCounter:
    """A progress display driven by its owner (``update(n, postfix)``) rather than by an iterable: a tqdm bar
    with a postfix on a terminal, else a plain line every :data:`LOG_INTERVAL_S` seconds and one at ``close()``.
    """

    def __init__(self, total: int, desc: str = "", unit: str = "it", initial: int = 0) -> None:
        self.total, self.desc, self.unit, self.n, self.postfix = total, desc, unit, initial, ""
        self._t0 = self._last = time.monotonic()
        self._bar: Any = None
        if sys.stderr.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit=unit, initial=initial)

    def update(self, n: int, postfix: str = "") -> None:
        """Show ``n`` of ``total`` done and ``postfix`` (e.g. the best values so far)."""
        if self._bar is not None:
            self._bar.update(max(0, n - self.n))
            if postfix and postfix != self.postfix:
                self._bar.set_postfix_str(postfix)
        elif time.monotonic() - self._last >= LOG_INTERVAL_S and (n != self.n or postfix != self.postfix):
            self._last = time.monotonic()
            self._line(n, postfix, f"({self._last - self._t0:.0f} s)")
        self.n, self.postfix = n, postfix or self.postfix

    def _line(self, n: int, postfix: str, when: str) -> None:
        more = f", {postfix}" if postfix else ""
        print(f"{self.desc}: {n}/{self.total} {self.unit} {when}{more}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        else:
            self._line(self.n, self.postfix, f"done in {time.monotonic() - self._t0:.1f} s")
