"""``--scheduler``: run a command's independent solves on a Dask cluster.

Multi-start searches, step-length sweeps and the stability runs (one analysis per
controller of ``--controller all``, one optimization per bound of ``--rho-max R,R,...``) are
independent tasks. Without ``--scheduler`` they run here: the searches and sweeps on a local
process pool, as the library functions create by default, the stability runs one after the
other. With ``--scheduler tcp://HOST:PORT`` they go to the executor of a
``distributed.Client`` connected to that scheduler (its workers need this package
installed). Results do not depend on where they ran.

A scheduler that cannot be reached within :data:`CONNECT_TIMEOUT` seconds, or an address
Dask cannot parse, is a user error (one line, exit code 2).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from concurrent.futures import Executor
from contextlib import AbstractContextManager, contextmanager, nullcontext
from typing import Any

from . import UserError

#: Seconds to wait for the scheduler before giving up.
CONNECT_TIMEOUT = 10.0


def add_scheduler_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--scheduler ADDRESS`` (default: a local process pool)."""
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run the independent solves on this Dask scheduler's workers (needs the "
        "'dask' extra; workers need compass_dmoc installed); default: run them here",
    )


def scheduler_executor(address: str | None) -> AbstractContextManager[Executor | None]:
    """Connect to the Dask scheduler at ``address`` now; the context yields its executor.

    Connecting before the work starts makes a bad address fail at once. The client is
    closed when the context exits. ``address=None`` yields None: the library functions
    then use their own local process pool. Raises :class:`UserError` if ``distributed``
    is not installed, the address is malformed, or no scheduler answers within
    :data:`CONNECT_TIMEOUT` s.
    """
    if address is None:
        return nullcontext(None)
    try:
        from distributed import Client
    except ImportError:
        raise UserError(
            "--scheduler needs dask.distributed: pip install 'compass_dmoc[dask]'"
        ) from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except ValueError as exc:
        raise UserError(f"--scheduler {address!r} is not a Dask address ({exc})") from None
    except (OSError, TimeoutError):
        raise UserError(
            f"no Dask scheduler answered at {address!r} within {CONNECT_TIMEOUT:g} s "
            "(expected tcp://HOST:PORT of a running dask scheduler)"
        ) from None
    return _client_executor(client)


@contextmanager
def _client_executor(client: Any) -> Iterator[Executor]:
    try:
        yield client.get_executor()
    finally:
        client.close()
