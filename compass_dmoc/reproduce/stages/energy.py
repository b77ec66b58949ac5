"""Stage ``energy`` (beyond the paper): the energy error of the variational integrator
(midpoint discrete Euler-Lagrange equations) against explicit fixed-step RK4 over many
periods of the unforced swing, and both integrators' observed orders of convergence.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from ... import discrete as dm
from ... import plots
from ...conventions import state_from_dict
from ...model import AnalyticCompassModel, forward_dynamics, total_energy
from ...parameters import CompassParameters
from ..report import fmt, val
from ..stage import Stage, StageContext


# -- 4. variational integrator vs RK4: energy (beyond the paper) ----------------------------------
def _energy_settings(quick: bool) -> dict[str, Any]:
    return {
        "params": CompassParameters().to_dict(),
        "start_state": {
            "theta_s": math.pi - 0.4,
            "theta_ns": 0.3,
            "dtheta_s": 0.0,
            "dtheta_ns": 0.0,
        },
        "motion": "unforced swing about the hanging equilibrium (theta_s, theta_ns) = (pi, 0), "
        "no impacts",
        "h": 0.03,
        "steps": 2000 if quick else 10000,
        "order_check": {"t_end": 1.0, "steps": [50, 100, 200]},
        "newton_tol": 1e-12,
    }


def _rk4(model: Any, x0: Any, h: float, steps: int) -> Any:
    """Classical explicit Runge-Kutta 4 on ``x' = (dq, M^-1(-C dq - N))``, unforced."""

    def f(x: Any) -> Any:
        return np.concatenate([x[2:], forward_dynamics(model, x[:2], x[2:], np.zeros(2))])

    out = np.empty((steps + 1, 4))
    out[0] = x = np.asarray(x0, dtype=float)
    for k in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[k + 1] = x
    return out


def _energy_run(ctx: StageContext) -> None:
    st = ctx.settings
    model = AnalyticCompassModel(CompassParameters(**st["params"]))
    x0 = state_from_dict(st["start_state"])
    h, steps = float(st["h"]), int(st["steps"])
    # Periods of the linearized swing: omega^2 = eig(M^-1 d2V/dq2) at the hanging equilibrium.
    q_eq = np.array([math.pi, 0.0])
    omega2 = np.linalg.eigvals(
        np.linalg.solve(model.mass_matrix(q_eq), model.gravity_jacobian(q_eq))
    )
    period = float(2.0 * math.pi / math.sqrt(float(np.min(np.real(omega2)))))
    ctx.log(f"variational integrator: {steps} steps of h = {h} s")
    vi = dm.variational_integrator(model, x0, h, steps, tol=st["newton_tol"])
    ctx.log(f"explicit RK4: {steps} steps of h = {h} s")
    rk = _rk4(model, x0, h, steps)
    e0 = float(total_energy(model, x0[:2], x0[2:]))
    e_vi = np.asarray(total_energy(model, vi.q, vi.dq))
    e_rk = np.asarray(total_energy(model, rk[:, :2], rk[:, 2:]))
    err_vi, err_rk = np.abs(e_vi - e0), np.abs(e_rk - e0)
    first, last = slice(0, max(2, steps // 10)), slice(steps // 2, None)
    ctx.value("E0", e0, "J", "initial energy E(0)")
    ctx.value("slow_period", period, "s", "period of the slower linearized swing mode")
    ctx.value("duration", h * steps, "s", "integrated time")
    ctx.value("periods", h * steps / period, "1", "integrated time in slow periods")
    ctx.value("vi.converged", bool(vi.converged), "", "every Newton solve converged")
    ctx.value(
        "vi.max_error_first_tenth", float(err_vi[first].max()), "J", "VI: max |E - E0|, first 10 %"
    )
    ctx.value(
        "vi.max_error_last_half", float(err_vi[last].max()), "J", "VI: max |E - E0|, last half"
    )
    ctx.value(
        "rk4.max_error_first_tenth",
        float(err_rk[first].max()),
        "J",
        "RK4: max |E - E0|, first 10 %",
    )
    ctx.value(
        "rk4.max_error_last_half", float(err_rk[last].max()), "J", "RK4: max |E - E0|, last half"
    )
    ctx.value("rk4.final_error", float(err_rk[-1]), "J", "RK4: |E - E0| at the end")
    ctx.value("vi.final_error", float(err_vi[-1]), "J", "VI: |E - E0| at the end")
    # Orders of convergence of the trajectory (not the energy) against a tight DOP853 run.
    oc = st["order_check"]
    ref = solve_ivp(
        lambda _t, x: np.concatenate([x[2:], forward_dynamics(model, x[:2], x[2:], np.zeros(2))]),
        (0.0, oc["t_end"]),
        x0,
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
    ).y[:2, -1]
    ev, er = [], []
    for n in oc["steps"]:
        hh = oc["t_end"] / n
        ev.append(float(np.max(np.abs(dm.variational_integrator(model, x0, hh, n).q[-1] - ref))))
        er.append(float(np.max(np.abs(_rk4(model, x0, hh, n)[-1, :2] - ref))))
    ctx.value("vi.order", float(math.log2(ev[-2] / ev[-1])), "1", "VI: observed order of q(t_end)")
    ctx.value(
        "rk4.order", float(math.log2(er[-2] / er[-1])), "1", "RK4: observed order of q(t_end)"
    )
    fig = plots.new_figure(7.0, 4.0)
    plots.plot_energy_error(
        fig.add_subplot(),
        vi.time,
        {"variational (midpoint DEL)": e_vi, "explicit RK4": e_rk},
        period=period,
    )
    fig.suptitle(f"Unforced swing, same step h = {h:g} s for both integrators", fontsize=10)
    ctx.save_figure(
        fig,
        "energy_vi_vs_rk4",
        "Energy error of the variational integrator (bounded, oscillating) and of explicit RK4 "
        "(drifting) over many periods of the unforced swing, same step size.",
    )


def _energy_summary(r: Mapping[str, Any]) -> str:
    v = r["values"]
    vi_ok = v["vi.max_error_last_half"]["value"] <= 1.2 * v["vi.max_error_first_tenth"]["value"]
    rk_grows = v["rk4.max_error_last_half"]["value"] > v["rk4.max_error_first_tenth"]["value"]
    return (
        f"Over {val(r, 'duration')} ({fmt(v['periods']['value'])} periods of the slow mode) with "
        f"h = {fmt(r['settings']['h'])} s, the variational integrator's energy error "
        f"{'stays bounded' if vi_ok else 'GROWS'}: at most {val(r, 'vi.max_error_first_tenth')} "
        f"in the first tenth and {val(r, 'vi.max_error_last_half')} in the last half. Explicit "
        f"RK4 with the same step {'drifts' if rk_grows else 'does not drift'}: "
        f"{val(r, 'rk4.max_error_first_tenth')} then {val(r, 'rk4.max_error_last_half')}, "
        f"ending at {val(r, 'rk4.final_error')}. Both trajectories converge with observed "
        f"orders {val(r, 'vi.order')} (variational) and {val(r, 'rk4.order')} (RK4)."
    )


#: The stage, registered by :mod:`compass_dmoc.reproduce.stages`.
STAGE = Stage(
    "energy",
    "Variational integrator vs explicit RK4: energy over many periods",
    "beyond the paper",
    _energy_settings,
    _energy_run,
    _energy_summary,
)
