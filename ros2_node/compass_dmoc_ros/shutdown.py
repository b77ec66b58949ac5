"""Signal handling of the node process, importable before rclpy and NumPy are.

rclpy's own handlers are not installed: they shut the context down from under running
callbacks, and a second signal during cleanup then raised ``KeyboardInterrupt`` from
``destroy_node()``. These handlers turn the first SIGINT/SIGTERM into a shutdown request
and ignore the later ones, from the first line of the entry point to the process's exit.
"""

from __future__ import annotations

import signal
from types import FrameType
from typing import Any


class Interrupted(BaseException):
    """The first SIGINT/SIGTERM while the process starts up (not an error: exit 0)."""


class ShutdownSignals:
    """SIGINT/SIGTERM handlers: the first signal asks for shutdown, later ones are ignored.

    While the process starts up (imports, gait computation) the first signal raises
    :class:`Interrupted`; once the node spins (``interrupt = False``), the spin loop polls
    :attr:`requested`. :meth:`release` hands the signals back:
    to the previous handlers, or, after a shutdown signal, to ``SIG_IGN``, since Python
    restores the default (fatal) SIGINT action while the interpreter exits.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self.interrupt = True
        self._previous: dict[int, Any] = {}

    def install(self) -> None:
        for sig in self.SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handle)

    def release(self) -> None:
        self.interrupt = False
        for sig in self.SIGNALS:
            signal.signal(sig, signal.SIG_IGN if self.requested else self._previous[sig])

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        first = not self.requested
        self.requested = True
        if first and self.interrupt:
            raise Interrupted
