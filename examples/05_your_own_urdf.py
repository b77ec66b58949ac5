"""Your robot, not ours: a hand-written compass-walker URDF through every layer.

The URDF below is a walker the paper's parameters cannot describe: rod legs (4 kg, 0.9 m,
inertia m l^2/12 about the centre of mass) whose centre of mass sits 0.36 m above the foot
(not at mid-leg), an 8 kg hip mass, continuous joints about -y with their own names, and
the swing leg mounted beside the stance leg (a lateral y offset, as real compass robots
are built). ``load_compass_urdf`` identifies Goswami's general compass in it (m, M, l, the
centre of mass a and inertia I_c of each leg), checks it against Pinocchio at load, and the
same model then drives the passive limit cycle, DMOC, the optimal gait and the gait file
that the ROS 2 node streams (the robot travels inside the file).

Run: python examples/05_your_own_urdf.py [--quick] [--out DIR]
The command line does the same: ``compass-dmoc limit-cycle --urdf FILE ...``,
``compass-dmoc dmoc --urdf FILE``, ``compass-dmoc gait --urdf FILE --actuation full``.
"""

import argparse
from pathlib import Path

from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.design import optimize_gait, solve_dmoc
from compass_dmoc.gait_file import Gait
from compass_dmoc.hybrid.limit_cycle import passive_limit_cycle
from compass_dmoc.model import load_compass_urdf
from compass_dmoc.ocp import DMOCProblem, GaitBounds, GaitSettings

URDF = """<?xml version="1.0"?>
<robot name="my_rod_walker">
  <link name="ground_contact"/>
  <link name="left_rod">
    <inertial>
      <origin xyz="0 0 0.36"/>
      <mass value="4"/>
      <inertia ixx="0.27" ixy="0" ixz="0" iyy="0.27" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <link name="pelvis">
    <inertial>
      <mass value="8"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <link name="right_rod">
    <inertial>
      <origin xyz="0 0 -0.54"/>
      <mass value="4"/>
      <inertia ixx="0.27" ixy="0" ixz="0" iyy="0.27" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <link name="right_toe"/>
  <joint name="left_ankle" type="continuous">
    <parent link="ground_contact"/>
    <child link="left_rod"/>
    <axis xyz="0 -1 0"/>
  </joint>
  <joint name="pelvis_mount" type="fixed">
    <parent link="left_rod"/>
    <child link="pelvis"/>
    <origin xyz="0 0 0.9"/>
  </joint>
  <joint name="hip_pitch" type="continuous">
    <parent link="left_rod"/>
    <child link="right_rod"/>
    <origin xyz="0 0.12 0.9"/>
    <axis xyz="0 -1 0"/>
  </joint>
  <joint name="toe_mount" type="fixed">
    <parent link="right_rod"/>
    <child link="right_toe"/>
    <origin xyz="0 0 -0.9"/>
  </joint>
</robot>
"""

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--quick", action="store_true", help="coarser grids")
parser.add_argument("--out", type=Path, default=Path("results/examples/05"))
args = parser.parse_args()
args.out.mkdir(parents=True, exist_ok=True)
urdf_path = args.out / "my_rod_walker.urdf"
urdf_path.write_text(URDF)

# 1. Load it: the joints, the swing foot frame and the general compass are read off the
#    Pinocchio model (and refused with one clear line if the URDF is not a compass walker).
robot = load_compass_urdf(urdf_path, gravity=9.81, slope=0.0525)
p = robot.params
print(f"identified: m = {p.mass_leg:g} kg, M = {p.mass_hip:g} kg, l = {p.leg_length:g} m, "
      f"a = {p.com_from_foot:.4g} m, I_c = {p.leg_inertia:.4g} kg m^2")  # fmt: skip
print("joints and foot:", robot.identity["ankle_joint"], robot.identity["hip_joint"],
      robot.identity["foot_frame"])  # fmt: skip

# 2. The passive walker down a 0.0525 rad slope: Newton on the Poincare map of the model.
passive = passive_limit_cycle(model=robot)
print(f"passive cycle: post-impact {passive.post_impact.round(5)}, step {passive.step_time:.4f} s,"
      f" |Floquet| {abs(passive.floquet_multipliers).round(3)}")  # fmt: skip

# 3. DMOC between the boundary states of the robot's controlled-symmetries gait (flat ground).
flat = load_compass_urdf(urdf_path, gravity=9.81)
cs = controlled_symmetries_limit_cycle(model=flat).to_gait(50 if args.quick else 100)
problem = DMOCProblem(cs.start_state, cs.end_state, cs.step_time, cs.intervals, model=flat)
dmoc = solve_dmoc(problem, problem.initial_guess_from(cs.time, cs.q, cs.u, generalized=True))
print(f"DMOC: {dmoc.status} in {dmoc.sqp.iterations} SQP iterations, "
      f"int ||u|| dt = {dmoc.int_norm_u:.4f} N m s")  # fmt: skip

# 4. An optimal periodic gait (fully actuated) of the same robot, validated by replay.
settings = GaitSettings(
    actuation="full",
    intervals=12 if args.quick else 24,
    bounds=GaitBounds(min_step_length=0.3, max_step_time=1.0, torque_limit=100.0),
    params=flat.params,
    model=flat,
)
gait = optimize_gait(settings)
print(f"optimal gait: eta = {gait.eta:.5f}, step {gait.step_length:.3f} m in "
      f"{gait.step_time:.3f} s, valid: {gait.valid}")  # fmt: skip
if gait.validation is not None and not gait.valid:  # e.g. a --quick grid is too coarse
    print("not validated:", "; ".join(gait.validation.reasons))

# 5. The gait file carries the URDF: `compass-dmoc stability` and the ROS 2 node
#    (`compass-dmoc-node --ros-args -p gait_file:=...`) rebuild this robot from it.
path = gait.gait.save(args.out / "my_rod_walker_gait.npz")
print("wrote", path, "for robot", Gait.load(path).model().identity["urdf_sha256"][:12])
