r"""A compass-walker URDF through Pinocchio, in the absolute angles of the general compass.

:class:`PinocchioCompassModel` evaluates the Lagrangian ``L = 1/2 dq^T M(q) dq - V(q)`` of
a URDF (the generated one of :mod:`compass_dmoc.model.urdf`, or the user's,
:func:`load_compass_urdf`) with Pinocchio (``crba``, ``computeGeneralizedGravity``,
``aba``, ``impulseDynamics``), mapped from joint coordinates by the identified affine joint
map ``theta = A phi + theta_0`` (:mod:`compass_dmoc.model.loading`), and checks it at load
time against the general compass identified in the same URDF
(:class:`~compass_dmoc.model.analytic.AnalyticCompassModel`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ..conventions import LEG_SWAP
from ..parameters import CompassParameters, ParameterError
from .analytic import AnalyticCompassModel, as_configuration
from .loading import (
    URDFModelError,
    build_models,
    identify_compass,
    read_urdf_text,
    urdf_sha256,
)
from .urdf import compass_urdf

Array = NDArray[Any]


def _relative_gap(a: ArrayLike, b: ArrayLike, scale: float) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale


class PinocchioCompassModel:
    r"""A compass-walker URDF through Pinocchio, in absolute angles.

    Parameters
    ----------
    params : CompassParameters, optional
        Generate the URDF from these (:func:`~compass_dmoc.model.urdf.compass_urdf`; default:
        the paper's robot); gravity and slope come from them.
    urdf : str or Path, optional
        Instead, the user's URDF (a path, or the XML text); see
        :mod:`compass_dmoc.model.loading` for what is accepted. Not with ``params``.
    ankle_joint, hip_joint, foot_frame : str, optional
        Names, when the URDF's chain does not tell them (they are checked when given).
    gravity : m/s^2, slope : rad
        With ``urdf`` (default 9.8 and 0): ``model.gravity = -g e_z`` (Pinocchio's default
        is 9.81) and the ground's slope.

    Attributes
    ----------
    params : CompassParameters
        The general compass identified from the loaded model (for ``params=``: those).
    urdf : str
        The URDF text. ``identity`` : dict naming the robot (generator parameters or the
        text's SHA-256, joints, foot frame, gravity, slope), for results to record.
    joint_map : :class:`~compass_dmoc.model.loading.JointMap`
        ``theta = A phi + theta_0``; ``M(q) = A^{-T} M_joint A^{-1}``,
        ``N(q) = A^{-T} g_joint``, ``C(q, dq) dq = A^{-T} (C_joint dphi)``.

    Notes
    -----
    Which route computes what:

    * Pinocchio on the loaded URDF: ``M`` (``crba``), ``C`` (``computeCoriolisMatrix``),
      ``N`` (``computeGeneralizedGravity``), the energies, ``ddq`` (``aba``) and its first
      derivatives (``computeABADerivatives``), ``dM/dq`` (``computeRNEADerivatives``),
      ``dN/dq`` (``computeGeneralizedGravityDerivatives``), the impact map
      (``impulseDynamics`` on the free-base model), the swing-foot and hip placements
      (frame and joint placements).
    * The general compass identified from the loaded model (:attr:`twin`, and
      :attr:`params` for whatever takes parameters): what Pinocchio's Python bindings do
      not offer -- ``d^2M/dq^2``, ``d^3M/dq^3``, ``d^2N/dq^2`` (:meth:`mass_matrix_derivatives`,
      :meth:`gravity_hessian`) and the impact map's Jacobian
      (:func:`~compass_dmoc.hybrid.impact.closed_form_impact_jacobian` of :attr:`params`) -- and
      the geometry the guard, clearance rows and step length use
      (``l (sin th_ns - sin th_s, cos th_s - cos th_ns)``), the weight ``W = (2m + M) g``.

    These are exact for the loaded robot because the load verifies the identified compass
    against Pinocchio (:meth:`_verify`): ``crba``, ``computeGeneralizedGravity``, the swing
    foot frame placement, the hip joint placement and ``impulseDynamics`` at random
    states, and ``computeTotalMass``, to :attr:`VERIFY_TOLERANCE` relative; a planar
    two-joint chain's dynamics has that trigonometric structure, so agreement at a few
    random states is agreement everywhere, and a URDF that fails is refused.
    Batched inputs are evaluated state by state.
    """

    #: Relative tolerance of the load-time check of the identified compass. The gaps are
    #: round-off: ~1e-16 for M and N on the test URDFs, up to ~1e-12 for the impulse
    #: balance (a linear solve of Pinocchio's) at random generator parameters.
    VERIFY_TOLERANCE: float = 1e-10

    def __init__(
        self,
        params: CompassParameters | None = None,
        *,
        urdf: str | Path | None = None,
        ankle_joint: str | None = None,
        hip_joint: str | None = None,
        foot_frame: str | None = None,
        gravity: float | None = None,
        slope: float | None = None,
    ) -> None:
        if urdf is not None and params is not None:
            raise ValueError("give params (the generated URDF) or urdf (yours), not both")
        self._arguments: dict[str, Any] = {
            "params": params,
            "urdf": None if urdf is None else read_urdf_text(urdf),
            "ankle_joint": ankle_joint,
            "hip_joint": hip_joint,
            "foot_frame": foot_frame,
            "gravity": gravity,
            "slope": slope,
        }
        if urdf is None:
            if (ankle_joint, hip_joint, foot_frame, gravity, slope) != (None,) * 5:
                raise ValueError(
                    "ankle_joint, hip_joint, foot_frame, gravity and slope go with urdf; the "
                    "generated URDF takes them from params"
                )
            given = params or CompassParameters()
            self.urdf = compass_urdf(given)
            grav, slp = given.gravity, given.slope
        else:
            given = None
            self.urdf = self._arguments["urdf"]
            grav = 9.8 if gravity is None else float(gravity)
            slp = 0.0 if slope is None else float(slope)
        ident = identify_compass(
            self.urdf, ankle_joint=ankle_joint, hip_joint=hip_joint, foot_frame=foot_frame
        )
        try:
            identified = CompassParameters(
                mass_leg=ident.mass_leg,
                mass_hip=ident.mass_hip,
                leg_length=ident.leg_length,
                gravity=grav,
                slope=slp,
                leg_com=ident.leg_com,
                leg_inertia=ident.leg_inertia,
            )
        except ParameterError as exc:
            raise URDFModelError(f"the URDF's compass is out of range: {exc}") from exc
        self.params = identified if given is None else given
        self.identification = ident
        self.joint_map = ident.joint_map
        self._a = ident.joint_map.absolute_from_joint
        self._ainv = ident.joint_map.joint_from_absolute
        self.identity: dict[str, Any] = {
            "source": "urdf" if given is None else "generator",
            "urdf_sha256": urdf_sha256(self.urdf),
            "ankle_joint": ident.ankle_joint,
            "hip_joint": ident.hip_joint,
            "foot_frame": ident.foot_frame,
            "gravity": float(grav),
            "slope": float(slp),
        }
        if given is not None:
            self.identity["params"] = given.to_dict()
        self.model, self.floating_model = build_models(self.urdf, grav)
        self.data = self.model.createData()
        self.floating_data = self.floating_model.createData()
        self.fixed_swing_foot_frame = self.model.getFrameId(ident.foot_frame)
        self.swing_foot_frame = self.floating_model.getFrameId(ident.foot_frame)
        self._stance_foot = ident.stance_foot
        self.twin = AnalyticCompassModel(self.params)
        self._verify(identified, given)

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        # Pinocchio's models do not pickle: a copy (e.g. for a process pool) is rebuilt
        # from the same URDF text and options, and verified again
        return _rebuild_pinocchio_model, (self._arguments,)

    # -- load-time check ---------------------------------------------------------------------
    def _verify(self, identified: CompassParameters, given: CompassParameters | None) -> None:
        """Refuse a URDF whose Pinocchio dynamics are not the identified general compass
        (and, for the generated URDF, one that does not identify as its parameters)."""
        if given is not None:
            gap = max(
                abs(getattr(identified, k) - getattr(given, k)) / max(abs(getattr(given, k)), 1.0)
                for k in ("mass_leg", "mass_hip", "leg_length", "com_from_foot", "leg_inertia")
            )
            if gap > 1e-9:
                raise URDFModelError(
                    f"the generated URDF identifies as {identified}, not as {given} (gap {gap:.2e})"
                )
        p, twin = identified, AnalyticCompassModel(identified)
        rng = np.random.default_rng(12)
        m_scale = p.total_mass * p.leg_length**2
        v_scale = p.weight * p.leg_length
        worst: dict[str, float] = {}
        for _ in range(3):
            q = rng.uniform(-np.pi, np.pi, 2)
            dq = rng.uniform(-5.0, 5.0, 2)
            checks = {
                "mass matrix (crba)": _relative_gap(
                    self._mass_one(q), twin.mass_matrix(q), m_scale
                ),
                "gravity (computeGeneralizedGravity)": _relative_gap(
                    self._gravity_one(q), twin.gravity(q), v_scale
                ),
                "swing foot frame placement": _relative_gap(
                    self.swing_foot_position(q), _twin_swing_foot(p, q), p.leg_length
                ),
                "hip joint placement": _relative_gap(
                    self.hip_position(q),
                    p.leg_length * np.array([-np.sin(q[0]), np.cos(q[0])]),
                    p.leg_length,
                ),
                # the balance's residual: well conditioned even where Q^+ is not
                "impact map (impulseDynamics)": _relative_gap(
                    twin.impact_matrices(q)[0] @ LEG_SWAP @ self.plastic_impact_velocity(q, dq)[2:],
                    twin.impact_matrices(q)[1] @ dq,
                    m_scale * max(1.0, float(np.max(np.abs(dq)))),
                ),
            }
            for k, v in checks.items():
                worst[k] = max(worst.get(k, 0.0), v)
        # W = (2 m + M) g of the cost of transport: every moving body's mass
        total = float(pin.computeTotalMass(self.model))
        worst["total mass (computeTotalMass)"] = abs(total - p.total_mass) / p.total_mass
        bad = {k: v for k, v in worst.items() if not v <= self.VERIFY_TOLERANCE}
        if bad:
            what = ", ".join(f"{k} differs by {v:.2e} (relative)" for k, v in bad.items())
            raise URDFModelError(f"the URDF is not a compass walker: {what}")

    # -- joint coordinates ---------------------------------------------------------------------
    def configuration(self, q: ArrayLike) -> Array:
        """Pinocchio configuration of the fixed-base model at ``theta = q`` (one state)."""
        return self.joint_map.configuration(q)

    def joint_velocity(self, dq: ArrayLike) -> Array:
        """``dphi = A^{-1} dtheta`` [rad/s]."""
        return self._ainv @ as_configuration(dq).reshape(2)

    def joint_torque(self, tau: ArrayLike) -> Array:
        """``tau_phi = A^T tau_theta`` [N m]: generalized forces in joint coordinates."""
        return self._a.T @ np.asarray(tau, dtype=float).reshape(2)

    # -- single-state kernels ------------------------------------------------------------
    def _mass_one(self, q: Array) -> Array:
        mj = np.array(pin.crba(self.model, self.data, self.configuration(q)))
        mj[1, 0] = mj[0, 1]  # crba fills the upper triangle
        return self._ainv.T @ mj @ self._ainv

    def _gravity_one(self, q: Array) -> Array:
        gj = pin.computeGeneralizedGravity(self.model, self.data, self.configuration(q))
        return self._ainv.T @ gj

    def _coriolis_one(self, q: Array, dq: Array) -> Array:
        cj = pin.computeCoriolisMatrix(
            self.model, self.data, self.configuration(q), self.joint_velocity(dq)
        )
        return self._ainv.T @ cj @ self._ainv

    def _potential_one(self, q: Array) -> float:
        # Pinocchio's zero is the world origin; the model's is the stance foot's height
        v = float(pin.computePotentialEnergy(self.model, self.data, self.configuration(q)))
        return v - self.params.weight * float(self._stance_foot[1])

    def _kinetic_one(self, q: Array, dq: Array) -> float:
        return float(
            pin.computeKineticEnergy(
                self.model, self.data, self.configuration(q), self.joint_velocity(dq)
            )
        )

    # -- the CompassModel interface --------------------------------------------------------
    def mass_matrix(self, q: ArrayLike) -> Array:
        q = as_configuration(q)
        return np.array([self._mass_one(x) for x in q.reshape(-1, 2)]).reshape(
            q.shape[:-1] + (2, 2)
        )

    def gravity(self, q: ArrayLike) -> Array:
        q = as_configuration(q)
        return np.array([self._gravity_one(x) for x in q.reshape(-1, 2)]).reshape(q.shape)

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> Array:
        q, dq = np.broadcast_arrays(as_configuration(q), as_configuration(dq))
        out = [
            self._coriolis_one(a, b)
            for a, b in zip(q.reshape(-1, 2), dq.reshape(-1, 2), strict=True)
        ]
        return np.array(out).reshape(q.shape[:-1] + (2, 2))

    def potential_energy(self, q: ArrayLike) -> Array:
        q = as_configuration(q)
        return np.array([self._potential_one(x) for x in q.reshape(-1, 2)]).reshape(q.shape[:-1])

    def kinetic_energy(self, q: ArrayLike, dq: ArrayLike) -> Array:
        q, dq = np.broadcast_arrays(as_configuration(q), as_configuration(dq))
        out = [
            self._kinetic_one(a, b)
            for a, b in zip(q.reshape(-1, 2), dq.reshape(-1, 2), strict=True)
        ]
        return np.array(out).reshape(q.shape[:-1])

    # -- dynamics through aba ------------------------------------------------------------------
    def acceleration(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> Array:
        """``ddq = M^{-1}(tau - C dq - N)`` [rad/s^2] by ``aba`` (one state)."""
        ddphi = pin.aba(
            self.model,
            self.data,
            self.configuration(q),
            self.joint_velocity(dq),
            self.joint_torque(tau),
        )
        return self._a @ np.asarray(ddphi)

    def acceleration_derivatives(
        self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike
    ) -> tuple[Array, Array, Array, Array]:
        """``(ddq, d ddq/dq, d ddq/d dq, M^{-1})`` by ``computeABADerivatives`` (one state).

        ``theta = A phi + theta_0``, ``tau_phi = A^T tau``: ``d ddq/dq = A (d ddphi/dphi)
        A^{-1}``, likewise for ``dq``, ``M^{-1} = A M_joint^{-1} A^T``. For a continuous joint
        Pinocchio's configuration derivative is along its tangent, i.e. ``d/dphi``.
        """
        a, ainv = self._a, self._ainv
        ddq_dq_j, ddq_dv_j, minv_j = pin.computeABADerivatives(
            self.model,
            self.data,
            self.configuration(q),
            self.joint_velocity(dq),
            self.joint_torque(tau),
        )
        minv_j = np.triu(np.asarray(minv_j))
        minv_j = minv_j + np.triu(minv_j, 1).T
        ddq = a @ np.asarray(self.data.ddq)
        return (
            ddq,
            a @ np.asarray(ddq_dq_j) @ ainv,
            a @ np.asarray(ddq_dv_j) @ ainv,
            a @ minv_j @ a.T,
        )

    # -- derivatives ---------------------------------------------------------------------------
    def mass_matrix_jacobian(self, q: ArrayLike) -> Array:
        """``dM/dq`` [kg m^2/rad] at one state, shape ``(2, 2, 2)``, by ``computeRNEADerivatives``.

        With ``dq = 0`` and ``ddq = e_j``, RNEA returns ``M e_j + g``; its ``q``-derivative
        minus ``dg/dq`` is column ``j`` of ``dM/dq`` (joint coordinates, then mapped:
        ``dM_theta/dq_a = sum_k A^{-T} dM_joint/dphi_k A^{-1} (A^{-1})_ka``).
        """
        ainv = self._ainv
        qj = self.configuration(q)
        dg = pin.computeGeneralizedGravityDerivatives(self.model, self.data, qj)
        djoint = np.zeros((2, 2, 2))  # [i, j, k] = d M_joint_ij / d phi_k
        for j in range(2):
            dtau_dq, _, _ = pin.computeRNEADerivatives(
                self.model, self.data, qj, np.zeros(2), np.eye(2)[j]
            )
            djoint[:, j, :] = np.asarray(dtau_dq) - np.asarray(dg)
        return np.einsum("ri,rsk,sj,ka->ija", ainv, djoint, ainv, ainv)

    def mass_matrix_derivatives(self, q: ArrayLike, order: int) -> Array:
        """``d^k M/dq^k``, ``k`` in 1..3 (:meth:`AnalyticCompassModel.mass_matrix_derivatives`)
        of the compass identified and verified at load (class Notes)."""
        return self.twin.mass_matrix_derivatives(q, order)

    def gravity_jacobian(self, q: ArrayLike) -> Array:
        """``dN/dq`` [N m/rad], shape ``(..., 2, 2)``, by Pinocchio's
        ``computeGeneralizedGravityDerivatives``."""
        q = as_configuration(q)
        out = [
            self._ainv.T
            @ np.asarray(
                pin.computeGeneralizedGravityDerivatives(
                    self.model, self.data, self.configuration(x)
                )
            )
            @ self._ainv
            for x in q.reshape(-1, 2)
        ]
        return np.array(out).reshape(q.shape[:-1] + (2, 2))

    def gravity_hessian(self, q: ArrayLike) -> Array:
        """``d^2N/dq^2`` [N m/rad^2] of the verified compass (class Notes)."""
        return self.twin.gravity_hessian(q)

    # -- kinematics and impact on the free-base model -----------------------------------------
    def swing_foot_position(self, q: ArrayLike) -> Array:
        """Swing-foot position ``(x, z)`` [m] relative to the stance foot (frame placement)."""
        pin.framesForwardKinematics(self.model, self.data, self.configuration(q))
        p = self.data.oMf[self.fixed_swing_foot_frame].translation
        return np.array([p[0], p[2]]) - self._stance_foot

    def hip_position(self, q: ArrayLike) -> Array:
        """Hip-axis position ``(x, z)`` [m] relative to the stance foot (the hip joint's
        placement)."""
        pin.forwardKinematics(self.model, self.data, self.configuration(q))
        p = self.data.oMi[2].translation
        return np.array([p[0], p[2]]) - self._stance_foot

    def plastic_impact_velocity(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """Velocities ``dq^+`` [rad/s] just after a plastic, non-slipping swing-foot impact.

        Solves the impulse balance of the free-base model (the root link on prismatic x, z)
        with Pinocchio's ``impulseDynamics``: ``M_f (v^+ - v^-) = J^T Lambda``,
        ``J v^+ = 0`` with ``J`` the swing foot frame's translational (x, z) Jacobian and
        ``r_coeff = 0``. Returns the absolute-angle velocities *before* the leg swap,
        ``(dtheta_s, dtheta_ns)`` of the pre-impact labelling, and the velocity of the
        old stance foot is whatever the impulse gives it (it lifts off).

        Returns
        -------
        (4,) array: ``(dx_old_stance_foot, dz_old_stance_foot, dtheta_s, dtheta_ns)``.
        """
        fm, fd = self.floating_model, self.floating_data
        qf = np.concatenate([[0.0, 0.0], self.configuration(q)])
        vf = np.concatenate([[0.0, 0.0], self.joint_velocity(dq)])
        pin.computeJointJacobians(fm, fd, qf)
        pin.framesForwardKinematics(fm, fd, qf)
        jac = pin.getFrameJacobian(
            fm, fd, self.swing_foot_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        jxz = np.asarray(jac)[[0, 2], :]
        vplus = np.asarray(pin.impulseDynamics(fm, fd, qf, vf, jxz, 0.0, 0.0))
        return np.concatenate([vplus[:2], self._a @ vplus[2:]])


def _rebuild_pinocchio_model(arguments: dict[str, Any]) -> PinocchioCompassModel:
    return PinocchioCompassModel(**arguments)


def _twin_swing_foot(p: CompassParameters, q: Array) -> Array:
    """``l (sin th_ns - sin th_s, cos th_s - cos th_ns)`` [m]: swing foot from the stance foot."""
    return p.leg_length * np.array([np.sin(q[1]) - np.sin(q[0]), np.cos(q[0]) - np.cos(q[1])])


def load_compass_urdf(
    source: str | Path,
    *,
    ankle_joint: str | None = None,
    hip_joint: str | None = None,
    foot_frame: str | None = None,
    gravity: float = 9.8,
    slope: float = 0.0,
) -> PinocchioCompassModel:
    """Your compass walker: a URDF (path or XML text) as a :class:`PinocchioCompassModel`.

    ``gravity`` [m/s^2] sets ``model.gravity = -g e_z``; ``slope`` [rad] is the ground's,
    positive downhill toward +x. Raises :class:`~compass_dmoc.model.loading.URDFModelError`
    (a ``ValueError``) with one line naming what does not fit (missing file, malformed XML,
    joint types and count, axes, chain, foot frame, legs not identical, hip mass, ...).
    """
    return PinocchioCompassModel(
        urdf=source,
        ankle_joint=ankle_joint,
        hip_joint=hip_joint,
        foot_frame=foot_frame,
        gravity=gravity,
        slope=slope,
    )
