r"""The residual groups of the periodic-gait NLP (:mod:`compass_dmoc.ocp.periodic_gait`, its
rows 1-10) and their exact derivatives, one function per group and derivative.

Each ``*_jacobian`` adds the COO blocks of its rows of ``dc/dz`` to a :class:`Triplets`,
each ``*_hessian`` those of ``lam^T d^2c/dz^2`` for its rows (:func:`objective_hessian`:
``obj_factor d^2 eta``); :class:`~compass_dmoc.ocp.periodic_gait.PeriodicGaitProblem`
calls them in a fixed order, so the sparsity patterns computed once stay valid. The
functions take the unpacked variables ``v`` (:meth:`GaitLayout.unpack`).

Geometry of the rows: the swing-foot height ``H`` and the step length ``d`` and their
derivatives (:mod:`compass_dmoc.hybrid.geometry`).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .. import discrete as dm
from ..conventions import LEG_SWAP
from ..discrete import slot_time_step_derivatives
from ..hybrid import (
    ground_distance,
    ground_distance_gradient,
    ground_distance_hessian_diagonal,
    impact_velocity_matrix_derivatives,
    swing_foot_height_gradient,
    swing_foot_height_hessian_diagonal,
    swing_foot_height_third_diagonal,
)
from .layout import GaitLayout, Triplets

Array = NDArray[Any]


class SlotJacobians(NamedTuple):
    """What the dynamics rows' Jacobian shares with the interior Legendre rows'."""

    xcol: Array  # (N, 4) columns of (q_j, q_j+1)
    j1: Array  # (N, 2, 4) d(D1 L_d)/d(q_j, q_j+1)
    d1_h: Array  # (N, 2) d(D1 L_d)/dh
    f_h: Array  # (N, 2) d(u_k^-)/dh


class SlotHessians(NamedTuple):
    """What the dynamics rows' Hessian shares with the interior Legendre rows'."""

    xcol: Array  # (N, 4) columns of (q_j, q_j+1)
    h1: Array  # (N, 2, 4, 4) d^2(D1 L_d)/d(q_j, q_j+1)^2
    d1_hx: Array  # (N, 2, 4) d^2(D1 L_d)/dh d(q_j, q_j+1)
    d1_hh: Array  # (N, 2) d^2(D1 L_d)/dh^2


def dynamics_jacobian(lay: GaitLayout, v: dict[str, Any], tr: Triplets) -> SlotJacobians:
    """Start Legendre, forced DEL and end Legendre rows (row group 1): slot Jacobians, the
    time-step column (``d/dT = d/dh / N``), the forces ``(h/4) B`` and the boundary momenta."""
    q = v["q"]
    u = v["u"]
    n = lay.intervals
    nu = lay.n_u
    h = v["step_time"] / n
    mdl = lay.model
    b = lay.B
    j = np.arange(n)
    c2 = np.arange(2)
    # -- dynamics rows: slot Jacobians
    j1, j2 = dm.slot_derivative_jacobians(mdl, q[:-1], q[1:], h)
    xcol = lay.slot_columns()
    rows_a = lay.row("dynamics", 2 * j[:, None] + c2[None, :])  # node j
    rows_b = rows_a + 2  # node j+1
    tr.add(rows_a[:, :, None], xcol[:, None, :], j1)
    tr.add(rows_b[:, :, None], xcol[:, None, :], j2)
    # time-step column (d/dT = d/dh / N)
    d1_h, d2_h, _, _, _, _ = slot_time_step_derivatives(mdl, q[:-1], q[1:], h)
    f_h = 0.25 * (u[:-1] + u[1:]) @ b.T
    tcol = lay.col("step_time")
    tr.add(rows_a, tcol, (d1_h + f_h) / n)
    tr.add(rows_b, tcol, (d2_h + f_h) / n)
    # forces (h/4) B on u_j and u_j+1 into nodes j and j+1
    quarter = 0.25 * h * b
    for rows in (rows_a, rows_b):
        for src in (j, j + 1):
            cols = lay.ucol(src[:, None, None], np.arange(nu)[None, None, :])
            tr.add(rows[:, :, None], cols, np.broadcast_to(quarter, (n, 2, nu)))
    # boundary momenta
    d1m0 = mdl.mass_matrix_derivatives(q[0], 1)
    d1mn = mdl.mass_matrix_derivatives(q[-1], 1)
    r0 = lay.row("dynamics", c2)
    rn = lay.row("dynamics", 2 * n + c2)
    tr.add(r0[:, None], lay.qcol(0, c2)[None, :], np.einsum("cja,j->ca", d1m0, v["start_velocity"]))
    tr.add(r0[:, None], lay.col("start_velocity", c2)[None, :], mdl.mass_matrix(q[0]))
    tr.add(rn[:, None], lay.qcol(n, c2)[None, :], -np.einsum("cja,j->ca", d1mn, v["end_velocity"]))
    tr.add(rn[:, None], lay.col("end_velocity", c2)[None, :], -mdl.mass_matrix(q[-1]))
    return SlotJacobians(xcol, j1, d1_h, f_h)


def gauge_jacobian(lay: GaitLayout, v: dict[str, Any], tr: Triplets) -> None:
    """Gauge rows ``sum_k (-1)^k u_k = 0`` (row group 2)."""
    n = lay.intervals
    nu = lay.n_u
    # -- gauge
    k = np.arange(n + 1)
    tr.add(
        lay.row("gauge", np.arange(nu))[None, :],
        lay.ucol(k[:, None], np.arange(nu)[None, :]),
        ((-1.0) ** k)[:, None],
    )


def work_jacobian(lay: GaitLayout, v: dict[str, Any], tr: Triplets) -> None:
    """Work-split rows ``e_i - e_i^+ + e_i^- = 0`` (row group 3) of the cost quadrature:
    endpoint power per actuator, endpoint power of all inputs, or the interval work."""
    q = v["q"]
    u = v["u"]
    n = lay.intervals
    nu = lay.n_u
    h = v["step_time"] / n
    b = lay.B
    j = np.arange(n)
    c2 = np.arange(2)
    tcol = lay.col("step_time")
    # -- work split
    ubar = 0.5 * (u[:-1] + u[1:])
    bu = ubar @ b.T  # (n, 2)
    if lay.endpoint_power and lay.per_actuator:
        # (h/2) (B^T dq_{k+s})_i ubar_k,i - e^+ + e^-, row (2k + s) n_u + i
        sides, ia = np.arange(2), np.arange(nu)
        slot = (2 * j[:, None, None] + sides[None, :, None]) * nu + ia[None, None, :]
        rw3 = lay.row("work", slot)  # (n, 2, nu)
        nodes = j[:, None] + sides[None, :]
        btv = lay.velocities(v)[nodes] @ b  # (n, 2, nu)
        tr.add(rw3, tcol, (0.5 / n) * btv * ubar[:, None, :])
        tr.add(
            rw3[..., None],
            lay.vcol(nodes[:, :, None, None], c2[None, None, None, :]),
            0.5 * h * b.T[None, None, :, :] * ubar[:, None, :, None],
        )
        for src in (j, j + 1):
            tr.add(rw3, lay.ucol(src[:, None, None], ia[None, None, :]), 0.25 * h * btv)
        tr.add(rw3, lay.col("work_positive", slot), -1.0)
        tr.add(rw3, lay.col("work_negative", slot), 1.0)
    elif lay.endpoint_power:
        # (h/2) dq_{k+s}^T B ubar_k - e^+ + e^- for side s = 0 (start), 1 (end)
        sides = np.arange(2)
        rw2 = lay.row("work", 2 * j[:, None] + sides[None, :])  # (n, 2)
        nodes = j[:, None] + sides[None, :]
        vel = lay.velocities(v)[nodes]  # (n, 2 sides, 2)
        tr.add(rw2, tcol, (0.5 / n) * np.einsum("ksc,kc->ks", vel, bu))
        tr.add(
            rw2[:, :, None],
            lay.vcol(nodes[:, :, None], c2[None, None, :]),
            0.5 * h * np.broadcast_to(bu[:, None, :], (n, 2, 2)),
        )
        for src in (j, j + 1):
            tr.add(
                rw2[:, :, None],
                lay.ucol(src[:, None, None], np.arange(nu)[None, None, :]),
                0.25 * h * (vel @ b),
            )
        tr.add(rw2, lay.col("work_positive", 2 * j[:, None] + sides[None, :]), -1.0)
        tr.add(rw2, lay.col("work_negative", 2 * j[:, None] + sides[None, :]), 1.0)
    else:
        dq = np.diff(q, axis=0)
        btdq = 0.5 * dq @ b  # (n, nu)
        rw = lay.row("work", j)
        tr.add(rw[:, None], lay.qcol(j[:, None], c2[None, :]), -bu)
        tr.add(rw[:, None], lay.qcol(j[:, None] + 1, c2[None, :]), bu)
        tr.add(rw[:, None], lay.ucol(j[:, None], np.arange(nu)[None, :]), btdq)
        tr.add(rw[:, None], lay.ucol(j[:, None] + 1, np.arange(nu)[None, :]), btdq)
        tr.add(rw, lay.col("work_positive", j), -1.0)
        tr.add(rw, lay.col("work_negative", j), 1.0)


def legendre_jacobian(
    lay: GaitLayout, v: dict[str, Any], slots: SlotJacobians, tr: Triplets
) -> None:
    """Interior Legendre rows (row group 10, endpoint-power quadrature only), from the slot
    Jacobians of :func:`dynamics_jacobian`."""
    q = v["q"]
    n = lay.intervals
    nu = lay.n_u
    h = v["step_time"] / n
    mdl = lay.model
    b = lay.B
    c2 = np.arange(2)
    tcol = lay.col("step_time")
    quarter = 0.25 * h * b
    xcol, j1, d1_h, f_h = slots
    if lay.endpoint_power:
        # interior Legendre rows M(q_k) dq_k + D1 L_d(q_k, q_k+1) + u_k^- = 0
        ki = np.arange(1, n)
        rl = lay.row("legendre", 2 * (ki - 1)[:, None] + c2[None, :])  # (n-1, 2)
        tr.add(rl[:, :, None], xcol[ki][:, None, :], j1[ki])
        tr.add(rl, tcol, (d1_h[ki] + f_h[ki]) / n)
        for src in (ki, ki + 1):
            cols = lay.ucol(src[:, None, None], np.arange(nu)[None, None, :])
            tr.add(rl[:, :, None], cols, np.broadcast_to(quarter, (n - 1, 2, nu)))
        vk = lay.velocities(v)[ki]
        d1mk = mdl.mass_matrix_derivatives(q[ki], 1)
        tr.add(
            rl[:, :, None],
            lay.qcol(ki[:, None, None], c2[None, None, :]),
            np.einsum("kcja,kj->kca", d1mk, vk),
        )
        tr.add(
            rl[:, :, None],
            lay.vcol(ki[:, None, None], c2[None, None, :]),
            mdl.mass_matrix(q[ki]),
        )


def boundary_jacobian(lay: GaitLayout, v: dict[str, Any], tr: Triplets) -> None:
    """Guard, reset, step-length and impact-rate rows (row groups 4, 6, 7, 8), all at
    ``q_N, dq(T)``."""
    q = v["q"]
    n = lay.intervals
    c2 = np.arange(2)
    # -- guard, reset, length, rate
    qn, vt = q[-1], v["end_velocity"]
    qn_cols = lay.qcol(n, c2)
    tr.add(lay.row("guard"), qn_cols, 1.0)
    rq = lay.row("reset_q", c2)
    tr.add(rq, lay.qcol(0, c2), 1.0)
    tr.add(rq[:, None], qn_cols[None, :], -LEG_SWAP)
    pm, dp, _ = impact_velocity_matrix_derivatives(lay.params, qn)
    sdel = math.sin(qn[0] - qn[1])
    dc = np.array([-sdel, sdel])
    rv = lay.row("reset_dq", c2)
    tr.add(rv, lay.col("start_velocity", c2), 1.0)
    tr.add(rv[:, None], qn_cols[None, :], -np.outer(dp @ vt, dc))
    tr.add(rv[:, None], lay.col("end_velocity", c2)[None, :], -pm)
    tr.add(lay.row("length"), qn_cols, ground_distance_gradient(lay.params, qn))
    tr.add(lay.row("length"), lay.col("step_length"), -1.0)
    tr.add(lay.row("rate"), qn_cols, swing_foot_height_hessian_diagonal(lay.params, qn) * vt)
    tr.add(lay.row("rate"), lay.col("end_velocity", c2), swing_foot_height_gradient(lay.params, qn))
    tr.add(lay.row("rate"), lay.col("impact_rate"), -1.0)


def clearance_jacobian(lay: GaitLayout, v: dict[str, Any], tr: Triplets) -> None:
    """Clearance rows ``H(q_k) - s_k = 0`` (row group 9, with a scuff allowance only)."""
    q = v["q"]
    n = lay.intervals
    c2 = np.arange(2)
    if lay.scuff:
        ki = np.arange(1, n)
        rc = lay.row("clearance", ki - 1)
        tr.add(
            rc[:, None],
            lay.qcol(ki[:, None], c2[None, :]),
            swing_foot_height_gradient(lay.params, q[1:-1]),
        )
        tr.add(rc, lay.col("clearance", ki - 1), -1.0)


def dynamics_hessian(lay: GaitLayout, v: dict[str, Any], lam: Array, tr: Triplets) -> SlotHessians:
    """``lam^T c`` of row group 1: slot Hessians of ``(q_j, q_j+1)``, time-step terms,
    force/time coupling and the boundary momenta ``lam . M(q) v``."""
    q = v["q"]
    n = lay.intervals
    nu = lay.n_u
    h = v["step_time"] / n
    mdl = lay.model
    b = lay.B
    j = np.arange(n)
    c2 = np.arange(2)
    ln = lam[lay.row_slices["dynamics"]].reshape(n + 1, 2)
    mu1, mu2 = ln[:-1], ln[1:]
    # -- dynamics: slot Hessians (q_j, q_j+1), time-step terms, force/time coupling
    h1, h2 = dm.slot_derivative_hessians(mdl, q[:-1], q[1:], h)
    _, _, d1_hx, d2_hx, d1_hh, d2_hh = slot_time_step_derivatives(mdl, q[:-1], q[1:], h)
    xcol = lay.slot_columns()
    hxx = np.einsum("jc,jcab->jab", mu1, h1) + np.einsum("jc,jcab->jab", mu2, h2)
    tr.add(xcol[:, :, None], xcol[:, None, :], hxx)
    hxt = (np.einsum("jc,jca->ja", mu1, d1_hx) + np.einsum("jc,jca->ja", mu2, d2_hx)) / n
    tcol = lay.col("step_time")
    tr.add(xcol, tcol, hxt, sym=True)
    htt = float(np.sum(mu1 * d1_hh) + np.sum(mu2 * d2_hh)) / (n * n)
    tr.add(tcol, tcol, htt)
    htu = 0.25 * (mu1 + mu2) @ b / n  # (n, nu)
    for src in (j, j + 1):
        tr.add(tcol, lay.ucol(src[:, None], np.arange(nu)[None, :]), htu, sym=True)
    # boundary momenta: lam . M(q) v
    d1m0 = mdl.mass_matrix_derivatives(q[0], 1)
    d2m0 = mdl.mass_matrix_derivatives(q[0], 2)
    d1mn = mdl.mass_matrix_derivatives(q[-1], 1)
    d2mn = mdl.mass_matrix_derivatives(q[-1], 2)
    l0, lnn = ln[0], ln[-1]
    q0c, qnc = lay.qcol(0, c2), lay.qcol(n, c2)
    tr.add(q0c[:, None], q0c[None, :], np.einsum("c,cjab,j->ab", l0, d2m0, v["start_velocity"]))
    tr.add(
        q0c[:, None], lay.col("start_velocity", c2)[None, :], np.einsum("c,cja->aj", l0, d1m0), True
    )
    tr.add(qnc[:, None], qnc[None, :], -np.einsum("c,cjab,j->ab", lnn, d2mn, v["end_velocity"]))
    tr.add(
        qnc[:, None], lay.col("end_velocity", c2)[None, :], -np.einsum("c,cja->aj", lnn, d1mn), True
    )
    return SlotHessians(xcol, h1, d1_hx, d1_hh)


def work_hessian(lay: GaitLayout, v: dict[str, Any], lam: Array, tr: Triplets) -> None:
    """``lam^T c`` of the work-split rows (row group 3): trilinear in ``T``, the velocities and
    the inputs (endpoint power) or bilinear in ``q`` and ``u`` (interval work)."""
    n = lay.intervals
    nu = lay.n_u
    h = v["step_time"] / n
    b = lay.B
    j = np.arange(n)
    c2 = np.arange(2)
    tcol = lay.col("step_time")
    mw = lam[lay.row_slices["work"]]
    if lay.endpoint_power and lay.per_actuator:
        # -- per input: mu_ksi (T/2N) (B^T dq_{k+s})_i (u_k,i + u_k+1,i)/2, trilinear
        mu3 = mw.reshape(n, 2, nu)
        ia = np.arange(nu)
        nodes = j[:, None] + np.arange(2)[None, :]
        btv = lay.velocities(v)[nodes] @ b  # (n, 2, nu)
        ubar = 0.5 * (v["u"][:-1] + v["u"][1:])
        vc4 = lay.vcol(nodes[:, :, None, None], c2[None, None, None, :])  # (n, 2, 1, 2)
        tr.add(tcol, vc4, (0.5 / n) * mu3[..., None] * b.T[None, None] * ubar[:, None, :, None],
               sym=True)  # fmt: skip
        for src in (j, j + 1):
            tr.add(tcol, lay.ucol(src[:, None, None], ia[None, None, :]),
                   (0.25 / n) * mu3 * btv, sym=True)  # fmt: skip
            tr.add(
                vc4,
                lay.ucol(src[:, None, None, None], ia[None, None, :, None]),
                0.25 * h * mu3[..., None] * b.T[None, None, :, :],
                sym=True,
            )
    elif lay.endpoint_power:
        # -- power split: mu_ks (T/2N) dq_{k+s}^T B (u_k + u_k+1)/2, trilinear
        mu = mw.reshape(n, 2)
        nodes = j[:, None] + np.arange(2)[None, :]
        vel = lay.velocities(v)[nodes]  # (n, 2, 2)
        bu = 0.5 * (v["u"][:-1] + v["u"][1:]) @ b.T
        vc = lay.vcol(nodes[:, :, None], c2[None, None, :])  # (n, 2, 2)
        tr.add(tcol, vc, (0.5 / n) * mu[:, :, None] * bu[:, None, :], sym=True)
        for src in (j, j + 1):
            ucols = lay.ucol(src[:, None, None], np.arange(nu)[None, None, :])
            tr.add(tcol, ucols, (0.25 / n) * mu[:, :, None] * (vel @ b), sym=True)
            tr.add(
                vc[:, :, :, None],
                lay.ucol(src[:, None, None, None], np.arange(nu)[None, None, None, :]),
                0.25 * h * mu[:, :, None, None] * b[None, None, :, :],
                sym=True,
            )
    else:
        # -- work split: mu_k (q_k+1 - q_k)^T B (u_k + u_k+1)/2
        half_b = 0.5 * mw[:, None, None] * b[None, :, :]  # (n, 2, nu)
        for qn_, sgn in ((j, -1.0), (j + 1, 1.0)):
            for un_ in (j, j + 1):
                tr.add(
                    lay.qcol(qn_[:, None, None], c2[None, :, None]),
                    lay.ucol(un_[:, None, None], np.arange(nu)[None, None, :]),
                    sgn * half_b,
                    sym=True,
                )


def legendre_hessian(
    lay: GaitLayout, v: dict[str, Any], lam: Array, slots: SlotHessians, tr: Triplets
) -> None:
    """``lam^T c`` of the interior Legendre rows (row group 10, endpoint power only), from the
    slot Hessians of :func:`dynamics_hessian`."""
    q = v["q"]
    n = lay.intervals
    nu = lay.n_u
    mdl = lay.model
    b = lay.B
    c2 = np.arange(2)
    tcol = lay.col("step_time")
    xcol, h1, d1_hx, d1_hh = slots
    if lay.endpoint_power:
        # -- interior Legendre rows: as the start row, at every interior node
        ki = np.arange(1, n)
        ll = lam[lay.row_slices["legendre"]].reshape(n - 1, 2)
        xk = xcol[ki]
        tr.add(xk[:, :, None], xk[:, None, :], np.einsum("kc,kcab->kab", ll, h1[ki]))
        tr.add(xk, tcol, np.einsum("kc,kca->ka", ll, d1_hx[ki]) / n, sym=True)
        tr.add(tcol, tcol, float(np.sum(ll * d1_hh[ki])) / (n * n))
        for src in (ki, ki + 1):
            ucols = lay.ucol(src[:, None], np.arange(nu)[None, :])
            tr.add(tcol, ucols, 0.25 * ll @ b / n, sym=True)
        vk = lay.velocities(v)[ki]
        qk = lay.qcol(ki[:, None], c2[None, :])
        d1mk = mdl.mass_matrix_derivatives(q[ki], 1)
        d2mk = mdl.mass_matrix_derivatives(q[ki], 2)
        tr.add(qk[:, :, None], qk[:, None, :], np.einsum("kc,kcjab,kj->kab", ll, d2mk, vk))
        tr.add(
            qk[:, :, None],
            lay.vcol(ki[:, None], c2[None, :])[:, None, :],
            np.einsum("kc,kcja->kaj", ll, d1mk),
            sym=True,
        )


def boundary_hessian(lay: GaitLayout, v: dict[str, Any], lam: Array, tr: Triplets) -> None:
    """``lam^T c`` of the reset-velocity, step-length and impact-rate rows (all at ``q_N,
    dq(T)``; the guard and the position reset are linear)."""
    q = v["q"]
    n = lay.intervals
    c2 = np.arange(2)
    qnc = lay.qcol(n, c2)
    # -- reset velocity, length, rate (all at q_N, dq(T)); the guard row is linear
    qn, vt = q[-1], v["end_velocity"]
    m_len = lam[lay.row_slices["length"]][0]
    m_rate = lam[lay.row_slices["rate"]][0]
    diag = m_len * ground_distance_hessian_diagonal(lay.params, qn) + m_rate * (
        swing_foot_height_third_diagonal(lay.params, qn) * vt
    )
    tr.add(qnc, qnc, diag)
    tr.add(
        qnc,
        lay.col("end_velocity", c2),
        m_rate * swing_foot_height_hessian_diagonal(lay.params, qn),
        sym=True,
    )
    mv = lam[lay.row_slices["reset_dq"]]
    _, dp, d2p = impact_velocity_matrix_derivatives(lay.params, qn)
    delta = qn[0] - qn[1]
    dc = np.array([-math.sin(delta), math.sin(delta)])
    d2c = -math.cos(delta) * np.array([[1.0, -1.0], [-1.0, 1.0]])
    phi1 = float(mv @ dp @ vt)
    phi2 = float(mv @ d2p @ vt)
    tr.add(qnc[:, None], qnc[None, :], -(phi2 * np.outer(dc, dc) + phi1 * d2c))
    tr.add(qnc[:, None], lay.col("end_velocity", c2)[None, :], -np.outer(dc, mv @ dp), sym=True)


def clearance_hessian(lay: GaitLayout, v: dict[str, Any], lam: Array, tr: Triplets) -> None:
    """``lam^T c`` of the clearance rows (row group 9, with a scuff allowance only)."""
    q = v["q"]
    n = lay.intervals
    c2 = np.arange(2)
    if lay.scuff:
        ki = np.arange(1, n)
        mc = lam[lay.row_slices["clearance"]]
        tr.add(lay.qcol(ki[:, None], c2[None, :]), lay.qcol(ki[:, None], c2[None, :]),
               mc[:, None] * swing_foot_height_hessian_diagonal(lay.params, q[1:-1]))  # fmt: skip


def objective_hessian(lay: GaitLayout, v: dict[str, Any], obj_factor: float, tr: Triplets) -> None:
    """``obj_factor d^2 eta``, ``eta = S / (W d(q_N))``, ``S = sum (e^+ + e^-)``: the cross term
    ``-grad d / (W d^2)`` between the work slacks and ``q_N``, and the ``q_N`` block."""
    q = v["q"]
    n = lay.intervals
    c2 = np.arange(2)
    qnc = lay.qcol(n, c2)
    qn = q[-1]
    # -- objective: obj_factor * S / (W d(q_N))
    d = float(ground_distance(lay.params, qn))
    s = float(np.sum(v["work_positive"]) + np.sum(v["work_negative"]))
    gd = ground_distance_gradient(lay.params, qn)
    w = lay.weight
    wcols = lay.flat_columns
    cross = -obj_factor / (w * d * d)
    tr.add(wcols[:, None], qnc[None, :], cross * gd[None, :], sym=True)
    hqq = (
        obj_factor
        * s
        / w
        * (
            2.0 * np.outer(gd, gd) / d**3
            - np.diag(ground_distance_hessian_diagonal(lay.params, qn)) / d**2
        )
    )
    tr.add(qnc[:, None], qnc[None, :], hqq)
