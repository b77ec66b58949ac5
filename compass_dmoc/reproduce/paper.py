"""The paper's printed numbers, the one table :data:`PAPER` the report compares with.

Pekarek, Ames & Marsden (2007): the controlled-symmetries fixed point and step time and
its step cost ``J_d = int ||u||_2 dt`` (Sec. III), the DMOC optimum on the same boundary
conditions (Sec. III, Fig. 3) and the optimal gaits' specific cost of transport ``eta``,
step length and hip torque (Sec. V, Figs. 4-7); source: ``docs/paper.rst``, "Printed
results". Each entry is a :class:`PaperValue` with its unit and printed decimals.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..conventions import STATE_FIELDS
from ..periodic import (
    PAPER_CS_COST,
    PAPER_CS_POST_IMPACT,
    PAPER_CS_PRE_IMPACT,
    PAPER_CS_STEP_TIME,
)

# -- the paper's numbers: the ONE table (source: docs/paper.rst, "Printed results") ----------


@dataclass(frozen=True)
class PaperValue:
    """A number printed in the paper: value, unit, printed decimals, where it is."""

    value: float
    unit: str
    decimals: int
    description: str
    where: str


def _paper_states(which: str, values: tuple[float, ...]) -> dict[str, PaperValue]:
    return {
        f"cs.{which}.{name}": PaperValue(
            v, "rad" if i < 2 else "rad/s", 4, f"controlled symmetries, {which} {name}", "Sec. III"
        )
        for i, (name, v) in enumerate(zip(STATE_FIELDS, values, strict=True))
    }


PAPER: dict[str, PaperValue] = {
    **_paper_states("pre_impact", tuple(map(float, PAPER_CS_PRE_IMPACT))),
    **_paper_states("post_impact", tuple(map(float, PAPER_CS_POST_IMPACT))),
    "cs.step_time": PaperValue(
        PAPER_CS_STEP_TIME, "s", 4, "controlled symmetries step time", "Sec. III"
    ),
    "cs.int_norm_u": PaperValue(
        PAPER_CS_COST,
        "N m s",
        4,
        "controlled symmetries step cost J_d = int ||u||_2 dt",
        "Sec. III",
    ),
    "dmoc.int_norm_u": PaperValue(
        6.5192, "N m s", 4, "DMOC optimum on the CS boundary conditions, int ||u||_2 dt", "Sec. III"
    ),
    "opt_full.cost_of_transport": PaperValue(
        0.013, "1", 3, "Simple Hybrid DMOC, fully actuated: specific cost of transport", "Sec. V"
    ),
    "opt_full.step_length_ratio": PaperValue(
        0.35, "1", 2, "fully actuated: step length / leg length", "Fig. 5"
    ),
    "opt_full.snapshot_spacing": PaperValue(
        0.18, "s", 2, "fully actuated: time between snapshots", "Fig. 5"
    ),
    "opt_under.cost_of_transport": PaperValue(
        0.027, "1", 3, "Simple Hybrid DMOC, underactuated: specific cost of transport", "Sec. V"
    ),
    "opt_under.step_length_ratio": PaperValue(
        0.37, "1", 2, "underactuated: step length / leg length", "Fig. 7"
    ),
    "opt_under.u_hip_0": PaperValue(
        38.44, "N m", 2, "underactuated: hip torque at t = 0", "Sec. V"
    ),
    "opt_under.snapshot_spacing": PaperValue(
        0.20, "s", 2, "underactuated: time between snapshots", "Fig. 7"
    ),
}
# Derived from the table above (not printed in the paper): DMOC's relative saving.
PAPER["dmoc.reduction"] = PaperValue(
    1.0 - PAPER["dmoc.int_norm_u"].value / PAPER["cs.int_norm_u"].value,
    "1",
    4,
    "relative reduction of int ||u||_2 dt by DMOC, 1 - "
    f"{PAPER['dmoc.int_norm_u'].value} / {PAPER['cs.int_norm_u'].value} (derived)",
    "Sec. III",
)


def paper_table() -> dict[str, dict[str, Any]]:
    """:data:`PAPER` as JSON (what ``results.json`` carries under ``paper``)."""
    return {
        k: {
            "value": v.value,
            "unit": v.unit,
            "decimals": v.decimals,
            "description": v.description,
            "where": v.where,
        }
        for k, v in PAPER.items()
    }
