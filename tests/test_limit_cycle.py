"""Limit cycles: the paper's controlled-symmetries gait, Floquet multipliers, scalings, CLI.

The paper's numbers (docs/paper.rst): pre-impact (-0.2884, 0.2884, -1.6009, -1.9762),
post-impact (0.2884, -0.2884, -1.1235, -0.2830), step time 0.7433 s, int ||u||_2 dt =
8.0032 N m s. Tolerances: states 2e-3, step time 1e-3 s, cost 0.1 %.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from compass_dmoc.cli import main
from compass_dmoc.control.symmetries import ControlledSymmetries, controlled_symmetries_limit_cycle
from compass_dmoc.gait_file import Gait
from compass_dmoc.hybrid import compass_gait_system, impact_map
from compass_dmoc.hybrid.limit_cycle import (
    LimitCycle,
    effective_slope,
    find_limit_cycle,
    passive_limit_cycle,
)
from compass_dmoc.hybrid.poincare import LimitCycleError, poincare_map
from compass_dmoc.hybrid.system import Passive
from compass_dmoc.model import PinocchioCompassModel
from compass_dmoc.paper import (
    PAPER_CS_COST,
    PAPER_CS_POST_IMPACT,
    PAPER_CS_PRE_IMPACT,
    PAPER_CS_STEP_TIME,
)
from compass_dmoc.parameters import PAPER_GAMMA, CompassParameters


@pytest.fixture(scope="module")
def cs() -> LimitCycle:
    return controlled_symmetries_limit_cycle()


def test_controlled_symmetries_reproduces_the_paper(cs: LimitCycle) -> None:
    rows = [
        ("pre-impact theta_s", PAPER_CS_PRE_IMPACT[0], cs.pre_impact[0]),
        ("pre-impact theta_ns", PAPER_CS_PRE_IMPACT[1], cs.pre_impact[1]),
        ("pre-impact dtheta_s", PAPER_CS_PRE_IMPACT[2], cs.pre_impact[2]),
        ("pre-impact dtheta_ns", PAPER_CS_PRE_IMPACT[3], cs.pre_impact[3]),
        ("post-impact theta_s", PAPER_CS_POST_IMPACT[0], cs.post_impact[0]),
        ("post-impact theta_ns", PAPER_CS_POST_IMPACT[1], cs.post_impact[1]),
        ("post-impact dtheta_s", PAPER_CS_POST_IMPACT[2], cs.post_impact[2]),
        ("post-impact dtheta_ns", PAPER_CS_POST_IMPACT[3], cs.post_impact[3]),
        ("step time [s]", PAPER_CS_STEP_TIME, cs.step_time),
        ("int ||u||_2 dt [N m s]", PAPER_CS_COST, cs.cost["int_norm_u"]),
        ("int ||u||^2 dt [N^2 m^2 s]", 86.0, cs.cost["int_norm_u_squared"]),
    ]
    print("\ncontrolled symmetries, g = 9.8, m = 5, M = 10, l = 1, gamma = pi/50")
    print(f"{'quantity':28s} {'paper':>10s} {'ours':>12s}")
    for name, paper, ours in rows:
        print(f"{name:28s} {paper:10.4f} {ours:12.6f}")
    print(
        "Floquet multipliers:",
        ", ".join(f"{z:.6f} (|{abs(z):.6f}|)" for z in cs.floquet_multipliers),
    )
    np.testing.assert_allclose(cs.pre_impact, PAPER_CS_PRE_IMPACT, atol=2e-3)
    np.testing.assert_allclose(cs.post_impact, PAPER_CS_POST_IMPACT, atol=2e-3)
    assert abs(cs.step_time - PAPER_CS_STEP_TIME) < 1e-3
    assert abs(cs.cost["int_norm_u"] / PAPER_CS_COST - 1.0) < 1e-3
    assert 85.0 < cs.cost["int_norm_u_squared"] < 87.0  # docs/paper.rst: "about 86"
    assert cs.stable and np.all(np.abs(cs.floquet_multipliers) < 1.0)
    assert cs.floquet_multipliers.shape == (3,)
    assert cs.step_length == pytest.approx(2.0 * math.sin(cs.pre_impact[1]), rel=1e-12)


def test_fixed_point_is_a_period_one_gait(cs: LimitCycle) -> None:
    system = cs.system
    assert cs.residual < 1e-10
    np.testing.assert_allclose(impact_map(system.model, cs.pre_impact), cs.post_impact, atol=1e-10)
    assert system.in_guard(cs.pre_impact)
    # energy: the work of the inputs over the step replaces the impact loss
    assert cs.cost["work"] == pytest.approx(cs.impact_energy_loss, rel=1e-8)
    # a long simulation from the fixed point stays on it
    from compass_dmoc.hybrid.simulation import simulate_hybrid

    flow = simulate_hybrid(system, cs.controller, cs.post_impact, n_steps=5)
    np.testing.assert_allclose(flow.final_state, cs.post_impact, atol=1e-8)


def test_poincare_jacobian_matches_finite_differences(cs: LimitCycle) -> None:
    system, section = cs.system, cs.system.section
    assert section is not None
    z0 = section.coordinates(cs.post_impact)
    h = 1e-6
    cols = []
    for e in np.eye(3):
        zp = section.coordinates(
            poincare_map(system, cs.controller, section.chart(z0 + h * e), jacobian=False).x_next
        )
        zm = section.coordinates(
            poincare_map(system, cs.controller, section.chart(z0 - h * e), jacobian=False).x_next
        )
        cols.append((zp - zm) / (2 * h))
    fd = np.column_stack(cols)
    print("\nDP_z exact:\n", cs.poincare_jacobian, "\nDP_z central differences:\n", fd)
    np.testing.assert_allclose(cs.poincare_jacobian, fd, rtol=1e-6, atol=1e-7)


def test_trivial_multipliers(cs: LimitCycle) -> None:
    """Monodromy Xi Phi: multiplier 1 along the flow; full DP: multiplier 0 along f(x+)."""
    ev = poincare_map(cs.system, cs.controller, cs.post_impact)
    f_plus = cs.system.vector_field(cs.post_impact, cs.controller(0.0, cs.post_impact))
    np.testing.assert_allclose(ev.monodromy @ f_plus, f_plus, atol=1e-8 * np.linalg.norm(f_plus))
    np.testing.assert_allclose(ev.jacobian @ f_plus, 0.0, atol=1e-8 * np.linalg.norm(f_plus))
    mono = np.linalg.eigvals(ev.monodromy)
    full = np.linalg.eigvals(ev.jacobian)
    for z in cs.floquet_multipliers:
        assert np.min(np.abs(mono - z)) < 1e-8 and np.min(np.abs(full - z)) < 1e-8
    assert np.min(np.abs(mono - 1.0)) < 1e-8 and np.min(np.abs(full)) < 1e-8


@pytest.mark.parametrize("k", [4.0, 0.25])
def test_gravity_rescaling(cs: LimitCycle, k: float) -> None:
    """g -> k g: theta(t) -> theta(sqrt(k) t) solves the scaled equations.

    True exponents: times * k^-1/2, rates * k^1/2, angles, step length and Floquet
    multipliers unchanged; the controlled-symmetries torques (proportional to g) * k, so
    int ||u|| dt * k^1/2 (as the issue claims), int ||u||^2 dt * k^3/2, work and impact
    loss * k.
    """
    scaled = controlled_symmetries_limit_cycle(CompassParameters(gravity=9.8 * k))
    r = math.sqrt(k)
    assert scaled.step_time == pytest.approx(cs.step_time / r, rel=1e-9)
    np.testing.assert_allclose(scaled.post_impact[:2], cs.post_impact[:2], atol=1e-9)
    np.testing.assert_allclose(scaled.post_impact[2:], r * cs.post_impact[2:], rtol=1e-8)
    np.testing.assert_allclose(scaled.pre_impact[2:], r * cs.pre_impact[2:], rtol=1e-8)
    assert scaled.cost["int_norm_u"] == pytest.approx(r * cs.cost["int_norm_u"], rel=1e-8)
    assert scaled.cost["int_norm_u_squared"] == pytest.approx(
        k**1.5 * cs.cost["int_norm_u_squared"], rel=1e-8
    )
    assert scaled.impact_energy_loss == pytest.approx(k * cs.impact_energy_loss, rel=1e-8)
    assert scaled.step_length == pytest.approx(cs.step_length, rel=1e-9)
    np.testing.assert_allclose(
        np.abs(scaled.floquet_multipliers), np.abs(cs.floquet_multipliers), atol=1e-7
    )
    u0 = cs.controller(0.0, cs.post_impact)
    assert np.allclose(scaled.controller(0.0, scaled.post_impact), k * u0, rtol=1e-8)


def test_mass_and_length_rescaling(cs: LimitCycle) -> None:
    """Masses * k: same motion, torques and costs * k (squared * k^2). Length * k: times and
    1/rates * sqrt(k), torques (m g l) * k, int ||u|| dt * k^3/2, step length * k."""
    k = 3.0
    heavy = controlled_symmetries_limit_cycle(
        CompassParameters(mass_leg=5.0 * k, mass_hip=10.0 * k)
    )
    np.testing.assert_allclose(heavy.post_impact, cs.post_impact, atol=1e-10)
    assert heavy.step_time == pytest.approx(cs.step_time, rel=1e-10)
    assert heavy.cost["int_norm_u"] == pytest.approx(k * cs.cost["int_norm_u"], rel=1e-9)
    assert heavy.cost["int_norm_u_squared"] == pytest.approx(
        k**2 * cs.cost["int_norm_u_squared"], rel=1e-9
    )
    long = controlled_symmetries_limit_cycle(CompassParameters(leg_length=k))
    r = math.sqrt(k)
    np.testing.assert_allclose(long.post_impact[:2], cs.post_impact[:2], atol=1e-9)
    np.testing.assert_allclose(long.post_impact[2:], cs.post_impact[2:] / r, rtol=1e-8)
    assert long.step_time == pytest.approx(r * cs.step_time, rel=1e-9)
    assert long.step_length == pytest.approx(k * cs.step_length, rel=1e-9)
    assert long.cost["int_norm_u"] == pytest.approx(k * r * cs.cost["int_norm_u"], rel=1e-8)


def test_passive_walker_is_controlled_symmetries_rotated(cs: LimitCycle) -> None:
    """theta_passive = theta_cs - gamma on the slope gamma; rates, times and stability equal."""
    passive = passive_limit_cycle(CompassParameters(slope=PAPER_GAMMA))
    np.testing.assert_allclose(passive.post_impact[:2], cs.post_impact[:2] - PAPER_GAMMA, atol=1e-9)
    np.testing.assert_allclose(passive.pre_impact[:2], cs.pre_impact[:2] - PAPER_GAMMA, atol=1e-9)
    np.testing.assert_allclose(passive.post_impact[2:], cs.post_impact[2:], atol=1e-9)
    np.testing.assert_allclose(passive.pre_impact[2:], cs.pre_impact[2:], atol=1e-9)
    assert passive.step_time == pytest.approx(cs.step_time, abs=1e-10)
    assert passive.step_length == pytest.approx(cs.step_length, abs=1e-10)
    assert passive.impact_energy_loss == pytest.approx(cs.impact_energy_loss, rel=1e-9)
    np.testing.assert_allclose(
        np.sort_complex(passive.floquet_multipliers),
        np.sort_complex(cs.floquet_multipliers),
        atol=1e-8,
    )
    assert passive.cost["int_norm_u"] == 0.0 and passive.stable
    # the passive walker's energy comes from gravity: loss = M_total g * (descent of the hip)
    descent = passive.step_length * math.sin(PAPER_GAMMA)
    assert passive.impact_energy_loss == pytest.approx(
        passive.system.params.weight * descent, rel=1e-9
    )


def test_pinocchio_model_gives_the_same_cycle(cs: LimitCycle) -> None:
    pin_cycle = controlled_symmetries_limit_cycle(model=PinocchioCompassModel())
    np.testing.assert_allclose(pin_cycle.post_impact, cs.post_impact, atol=1e-9)
    assert pin_cycle.step_time == pytest.approx(cs.step_time, abs=1e-10)
    np.testing.assert_allclose(
        np.abs(pin_cycle.floquet_multipliers), np.abs(cs.floquet_multipliers), atol=1e-8
    )


def test_full_actuation_is_the_same_gait(cs: LimitCycle) -> None:
    full = controlled_symmetries_limit_cycle(actuation="full")
    np.testing.assert_allclose(full.post_impact, cs.post_impact, atol=1e-10)
    assert full.cost["int_norm_u"] == pytest.approx(cs.cost["int_norm_u"], rel=1e-9)  # of B u


def test_other_parameters_converge() -> None:
    """From the default guess, or (m/M = 2 here) by continuation from the paper's gait."""
    for params, gamma in [
        (CompassParameters(mass_leg=2.0, mass_hip=20.0, leg_length=0.8, gravity=9.81), 0.04),
        (CompassParameters(mass_leg=8.0, mass_hip=4.0, leg_length=1.5), 0.05),
        (CompassParameters(slope=0.02), 0.03),
    ]:
        lc = controlled_symmetries_limit_cycle(params, gamma)
        assert lc.residual < 1e-10
        assert lc.post_impact[0] + lc.post_impact[1] == pytest.approx(
            -2.0 * params.slope, abs=1e-12
        )


def test_the_equivalent_passive_slope_is_the_grounds_plus_gamma() -> None:
    """Spong & Bullo: controlled symmetries with angle gamma on slope s is the passive walker
    on s + gamma; the passive walker is itself; another controller has no such slope."""
    system = compass_gait_system(CompassParameters(slope=0.02))
    assert effective_slope(system, Passive()) == 0.02
    cs_loop = ControlledSymmetries(system.model, 0.05)
    assert effective_slope(system, cs_loop) == pytest.approx(0.07, abs=1e-15)

    class Tracker:
        name, actuation = "tracker", "generalized"

        def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
            return np.zeros(2)

        def jacobian(self, t: float, x: np.ndarray) -> None:
            return None

    assert effective_slope(system, Tracker()) is None


def test_explicit_guess_is_projected_onto_the_section(cs: LimitCycle) -> None:
    off = cs.post_impact + np.array([0.01, 0.03, -0.05, 0.04])  # th_s + th_ns != 0
    lc = find_limit_cycle(cs.system, cs.controller, off)
    np.testing.assert_allclose(lc.post_impact, cs.post_impact, atol=1e-10)
    with pytest.raises(ValueError, match="guess"):
        find_limit_cycle(cs.system, cs.controller, np.array([0.1, 0.2]))


def test_no_cycle_raises_limit_cycle_error() -> None:
    system = compass_gait_system()  # flat ground, no control: the walker stops and falls
    with pytest.raises(LimitCycleError) as info:
        find_limit_cycle(system, Passive())
    assert info.value.best_guess is not None and info.value.best_guess.shape == (4,)
    assert "degenerate" in str(info.value)  # Newton drifts to the standing biped
    # controlled symmetries uphill steeper than gamma: still no energy source
    with pytest.raises(LimitCycleError, match="no downhill slope"):
        controlled_symmetries_limit_cycle(CompassParameters(slope=-0.1), 0.05)


def test_to_gait_and_to_dict(cs: LimitCycle, tmp_path) -> None:
    gait = cs.to_gait(100, name="cs")
    assert gait.intervals == 100 and gait.step_time == pytest.approx(cs.step_time)
    np.testing.assert_array_equal(gait.start_state, cs.post_impact)
    np.testing.assert_array_equal(gait.end_state, cs.pre_impact)
    np.testing.assert_allclose(gait.q[50], cs.interval.state(gait.time[50])[:2], atol=1e-14)
    controller = ControlledSymmetries(cs.system.model, PAPER_GAMMA)
    np.testing.assert_allclose(
        gait.u[37], controller(0.0, np.concatenate([gait.q[37], gait.dq[37]])), atol=1e-12
    )
    np.testing.assert_allclose(
        impact_map(cs.system.model, gait.end_state), gait.start_state, atol=1e-10
    )
    loaded = Gait.load(gait.save(tmp_path / "cs.npz"))
    np.testing.assert_array_equal(loaded.q, gait.q)
    assert loaded.meta["controller"] == "controlled-symmetries"
    d = json.loads(json.dumps(cs.to_dict()))
    assert d["params"]["gamma"] == pytest.approx(PAPER_GAMMA)
    assert len(d["floquet_multipliers"]) == 3 and all(len(z) == 2 for z in d["floquet_multipliers"])


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------
def test_cli_json(tmp_path, capsys) -> None:
    out = tmp_path / "cs.json"
    npz = tmp_path / "cs.npz"
    assert main(["limit-cycle", "--json", str(out), "--npz", str(npz)]) == 0
    printed = capsys.readouterr().out
    assert "step time" in printed and "stable: yes" in printed
    d = json.loads(out.read_text())
    for key in (
        "controller",
        "params",
        "pre_impact",
        "post_impact",
        "step_time",
        "step_length",
        "cost",
        "floquet_multipliers",
        "stable",
    ):
        assert key in d
    assert set(d["params"]) >= {"mass_leg", "mass_hip", "leg_length", "gravity", "gamma", "slope"}
    for key in ("pre_impact", "post_impact"):
        assert set(d[key]) == {"theta_s", "theta_ns", "dtheta_s", "dtheta_ns"}
    assert set(d["cost"]) >= {"int_norm_u", "int_norm_u_squared"}
    assert d["controller"] == "controlled-symmetries" and d["stable"] is True
    assert abs(d["cost"]["int_norm_u"] - PAPER_CS_COST) / PAPER_CS_COST < 1e-3
    assert Gait.load(npz).intervals == 100


def test_cli_passive(tmp_path) -> None:
    out = tmp_path / "p.json"
    assert (
        main(["limit-cycle", "--controller", "passive", "--slope", "0.05", "--json", str(out)]) == 0
    )
    d = json.loads(out.read_text())
    assert (
        d["controller"] == "passive"
        and d["params"]["slope"] == 0.05
        and d["params"]["gamma"] is None
    )


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--mass-leg", "-1"], "mass_leg"),
        (["--mass-hip", "0"], "mass_hip"),
        (["--leg-length", "0"], "leg_length"),
        (["--gamma", "0.7"], "--gamma"),
        (["--gamma", "0"], "--gamma"),
        (["--slope", "-0.1", "--gamma", "0.05"], "no limit cycle"),
        (["--controller", "passive", "--slope", "0"], "downhill"),
    ],
)
def test_cli_bad_parameters_exit_2(argv, needle, capsys) -> None:
    assert main(["limit-cycle", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if "error" in line]
    assert len(errors) == 1 and needle in errors[0]
    assert "Traceback" not in "\n".join(err)


def test_cli_subprocess_bad_parameter() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from compass_dmoc.cli import main; sys.exit(main())",
            "limit-cycle",
            "--leg-length",
            "-2",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert (
        proc.stderr.strip()
        .splitlines()[-1]
        .startswith("compass-dmoc limit-cycle: error: leg_length")
    )
