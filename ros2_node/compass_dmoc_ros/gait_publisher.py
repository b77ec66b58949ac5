"""Entry point of the ROS 2 node ``gait_publisher`` (``compass-dmoc-node``).

The node is :mod:`compass_dmoc_ros.node`. This module stays light so that the signal
handlers are in place before rclpy, NumPy and the gait library are imported: a SIGINT at
any moment of the process's life shuts it down cleanly.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from compass_dmoc_ros.shutdown import Interrupted, ShutdownSignals


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gait_publisher``; returns the exit code.

    0 after a finished walk or a shutdown (SIGINT/SIGTERM, however many and whenever they
    arrive), 2 on bad ROS arguments, bad parameters or an unusable gait (the reason is
    logged as one error line), 1 on an unexpected failure.
    """
    signals = ShutdownSignals()
    signals.install()
    try:
        # Imported here, not at the top: the handlers above must be installed first.
        from compass_dmoc_ros.node import run

        return run(list(argv) if argv is not None else sys.argv, signals)
    except Interrupted:
        return 0
    finally:
        signals.release()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
