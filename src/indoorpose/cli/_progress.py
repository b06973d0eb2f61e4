"""Progress for long commands, the same on a terminal and in a log.

On a terminal: a tqdm bar on stderr. When stderr is a file or a pipe (CI, ``nohup``, ``2> log``),
tqdm's carriage returns make an unreadable log and hiding the bar says nothing: :class:`LineProgress`
prints one plain line each time another 10 % is done (from 2 s into the run on; a shorter run prints
nothing), with the rate and the time left. ``quiet`` silences both. Written here because tqdm has no line mode for
non-terminals.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Iterable, Iterator, TypeVar

__all__ = ["LineProgress", "progress_bar", "INTERRUPTED", "raise_if_interrupted"]

#: set by the command line's SIGINT handler (``cli.main``): a Ctrl-C that Python swallowed - raised inside a
#: garbage-collector callback or a ``__del__``, where an exception is only printed - is raised again at the next item
INTERRUPTED = threading.Event()


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt when a Ctrl-C came and was swallowed on its way (see :data:`INTERRUPTED`)."""
    if INTERRUPTED.is_set():
        raise KeyboardInterrupt

T = TypeVar("T")


def _duration(s: float) -> str:
    s = max(0.0, s)
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def _rate(r: float) -> str:
    """A rate with the digits that matter: 16, 2.8, 0.014 (a slow experiment's runs per second)."""
    return f"{r:.0f}" if r >= 10 else f"{r:.1f}" if r >= 0.1 else f"{r:.2g}"


class LineProgress:
    """A tqdm-like progress report that prints a plain line per 10 % once the run has lasted 2 s (with no
    total: per 10 items, at most every 2 s).

    Parameters
    ----------
    total : int or None
    desc : str
    unit : str
    file : file object
        Default ``sys.stderr``.
    """

    #: a run shorter than this (seconds) prints nothing
    silent_for_s: float = 2.0

    def __init__(self, total: int | None, desc: str, unit: str = "it", file=None, step_pct: float = 10.0) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self.file = file or sys.stderr
        self.n = 0
        self.t0 = time.monotonic()
        self._last_t = -1e9
        self._next = step_pct / 100.0
        self._step = step_pct / 100.0

    def update(self, n: int = 1) -> None:
        """Count ``n`` more items done; print a line when another step is reached."""
        raise_if_interrupted()
        self.n += n
        now = time.monotonic()
        if self.total:
            frac = self.n / self.total
            if frac + 1e-12 < self._next and self.n < self.total:
                return
            while self._next <= frac + 1e-12:
                self._next += self._step
            if now - self.t0 < self.silent_for_s:  # a short run says nothing
                return
        elif self.n % 10 or now - self._last_t < self.silent_for_s:
            return
        self._last_t = now
        self._print(now)

    def _print(self, now: float) -> None:
        dt = now - self.t0
        rate = self.n / dt if dt > 0 else 0.0
        if self.total:
            left = (self.total - self.n) / rate if rate > 0 else 0.0
            msg = (f"{self.desc}: {100 * self.n / self.total:3.0f} % ({self.n}/{self.total} {self.unit}), "
                   f"{_duration(dt)}, {_rate(rate)} {self.unit}/s, about {_duration(left)} left")
        else:
            msg = f"{self.desc}: {self.n} {self.unit}, {_duration(dt)}, {_rate(rate)} {self.unit}/s"
        print(msg, file=self.file, flush=True)

    def reset(self, total: int | None = None) -> None:
        """Start again from 0 of ``total`` (as ``tqdm.reset``)."""
        self.total, self.n, self._next, self.t0 = total, 0, self._step, time.monotonic()

    def write(self, line: str, file=None) -> None:
        """Print a message line (as ``tqdm.write``)."""
        print(line, file=file or self.file, flush=True)

    def close(self) -> None:
        """Nothing to clear: every line stays in the log."""

    def __enter__(self) -> "LineProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Silent(LineProgress):
    def update(self, n: int = 1) -> None:
        raise_if_interrupted()
        self.n += n


def progress_bar(total: int | None, desc: str, unit: str = "it", quiet: bool = False, file=None):
    """A tqdm bar on a terminal, :class:`LineProgress` otherwise, a silent counter with ``quiet``.

    All three have ``update(n)``, ``reset(total)``, ``write(line, file=)`` and ``close()``.
    """
    file = file or sys.stderr
    if quiet:
        return _Silent(total, desc, unit, file)
    if getattr(file, "isatty", lambda: False)():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=file, leave=False, dynamic_ncols=True)
    return LineProgress(total, desc, unit, file)


def iterate(items: Iterable[T], total: int | None, desc: str, unit: str = "it", quiet: bool = False) -> Iterator[T]:
    """Iterate ``items`` with :func:`progress_bar`."""
    bar = progress_bar(total, desc, unit, quiet)
    try:
        for x in items:
            raise_if_interrupted()
            yield x
            bar.update(1)
    finally:
        bar.close()
