"""Loading the user's URDF: identification, agreement with the general compass, refusals.

The hand-written URDFs of ``tests/data`` state their robot in their header comment; the
expected parameters below are written from those comments, not read from the loader.
Agreement tolerances: 1e-10 relative (M, C dq, N, V, T, dM/dq, dN/dq, impact map, foot
placement, aba); derivatives vs central differences to 1e-6 relative.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import compass_dmoc.model.pinocchio as model_module
from compass_dmoc.cli import main
from compass_dmoc.gait_file import Gait, GaitFileError, robot_record
from compass_dmoc.hybrid import (
    closed_form_impact_map,
    compass_gait_system,
    ground_distance,
    impact_map,
    impact_velocity_matrix_derivatives,
    swing_foot_height,
)
from compass_dmoc.model import (
    AnalyticCompassModel,
    PinocchioCompassModel,
    coriolis_force,
    forward_dynamics,
    load_compass_urdf,
)
from compass_dmoc.model.loading import URDFModelError, urdf_sha256
from compass_dmoc.ocp import GaitBounds, GaitSettings, PeriodicGaitProblem
from compass_dmoc.parameters import CompassParameters

DATA = Path(__file__).parent / "data"
PLUS_Y = DATA / "compass_plus_y_point_masses.urdf"
ROD = DATA / "compass_rod_legs_continuous.urdf"
REL = 1e-10

#: name -> (file, its robot as its header comment states it, joints, foot)
HAND_WRITTEN = {
    "plus_y_point_masses": (
        PLUS_Y,
        CompassParameters(mass_leg=5.0, mass_hip=10.0, leg_length=1.0, leg_com=0.5),
        ("ankle_pitch", "hip_pitch", "toe_b"),
    ),
    "rod_legs_continuous": (
        ROD,
        CompassParameters(
            mass_leg=4.0, mass_hip=8.0, leg_length=0.9, leg_com=0.36, leg_inertia=0.27
        ),
        ("j_ankle", "j_hip", "foot_r"),
    ),
}
_LOADED: dict[str, tuple[PinocchioCompassModel, AnalyticCompassModel]] = {}


def loaded(name: str) -> tuple[PinocchioCompassModel, AnalyticCompassModel]:
    if name not in _LOADED:
        path, expected, _ = HAND_WRITTEN[name]
        _LOADED[name] = (load_compass_urdf(path), AnalyticCompassModel(expected))
    return _LOADED[name]


def close(a: np.ndarray, b: np.ndarray, scale: float) -> None:
    np.testing.assert_allclose(a, b, rtol=0, atol=REL * scale)


@pytest.mark.parametrize("name", list(HAND_WRITTEN))
def test_the_hand_written_robot_is_identified(name: str) -> None:
    path, expected, (ankle, hip, foot) = HAND_WRITTEN[name]
    pin_model, _ = loaded(name)
    got = pin_model.params
    for field in ("mass_leg", "mass_hip", "leg_length", "com_from_foot", "leg_inertia"):
        assert getattr(got, field) == pytest.approx(getattr(expected, field), rel=1e-12, abs=1e-14)
    assert (got.gravity, got.slope) == (9.8, 0.0)
    ident = pin_model.identity
    assert (ident["ankle_joint"], ident["hip_joint"], ident["foot_frame"]) == (ankle, hip, foot)
    assert ident["urdf_sha256"] == urdf_sha256(path.read_text())
    assert ident["source"] == "urdf"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(list(HAND_WRITTEN)),
    q=st.tuples(*[st.floats(-np.pi, np.pi)] * 2),
    dq=st.tuples(*[st.floats(-6.0, 6.0)] * 2),
    tau=st.tuples(*[st.floats(-20.0, 20.0)] * 2),
)
def test_pinocchio_on_the_hand_written_urdf_is_the_general_compass(
    name: str, q: tuple[float, float], dq: tuple[float, float], tau: tuple[float, float]
) -> None:
    pin_model, ana = loaded(name)
    p = ana.params
    qa, dqa, taua = np.array(q), np.array(dq), np.array(tau)
    m_scale = p.total_mass * p.leg_length**2
    v_scale = p.weight * p.leg_length
    t_scale = m_scale * max(1.0, float(dqa @ dqa))
    close(pin_model.mass_matrix(qa), ana.mass_matrix(qa), m_scale)
    close(pin_model.gravity(qa), ana.gravity(qa), v_scale)
    close(pin_model.potential_energy(qa), ana.potential_energy(qa), v_scale)
    close(pin_model.kinetic_energy(qa, dqa), ana.kinetic_energy(qa, dqa), t_scale)
    close(coriolis_force(pin_model, qa, dqa), coriolis_force(ana, qa, dqa), t_scale)
    close(pin_model.mass_matrix_jacobian(qa), ana.mass_matrix_derivatives(qa, 1), m_scale)
    close(pin_model.gravity_jacobian(qa), ana.gravity_jacobian(qa), v_scale)
    acc = forward_dynamics(ana, qa, dqa, taua)
    close(pin_model.acceleration(qa, dqa, taua), acc, max(1.0, float(np.max(np.abs(acc)))))
    foot = p.leg_length * np.array([np.sin(q[1]) - np.sin(q[0]), np.cos(q[0]) - np.cos(q[1])])
    close(pin_model.swing_foot_position(qa), foot, p.leg_length)
    x = np.concatenate([qa, dqa])
    close(impact_map(pin_model, x), closed_form_impact_map(p, x), 1.0 + float(np.max(np.abs(dqa))))


@pytest.mark.parametrize("name", list(HAND_WRITTEN))
def test_aba_derivatives_of_the_loaded_model_match_finite_differences(name: str) -> None:
    pin_model, _ = loaded(name)
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(3):
        q, dq, tau = rng.uniform(-1, 1, 2), rng.uniform(-3, 3, 2), rng.uniform(-10, 10, 2)
        ddq, d_q, d_dq, minv = pin_model.acceleration_derivatives(q, dq, tau)
        fd_q = np.column_stack(
            [
                (
                    pin_model.acceleration(q + h * e, dq, tau)
                    - pin_model.acceleration(q - h * e, dq, tau)
                )
                / (2 * h)
                for e in np.eye(2)
            ]
        )
        fd_dq = np.column_stack(
            [
                (
                    pin_model.acceleration(q, dq + h * e, tau)
                    - pin_model.acceleration(q, dq - h * e, tau)
                )
                / (2 * h)
                for e in np.eye(2)
            ]
        )
        scale = max(1.0, float(np.max(np.abs(fd_q))))
        np.testing.assert_allclose(d_q, fd_q, rtol=0, atol=1e-6 * scale)
        np.testing.assert_allclose(d_dq, fd_dq, rtol=0, atol=1e-6 * scale)
        np.testing.assert_allclose(minv, np.linalg.inv(pin_model.mass_matrix(q)), atol=1e-12)
        np.testing.assert_allclose(ddq, pin_model.acceleration(q, dq, tau), atol=1e-12)


@pytest.mark.parametrize("name", list(HAND_WRITTEN))
def test_second_and_third_derivatives_match_finite_differences_of_pinocchio(name: str) -> None:
    """The structure-based orders 2, 3 and d^2N against differences of Pinocchio's own
    first derivatives (computeRNEADerivatives, computeGeneralizedGravityDerivatives)."""
    pin_model, _ = loaded(name)
    q, h = np.array([0.37, -0.52]), 1e-5
    d2 = pin_model.mass_matrix_derivatives(q, 2)
    d3 = pin_model.mass_matrix_derivatives(q, 3)
    d2n = pin_model.gravity_hessian(q)
    for a, e in enumerate(np.eye(2)):
        fd2 = (
            pin_model.mass_matrix_jacobian(q + h * e) - pin_model.mass_matrix_jacobian(q - h * e)
        ) / (2 * h)
        np.testing.assert_allclose(d2[..., a], fd2, atol=1e-7 * np.max(np.abs(d2)))
        fd3 = (
            pin_model.mass_matrix_derivatives(q + h * e, 2)
            - pin_model.mass_matrix_derivatives(q - h * e, 2)
        ) / (2 * h)
        np.testing.assert_allclose(d3[..., a], fd3, atol=1e-7 * np.max(np.abs(d3)))
        fdn = (pin_model.gravity_jacobian(q + h * e) - pin_model.gravity_jacobian(q - h * e)) / (
            2 * h
        )
        np.testing.assert_allclose(d2n[..., a], fdn, atol=1e-7 * np.max(np.abs(d2n)))


@pytest.mark.parametrize("name", list(HAND_WRITTEN))
def test_reset_jacobian_of_the_system_is_the_loaded_models(name: str) -> None:
    """The saltation / Floquet / LQR reset Jacobian against differences of Pinocchio's
    impulse map on the loaded URDF's free-base model."""
    pin_model, _ = loaded(name)
    system = compass_gait_system(model=pin_model)
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(4):
        alpha = rng.uniform(0.1, 0.5)
        x = np.array([-alpha, alpha, *rng.uniform(-3, 0, 2)])
        fd = np.column_stack(
            [
                (impact_map(pin_model, x + h * e) - impact_map(pin_model, x - h * e)) / (2 * h)
                for e in np.eye(4)
            ]
        )
        np.testing.assert_allclose(
            system.reset_jacobian(x), fd, rtol=0, atol=1e-7 * max(1.0, np.max(np.abs(fd)))
        )


def test_geometry_follows_the_loaded_leg_not_the_lateral_offset() -> None:
    """Height and distance of the swing foot from its frame placement (the rod URDF's swing
    leg sits 0.15 m beside the stance leg and is pitched at zero joint angle)."""
    pin_model, _ = loaded("rod_legs_continuous")
    p = pin_model.params.with_(slope=0.04)
    normal, tangent = (
        np.array([np.sin(0.04), np.cos(0.04)]),
        np.array([np.cos(0.04), -np.sin(0.04)]),
    )
    for q in np.random.default_rng(3).uniform(-1, 1, (10, 2)):
        foot = pin_model.swing_foot_position(q)
        assert swing_foot_height(p, q) == pytest.approx(foot @ normal, abs=1e-14)
        assert ground_distance(p, q) == pytest.approx(foot @ tangent, abs=1e-14)


def test_generated_urdf_identifies_as_its_parameters() -> None:
    p = CompassParameters(mass_leg=3.0, mass_hip=6.0, leg_length=1.2, leg_com=0.45, leg_inertia=0.3)
    pin_model = PinocchioCompassModel(p)
    assert pin_model.params == p
    assert pin_model.identity["source"] == "generator"
    assert pin_model.identity["params"] == p.to_dict()
    # the same robot from its text is identified to the same numbers
    again = load_compass_urdf(pin_model.urdf, gravity=p.gravity)
    for field in ("mass_leg", "mass_hip", "leg_length", "com_from_foot"):
        assert getattr(again.params, field) == pytest.approx(getattr(p, field), rel=1e-12)
    assert again.params.leg_inertia == pytest.approx(p.leg_inertia, rel=1e-10)


def test_gravity_and_slope_are_options() -> None:
    pin_model = load_compass_urdf(ROD, gravity=9.81, slope=0.05)
    assert (pin_model.params.gravity, pin_model.params.slope) == (9.81, 0.05)
    np.testing.assert_allclose(pin_model.model.gravity.linear, [0.0, 0.0, -9.81])
    with pytest.raises(ValueError, match="not both"):
        PinocchioCompassModel(CompassParameters(), urdf=ROD)


# --------------------------------------------------------------------------------------------
# refusals: one line naming what is wrong
# --------------------------------------------------------------------------------------------
BASE = PLUS_Y.read_text()
_EXTRA_JOINT = """  <link name="knee"/>
  <joint name="knee_pitch" type="revolute">
    <parent link="leg_b"/>
    <child link="knee"/>
    <origin xyz="0 0 -0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>"""
_SECOND_TOE = """  <link name="toe_c"/>
  <joint name="toe_c_mount" type="fixed">
    <parent link="leg_b"/>
    <child link="toe_c"/>
    <origin xyz="0.6 0 -0.8" rpy="0 0 0"/>
  </joint>
</robot>"""
_MASSIVE_ROOT = """<link name="ground_contact">
    <inertial><mass value="1"/>
      <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
  </link>"""


def _sub(old: str, new: str, count: int = 1) -> str:
    assert old in BASE
    return BASE.replace(old, new, count)


def _hip_joint(old: str, new: str) -> str:
    head, tail = BASE.split('<joint name="hip_pitch"')
    joint, rest = tail.split("</joint>", 1)
    assert old in joint
    return head + '<joint name="hip_pitch"' + joint.replace(old, new) + "</joint>" + rest


def _link(name: str, old: str, new: str) -> str:
    head, tail = BASE.split(f'<link name="{name}">')
    link, rest = tail.split("</link>", 1)
    assert old in link
    return head + f'<link name="{name}">' + link.replace(old, new) + "</link>" + rest


REFUSALS = {
    "malformed XML": (BASE[:-30], {}, "malformed URDF XML"),
    "not a robot": ("<model/>", {}, "not a URDF"),
    "three moving joints": (_sub("</robot>", _EXTRA_JOINT), {}, "exactly two moving joints"),
    "prismatic": (_hip_joint('type="revolute"', 'type="prismatic"'), {}, "prismatic"),
    "axis not along y": (_hip_joint('xyz="0 1 0"', 'xyz="1 0 0"'), {}, "turns about"),
    "axis tilted": (_hip_joint('xyz="0 1 0"', 'xyz="0 1 0.1"'), {}, "turns about"),
    "not a chain": (
        _hip_joint('<parent link="leg_a"/>', '<parent link="ground_contact"/>'),
        {},
        "chain",
    ),
    "foot on the stance leg": (BASE, {"foot_frame": "leg_a"}, "not on the swing leg"),
    "unknown foot frame": (BASE, {"foot_frame": "heel"}, "no frame named 'heel'"),
    "wrong ankle name": (BASE, {"ankle_joint": "hip_pitch"}, "ankle joint 'hip_pitch'"),
    "leg lengths differ": (
        _sub('<origin xyz="0 0 -1" rpy="0 0 0"/>', '<origin xyz="0 0 -0.9" rpy="0 0 0"/>'),
        {},
        "length",
    ),
    "centre of mass along the leg differs": (
        _link("leg_a", 'xyz="0 0 0.5"', 'xyz="0 0 0.4"'),
        {},
        "centre of mass along the leg",
    ),
    "leg mass differs": (
        _link("leg_b", '<mass value="5"/>', '<mass value="6"/>'),
        {},
        "not identical",
    ),
    "leg inertia differs": (_link("leg_b", 'iyy="0"', 'iyy="0.1"'), {}, "inertia about y"),
    "hip body with its own inertia": (
        _link("pelvis", 'iyy="0"', 'iyy="0.05"'),
        {},
        "hip body with an inertia of its own",
    ),
    "hip mass off the hip axis": (
        _link("pelvis", '<origin xyz="0 0 0"', '<origin xyz="0.1 0 0"'),
        {},
        "off the leg axis",
    ),
    "leg centre of mass off the leg axis": (
        _link("leg_a", 'xyz="0 0 0.5"', 'xyz="0.05 0 0.5"'),
        {},
        "off the leg axis",
    ),
    "mass on the root link": (
        _sub('<link name="ground_contact"/>', _MASSIVE_ROOT),
        {},
        "root link",
    ),
    "no hip mass": (_link("pelvis", '<mass value="10"/>', '<mass value="0"/>'), {}, "no hip mass"),
    "ambiguous foot": (_sub("</robot>", _SECOND_TOE), {}, "cannot tell which frame"),
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_a_urdf_that_is_not_a_compass_walker_is_refused_in_one_line(case: str) -> None:
    text, kwargs, match = REFUSALS[case]
    with pytest.raises(URDFModelError, match=match) as info:
        load_compass_urdf(text, **kwargs)
    assert "\n" not in str(info.value)


def test_a_missing_file_is_refused() -> None:
    with pytest.raises(URDFModelError, match="URDF file not found: .*nope.urdf"):
        load_compass_urdf(DATA / "nope.urdf")


def test_an_ambiguous_foot_is_resolved_by_name() -> None:
    text = REFUSALS["ambiguous foot"][0]
    assert load_compass_urdf(text, foot_frame="toe_b").identity["foot_frame"] == "toe_b"


def test_a_model_that_fails_verification_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """The load-time check compares Pinocchio with the identified compass: an identification
    that is off (here: the leg inertia) must not get through."""
    real = model_module.identify_compass

    def off(*args: object, **kwargs: object) -> object:
        return dataclasses.replace(real(*args, **kwargs), leg_inertia=0.01)  # type: ignore[arg-type]

    monkeypatch.setattr(model_module, "identify_compass", off)
    with pytest.raises(URDFModelError, match="not a compass walker: mass matrix .crba. differs"):
        load_compass_urdf(PLUS_Y)


# --------------------------------------------------------------------------------------------
# the robot travels with its gaits
# --------------------------------------------------------------------------------------------
def _gait(model: object, params: CompassParameters) -> Gait:
    t = np.linspace(0.0, 0.7, 5)
    q = np.column_stack([np.linspace(0.2, -0.3, 5), np.linspace(-0.3, 0.2, 5)])
    return Gait(
        "g", t, q, -np.ones((5, 2)), np.zeros((5, 2)), "full", params, {}, robot_record(model)
    )


def test_a_gait_file_carries_its_urdf_robot(tmp_path: Path) -> None:
    pin_model = load_compass_urdf(ROD, gravity=9.81, slope=0.03)
    path = _gait(pin_model, pin_model.params).save(tmp_path / "g.npz")
    back = Gait.load(path)
    assert back.params == pin_model.params
    assert back.robot is not None and back.robot["urdf"] == ROD.read_text()
    rebuilt = back.model()
    assert isinstance(rebuilt, PinocchioCompassModel)
    assert rebuilt.identity == pin_model.identity
    q = np.array([0.3, -0.1])
    np.testing.assert_array_equal(rebuilt.mass_matrix(q), pin_model.mass_matrix(q))


def test_a_gait_file_whose_robot_does_not_match_is_refused(tmp_path: Path) -> None:
    pin_model = load_compass_urdf(ROD)
    # parameters that are not the recorded URDF's
    wrong = pin_model.params.with_(mass_hip=9.0)
    path = _gait(pin_model, wrong).save(tmp_path / "wrong_params.npz")
    with pytest.raises(GaitFileError, match="are not its robot's"):
        Gait.load(path)
    # a recorded URDF that is not the robot named by the record
    record = robot_record(pin_model)
    assert record is not None
    edited = {**record, "urdf": record["urdf"].replace('value="4"', 'value="4.5"')}
    g = dataclasses.replace(_gait(pin_model, pin_model.params), robot=edited)
    with pytest.raises(GaitFileError, match="robot"):
        Gait.load(g.save(tmp_path / "edited.npz"))
    # the same robot in other words (a comment changed): not the recorded text
    reworded = {**record, "urdf": record["urdf"].replace("hand-written", "handwritten")}
    g = dataclasses.replace(_gait(pin_model, pin_model.params), robot=reworded)
    with pytest.raises(GaitFileError, match="does not match its record: rebuilt urdf_sha256"):
        Gait.load(g.save(tmp_path / "reworded.npz"))


def test_a_gait_file_without_a_robot_is_its_parameters(tmp_path: Path) -> None:
    g = _gait(AnalyticCompassModel(), CompassParameters())
    assert g.robot is None
    back = Gait.load(g.save(tmp_path / "old.npz"))
    assert back.robot is None and isinstance(back.model(), AnalyticCompassModel)
    assert back.model().params == CompassParameters()


# --------------------------------------------------------------------------------------------
# the optimal-gait NLP on the loaded model
# --------------------------------------------------------------------------------------------
def test_impact_velocity_matrix_derivatives_of_the_general_compass() -> None:
    p = HAND_WRITTEN["rod_legs_continuous"][1]

    def at(c: float) -> tuple[np.ndarray, ...]:
        return impact_velocity_matrix_derivatives(p, np.array([np.arccos(c), 0.0]))

    c, h = 0.83, 1e-6
    pm, dp, d2p = at(c)
    np.testing.assert_allclose(dp, (at(c + h)[0] - at(c - h)[0]) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(d2p, (at(c + h)[1] - at(c - h)[1]) / (2 * h), atol=1e-6)
    x = np.array([np.arccos(c), 0.0, -1.2, 0.4])
    np.testing.assert_allclose(pm @ x[2:], closed_form_impact_map(p, x)[2:], atol=1e-14)


def test_the_gait_nlp_on_a_loaded_urdf_is_the_nlp_of_its_compass() -> None:
    """Rows, Jacobian and Hessian of the periodic-gait NLP with the Pinocchio model of the
    rod URDF (M, N through crba / computeGeneralizedGravity) against the same NLP on the
    analytic compass its header states; and the Jacobian against differences."""
    pin_model, ana = loaded("rod_legs_continuous")
    bounds = GaitBounds(min_step_length=0.3)
    on_pin = PeriodicGaitProblem(
        GaitSettings(intervals=6, bounds=bounds, params=pin_model.params, model=pin_model)
    )
    on_ana = PeriodicGaitProblem(GaitSettings(intervals=6, bounds=bounds, params=ana.params))
    z = on_ana.default_point() + np.random.default_rng(2).normal(0, 0.01, on_ana.n_variables)
    lam = np.random.default_rng(3).normal(size=on_ana.n_equalities)
    np.testing.assert_allclose(on_pin.constraints(z), on_ana.constraints(z), atol=1e-9)
    jac = on_pin.jacobian(z).toarray()
    np.testing.assert_allclose(jac, on_ana.jacobian(z).toarray(), atol=1e-9)
    np.testing.assert_allclose(
        on_pin.lagrangian_hessian(z, lam).toarray(),
        on_ana.lagrangian_hessian(z, lam).toarray(),
        atol=1e-8,
    )
    h = 1e-6
    for i in np.random.default_rng(4).choice(on_pin.n_variables, 8, replace=False):
        e = np.zeros(on_pin.n_variables)
        e[i] = h
        fd = (on_pin.constraints(z + e) - on_pin.constraints(z - e)) / (2 * h)
        np.testing.assert_allclose(jac[:, i], fd, atol=1e-6 * max(1.0, np.max(np.abs(fd))))
    assert on_pin.weight == pytest.approx(pin_model.params.total_mass * 9.8, rel=1e-14)
    assert pin_model.params.total_mass == pytest.approx(
        sum(i.mass for i in pin_model.model.inertias), rel=1e-14
    )


# --------------------------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (
            ["limit-cycle", "--urdf", str(ROD), "--mass-leg", "3"],
            "do not combine it with --mass-leg",
        ),
        (["gait", "--urdf", str(ROD), "--leg-inertia", "0.1"], "--leg-inertia"),
        (["limit-cycle", "--hip-joint", "hip"], "give it with --urdf"),
        (["dmoc", "--urdf", str(DATA / "nope.urdf")], "URDF file not found"),
        (["limit-cycle", "--urdf", str(ROD), "--foot-frame", "contact"], "not on the swing leg"),
    ],
)
def test_cli_robot_errors_are_one_line_exit_2(
    argv: list[str], match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"compass-dmoc {argv[0]}: error: ")
    assert match in err[0]


def test_cli_leg_shape_options_reach_the_parameters(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "c.json"
    argv = ["limit-cycle", "--leg-com", "0.4", "--leg-inertia", "0.2", "--json", str(out)]
    assert main(argv) == 0
    d = json.loads(out.read_text())
    assert d["params"]["leg_com"] == 0.4 and d["params"]["leg_inertia"] == 0.2
