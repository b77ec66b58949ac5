"""Progress of the long commands on stderr: a bar on a terminal, plain lines otherwise.

The library reports progress through ``progress(message)`` callbacks, one call per
finished unit of work (a start of a multi-start search, a step-length floor, a stage).
:class:`Progress` is such a callback. When its stream is a terminal it draws a ``tqdm``
bar (units done out of the total, elapsed time, an estimate of the time left; elapsed
time alone when the total is unknown) and writes each message above it; otherwise it
writes each message as one line, ``PREFIX message``, exactly as the commands did before
it existed, so logs and pipes read the same.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from types import TracebackType
from typing import TextIO

from tqdm import tqdm

#: The bar of an unknown total: units done and elapsed time.
UNKNOWN_TOTAL_FORMAT = "{desc}: {n_fmt} {unit}(s) done [{elapsed}]"
#: Seconds between redraws of the elapsed time while no unit finishes.
REFRESH_INTERVAL = 1.0


def is_terminal(stream: TextIO) -> bool:
    """True if ``stream`` is an open terminal (a closed or fd-less stream is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def is_iteration(message: str) -> bool:
    """Whether a message of :func:`compass_dmoc.design.stable_gait.stability_aware_gait` ends an
    iteration of its trust-region search (``"  iteration K: ..."``)."""
    return message.lstrip().startswith("iteration ")


class Progress:
    """A ``progress(message)`` callback that counts finished units on a bar.

    Parameters
    ----------
    prefix : str, written before each plain line (e.g. ``"compass-dmoc gait: "``)
    total : int or None, units expected (None: unknown, the bar shows elapsed time only)
    unit : str, what a unit is, for the bar's rate (``"start"``, ``"stage"``)
    counts : message -> bool, whether a message marks a finished unit (default: all do)
    stream : TextIO, where to write (default ``sys.stderr`` at construction)

    Use it as a context manager so the bar is closed however the command ends.
    """

    def __init__(
        self,
        prefix: str,
        total: int | None = None,
        *,
        unit: str = "step",
        counts: Callable[[str], bool] | None = None,
        stream: TextIO | None = None,
    ) -> None:
        self.prefix = prefix
        self.stream = sys.stderr if stream is None else stream
        self.counts = counts
        self.bar: tqdm | None = None
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        if not is_terminal(self.stream):
            return
        self.bar = tqdm(
            total=total,
            desc=prefix.rstrip(": ") or None,
            unit=unit,
            file=self.stream,
            dynamic_ncols=True,
            leave=True,
            bar_format=None if total else UNKNOWN_TOTAL_FORMAT,
        )
        self._ticker = threading.Thread(target=self._tick, daemon=True)
        self._ticker.start()

    def _tick(self) -> None:
        # tqdm redraws only on updates; a long unit would freeze the elapsed time.
        while not self._stop.wait(REFRESH_INTERVAL):
            if self.bar is not None:
                self.bar.refresh()

    def __call__(self, message: str) -> None:
        """Write ``message``; advance the bar by one if it marks a finished unit."""
        line = f"{self.prefix}{message}"
        if self.bar is None:
            print(line, file=self.stream, flush=True)
            return
        self.bar.write(line, file=self.stream)
        if self.counts is None or self.counts(message):
            self.bar.update(1)

    def reached(self, done: int, total: int | None = None) -> None:
        """Set the bar to ``done`` finished units (and the total, if it became known)."""
        if self.bar is None:
            return
        if total is not None:
            self.bar.total = total
            self.bar.bar_format = None  # the full bar, with the estimate
        self.bar.n = done
        self.bar.refresh()

    def close(self) -> None:
        """Stop the redraws and close the bar (idempotent)."""
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join()
            self._ticker = None
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
