"""The paper's experiments and those beyond it, one module per stage, registered here in
run order: the controlled-symmetries limit cycle (Sec. III, Fig. 2), DMOC on its boundary
conditions (Sec. III, Fig. 3), the mesh study, the variational integrator's energy, the
optimal gaits by cost of transport (Sec. V, Figs. 4-7) and stability (Sec. VI).
"""

from __future__ import annotations

from ..stage import Stage, register_stage
from . import dmoc, energy, limit_cycle, mesh, optimal, stability

#: The stages in run order (a stage runs after the ones it requires).
PAPER_STAGES: tuple[Stage, ...] = (
    limit_cycle.STAGE,
    dmoc.STAGE,
    mesh.STAGE,
    energy.STAGE,
    optimal.STAGE,
    stability.STAGE,
)

for _stage in PAPER_STAGES:
    register_stage(_stage)
