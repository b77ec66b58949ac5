"""Shared test settings."""

from __future__ import annotations

import os

# ROS 2 traffic of the tests stays on this machine and in a domain of its own, also when
# pytest is run directly rather than through `make test`.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))
# Under pytest-xdist every worker ("gw0", "gw1", ...) inherits the run's domain: give each
# its own, so that two workers' nodes and subscribers cannot hear each other.
_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
if _worker.startswith("gw"):
    _base = int(os.environ["ROS_DOMAIN_ID"])
    os.environ["ROS_DOMAIN_ID"] = str(10 + (_base - 10 + 1 + int(_worker[2:])) % 200)
os.environ.setdefault("MPLBACKEND", "Agg")
