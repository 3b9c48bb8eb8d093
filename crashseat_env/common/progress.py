"""Progress reports that fit where they go: the one place the package and train.py make them.

:func:`progress_bar` is a tqdm bar when its stream (standard error by default) is a terminal.  On a pipe or a
file, where tqdm's redrawn bar would leave a line (or a carriage-return frame) for every refresh, it is a
:class:`PlainProgress` instead: one line ``desc: i/total`` at most every :data:`PLAIN_INTERVAL_S` seconds while
it runs and a final line when it ends.  Both take the subset of tqdm the callers use: iterate over it, or call
``update(n)`` and ``close()``; ``n`` is the count so far.  :func:`write` prints a message without breaking a bar.
tqdm is imported only for a terminal.
"""
from __future__ import annotations

import sys
import time

#: Least seconds between two plain progress lines of one stage (the final line is always written).
PLAIN_INTERVAL_S = 5.0


def is_terminal(stream) -> bool:
    """Whether ``stream`` is an interactive terminal (False for pipes, files, closed or odd streams)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class PlainProgress:
    """A progress report for a pipe or a file: ``desc: i/total unit`` (``desc: i unit`` without a total), at
    most one line every ``interval`` seconds of ``clock`` and a final line at ``close()`` (or at the end of the
    iteration); nothing at all when ``disable``."""

    def __init__(self, iterable=None, desc: str = "", total=None, *, unit: str = "it", initial: int = 0,
                 disable: bool = False, stream=None, interval: float = PLAIN_INTERVAL_S, clock=time.monotonic):
        if total is None and iterable is not None:
            try:
                total = len(iterable)
            except TypeError:
                total = None
        self.iterable, self.desc, self.total, self.unit = iterable, desc, total, unit
        self.n, self.disable, self.interval, self.clock = initial, disable, interval, clock
        self.stream = stream
        self._start = self._last = clock()
        self._printed_n = None
        self.postfix = ""
        self.closed = False

    def _line(self) -> str:
        count = f"{self.n}/{self.total}" if self.total is not None else f"{self.n}"
        unit = f" {self.unit}" if self.unit and self.unit != "it" else ""
        tail = f", {self.postfix}" if self.postfix else ""
        return f"{self.desc + ': ' if self.desc else ''}{count}{unit} ({self.clock() - self._start:.0f} s{tail})"

    def _print(self) -> None:
        stream = self.stream if self.stream is not None else sys.stderr
        print(self._line(), file=stream, flush=True)
        self._printed_n = self.n
        self._last = self.clock()

    def update(self, n: int = 1) -> None:
        self.n += n
        if not self.disable and not self.closed and self.clock() - self._last >= self.interval:
            self._print()

    def set_postfix(self, **values) -> None:
        """tqdm's ``set_postfix``: the values join the next line (``key=value``)."""
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def close(self) -> None:
        if not self.closed and not self.disable and self._printed_n != self.n:
            self._print()
        self.closed = True

    def __iter__(self):
        try:
            for item in self.iterable:
                yield item
                self.update()
        finally:
            self.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def progress_bar(iterable=None, desc: str = "", total=None, *, unit: str = "it", initial: int = 0,
                 disable: bool = False, stream=None, interval: float = PLAIN_INTERVAL_S, clock=time.monotonic,
                 **tqdm_kwargs):
    """A tqdm bar over ``iterable`` (or counting to ``total`` by ``update``) when ``stream`` (default: standard
    error) is a terminal, else a :class:`PlainProgress` (``interval`` and ``clock`` are its own);
    ``tqdm_kwargs`` (``mininterval``, ``leave``, ...) go to tqdm only."""
    target = stream if stream is not None else sys.stderr
    if disable or not is_terminal(target):
        return PlainProgress(iterable, desc, total, unit=unit, initial=initial, disable=disable, stream=stream,
                             interval=interval, clock=clock)
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, total=total, unit=unit, initial=initial, file=target, **tqdm_kwargs)


def write(message: str, stream=None) -> None:
    """Print ``message`` (default: to standard output) without breaking a tqdm bar on the terminal."""
    if "tqdm" in sys.modules:
        from tqdm import tqdm

        tqdm.write(message, file=stream)
    else:
        print(message, file=stream if stream is not None else sys.stdout, flush=True)
