"""Paper Sec. IV-V: an optimal periodic gait by specific cost of transport (Simple Hybrid DMOC).

The whole periodic step is one NLP: the discrete path and torques, the boundary states and
the step time, under the DEL equations, the discrete Legendre boundary conditions, the
heel-strike guard and the plastic-impact reset. The gait is then validated: replayed in
the continuous hybrid simulation (end state, step, and the cost the replayed torques
really have) and re-solved on twice as many intervals.

Run: python examples/03_optimal_gait.py [--quick] [--out DIR]
"""

import argparse
from pathlib import Path

from compass_dmoc.design import optimize_gait
from compass_dmoc.ocp import GaitBounds, GaitSettings

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--quick", action="store_true", help="12 intervals instead of 24")
parser.add_argument("--out", type=Path, default=Path("results/examples/03"))
args = parser.parse_args()

# 1. Fully actuated (ankle and hip), steps of at least 0.35 m (the paper's optimum), T <= 1 s:
#    explicit bounds, because without a step-length floor eta degenerates to ever shorter steps.
bounds = GaitBounds(min_step_length=0.35, max_step_time=1.0, torque_limit=100.0)
settings = GaitSettings(actuation="full", intervals=12 if args.quick else 24, bounds=bounds)

# 2. Solve from the controlled-symmetries gait, then validate (replay + mesh check).
gait = optimize_gait(settings)

# 3. The specific cost of transport eta = (1/(W d)) int |dtheta^T B u| dt, next to the paper's.
#    The default quadrature takes |power| at both ends of every interval (nodal Legendre
#    velocities): the paper's interval work can hide power sign changes inside an interval.
print(f"eta = {gait.eta:.5f} (paper 0.013), impact-loss lower bound {gait.impact_loss_bound:.5f}")
if gait.validation is not None:
    # what the walker pays: the torques replayed in continuous time, int |p| dt / (W d)
    print(f"eta of the replayed torques = {gait.validation.eta_replay:.5f}")
print(f"step {gait.step_length:.3f} m in {gait.step_time:.3f} s ({gait.speed:.3f} m/s)")
print(f"peak torques: {gait.peak_torque} N m; valid: {gait.valid}")
if gait.validation is not None and not gait.valid:  # e.g. a --quick grid is too coarse
    print("not validated:", "; ".join(gait.validation.reasons))

# 4. The gait file: what the ROS 2 node and `compass-dmoc stability` read.
args.out.mkdir(parents=True, exist_ok=True)
print("wrote", gait.gait.save(args.out / "optimal_full.npz"))
