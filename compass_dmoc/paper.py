r"""The numbers printed in the paper, once (:doc:`/paper`).

Sec. III: the controlled-symmetries gait of the paper's walker (g = 9.8 m/s^2, m = 5 kg,
M = 10 kg, l = 1 m, flat ground, gamma = pi/50), its pre- and post-impact states
``(theta_s, theta_ns, dtheta_s, dtheta_ns)``, its step time and its step cost
``J_d = int ||u||_2 dt``, and the DMOC optimum on the same boundary conditions. Sec. V and
Figs. 5 and 7: the optimal periodic gaits (specific cost of transport, step length, the
hip torque at t = 0, the time between the figures' snapshots).

:data:`PAPER` is the table (value, unit, printed decimals, where it is printed) that
comparisons with the paper read; the ``PAPER_CS_*`` arrays are the same numbers in the form
the simulators and the DMOC problem take.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .conventions import STATE_FIELDS

Array = NDArray[np.float64]

#: The paper's controlled-symmetries post-impact state (theta_s, theta_ns, dtheta_s,
#: dtheta_ns) for g = 9.8, m = 5, M = 10, l = 1, gamma = pi/50 [rad, rad/s].
PAPER_CS_POST_IMPACT: Array = np.array([0.2884, -0.2884, -1.1235, -0.2830])
#: The paper's controlled-symmetries pre-impact ("impact") state.
PAPER_CS_PRE_IMPACT: Array = np.array([-0.2884, 0.2884, -1.6009, -1.9762])
#: The paper's controlled-symmetries step time [s] and step cost int ||u||_2 dt [N m s].
PAPER_CS_STEP_TIME: float = 0.7433
PAPER_CS_COST: float = 8.0032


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


__all__ = [
    "PAPER",
    "PAPER_CS_COST",
    "PAPER_CS_POST_IMPACT",
    "PAPER_CS_PRE_IMPACT",
    "PAPER_CS_STEP_TIME",
    "PaperValue",
]
