"""Shared test settings."""

from __future__ import annotations

import os

# ROS 2 traffic of the tests stays on this machine and in a domain of its own, also when
# pytest is run directly rather than through `make test`.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))
os.environ.setdefault("MPLBACKEND", "Agg")
