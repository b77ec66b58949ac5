"""A URDF robot travels with its gait: every layer rebuilds the same model from the file.

* the layers (stability's and tracking's reference system, validation's replay) simulate
  the recorded robot through Pinocchio, not a compass of the gait's parameters;
* a gait file's model is built and verified once, a mismatched record is refused by the
  commands that read gait files, an old file without a record is the paper's robot;
* the walk's JointStates in the user's joint coordinates put the robot where the walk
  says: checked with Pinocchio's forward kinematics of the recorded URDF text.

References: the paper's Table I written out by hand, Pinocchio's own kinematics of the
URDF text (built here, not by the library), and ``crba``-route forward dynamics against
the ``aba`` route the layers use.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import compass_dmoc.analysis.validation as validation_module
import compass_dmoc.gait_file as gait_file_module
from compass_dmoc.analysis import validate_gait
from compass_dmoc.cli import main
from compass_dmoc.control.factory import make_controller
from compass_dmoc.control.reference import reference_system, with_actuation
from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.gait_file import Gait, GaitFileError, robot_record
from compass_dmoc.gaits.walking import RobotJoints, Walk
from compass_dmoc.hybrid.poincare import poincare_map
from compass_dmoc.model import (
    AnalyticCompassModel,
    PinocchioCompassModel,
    forward_dynamics,
    load_compass_urdf,
)
from compass_dmoc.parameters import CompassParameters

DATA = Path(__file__).parent / "data"
ROD = DATA / "compass_rod_legs_continuous.urdf"
OLD_FILE = DATA / "optimal_full_interval_work.npz"  # written before gait files had a robot


@pytest.fixture(scope="module")
def rod_model() -> PinocchioCompassModel:
    return load_compass_urdf(ROD)


@pytest.fixture(scope="module")
def rod_gait(rod_model: PinocchioCompassModel) -> Gait:
    """The controlled-symmetries cycle of the rod-leg URDF, N = 30 (computed on its
    identified compass, which is 50x faster than through Pinocchio), recording the URDF."""
    cycle = controlled_symmetries_limit_cycle(model=rod_model.twin).to_gait(30)
    return dataclasses.replace(cycle, robot=robot_record(rod_model))


@pytest.fixture(scope="module")
def rod_file(rod_gait: Gait, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return rod_gait.save(tmp_path_factory.mktemp("rod") / "rod.npz")


# --------------------------------------------------------------------------------------------
# every layer through the loaded model
# --------------------------------------------------------------------------------------------
def test_the_reference_system_of_a_urdf_gait_is_its_robot(
    rod_file: Path, rod_model: PinocchioCompassModel
) -> None:
    gait = Gait.load(rod_file)
    for g in (gait, with_actuation(gait, "full")):
        assert g.robot == gait.robot  # a conversion keeps the robot
        system = reference_system(g)
        assert isinstance(system.model, PinocchioCompassModel)
        assert system.model.identity == rod_model.identity
    # its vector field is the robot's (aba) dynamics: against crba / Coriolis / gravity
    system = reference_system(gait)
    point_masses = AnalyticCompassModel(gait.params.with_(leg_com=None, leg_inertia=0.0))
    rng = np.random.default_rng(5)
    for _ in range(4):
        x, u = rng.uniform(-1, 1, 4), rng.uniform(-5, 5, 2)
        acc = system.vector_field(x, u)[2:]
        np.testing.assert_allclose(
            acc, forward_dynamics(rod_model, x[:2], x[2:], u), rtol=0, atol=1e-10
        )
        # not the point-mass compass of the same m, M, l
        assert np.max(np.abs(acc - forward_dynamics(point_masses, x[:2], x[2:], u))) > 1e-2


def test_validation_replays_the_gait_on_its_robot(
    rod_gait: Gait, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen = []
    simulate = validation_module.simulate_hybrid

    def spy(system, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(system.model)
        return simulate(system, *args, **kwargs)

    monkeypatch.setattr(validation_module, "simulate_hybrid", spy)
    result = validate_gait(rod_gait)
    assert len(seen) == 1 and isinstance(seen[0], PinocchioCompassModel)
    assert seen[0].identity == rod_gait.robot["identity"]  # type: ignore[index]
    # the cycle's torques replayed (interval averages, N = 30) on its robot end near its end
    # state; on the point-mass compass of the same m, M, l far from it
    assert result.replay_state_error < 1e-3
    point_masses = AnalyticCompassModel(rod_gait.params.with_(leg_com=None, leg_inertia=0.0))
    assert validate_gait(rod_gait, model=point_masses).replay_state_error > 1e-2


# --------------------------------------------------------------------------------------------
# the robot travels with the file
# --------------------------------------------------------------------------------------------
def test_a_gait_file_builds_and_verifies_its_model_once(
    rod_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    built = []

    class Counting(PinocchioCompassModel):
        def __init__(self, *args, **kwargs):  # type: ignore[no-untyped-def]
            built.append(1)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(gait_file_module, "PinocchioCompassModel", Counting)
    gait = Gait.load(rod_file)
    assert gait.model() is gait.model() and isinstance(gait.model(), Counting)
    reference_system(gait)
    assert len(built) == 1


def test_an_old_gait_file_without_a_robot_is_the_papers_robot() -> None:
    gait = Gait.load(OLD_FILE)
    assert gait.robot is None and gait.params == CompassParameters()
    model = reference_system(gait).model
    assert type(model) is AnalyticCompassModel
    # Table I (m = 5, M = 10, l = 1, a = b = 1/2): M(q) by hand
    q = np.array([0.3, -0.2])
    c = np.cos(q[0] - q[1])
    table_one = np.array([[5 * 0.25 + 15.0, -2.5 * c], [-2.5 * c, 5 * 0.25]])
    np.testing.assert_allclose(model.mass_matrix(q), table_one, rtol=1e-15)


def _tampered(rod_file: Path, tmp_path: Path) -> Path:
    """The rod gait whose recorded URDF text was edited (an inertia about z, which the
    planar dynamics ignore) and its record kept: the recorded identity is not the text's."""
    gait = Gait.load(rod_file)
    record = dict(gait.robot or {})
    urdf = str(record["urdf"])
    assert 'izz="0.001"' in urdf
    record["urdf"] = urdf.replace('izz="0.001"', 'izz="0.002"', 1)
    return dataclasses.replace(gait, robot=record).save(tmp_path / "tampered.npz")


def test_a_mismatched_robot_is_refused_by_the_commands_that_read_gaits(
    rod_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = _tampered(rod_file, tmp_path)
    with pytest.raises(GaitFileError, match="robot does not match its record: rebuilt urdf_sha256"):
        Gait.load(bad)
    for argv in (
        ["stability", str(bad), "--controller", "phase"],
        ["export-bag", str(bad), "--out", str(tmp_path / "walk.mcap")],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) >= 1 and "does not match its record" in err[-1], err
        assert err[-1].startswith(f"compass-dmoc {argv[0]}: error: "), err


def test_the_recorded_robot_cannot_be_swapped_for_another(rod_gait: Gait, tmp_path: Path) -> None:
    """Parameters of another robot beside a record, or another URDF beside the parameters."""
    other = load_compass_urdf(DATA / "compass_plus_y_point_masses.urdf")
    mixed = dataclasses.replace(rod_gait, robot=robot_record(other))
    with pytest.raises(GaitFileError, match="are not its robot's"):
        Gait.load(mixed.save(tmp_path / "mixed.npz"))


# --------------------------------------------------------------------------------------------
# JointStates in the user's joints
# --------------------------------------------------------------------------------------------
def _pinocchio_configuration(model: pin.Model, names: tuple[str, str], phi: tuple) -> np.ndarray:
    """Pinocchio configuration of a URDF model from joint angles by name (continuous
    joints as (cos, sin))."""
    q = pin.neutral(model)
    for name, angle in zip(names, phi, strict=True):
        j = model.getJointId(name)
        iq = model.joints[j].idx_q
        if model.joints[j].nq == 2:
            q[iq : iq + 2] = (np.cos(angle), np.sin(angle))
        else:
            q[iq] = angle
    return q


def test_joint_states_in_the_users_joints_put_the_robot_where_the_walk_is(
    rod_gait: Gait, rod_model: PinocchioCompassModel
) -> None:
    text = rod_gait.robot["urdf"]  # type: ignore[index]
    urdf = pin.buildModelFromXML(text)
    data = urdf.createData()
    joints = RobotJoints.of(rod_model)
    assert joints.names == ("j_ankle", "j_hip")
    walk = Walk(rod_gait, "right")
    length = rod_gait.params.leg_length
    ankle, hip = (urdf.getJointId(n) for n in joints.names)
    foot = urdf.getFrameId("foot_r")
    for t in np.linspace(0.0, 2.9 * rod_gait.step_time, 23):
        s = walk.sample_at(float(t))
        phi, dphi, effort = joints.joint_state(s)
        q = _pinocchio_configuration(urdf, joints.names, phi)
        v = np.zeros(urdf.nv)
        for name, rate in zip(joints.names, dphi, strict=True):
            v[urdf.joints[urdf.getJointId(name)].idx_v] = rate
        pin.forwardKinematics(urdf, data, q, v)
        pin.updateFramePlacements(urdf, data)
        root = data.oMi[ankle].translation[[0, 2]]
        # the hip where the walk puts it, relative to the stance foot
        walk_hip = np.array(s.position[:2]) - walk.stance_foot(s.step)
        np.testing.assert_allclose(data.oMi[hip].translation[[0, 2]] - root, walk_hip, atol=1e-12)
        hip_velocity = pin.getVelocity(urdf, data, hip, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(hip_velocity.linear[[0, 2]], s.velocity[:2], atol=1e-11)
        # the swing foot at the end of the swing leg's absolute angle
        th_ns = s.position[3] if s.left_stance else s.position[2]
        swing = walk_hip + length * np.array([np.sin(th_ns), -np.cos(th_ns)])
        np.testing.assert_allclose(data.oMf[foot].translation[[0, 2]] - root, swing, atol=1e-12)
        # joint torques do the generalized forces' work: tau_phi . dphi = tau . dtheta
        legs = slice(2, 4)
        assert np.dot(effort, dphi) == pytest.approx(
            np.dot(s.effort[legs], s.velocity[legs]), rel=1e-12, abs=1e-12
        )


def test_the_walks_trajectory_in_the_users_joints_is_its_nodes(
    rod_gait: Gait, rod_model: PinocchioCompassModel
) -> None:
    joints = RobotJoints.of(rod_model)
    walk = Walk(rod_gait)
    points = joints.trajectory(walk.trajectory(2), walk)
    urdf = pin.buildModelFromXML(rod_gait.robot["urdf"])  # type: ignore[index]
    data = urdf.createData()
    hip = urdf.getJointId(joints.names[1])
    n = rod_gait.intervals
    for i in (0, 7, n - 1, n + 3, 2 * n):
        k, j = divmod(i, n) if i < 2 * n else (1, n)
        pin.forwardKinematics(
            urdf, data, _pinocchio_configuration(urdf, joints.names, points.position[i])
        )
        ankle = data.oMi[urdf.getJointId(joints.names[0])].translation[[0, 2]]
        th_s = rod_gait.q[j, 0]
        np.testing.assert_allclose(
            data.oMi[hip].translation[[0, 2]] - ankle,
            rod_gait.params.leg_length * np.array([-np.sin(th_s), np.cos(th_s)]),
            atol=1e-12,
        )
        assert points.step[i] == k


def test_node_description_is_the_recorded_urdf(rod_gait: Gait) -> None:
    node = pytest.importorskip("compass_dmoc_ros.node")
    assert node.robot_description(rod_gait) == rod_gait.robot["urdf"]  # type: ignore[index]
    paper = Gait.load(OLD_FILE)
    description = node.robot_description(paper)
    assert [n for n in pin.buildModelFromXML(description).names][1:] == [
        "base_x",
        "base_z",
        "left_hip",
        "right_hip",
    ]


def test_the_bag_of_a_urdf_gait_names_its_joints(rod_file: Path, tmp_path: Path) -> None:
    """``export-bag`` writes the JointStates the node publishes for a URDF gait: the URDF's
    ankle and hip joints, at angles whose Pinocchio kinematics is a state of the gait."""
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = tmp_path / "walk.mcap"
    assert (
        main(["export-bag", str(rod_file), "--out", str(out), "--steps", "2", "--rate", "50"]) == 0
    )
    gait = Gait.load(rod_file)
    urdf = pin.buildModelFromXML(gait.robot["urdf"])  # type: ignore[index]
    data = urdf.createData()
    names = ("j_ankle", "j_hip")
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in ("/joint_states", "/gait_trajectory")]
        messages = [
            (c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages(conns)
        ]
    states = [m for topic, m in messages if topic == "/joint_states"]
    assert len(states) > 50 and all(tuple(m.name) == names for m in states)
    assert [tuple(m.joint_names) for topic, m in messages if topic == "/gait_trajectory"] == [names]
    foot = urdf.getFrameId("foot_r")
    found = []
    for m in states:
        q = _pinocchio_configuration(urdf, names, tuple(m.position))
        pin.framesForwardKinematics(urdf, data, q)
        base = data.oMi[urdf.getJointId("j_ankle")].translation
        h = data.oMi[urdf.getJointId("j_hip")].translation - base
        f = data.oMf[foot].translation - base
        found.append([np.arctan2(-h[0], h[2]), np.arctan2(f[0] - h[0], h[2] - f[2])])
    # each sample's (theta_s, theta_ns) lies on the gait's path (positions linear in time
    # between nodes: the polyline through the nodes)
    a, d = gait.q[:-1], np.diff(gait.q, axis=0)
    rel = np.array(found)[:, None, :] - a[None]
    t = np.clip(np.sum(rel * d, axis=2) / np.sum(d * d, axis=1), 0.0, 1.0)
    assert np.max(np.min(np.linalg.norm(rel - t[..., None] * d, axis=2), axis=1)) < 1e-9


def test_the_poincare_jacobian_of_a_urdf_gait_is_its_robots(rod_gait: Gait) -> None:
    """``DP`` (flow derivatives from ``computeABADerivatives``, the saltation matrix with the
    impact Jacobian): against central differences of the robot's own step map (Pinocchio's
    ``aba`` and ``impulseDynamics``) -- what Floquet multipliers and the LQR are made of."""
    system = reference_system(rod_gait)
    controller = make_controller("feedforward-phase", rod_gait)
    x = rod_gait.start_state
    exact = poincare_map(system, controller, x).jacobian
    assert exact is not None
    h = 1e-5
    fd = np.column_stack(
        [
            (
                poincare_map(system, controller, x + h * e, jacobian=False).x_next
                - poincare_map(system, controller, x - h * e, jacobian=False).x_next
            )
            / (2 * h)
            for e in np.eye(4)
        ]
    )
    # gap found 2e-7 (relative); with the point-mass compass's impact Jacobian it is 1.5
    np.testing.assert_allclose(exact, fd, rtol=0, atol=2e-6 * np.max(np.abs(fd)))
