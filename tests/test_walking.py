"""The walk (ROS-free): leg swap, left/right signals, sampling, trajectory nodes, URDF."""

from __future__ import annotations

import importlib.util
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest_ros import expected_walk, sine_gait

from compass_dmoc.conventions import input_map
from compass_dmoc.gait_file import Gait, GaitFileError
from compass_dmoc.gaits.registry import (
    DATA_DIR,
    UnknownGaitError,
    gait_descriptions,
    gait_names,
    load_gait,
    named_gait,
    register_gait,
)
from compass_dmoc.gaits.walking import (
    JOINT_NAMES,
    Walk,
    WalkingError,
    periodicity_gap,
    sample_count,
    sample_times,
)
from compass_dmoc.model import AnalyticCompassModel
from compass_dmoc.model.urdf import WALKING_URDF_PATH, compass_urdf, walking_urdf


@pytest.fixture(scope="module")
def cs_gait():
    return named_gait("controlled-symmetries", 100)


@pytest.mark.parametrize("actuation", ["full", "generalized", "under"])
@pytest.mark.parametrize("first", ["left", "right"])
def test_samples_equal_gait_samples_relabelled(actuation, first):
    gait = sine_gait(actuation)
    walk = Walk(gait, first)
    t = np.sort(np.random.default_rng(0).uniform(0, 4 * gait.step_time, 500))
    got = walk.sample(t)
    exp = expected_walk(gait, t, first_left=first == "left")
    for key in ("position", "velocity", "effort"):
        np.testing.assert_allclose(getattr(got, key), exp[key], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.actuator_torques, exp["torques"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.step, exp["step"])
    np.testing.assert_array_equal(got.left_stance, exp["left"])
    # The raw inputs are Gait.sample's interval averages.
    np.testing.assert_array_equal(got.inputs, gait.sample(t - got.step * gait.step_time)[2])


def test_actuator_torques_reproduce_generalized_forces():
    # (ankle on the stance leg, hip between the legs) must give back B u: the stance leg
    # feels ankle - hip_on_swing, the swing leg +hip_on_swing.
    gait = sine_gait("generalized")
    s = Walk(gait).sample(np.linspace(0, 3 * gait.step_time, 301))
    la, ra, hip = s.actuator_torques.T
    left = s.left_stance
    hip_on_swing = np.where(left, hip, -hip)
    ankle = np.where(left, la, ra)
    np.testing.assert_array_equal(np.where(left, ra, la), 0.0)
    tau_stance, tau_swing = ankle - hip_on_swing, hip_on_swing
    eff_l, eff_r = s.effort[:, 2], s.effort[:, 3]
    np.testing.assert_allclose(np.where(left, eff_l, eff_r), tau_stance, atol=1e-12)
    np.testing.assert_allclose(np.where(left, eff_r, eff_l), tau_swing, atol=1e-12)


def test_leg_angles_continuous_across_impacts(cs_gait):
    gait = cs_gait
    assert periodicity_gap(gait) < 1e-10
    walk = Walk(gait)
    rate = 1000.0
    t = sample_times(rate, 4 * gait.step_time)
    s = walk.sample(t)
    impacts = np.flatnonzero(np.diff(s.step) != 0)
    assert len(impacts) == 3  # steps 0..3
    bound = np.max(np.abs(gait.dq)) / rate * 1.01
    legs = s.position[:, 2:]
    jumps = np.abs(np.diff(legs, axis=0))
    assert np.max(jumps) <= bound, np.max(jumps)
    # ...while the stance angle theta_s jumps by 2 alpha at each impact (the swap is real).
    q_stance = np.where(s.left_stance, legs[:, 0], legs[:, 1])
    assert np.min(np.abs(np.diff(q_stance)[impacts])) > 0.5
    # The hip moves continuously and forward; the stance foot advances by one step length.
    hip_jumps = np.abs(np.diff(s.position[:, :2], axis=0))
    assert np.max(hip_jumps) <= 1.01 * gait.params.leg_length * bound
    assert np.all(np.diff(s.position[:, 0]) > 0)
    step_length = gait.meta["step_length"]
    np.testing.assert_allclose(walk.step_advance, [step_length, 0.0], atol=1e-9)


def test_exact_impact_instant_is_post_impact_and_finite_walk_ends_pre_impact():
    gait = sine_gait()
    walk = Walk(gait)
    big_t = gait.step_time
    k, tau = walk.step_and_phase(np.array([0.0, big_t, 2 * big_t]))
    np.testing.assert_array_equal(k, [0, 1, 2])
    np.testing.assert_allclose(tau, 0.0, atol=1e-15)
    k, tau = walk.step_and_phase(np.array([2 * big_t]), steps=2)
    assert k[0] == 1 and tau[0] == pytest.approx(big_t, abs=1e-15)
    end = walk.sample(2 * big_t, steps=2)
    np.testing.assert_allclose(end.position[0, 2:], gait.q[-1][::-1], atol=1e-15)  # right stance
    with pytest.raises(WalkingError, match="walking times"):
        walk.sample(2.1 * big_t, steps=2)
    with pytest.raises(WalkingError, match="stance leg"):
        Walk(gait, "middle")


def test_sample_times_are_i_over_rate():
    t = sample_times(200.0, 1.0)
    assert t.shape == (201,)
    assert all(t[i] == i / 200.0 for i in range(201))
    assert sample_count(200.0, 2, 0.7433) == int(np.floor(2 * 0.7433 * 200)) + 1
    with pytest.raises(WalkingError, match="rate"):
        sample_times(0.0, 1.0)


@pytest.mark.parametrize("steps", [1, 3])
def test_trajectory_points_are_the_nodes(steps):
    gait = sine_gait("full")
    traj = Walk(gait).trajectory(steps)
    n, big_t = gait.intervals, gait.step_time
    assert traj.time_from_start.shape == (steps * n + 1,)
    assert traj.time_from_start[0] == 0.0
    assert np.all(np.diff(traj.time_from_start) > 0)
    assert traj.time_from_start[-1] == pytest.approx(steps * big_t, abs=1e-12)
    gen = gait.interval_inputs() @ gait.input_map.T
    for k in range(steps):
        rows = slice(k * n, k * n + n + (k == steps - 1))
        j = np.arange(rows.stop - rows.start)
        order = [0, 1] if k % 2 == 0 else [1, 0]
        np.testing.assert_array_equal(traj.position[rows], gait.q[j][:, order])
        np.testing.assert_array_equal(traj.velocity[rows], gait.dq[j][:, order])
        np.testing.assert_array_equal(traj.effort[rows], gen[np.minimum(j, n - 1)][:, order])
        # Efforts at the nodes are what Gait.sample returns there.
        u_nodes = gait.sample(gait.time[j])[2] @ gait.input_map.T
        np.testing.assert_allclose(traj.effort[rows], u_nodes[:, order], atol=1e-14)
    # Each leg is continuous at the impact times (the sine gait is exactly periodic).
    assert np.max(np.abs(np.diff(traj.position, axis=0))) < 0.1


def test_walking_urdf_checked_in_and_compass_urdf_unchanged():
    assert WALKING_URDF_PATH.read_text() == walking_urdf()
    root = ET.fromstring(walking_urdf())
    movable = [j.get("name") for j in root.iter("joint") if j.get("type") != "fixed"]
    assert tuple(movable) == JOINT_NAMES
    assert "left_hip" not in compass_urdf()


def test_urdf_kinematics_and_energy_agree_with_the_walk(cs_gait):
    """Pinocchio on the walking URDF: the stance foot sits at the walk's foot position with
    zero velocity, the swing foot lands where the next step starts, and the kinetic and
    potential energies equal the analytic model's."""
    gait = cs_gait
    walk = Walk(gait)
    model = pin.buildModelFromXML(walking_urdf(gait.params))
    model.gravity.linear = np.array([0.0, 0.0, -gait.params.gravity])
    data = model.createData()
    idx = [model.joints[model.getJointId(n)].idx_q for n in JOINT_NAMES]
    feet = {leg: model.getFrameId(f"{leg}_foot") for leg in ("left", "right")}
    analytic = AnalyticCompassModel(gait.params)
    t = np.linspace(0, 3 * gait.step_time, 61)
    s = walk.sample(t, steps=3)
    ke_pin, ke_ana, pe_pin, pe_ana = [], [], [], []
    for i in range(len(s)):
        q = np.zeros(model.nq)
        v = np.zeros(model.nv)
        q[idx], v[idx] = s.position[i], s.velocity[i]
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        stance = s.stance_leg(i)
        swing = "right" if stance == "left" else "left"
        foot = data.oMf[feet[stance]].translation
        np.testing.assert_allclose(foot[[0, 2]], walk.stance_foot(s.step[i]), atol=1e-12)
        vel = pin.getFrameVelocity(model, data, feet[stance], pin.LOCAL_WORLD_ALIGNED).linear
        np.testing.assert_allclose(vel, 0.0, atol=1e-12)
        if i == len(s) - 1:  # heel strike ending step 2: the swing foot is step 3's stance foot
            swing_foot = data.oMf[feet[swing]].translation[[0, 2]]
            np.testing.assert_allclose(swing_foot, walk.stance_foot(3), atol=1e-12)
        ke_pin.append(pin.computeKineticEnergy(model, data, q, v))
        pe_pin.append(pin.computePotentialEnergy(model, data, q))
        th = np.where(s.left_stance[i], s.position[i, 2:], s.position[i, 2:][::-1])
        dth = np.where(s.left_stance[i], s.velocity[i, 2:], s.velocity[i, 2:][::-1])
        ke_ana.append(analytic.kinetic_energy(th, dth))
        pe_ana.append(analytic.potential_energy(th))
    np.testing.assert_allclose(ke_pin, ke_ana, rtol=1e-9, atol=1e-9)
    # Potential energies differ by the constant reference height of the stance foot (0 on
    # level ground).
    np.testing.assert_allclose(pe_pin, pe_ana, rtol=1e-9, atol=1e-9)


def test_gait_registry_names_errors_and_files(tmp_path):
    assert {"controlled-symmetries", "passive"} <= set(gait_names())
    with pytest.raises(UnknownGaitError, match="valid gait names: .*controlled-symmetries"):
        named_gait("no-such-gait")
    with pytest.raises(UnknownGaitError, match="neither a gait file nor a gait name"):
        load_gait("no-such-gait")
    with pytest.raises(GaitFileError, match="does not exist"):
        load_gait(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(GaitFileError, match="not a readable NPZ"):
        load_gait(bad)
    path = sine_gait().save(tmp_path / "sine.npz")
    np.testing.assert_array_equal(load_gait(path).q, sine_gait().q)
    register_gait("test-sine", lambda n: sine_gait(n=n), "sine step for the tests")
    assert named_gait("test-sine", 12).intervals == 12


def test_passive_gait_walks_downhill():
    gait = named_gait("passive", 50)
    assert periodicity_gap(gait) < 1e-10
    np.testing.assert_allclose(gait.u, 0.0, atol=1e-12)
    walk = Walk(gait)
    # On a downhill slope s the stance foot of every step is lower: dz = -dx tan(s).
    dx, dz = walk.step_advance
    assert dx > 0
    assert dz == pytest.approx(-dx * np.tan(gait.params.slope), abs=1e-9)


def test_shipped_optimal_gait_is_a_periodic_orbit() -> None:
    """The registered optimal gait ends on the guard and its reset is its start (1e-8)."""
    from compass_dmoc.gaits.registry import named_gait
    from compass_dmoc.hybrid import closed_form_impact_map, swing_foot_height

    gait = named_gait("optimal-full")
    assert gait.actuation == "full" and gait.intervals >= 10
    assert abs(float(swing_foot_height(gait.params, gait.q[-1]))) < 1e-8
    np.testing.assert_allclose(
        closed_form_impact_map(gait.params, gait.end_state), gait.start_state, atol=1e-8
    )
    # eta recomputed from the file's signals by a dense midpoint quadrature of the input
    # power |dtheta^T B u| (the file's sampling rule: velocities linear, inputs constant per
    # interval), W = (M + 2 m) g, d = l (|sin theta_s| + |sin theta_ns|) at heel strike
    p = gait.params
    n = 200 * gait.intervals
    _, dq, u = gait.sample((np.arange(n) + 0.5) * gait.step_time / n)
    power = np.einsum("ti,ij,tj->t", dq, input_map(gait.actuation), u)  # W
    weight = (p.mass_hip + 2 * p.mass_leg) * p.gravity
    d = p.leg_length * np.sum(np.abs(np.sin(gait.q[-1])))
    eta = np.sum(np.abs(power)) * gait.step_time / n / (weight * d)
    assert gait.meta["eta"] == pytest.approx(eta, rel=1e-6)
    assert eta < 0.013  # below the paper's best fully actuated local minimum (Sec. V)
    # energy balance on flat ground: the net input work is what the heel strike dissipates,
    # T = 1/2 dtheta^T M dtheta with the M of docs/conventions.rst in (theta_ns, theta_s)
    # order (O(h^2))
    assert p.slope == 0.0

    def kinetic(x: np.ndarray) -> float:
        m, mh, l = p.mass_leg, p.mass_hip, p.leg_length
        c = np.cos(x[0] - x[1])
        mass = np.array(
            [[m * l**2 / 4, -m * l**2 / 2 * c], [-m * l**2 / 2 * c, (1.25 * m + mh) * l**2]]
        )
        v = np.array([x[3], x[2]])
        return float(0.5 * v @ mass @ v)

    loss = kinetic(gait.end_state) - kinetic(closed_form_impact_map(p, gait.end_state))
    assert np.sum(power) * gait.step_time / n == pytest.approx(loss, rel=3e-3)
    # so eta is at least the impact-loss bound (|P| >= P)
    assert eta >= loss / (weight * d) * (1 - 3e-3)


@pytest.mark.parametrize("actuation", ["full", "under"])
@pytest.mark.parametrize("first", ["left", "right"])
@pytest.mark.parametrize("steps", [None, 3])
def test_one_sample_at_a_time_equals_gait_samples(actuation, first, steps):
    # The node's per-sample path (Walk.sample_at) against Gait.sample and the documented
    # maps (conftest_ros.expected_walk), including node instants, impacts and the end.
    gait = sine_gait(actuation)
    walk = Walk(gait, first)
    big_t = gait.step_time
    rng = np.random.default_rng(1)
    t = np.concatenate(
        [rng.uniform(0, 3 * big_t, 300), gait.time, big_t + gait.time, [2 * big_t, 3 * big_t]]
    )
    exp = expected_walk(gait, t, first_left=first == "left", steps=steps)
    got = [walk.sample_at(float(ti), steps) for ti in t]
    for key in ("position", "velocity", "effort"):
        np.testing.assert_allclose([getattr(s, key) for s in got], exp[key], rtol=0, atol=1e-12)
    np.testing.assert_allclose([s.actuator_torques for s in got], exp["torques"], atol=1e-12)
    np.testing.assert_array_equal([s.step for s in got], exp["step"])
    np.testing.assert_array_equal([s.left_stance for s in got], exp["left"])
    assert {s.stance_leg for s in got} == {"left", "right"}
    with pytest.raises(WalkingError, match="finite and >= 0"):
        walk.sample_at(-1e-3)
    with pytest.raises(WalkingError, match="must lie in"):
        walk.sample_at(4 * big_t, steps=3)


def test_every_shipped_gait_file_carries_its_registry_name():
    files = sorted(DATA_DIR.glob("*.npz"))
    assert files, "no shipped gait files"
    for path in files:
        shipped = Gait.load(path)
        assert shipped.name in gait_names(), f"{path.name} is named {shipped.name!r}"
        # ... and that registered name loads this very file.
        np.testing.assert_array_equal(named_gait(shipped.name).q, shipped.q)
        assert path.stem == shipped.name.replace("-", "_")
        # the registry's one-line description states the file's grid
        assert f"N = {shipped.intervals})" in gait_descriptions()[shipped.name]


def test_regenerate_script_writes_the_registry_name(tmp_path, monkeypatch):
    # The producers name their gaits after the actuation ("optimal-under" for the strict
    # one too): the script must store the registry name. Producers replaced by a gait.
    script = Path(__file__).resolve().parent.parent / "scripts" / "regenerate_gaits.py"
    spec = importlib.util.spec_from_file_location("regenerate_gaits", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    gait = sine_gait("under")
    done = types.SimpleNamespace(gait=gait, validation=None, eta=0.1, valid=True, solver=None)
    monkeypatch.setattr(module, "DATA_DIR", tmp_path)
    for name in module.PRODUCERS:
        fname = module.PRODUCERS[name][0]
        monkeypatch.setitem(module.PRODUCERS, name, (fname, lambda: done))
    assert module.main([]) == 0
    for name, (fname, _) in module.PRODUCERS.items():
        assert Gait.load(tmp_path / fname).name == name
