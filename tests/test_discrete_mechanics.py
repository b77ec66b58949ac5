"""Discrete mechanics: exact derivatives vs finite differences, the residuals through
Pinocchio, and the variational integrator's energy behaviour and order."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from compass_dmoc import discrete as dm
from compass_dmoc.conventions import input_map
from compass_dmoc.model import (
    AnalyticCompassModel,
    PinocchioCompassModel,
    forward_dynamics,
    total_energy,
)

MODEL = AnalyticCompassModel()
H = 0.03
FD_STEP = 1e-6
REL_TOL = 1e-6
# A hanging double pendulum (stance leg below its pivot): bounded, non-trivial motion.
SWING_START = np.array([np.pi - 0.5, np.pi + 0.4, 0.0, 0.0])


@pytest.fixture(scope="module")
def pinocchio_model() -> PinocchioCompassModel:
    return PinocchioCompassModel()


def _intervals(n: int = 6, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-0.8, 0.8, size=(n, 2))
    return q0, q0 + rng.normal(scale=0.05, size=(n, 2))


def _rel_err(approx: np.ndarray, exact: np.ndarray) -> float:
    return float(np.max(np.abs(approx - exact)) / max(1.0, float(np.max(np.abs(exact)))))


def _central(fun, x: np.ndarray, a: int) -> np.ndarray:
    e = np.zeros(x.shape[-1])
    e[a] = FD_STEP
    xp, xm = x + e, x - e
    return (fun(xp[..., :2], xp[..., 2:]) - fun(xm[..., :2], xm[..., 2:])) / (2 * FD_STEP)


def test_slot_derivatives_are_gradients_of_the_discrete_lagrangian() -> None:
    q0, q1 = _intervals()
    x = np.concatenate([q0, q1], axis=-1)
    exact = np.concatenate(
        [dm.D1_discrete_lagrangian(MODEL, q0, q1, H), dm.D2_discrete_lagrangian(MODEL, q0, q1, H)],
        axis=-1,
    )
    fd = np.stack(
        [_central(lambda a, b: dm.discrete_lagrangian(MODEL, a, b, H), x, i) for i in range(4)],
        axis=-1,
    )
    assert _rel_err(fd, exact) < REL_TOL


def test_slot_jacobians_match_finite_differences() -> None:
    q0, q1 = _intervals()
    x = np.concatenate([q0, q1], axis=-1)
    j1, j2 = dm.slot_derivative_jacobians(MODEL, q0, q1, H)
    for i in range(4):
        fd1 = _central(lambda a, b: dm.D1_discrete_lagrangian(MODEL, a, b, H), x, i)
        fd2 = _central(lambda a, b: dm.D2_discrete_lagrangian(MODEL, a, b, H), x, i)
        assert _rel_err(fd1, j1[..., i]) < REL_TOL, f"d D1/dx_{i}"
        assert _rel_err(fd2, j2[..., i]) < REL_TOL, f"d D2/dx_{i}"


def test_slot_hessians_match_finite_differences_and_are_symmetric() -> None:
    q0, q1 = _intervals()
    x = np.concatenate([q0, q1], axis=-1)
    h1, h2 = dm.slot_derivative_hessians(MODEL, q0, q1, H)
    np.testing.assert_allclose(h1, np.swapaxes(h1, -1, -2), atol=1e-10)
    np.testing.assert_allclose(h2, np.swapaxes(h2, -1, -2), atol=1e-10)
    for i in range(4):
        fd1 = _central(lambda a, b: dm.slot_derivative_jacobians(MODEL, a, b, H)[0], x, i)
        fd2 = _central(lambda a, b: dm.slot_derivative_jacobians(MODEL, a, b, H)[1], x, i)
        assert _rel_err(fd1, h1[..., i]) < REL_TOL, f"d2 D1/dx dx_{i}"
        assert _rel_err(fd2, h2[..., i]) < REL_TOL, f"d2 D2/dx dx_{i}"


def test_residuals_through_pinocchio_equal_the_analytic_model(pinocchio_model) -> None:
    rng = np.random.default_rng(3)
    n = 8
    q = np.linspace([0.3, -0.3], [-0.3, 0.3], n + 1) + rng.normal(scale=0.01, size=(n + 1, 2))
    u = rng.normal(size=(n + 1, 1))
    b = input_map("under")
    x0, xt = np.array([0.3, -0.3, -1.1, -0.3]), np.array([-0.3, 0.3, -1.6, -2.0])
    for fun in (dm.D1_discrete_lagrangian, dm.D2_discrete_lagrangian, dm.discrete_lagrangian):
        np.testing.assert_allclose(
            fun(pinocchio_model, q[:-1], q[1:], H), fun(MODEL, q[:-1], q[1:], H), atol=1e-11
        )
    np.testing.assert_allclose(
        dm.discrete_euler_lagrange_residuals(pinocchio_model, q, u, H, b),
        dm.discrete_euler_lagrange_residuals(MODEL, q, u, H, b),
        atol=1e-11,
    )
    for a, c in zip(
        dm.boundary_residuals(pinocchio_model, q, u, H, x0, xt, b),
        dm.boundary_residuals(MODEL, q, u, H, x0, xt, b),
        strict=True,
    ):
        np.testing.assert_allclose(a, c, atol=1e-11)


def test_second_derivatives_need_second_order_terms() -> None:
    class FirstOrderOnly:
        params = MODEL.params
        mass_matrix = staticmethod(MODEL.mass_matrix)
        gravity = staticmethod(MODEL.gravity)

    with pytest.raises(TypeError, match="gravity_hessian|mass_matrix_derivatives"):
        dm.slot_derivative_hessians(FirstOrderOnly(), np.zeros(2), np.ones(2), H)


def test_pinocchio_slot_hessians_match_finite_differences_of_its_first_derivatives(
    pinocchio_model,
) -> None:
    """The Pinocchio model's second-order terms (the verified compass structure) against
    central differences of D1/D2 L_d evaluated through Pinocchio's own crba and gravity."""
    q0, q1 = np.array([0.3, -0.2]), np.array([0.25, -0.1])
    h1, h2 = dm.slot_derivative_hessians(pinocchio_model, q0, q1, H)
    x = np.concatenate([q0, q1])
    for fn, hess in ((dm.D1_discrete_lagrangian, h1), (dm.D2_discrete_lagrangian, h2)):
        jac = np.empty((2, 4, 4))
        for a in range(4):
            e = np.zeros(4)
            e[a] = 1e-4
            for b_ in range(4):
                f = np.zeros(4)
                f[b_] = 1e-4

                def g(y: np.ndarray, fn=fn) -> np.ndarray:
                    return np.asarray(fn(pinocchio_model, y[:2], y[2:], H))

                jac[:, a, b_] = (g(x + e + f) - g(x + e - f) - g(x - e + f) + g(x - e - f)) / (4e-8)
        assert _rel_err(jac, hess) < 1e-5


def test_fused_slot_terms_equal_the_general_formulas_and_finite_differences() -> None:
    """The closed-form SlotTerms of the compass structure give the same values,
    Jacobians and multiplier-weighted Hessians as the general tensor formulas (to
    round-off), and the weighted Hessian is the FD derivative of the weighted Jacobian."""
    q0, q1 = _intervals(9, seed=4)
    terms = dm.SlotTerms(MODEL, q0, q1, H)
    assert terms.structure is not None
    d1, d2 = terms.values()
    np.testing.assert_allclose(d1, dm.D1_discrete_lagrangian(MODEL, q0, q1, H), atol=1e-12)
    np.testing.assert_allclose(d2, dm.D2_discrete_lagrangian(MODEL, q0, q1, H), atol=1e-12)
    j1, j2 = terms.jacobians()
    g1, g2 = dm.slot_derivative_jacobians(MODEL, q0, q1, H)
    assert _rel_err(j1, g1) < 1e-13 and _rel_err(j2, g2) < 1e-13
    rng = np.random.default_rng(6)
    l1, l2 = rng.normal(size=(9, 2)), rng.normal(size=(9, 2))
    h1, h2 = dm.slot_derivative_hessians(MODEL, q0, q1, H)
    general = np.einsum("nc,ncab->nab", l1, h1) + np.einsum("nc,ncab->nab", l2, h2)
    fused = terms.weighted_hessian(l1, l2)
    assert _rel_err(fused, general) < 1e-13
    x = np.concatenate([q0, q1], axis=-1)

    def weighted_jacobian(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        jac = dm.SlotTerms(MODEL, a, b, H, terms.structure).jacobian_array()
        return np.einsum("nc,nca->na", l1, jac[:, 0]) + np.einsum("nc,nca->na", l2, jac[:, 1])

    for i in range(4):
        assert _rel_err(_central(weighted_jacobian, x, i), fused[..., i]) < REL_TOL


def test_compass_structure_is_recognized_only_where_it_holds(pinocchio_model) -> None:
    st = dm.compass_structure(MODEL)
    assert st is not None and st.b == pytest.approx(0.5 * MODEL.params.mass_leg)
    assert dm.compass_structure(pinocchio_model) is not None  # the same Lagrangian

    class Stiffer(AnalyticCompassModel):  # an extra potential term: no longer that form
        def gravity(self, q):  # type: ignore[no-untyped-def]
            return super().gravity(q) + 0.1 * np.asarray(q)

    assert dm.compass_structure(Stiffer()) is None
    assert dm.SlotTerms(Stiffer(), np.zeros((1, 2)), np.ones((1, 2)), H).structure is None


def test_integrated_path_satisfies_every_residual_and_the_legendre_transforms() -> None:
    """A forced VI path makes every DEL and both boundary residuals vanish, and its
    nodal velocities are the Legendre transforms of the path."""
    n = 40
    rng = np.random.default_rng(5)
    u = rng.normal(scale=3.0, size=(n + 1, 2))
    b = input_map("full")
    x0 = np.array([0.25, -0.25, -1.0, -0.5])
    run = dm.variational_integrator(MODEL, x0, 0.01, n, u=u, input_map=b)
    assert run.converged
    assert np.max(np.abs(dm.discrete_euler_lagrange_residuals(MODEL, run.q, u, 0.01, b))) < 1e-11
    xt = np.concatenate([run.q[-1], run.dq[-1]])
    start, end = dm.boundary_residuals(MODEL, run.q, u, 0.01, x0, xt, b)
    assert np.max(np.abs(start)) < 1e-11 and np.max(np.abs(end)) < 1e-11
    np.testing.assert_allclose(dm.nodal_velocities(MODEL, run.q, u, 0.01, b), run.dq, atol=1e-10)


def _rk4(x0: np.ndarray, h: float, steps: int) -> np.ndarray:
    def f(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[2:], forward_dynamics(MODEL, x[:2], x[2:], np.zeros(2))])

    out = np.empty((steps + 1, 4))
    out[0] = x = x0
    for k in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = x
    return out


def test_variational_integrator_energy_stays_bounded_while_rk4_drifts() -> None:
    steps = 10_000
    run = dm.variational_integrator(MODEL, SWING_START, H, steps)
    assert run.converged
    e0 = float(total_energy(MODEL, SWING_START[:2], SWING_START[2:]))
    err_vi = np.abs(total_energy(MODEL, run.q, run.dq) - e0)
    rk = _rk4(SWING_START, H, steps)
    err_rk = np.abs(total_energy(MODEL, rk[:, :2], rk[:, 2:]) - e0)
    first, last = slice(0, 1000), slice(steps // 2, None)
    # VI: the error oscillates with no secular growth (last half no larger than the first 10%)
    assert err_vi[last].max() <= 1.2 * err_vi[first].max()
    # RK4: the error grows steadily, an order of magnitude over the run
    assert err_rk[-1000:].max() >= 5.0 * err_rk[first].max()
    assert err_rk[-1000:].max() > 2.0 * err_vi.max()


def test_variational_integrator_and_rk4_converge_at_second_order_or_better() -> None:
    t_end = 1.0
    ref = solve_ivp(
        lambda _t, x: np.concatenate([x[2:], forward_dynamics(MODEL, x[:2], x[2:], np.zeros(2))]),
        (0.0, t_end),
        SWING_START,
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
    ).y[:2, -1]
    err_vi, err_rk = [], []
    for steps in (50, 100, 200):
        h = t_end / steps
        err_vi.append(
            np.max(np.abs(dm.variational_integrator(MODEL, SWING_START, h, steps).q[-1] - ref))
        )
        err_rk.append(np.max(np.abs(_rk4(SWING_START, h, steps)[-1, :2] - ref)))
    order_vi = np.log2(np.array(err_vi[:-1]) / np.array(err_vi[1:]))
    order_rk = np.log2(np.array(err_rk[:-1]) / np.array(err_rk[1:]))
    assert np.all(order_vi >= 1.9), order_vi
    assert np.all(order_rk >= 1.9), order_rk


def test_bad_inputs_raise_clear_errors() -> None:
    with pytest.raises(ValueError, match="last axis of size 2"):
        dm.discrete_lagrangian(MODEL, np.zeros(3), np.zeros(3), H)
    with pytest.raises(ValueError, match="h must be > 0"):
        dm.D1_discrete_lagrangian(MODEL, np.zeros(2), np.zeros(2), 0.0)
    with pytest.raises(ValueError, match=r"shape \(N\+1, n_u\)"):
        dm.discrete_forces(np.zeros(3), H)
    with pytest.raises(ValueError, match="input_map must have shape"):
        dm.discrete_forces(np.zeros((3, 2)), H, input_map("under"))
