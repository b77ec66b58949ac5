"""Paper Sec. III: DMOC between the controlled-symmetries boundary states (Fig. 3).

Run: python examples/02_dmoc_on_given_boundary_conditions.py [--quick] [--out DIR]
"""

import argparse
from pathlib import Path

import numpy as np

from compass_dmoc import plots
from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.design import solve_dmoc
from compass_dmoc.ocp import DMOCProblem, effort_integrals
from compass_dmoc.paper import PAPER

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--quick", action="store_true", help="25 intervals instead of 100")
parser.add_argument("--out", type=Path, default=Path("results/examples/02"))
args = parser.parse_args()
n = 25 if args.quick else 100

# 1. Boundary conditions from the controlled-symmetries limit cycle: the post-impact state
#    at t = 0, the pre-impact state at t = T, and its step time T.
cycle = controlled_symmetries_limit_cycle()
cs = cycle.to_gait(n, name="controlled symmetries")

# 2. The DMOC NLP on N intervals: forced discrete Euler-Lagrange equations and the two
#    discrete Legendre boundary conditions; inputs are the generalized forces (B = I);
#    objective: the squared effort int ||u||^2 dt (midpoint rule).
problem = DMOCProblem(cycle.post_impact, cycle.pre_impact, cycle.step_time, n)

# 3. Solve with the SQP (QP subproblems on ProxSuite), started from the controlled-symmetries
#    trajectory and torques resampled on the grid.
solution = solve_dmoc(problem, problem.initial_guess_from(cs.time, cs.q, cs.u))
print(f"SQP: {solution.status} in {solution.sqp.iterations} iterations")

# 4. Do not trust the solver's report: re-evaluate every residual from the returned path.
residuals = problem.residuals(solution.q, solution.u)
print("max |residual| =", max(float(np.max(np.abs(r))) for r in residuals.values()), "N m s")

# 5. The paper's comparison metric, int ||u||_2 dt, of both steps on the same grid.
j_cs, _ = effort_integrals(cs.u, cs.step_time / n)
paper_cs, paper_dmoc = PAPER["cs.int_norm_u"].value, PAPER["dmoc.int_norm_u"].value
print(f"controlled symmetries: {j_cs:.4f} N m s (paper {paper_cs})")
print(f"DMOC optimum:          {solution.int_norm_u:.4f} N m s (paper {paper_dmoc})")

# 6. Fig. 3: trajectories, inputs and phase portraits of the two, and the optimum's gait file.
args.out.mkdir(parents=True, exist_ok=True)
dmoc_gait = solution.to_gait("DMOC")
dmoc_gait.save(args.out / "dmoc.npz")
plots.save_figure(plots.comparison_figure([cs, dmoc_gait]), args.out / "fig3_cs_vs_dmoc")
print(f"wrote {args.out}/")
