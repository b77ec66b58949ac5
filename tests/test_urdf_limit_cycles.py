"""Limit cycles of hand-written URDFs through ``compass-dmoc limit-cycle --urdf``.

* Point masses at mid-leg (``tests/data/compass_plus_y_point_masses.urdf``: +y axes, other
  names, the hip mass on the swing leg): the passive and controlled-symmetries fixed points
  equal the paper robot's (the analytic Table-I model, ``CompassParameters()``) to 1e-9.
* Rod legs with an offset centre of mass (``compass_rod_legs_continuous.urdf``): the passive
  fixed point equals an independent reference to 1e-9 -- the Lagrangian of the robot its
  header comment states, derived by hand below, integrated with ``solve_ivp`` to heel
  strike, the impact solved from the two angular-momentum balances of the bodies, and the
  fixed point found by ``scipy.optimize.root`` -- and differs from the point-mass compass
  of the same m, M, l by more than 1e-2. Its controlled-symmetries cycle equals that of
  the analytic general compass of the stated parameters.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import root

from compass_dmoc.cli import main
from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.hybrid.limit_cycle import passive_limit_cycle
from compass_dmoc.parameters import PAPER_GAMMA, CompassParameters

DATA = Path(__file__).parent / "data"
PLUS_Y = DATA / "compass_plus_y_point_masses.urdf"
ROD = DATA / "compass_rod_legs_continuous.urdf"
#: the rod URDF's robot, from its header comment
M_LEG, M_HIP, LENGTH, COM, INERTIA, G = 4.0, 8.0, 0.9, 0.36, 0.27, 9.8
SLOPE = 0.0525
FIELDS = ("theta_s", "theta_ns", "dtheta_s", "dtheta_ns")


def cli_cycle(tmp_path: Path, *args: str) -> dict:
    out = tmp_path / "cycle.json"
    assert main(["limit-cycle", *args, "--json", str(out)]) == 0
    return json.loads(out.read_text())


def post_impact(d: dict) -> np.ndarray:
    return np.array([d["post_impact"][k] for k in FIELDS])


# --------------------------------------------------------------------------------------------
# the independent reference: the rod compass derived by hand
# --------------------------------------------------------------------------------------------
def e(t: float) -> np.ndarray:
    """Unit foot-to-hip vector of a leg at absolute angle t (x forward, z up)."""
    return np.array([-np.sin(t), np.cos(t)])


def de(t: float) -> np.ndarray:
    return np.array([-np.cos(t), -np.sin(t)])


def rod_rhs(_: float, x: np.ndarray) -> np.ndarray:
    """Lagrange's equations of T = 1/2 sum(m_i |v_i|^2 + I_i w_i^2), V = g sum(m_i z_i) with
    the stance foot fixed: stance COM a e(ts), hip l e(ts), swing COM l e(ts) - b e(tns)."""
    ts, tn, ws, wn = x
    m, mh, l, a, i_c = M_LEG, M_HIP, LENGTH, COM, INERTIA
    b = l - a
    c, s = np.cos(ts - tn), np.sin(ts - tn)
    # T = 1/2 [A ws^2 + B wn^2] - K c ws wn
    big_a = m * a * a + i_c + (m + mh) * l * l
    big_b = m * b * b + i_c
    k = m * l * b
    mass = np.array([[big_a, -k * c], [-k * c, big_b]])
    # d/dt(dT/dws) - dT/dts = A dws - K c dwn + K s (ws - wn) wn - K s ws wn, and likewise
    # d/dt(dT/dwn) - dT/dtn = B dwn - K c dws + K s (ws - wn) ws + K s ws wn
    coriolis = np.array([-k * s * wn * wn, k * s * ws * ws])
    # V = g [(m a + (m + M) l) cos ts - m b cos tn]
    grav = G * np.array([-(m * a + (m + mh) * l) * np.sin(ts), m * b * np.sin(tn)])
    acc = np.linalg.solve(mass, -coriolis - grav)
    return np.array([ws, wn, *acc])


def heel_strike(_: float, x: np.ndarray) -> float:
    # swing foot on the slope: cos(ts + sigma) - cos(tn + sigma) = 0 with the foot ahead
    return float(x[0] + x[1] + 2.0 * SLOPE)


heel_strike.terminal = True  # type: ignore[attr-defined]
heel_strike.direction = -1  # type: ignore[attr-defined]


def bodies(
    x: np.ndarray, foot: np.ndarray
) -> list[tuple[float, np.ndarray, np.ndarray, float, str]]:
    """(mass, COM, velocity, spin I w, name) of each body with the stance foot at ``foot``."""
    ts, tn, ws, wn = x
    l, a = LENGTH, COM
    b = l - a
    hip, v_hip = foot + l * e(ts), l * de(ts) * ws
    return [
        (M_LEG, foot + a * e(ts), a * de(ts) * ws, INERTIA * ws, "stance"),
        (M_HIP, hip, v_hip, 0.0, "hip"),
        (M_LEG, hip - b * e(tn), v_hip - b * de(tn) * wn, INERTIA * wn, "swing"),
    ]


def momenta(x: np.ndarray, foot: np.ndarray, impact_point: np.ndarray, trailing: str) -> np.ndarray:
    """Angular momentum of all bodies about the impact point; of the trailing leg about the hip."""
    bs = bodies(x, foot)
    hip = bs[1][1]

    def about(p: np.ndarray, r: np.ndarray, v: np.ndarray, mass: float, spin: float) -> float:
        d = r - p
        return mass * (d[0] * v[1] - d[1] * v[0]) + spin

    total = sum(about(impact_point, r, v, mass, spin) for mass, r, v, spin, _ in bs)
    trail = sum(about(hip, r, v, mass, spin) for mass, r, v, spin, n in bs if n == trailing)
    return np.array([total, trail])


def reference_impact(x: np.ndarray) -> np.ndarray:
    """Post-impact state (legs swapped): the two momenta are linear in the rates, solved."""
    foot_new = LENGTH * (e(x[0]) - e(x[1]))
    before = momenta(x, np.zeros(2), foot_new, "stance")
    q_new = np.array([x[1], x[0]])
    cols = [momenta(np.concatenate([q_new, w]), foot_new, foot_new, "swing") for w in np.eye(2)]
    return np.concatenate([q_new, np.linalg.solve(np.column_stack(cols), before)])


def reference_step(z: np.ndarray) -> np.ndarray:
    """Poincare map on (theta_s, dtheta_s, dtheta_ns), theta_ns = -2 sigma - theta_s."""
    x0 = np.array([z[0], -2.0 * SLOPE - z[0], z[1], z[2]])
    # leave the section first (the start lies on it), then stop at heel strike
    sol = solve_ivp(rod_rhs, (0.0, 0.05), x0, method="DOP853", rtol=1e-13, atol=1e-13)
    sol2 = solve_ivp(
        rod_rhs, (0.05, 5.0), sol.y[:, -1], method="DOP853", rtol=1e-13, atol=1e-13,
        events=heel_strike,
    )  # fmt: skip
    xp = reference_impact(sol2.y_events[0][0])
    return np.array([xp[0], xp[2], xp[3]])


# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("controller", ["passive", "controlled-symmetries"])
def test_point_mass_urdf_reproduces_the_paper_robots_cycle(tmp_path: Path, controller: str) -> None:
    got = post_impact(cli_cycle(tmp_path, "--urdf", str(PLUS_Y), "--controller", controller))
    if controller == "passive":
        today = passive_limit_cycle(CompassParameters(slope=PAPER_GAMMA))
    else:
        today = controlled_symmetries_limit_cycle(CompassParameters(), PAPER_GAMMA)
    np.testing.assert_allclose(got, today.post_impact, rtol=0, atol=1e-9)


def test_rod_leg_urdf_passive_cycle_equals_the_hand_derived_reference(tmp_path: Path) -> None:
    d = cli_cycle(tmp_path, "--urdf", str(ROD), "--controller", "passive", "--slope", str(SLOPE))
    got = post_impact(d)
    z0 = np.array([got[0], got[2], got[3]]) + np.array([0.01, -0.02, 0.03])
    ref = root(lambda z: reference_step(z) - z, z0, method="hybr", tol=1e-13)
    assert ref.success
    ref_state = np.array([ref.x[0], -2 * SLOPE - ref.x[0], ref.x[1], ref.x[2]])
    np.testing.assert_allclose(got, ref_state, rtol=0, atol=1e-9)
    # the point-mass compass of the same m, M, l walks measurably differently
    point = passive_limit_cycle(
        CompassParameters(mass_leg=M_LEG, mass_hip=M_HIP, leg_length=LENGTH, slope=SLOPE)
    )
    assert np.max(np.abs(point.post_impact - got)) > 1e-2


def test_rod_leg_urdf_controlled_symmetries_cycle_equals_the_analytic_twin(tmp_path: Path) -> None:
    got = post_impact(cli_cycle(tmp_path, "--urdf", str(ROD)))
    stated = CompassParameters(
        mass_leg=M_LEG, mass_hip=M_HIP, leg_length=LENGTH, leg_com=COM, leg_inertia=INERTIA
    )
    twin = controlled_symmetries_limit_cycle(stated, PAPER_GAMMA)
    np.testing.assert_allclose(got, twin.post_impact, rtol=0, atol=1e-9)
    point = controlled_symmetries_limit_cycle(stated.with_(leg_com=None, leg_inertia=0.0))
    assert np.max(np.abs(point.post_impact - got)) > 1e-2
