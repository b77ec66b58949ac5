r"""The one-shot periodic-gait NLP written once more in CasADi, for IPOPT with CasADi's AD.

The NLP of :class:`compass_dmoc.ocp.periodic_gait.PeriodicGaitProblem` (its rows are listed in
:mod:`compass_dmoc.ocp.periodic_gait`), rebuilt from the physics rather than from our code, so
that an agreement of the two is a check of both:

* the Lagrangian ``L = T - V`` of the general compass from its bodies: stance-leg centre
  of mass at ``a`` from the stance foot, hip point mass ``M`` at ``l``, swing-leg centre
  of mass ``b = l - a`` below the hip, each leg with inertia ``I_c`` about its centre of
  mass; ``M(q) = d^2 T / d dq^2`` and all derivatives by CasADi's AD;
* the midpoint discrete Lagrangian ``L_d = h L((q_k + q_k+1)/2, (q_k+1 - q_k)/h)``,
  ``h = T/N`` a variable, the discrete forces ``u_k^- = u_k^+ = (h/4) B (u_k + u_k+1)``,
  ``B`` the transpose of ``d phi / d theta`` (joint angles ``phi = (th_s, th_ns - th_s)``:
  ankle, hip) and the forced DEL and boundary Legendre rows;
* the plastic impact from the impulse balance in extended coordinates (stance-foot
  position and both angles): ``M_e (dq_e^+ - dq_e^-) = J^T Lambda``, ``J dq_e^+ = 0``
  with ``J`` the Jacobian of the impacting foot, then the leg swap (not our
  angular-momentum closed form);
* foot height ``H`` and step length ``d`` as the swing foot's coordinates normal and
  along the ground of slope ``gamma``; the impact rate ``dH/dq dq(T)`` by AD;
* the eta objective ``sum (e^+ + e^-) / (W d(q_N))``, ``W = (M + 2 m) g``, with the work
  split of the configured quadrature (endpoint power: the trapezoid ``(h/2) dq_{k+s}^T B
  ubar_k`` at both ends of each interval, per input with ``work_per_actuator``; interval
  work ``(q_k+1 - q_k)^T B ubar_k``);
* the variable bounds of :class:`~compass_dmoc.ocp.settings.GaitBounds` and the linear
  rows (torque limits on the interval averages, the foot-clearance half-planes about the
  crossing node, or the nonlinear clearance rows with a scuff allowance).

Variables and rows are laid out as in our problem's docstring (so that one vector is a
point of both). The NLP is built on the scaled variables ``y = z / s`` with the objective
times ``objective_scale``, as :func:`compass_dmoc.design.nlp.solve_nlp` gives it to our
SQP. Benchmark peer only (``bench/gait_solvers.py``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from compass_dmoc.ocp import GaitSettings

Array = NDArray[Any]

#: Row groups of the equality constraints, in our problem's order.
EQUALITY_GROUPS: tuple[str, ...] = (
    "dynamics",
    "gauge",
    "work",
    "guard",
    "reset_q",
    "reset_dq",
    "length",
    "rate",
    "clearance",
    "legendre",
)


def _rot(theta: Any) -> Any:
    """Unit vector along a leg from its foot to the hip, at ``theta`` from the vertical
    (``theta > 0``: the hip behind the foot): ``(-sin theta, cos theta)``."""
    return ca.vertcat(-ca.sin(theta), ca.cos(theta))


class _Compass:
    """Kinematics, Lagrangian and impact of the general compass, symbolic."""

    def __init__(self, settings: GaitSettings) -> None:
        if settings.actuation not in ("full", "under"):
            raise ValueError(f"actuation must be 'full' or 'under', got {settings.actuation!r}")
        p = settings.params
        m, mh, lg, g = p.mass_leg, p.mass_hip, p.leg_length, p.gravity
        a = p.com_from_foot
        b = lg - a
        ic = p.leg_inertia
        q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
        foot = ca.SX.sym("foot", 2)  # stance-foot position (extended coordinates)
        qe, dqe = ca.vertcat(foot, q), ca.SX.sym("dqe", 4)
        stance_com = foot + a * _rot(q[0])
        hip = foot + lg * _rot(q[0])
        swing_com = hip - b * _rot(q[1])
        swing_foot = hip - lg * _rot(q[1])
        bodies = ((m, stance_com), (mh, hip), (m, swing_com))

        def kinetic(vel: Any) -> Any:
            out = 0.5 * ic * (vel[2] ** 2 + vel[3] ** 2)
            for mass, pos in bodies:
                v = ca.jtimes(pos, qe, vel)
                out += 0.5 * mass * ca.dot(v, v)
            return out

        dqe_fixed = ca.vertcat(0.0, 0.0, dq)  # stance foot on the ground
        t_kin = ca.substitute(kinetic(dqe_fixed), foot, ca.DM.zeros(2))
        potential = ca.substitute(
            sum(mass * g * pos[1] for mass, pos in bodies), foot, ca.DM.zeros(2)
        )
        mass_matrix = ca.hessian(t_kin, dq)[0]
        self.lagrangian = ca.Function("L", [q, dq], [t_kin - potential])
        self.mass_matrix = ca.Function("M", [q], [ca.substitute(mass_matrix, dq, 0)])
        # impact: extended mass matrix, impulse at the swing foot, which then sticks
        m_e = ca.hessian(kinetic(dqe), dqe)[0]
        jac = ca.jacobian(swing_foot, qe)
        kkt = ca.vertcat(ca.horzcat(m_e, -jac.T), ca.horzcat(jac, ca.SX.zeros(2, 2)))
        post = ca.solve(kkt, ca.vertcat(m_e @ dqe_fixed, 0.0, 0.0))
        swap = ca.DM([[0.0, 1.0], [1.0, 0.0]])
        reset_velocity = swap @ post[2:4]
        self.reset_velocity = ca.Function(
            "reset", [q, dq], [ca.substitute(reset_velocity, foot, ca.DM.zeros(2))]
        )
        # swing foot along and normal to the ground of slope gamma (downhill toward +x)
        s = p.slope
        rel = ca.substitute(swing_foot - foot, foot, ca.DM.zeros(2))
        along, normal = ca.DM([np.cos(s), -np.sin(s)]), ca.DM([np.sin(s), np.cos(s)])
        self.height = ca.Function("H", [q], [ca.dot(rel, normal)])
        self.distance = ca.Function("d", [q], [ca.dot(rel, along)])
        self.height_gradient = ca.Function("dH", [q], [ca.gradient(ca.dot(rel, normal), q)])
        # input map: virtual work of the joint torques, phi = (th_s, th_ns - th_s)
        joints = ca.jacobian(ca.vertcat(q[0], q[1] - q[0]), q)
        b_full = np.asarray(ca.DM(ca.evalf(joints.T)))
        self.B = b_full if settings.actuation == "full" else b_full[:, 1:]
        self.weight = (mh + 2.0 * m) * g
        qa, qb, h = ca.SX.sym("qa", 2), ca.SX.sym("qb", 2), ca.SX.sym("h")
        ld = h * self.lagrangian((qa + qb) / 2, (qb - qa) / h)
        self.d1 = ca.Function("D1", [qa, qb, h], [ca.gradient(ld, qa)])
        self.d2 = ca.Function("D2", [qa, qb, h], [ca.gradient(ld, qb)])


@dataclass
class CasadiGaitNLP:
    """The gait NLP in CasADi (scaled variables ``y = z / scales``).

    Attributes
    ----------
    y : SX (n,) the NLP's variables; z : SX (n,) ``scales * y``, our problem's variables
    objective : SX, ``objective_scale * eta(z)``; eta : SX, eta(z)
    equalities : dict group -> SX rows (:data:`EQUALITY_GROUPS`)
    inequalities : SX rows ``l <= g_in <= u`` (torque limits, clearance half-planes)
    lbx, ubx : (n,) bounds of ``z`` (not scaled); lbg_in, ubg_in : bounds of ``inequalities``
    scales : (n,); objective_scale : float; build_time_s : s
    """

    y: Any
    z: Any
    objective: Any
    eta: Any
    equalities: dict[str, Any]
    inequalities: Any
    lbx: Array
    ubx: Array
    lbg_in: Array
    ubg_in: Array
    scales: Array
    objective_scale: float
    build_time_s: float
    _functions: dict[str, ca.Function] | None = field(default=None, init=False, repr=False)

    @property
    def g(self) -> Any:
        """All rows: the equalities in group order, then the inequalities."""
        return ca.vertcat(*(self.equalities[k] for k in EQUALITY_GROUPS), self.inequalities)

    @property
    def n_equalities(self) -> int:
        return int(sum(self.equalities[k].numel() for k in EQUALITY_GROUPS))

    def functions(self) -> dict[str, ca.Function]:
        """Numerical functions of ``z`` (not scaled): ``eta``, each equality group, the
        inequality rows, the equality Jacobian ``dc/dz`` and ``d^2/dz^2 [sigma eta + lam^T
        c]``; built once."""
        if self._functions is not None:
            return self._functions
        c = ca.vertcat(*(self.equalities[k] for k in EQUALITY_GROUPS))
        zs = ca.SX.sym("z", self.z.numel())
        lam = ca.SX.sym("lam", c.numel())
        sigma = ca.SX.sym("sigma")
        y_of_z = zs * ca.DM(1.0 / self.scales)

        def of_z(expr: Any) -> Any:
            return ca.substitute(expr, self.y, y_of_z)

        c_z = of_z(c)
        eta_z = of_z(self.eta)
        out = {
            "eta": ca.Function("eta", [zs], [eta_z]),
            "inequalities": ca.Function("g_in", [zs], [of_z(self.inequalities)]),
            "jacobian": ca.Function("eq_jacobian", [zs], [ca.jacobian(c_z, zs)]),
            "hessian": ca.Function(
                "lagrangian_hessian",
                [zs, lam, sigma],
                [ca.hessian(sigma * eta_z + ca.dot(lam, c_z), zs)[0]],
            ),
        }
        for k in EQUALITY_GROUPS:
            out[k] = ca.Function(k, [zs], [of_z(self.equalities[k])])
        self._functions = out
        return out


def build_gait_nlp(
    settings: GaitSettings,
    crossing_node: int,
    scales: Array | None = None,
    objective_scale: float = 1.0,
) -> CasadiGaitNLP:
    """Build the one-shot gait NLP of ``settings`` (analytic compass, ``settings.model`` must
    be None) around the clearance crossing node ``crossing_node`` (nodes ``1..k_c`` before
    the legs pass, ``k_c+1..N-1`` after), in the variables ``y = z / scales``."""
    if settings.model is not None:
        raise ValueError("the CasADi gait NLP models the analytic compass only (model=None)")
    settings.check()
    t0 = time.perf_counter()
    cm = _Compass(settings)
    bnd, p = settings.bounds, settings.params
    n = int(settings.intervals)
    b = cm.B
    nu = b.shape[1]
    endpoint = settings.cost_quadrature == "endpoint-power"
    per_actuator = bool(settings.work_per_actuator)
    scuff = bool(bnd.foot_clearance) and bnd.scuff_depth > 0.0
    n_w = (2 * n * (nu if per_actuator else 1)) if endpoint else n
    sizes = {
        "q": 2 * (n + 1),
        "u": nu * (n + 1),
        "v0": 2,
        "vT": 2,
        "T": 1,
        "ep": n_w,
        "em": n_w,
        "sd": 1,
        "sr": 1,
        "sc": n - 1 if scuff else 0,
        "vn": 2 * (n - 1) if endpoint else 0,
    }
    n_var = sum(sizes.values())
    s = np.ones(n_var) if scales is None else np.asarray(scales, dtype=float)
    if s.shape != (n_var,):
        raise ValueError(f"scales must have shape ({n_var},), got {s.shape}")
    y = ca.SX.sym("y", n_var)
    z = y * ca.DM(s)
    blocks: dict[str, Any] = {}
    lo, hi = {}, {}
    o = 0
    for name, size in sizes.items():
        blocks[name] = z[o : o + size]
        lo[name], hi[name] = np.full(size, -np.inf), np.full(size, np.inf)
        o += size
    q = [blocks["q"][2 * k : 2 * k + 2] for k in range(n + 1)]
    u = [blocks["u"][nu * k : nu * k + nu] for k in range(n + 1)]
    v0, vt, t_step = blocks["v0"], blocks["vT"], blocks["T"]
    h = t_step / n
    ubar = [(u[k] + u[k + 1]) / 2 for k in range(n)]
    force = [h / 2 * (ca.DM(b) @ ubar[k]) for k in range(n)]  # (h/4) B (u_k + u_k+1)
    d1 = [cm.d1(q[k], q[k + 1], h) for k in range(n)]
    d2 = [cm.d2(q[k], q[k + 1], h) for k in range(n)]
    dyn = [cm.mass_matrix(q[0]) @ v0 + d1[0] + force[0]]
    dyn += [d2[k - 1] + d1[k] + force[k - 1] + force[k] for k in range(1, n)]
    dyn.append(-cm.mass_matrix(q[n]) @ vt + d2[n - 1] + force[n - 1])
    eq: dict[str, Any] = {"dynamics": ca.vertcat(*dyn)}
    eq["gauge"] = sum(((-1.0) ** k) * u[k] for k in range(n + 1))
    ep, em = blocks["ep"], blocks["em"]
    if endpoint:
        vn = blocks["vn"]
        vel = [v0] + [vn[2 * (k - 1) : 2 * k] for k in range(1, n)] + [vt]
        halves = []
        for k in range(n):
            for side in (0, 1):
                btv = ca.DM(b).T @ vel[k + side]
                share = (h / 2) * btv * ubar[k]
                halves.append(share if per_actuator else ca.sum1(share))
        work = ca.vertcat(*halves)
        eq["legendre"] = ca.vertcat(
            *(cm.mass_matrix(q[k]) @ vel[k] + d1[k] + force[k] for k in range(1, n))
        )
    else:
        work = ca.vertcat(*((q[k + 1] - q[k]).T @ ca.DM(b) @ ubar[k] for k in range(n)))
        eq["legendre"] = ca.SX(0, 1)
    eq["work"] = work - ep + em
    qn = q[n]
    eq["guard"] = qn[0] + qn[1] + 2.0 * p.slope
    eq["reset_q"] = q[0] - ca.vertcat(qn[1], qn[0])
    eq["reset_dq"] = v0 - cm.reset_velocity(qn, vt)
    eq["length"] = cm.distance(qn) - blocks["sd"]
    eq["rate"] = ca.dot(cm.height_gradient(qn), vt) - blocks["sr"]
    if scuff:
        sc = blocks["sc"]
        eq["clearance"] = ca.vertcat(*(cm.height(q[k]) - sc[k - 1] for k in range(1, n)))
    else:
        eq["clearance"] = ca.SX(0, 1)
    eta = ca.sum1(ep + em) / (cm.weight * cm.distance(qn))
    # bounds (GaitBounds)
    lo["q"][:], hi["q"][:] = -bnd.max_angle, bnd.max_angle
    for name in ("v0", "vT"):
        lo[name][:], hi[name][:] = -bnd.max_rate, bnd.max_rate
    lo["T"][:], hi["T"][:] = bnd.min_step_time, bnd.max_step_time
    lo["ep"][:] = 0.0
    lo["em"][:] = 0.0
    lo["sd"][:], hi["sd"][:] = bnd.min_step_length, bnd.max_step_length
    hi["sr"][:] = -bnd.min_impact_rate
    lo["sc"][:] = -bnd.scuff_depth
    # linear rows: torque limits on the interval averages, then the clearance half-planes
    lims = np.full(nu, np.inf if bnd.torque_limit is None else bnd.torque_limit)
    if bnd.ankle_torque_limit is not None and settings.actuation == "full":
        lims[0] = min(lims[0], bnd.ankle_torque_limit)
    g_in, lg_in, ug_in = [], [], []
    if np.any(np.isfinite(lims)):
        for k in range(n):
            g_in.append(ubar[k])
            lg_in.append(-lims)
            ug_in.append(lims)
    if bnd.foot_clearance and not scuff:
        for k in range(1, n):
            before = k <= crossing_node
            g_in.append(ca.vertcat(q[k][0] - q[k][1], q[k][0] + q[k][1]))
            off = -2.0 * p.slope
            lg_in.append(np.array([0.0, -np.inf]) if before else np.array([-np.inf, off]))
            ug_in.append(np.array([np.inf, off]) if before else np.array([0.0, np.inf]))
    ineq = ca.vertcat(*g_in) if g_in else ca.SX(0, 1)
    return CasadiGaitNLP(
        y=y,
        z=z,
        objective=objective_scale * eta,
        eta=eta,
        equalities=eq,
        inequalities=ineq,
        lbx=np.concatenate([lo[k] for k in sizes]),
        ubx=np.concatenate([hi[k] for k in sizes]),
        lbg_in=np.concatenate(lg_in) if lg_in else np.zeros(0),
        ubg_in=np.concatenate(ug_in) if ug_in else np.zeros(0),
        scales=s,
        objective_scale=float(objective_scale),
        build_time_s=time.perf_counter() - t0,
    )


@dataclass
class CasadiSolve:
    """IPOPT's answer through CasADi (``z`` not scaled)."""

    status: str
    success: bool
    iterations: int
    z: Array
    solve_time_s: float
    build_time_s: float


class CasadiIpopt:
    """IPOPT (CasADi's build) on a :class:`CasadiGaitNLP`: built once, solved per call."""

    def __init__(self, nlp: CasadiGaitNLP, ipopt_options: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        self.nlp = nlp
        opts: dict[str, Any] = {"print_time": 0, "ipopt.sb": "yes", "ipopt.print_level": 0}
        opts.update({f"ipopt.{k}": v for k, v in ipopt_options.items()})
        self.solver = ca.nlpsol("gait", "ipopt", {"x": nlp.y, "f": nlp.objective, "g": nlp.g}, opts)
        m_eq = nlp.n_equalities
        self.lbg = np.concatenate([np.zeros(m_eq), nlp.lbg_in])
        self.ubg = np.concatenate([np.zeros(m_eq), nlp.ubg_in])
        self.build_time_s = nlp.build_time_s + time.perf_counter() - t0

    def solve(self, z0: Array) -> CasadiSolve:
        """IPOPT from ``z0`` (our variables; clipped into the bounds, then scaled)."""
        s = self.nlp.scales
        y0 = np.clip(z0, self.nlp.lbx, self.nlp.ubx) / s
        t0 = time.perf_counter()
        sol = self.solver(
            x0=y0, lbx=self.nlp.lbx / s, ubx=self.nlp.ubx / s, lbg=self.lbg, ubg=self.ubg
        )
        wall = time.perf_counter() - t0
        stats = self.solver.stats()
        return CasadiSolve(
            status=str(stats["return_status"]),
            success=bool(stats["success"]),
            iterations=int(stats["iter_count"]),
            z=np.asarray(sol["x"]).ravel() * s,
            solve_time_s=wall,
            build_time_s=self.build_time_s,
        )


def compare_with(problem: Any, nlp: CasadiGaitNLP, points: list[Array]) -> dict[str, float]:
    """Largest differences between ``problem`` (ours) and ``nlp`` at ``points`` (our
    variables): eta, each equality group, the linear rows (``C z`` inside the same bounds),
    the variable bounds, the equality Jacobian and the Lagrangian Hessian (random
    multipliers), each relative to ``max(1, |ours|)`` of that quantity."""
    fn = nlp.functions()
    rng = np.random.default_rng(0)
    out: dict[str, float] = {}

    def put(key: str, ours: Array, theirs: Array) -> None:
        a, b = np.asarray(ours, dtype=float), np.asarray(theirs, dtype=float)
        if a.shape != b.shape:
            raise ValueError(f"{key}: shapes differ, ours {a.shape}, CasADi {b.shape}")
        scale = max(1.0, float(np.max(np.abs(a), initial=0.0)))
        diff = float(np.max(np.abs(a - b), initial=0.0)) / scale
        out[key] = max(out.get(key, 0.0), diff)

    def put_bounds(key: str, ours: Array, theirs: Array) -> None:
        a, b = np.asarray(ours, dtype=float), np.asarray(theirs, dtype=float)
        if a.shape != b.shape or not np.array_equal(np.isfinite(a), np.isfinite(b)):
            out[key] = np.inf
            return
        fin = np.isfinite(a)
        put(key, a[fin], b[fin])
        put(key, np.sign(a[~fin]), np.sign(b[~fin]))

    lb, ub = problem.bounds()
    put_bounds("lower_bounds", lb, nlp.lbx)
    put_bounds("upper_bounds", ub, nlp.ubx)
    lin = problem.linear_inequalities()
    if lin is not None:
        put_bounds("linear_lower", lin[1], nlp.lbg_in)
        put_bounds("linear_upper", lin[2], nlp.ubg_in)
    for z in points:
        c = problem.constraints(z)
        put("eta", [problem.objective(z)], [float(fn["eta"](z))])
        for k in EQUALITY_GROUPS:
            sl = problem.row_slices[k]
            put(k, c[sl], np.asarray(fn[k](z)).ravel())
        if lin is not None:
            put("linear_rows", lin[0] @ z, np.asarray(fn["inequalities"](z)).ravel())
        put("jacobian", problem.jacobian(z).toarray(), np.asarray(fn["jacobian"](z)))
        lam = rng.standard_normal(problem.n_equalities)
        sigma = 1.7
        ours = problem.lagrangian_hessian(z, lam, obj_factor=sigma).toarray()
        put("hessian", ours, np.asarray(fn["hessian"](z, lam, sigma)))
    return out
