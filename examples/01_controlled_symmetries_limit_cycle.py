"""Paper Sec. III: the controlled-symmetries walker and its limit cycle (Fig. 2).

Run: python examples/01_controlled_symmetries_limit_cycle.py [--quick] [--out DIR]
"""

import argparse
from pathlib import Path

import numpy as np

from compass_dmoc import plots
from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.conventions import STATE_FIELDS
from compass_dmoc.ocp import effort_integrals
from compass_dmoc.paper import PAPER
from compass_dmoc.parameters import PAPER_GAMMA, CompassParameters

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--quick", action="store_true", help="coarser gait grid, no animation")
parser.add_argument("--out", type=Path, default=Path("results/examples/01"))
args = parser.parse_args()

# 1. The paper's biped: m = 5 kg per leg, M = 10 kg at the hip, l = 1 m, g = 9.8 m/s^2.
params = CompassParameters()

# 2. Controlled symmetries u = N(theta) - N(theta - gamma) makes flat ground look like a
#    slope of gamma = pi/50; the limit cycle is the fixed point of the Poincare map (Newton).
cycle = controlled_symmetries_limit_cycle(params, PAPER_GAMMA)

# 3. The heel-strike state and the reset state, named field by field.
for label, state in (("pre-impact ", cycle.pre_impact), ("post-impact", cycle.post_impact)):
    print(label, ", ".join(f"{k} = {v:+.4f}" for k, v in zip(STATE_FIELDS, state, strict=True)))
print(f"step time T = {cycle.step_time:.4f} s, step length = {cycle.step_length:.4f} m")

# 4. Stability: all Floquet multipliers inside the unit circle.
print(
    "|Floquet multipliers| =",
    np.round(np.abs(cycle.floquet_multipliers), 4),
    "stable:",
    cycle.stable,
)

# 5. The effort of one step, int ||u||_2 dt: in continuous time, and as DMOC's midpoint sum.
n = 50 if args.quick else 400
gait = cycle.to_gait(n, name="controlled symmetries")
j_d, _ = effort_integrals(gait.u, gait.step_time / n)
print(f"int ||u||_2 dt = {cycle.cost['int_norm_u']:.4f} N m s (continuous)")
print(f"J_d = {j_d:.4f} N m s (midpoint sum, N = {n}); paper: {PAPER['cs.int_norm_u'].value} N m s")

# 6. The step as a gait file, Fig. 2 (the flow in the (H, dH/dt) plane) and a snapshot strip.
args.out.mkdir(parents=True, exist_ok=True)
gait.save(args.out / "controlled_symmetries.npz")
fig = plots.new_figure(6, 4.5)
t = np.linspace(0.0, cycle.step_time, 120)
plots.plot_hybrid_flow(fig.add_subplot(), cycle.interval.state(t), params.leg_length)
plots.save_figure(fig, args.out / "fig2_hybrid_flow")
fig = plots.new_figure(11, 2.6)
plots.snapshot_strip(fig.add_subplot(), gait, n_snapshots=9, steps=2)
plots.save_figure(fig, args.out / "snapshots", formats=("png",))

# 7. Four steps of walking as an animated GIF.
if not args.quick:
    plots.animate_gait(gait, args.out / "controlled_symmetries.gif")
print(f"wrote {args.out}/")
