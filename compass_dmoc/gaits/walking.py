"""Walking: one periodic gait step repeated step after step, in left/right leg terms.

A gait file holds one step in the library's stance/swing coordinates
``q = (theta_s, theta_ns)``. A walking biped has a *left* and a *right* leg that trade
roles at every heel strike. This module (ROS-free; the ROS 2 node and the bag exporter
only convert its arrays to messages) turns the step into a walk:

* step ``k = 0, 1, 2, ...`` covers walking time ``[k T, (k+1) T)``; the stance leg of step
  ``k`` is ``first_stance`` for even ``k`` and the other leg for odd ``k``;
* inside step ``k`` at local time ``tau = t - k T`` the state is ``Gait.sample(tau)`` (positions
  linear, velocities linear between the nodal values, inputs constant = interval average:
  the DMOC sampling rule, nothing smoothed);
* the leg swap ``theta^+ = S theta^-`` at each impact becomes a relabelling: the leg that was
  swing is now stance, so each leg's angle is continuous across the impact (for a periodic
  gait, ``q_0 = S q_N``; :func:`periodicity_gap` measures how far a gait is from that).
  Velocities jump at heel strike: that is the plastic impact.

Joints of the walking URDF (:func:`compass_dmoc.model.urdf.walking_urdf`)
-------------------------------------------------------------------------
``JOINT_NAMES = (base_x, base_z, left_hip, right_hip)``: the hip point (a body that
translates, it does not rotate) rides on prismatic ``base_x`` [m] (toward the walking
direction) and ``base_z`` [m] (up) joints above the world origin, and each leg hangs from
it on a revolute joint about ``-y``. A leg's joint angle **is its absolute angle**
(:doc:`/conventions`: the foot-to-hip vector's angle counter-clockwise from the upward
vertical): the hip body does not rotate, and turning the downward hip-to-foot vector by
the angle turns the upward foot-to-hip vector by the same angle. So

    left_hip = theta_s,  right_hip = theta_ns    while the left leg is in stance,
    left_hip = theta_ns, right_hip = theta_s     while the right leg is in stance.

Base pose: the stance foot of step 0 is at the world origin (on the ground), the stance
foot of step ``k`` at ``k d``, ``d = l (sin theta_ns^- - sin theta_s^-, cos theta_s^- -
cos theta_ns^-)`` (the swing-foot position at heel strike relative to the stance foot), and
the hip at ``p_hip = p_foot + l (-sin theta_s, cos theta_s)`` with velocity
``l (-cos theta_s, -sin theta_s) dtheta_s``.

Efforts and torques
-------------------
JointState efforts are the generalized forces conjugate to the published joint positions:
``B u`` (the gait's generalized forces of ``(theta_s, theta_ns)``) relabelled to the legs;
the base joints carry none (the ankle and hip torques are internal to the biped or act
between ground and stance leg, and do no work on the base coordinates while the stance foot
is pinned). The torques topic carries the actuator torques
``(left_ankle, right_ankle, hip)`` [N m]: ``(ankle, hip) = A^{-T} B u`` (conventions.py),
the ankle torque on the stance leg's ankle (the swing ankle is in the air: 0), and ``hip``
the torque the hip actuator applies to the right leg (its reaction ``-hip`` acts on the
left leg), i.e. ``+hip_on_swing`` while the left leg is in stance and ``-hip_on_swing``
while the right leg is.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import ABSOLUTE_FROM_JOINT, LEG_SWAP
from ..gait_file import Gait

Array = NDArray[np.float64]

LEFT: str = "left"
RIGHT: str = "right"
#: Legs, in the order used for the leg joints.
LEGS: tuple[str, str] = (LEFT, RIGHT)
#: Prismatic joints carrying the hip point [m].
BASE_JOINT_NAMES: tuple[str, str] = ("base_x", "base_z")
#: Revolute leg joints [rad]; their angles are the legs' absolute angles.
LEG_JOINT_NAMES: tuple[str, str] = ("left_hip", "right_hip")
#: Joints of the walking URDF, in the order of JointState messages.
JOINT_NAMES: tuple[str, str, str, str] = BASE_JOINT_NAMES + LEG_JOINT_NAMES
#: Entries of the actuator-torque vector [N m].
ACTUATOR_TORQUE_NAMES: tuple[str, str, str] = ("left_ankle", "right_ankle", "hip")

#: Default topic names (relative, so a namespace applies), shared by node and bag.
DEFAULT_TOPICS: dict[str, str] = {
    "joint_states": "joint_states",
    "torques": "joint_torques",
    "trajectory": "gait_trajectory",
    "step": "gait_step",
    "stance_leg": "stance_leg",
}


class WalkingError(ValueError):
    """Invalid walking request (bad leg name, rate, number of steps or times)."""


@dataclass(frozen=True)
class WalkingSamples:
    """The walking biped at ``n`` walking times.

    Attributes
    ----------
    time : (n,) s, walking time since the start of step 0
    step : (n,) int, step index ``k``
    left_stance : (n,) bool, True where the left leg is the stance leg
    position : (n, 4) ``JOINT_NAMES`` order: base_x, base_z [m], left_hip, right_hip [rad]
    velocity : (n, 4) m/s, rad/s
    effort : (n, 4) N, N m (generalized forces; zero on the base joints)
    actuator_torques : (n, 3) N m, ``ACTUATOR_TORQUE_NAMES`` order
    inputs : (n, n_u) N m, the gait's sampled inputs ``u`` (interval averages)
    """

    time: Array
    step: NDArray[np.int64]
    left_stance: NDArray[np.bool_]
    position: Array
    velocity: Array
    effort: Array
    actuator_torques: Array
    inputs: Array

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def stance_leg(self, i: int) -> str:
        """``"left"`` or ``"right"`` at sample ``i``."""
        return LEFT if bool(self.left_stance[i]) else RIGHT


@dataclass(frozen=True, slots=True)
class WalkingSample:
    """The walking biped at one walking time (what one JointState carries).

    The fields are those of :class:`WalkingSamples` at one instant, as Python floats.
    """

    time: float
    step: int
    left_stance: bool
    position: tuple[float, float, float, float]
    velocity: tuple[float, float, float, float]
    effort: tuple[float, float, float, float]
    actuator_torques: tuple[float, float, float]

    @property
    def stance_leg(self) -> str:
        """``"left"`` or ``"right"``."""
        return LEFT if self.left_stance else RIGHT


@dataclass(frozen=True)
class TrajectoryPoints:
    """Nodes of ``steps`` walking steps, for a ``JointTrajectory`` of the leg joints.

    Step ``k`` contributes its nodes ``t_0 .. t_{N-1}`` at ``k T + t_j`` with the nodal
    positions and velocities of the gait file (for DMOC gaits, the discrete Legendre
    transforms) and, as efforts, the interval-average generalized forces of the interval
    that starts at the node; the last step adds its pre-impact node ``t_N``. At an
    impact time ``k T`` (``k >= 1``) the point carries the post-impact state.

    Attributes
    ----------
    time_from_start : (M,) s, strictly increasing, first 0
    position : (M, 2) rad, ``LEG_JOINT_NAMES`` order
    velocity : (M, 2) rad/s
    effort : (M, 2) N m
    step : (M,) int
    """

    time_from_start: Array
    position: Array
    velocity: Array
    effort: Array
    step: NDArray[np.int64]


@dataclass(frozen=True)
class RobotJoints:
    r"""The ankle and hip joints of a gait's own URDF (a stance-foot-rooted compass walker,
    :func:`compass_dmoc.model.pinocchio.load_compass_urdf`), for JointStates its
    robot_state_publisher matches.

    The URDF's root is the stance foot, so its first leg is always the stance leg: joint
    angles ``phi = A^{-1}(theta - theta_0)`` of ``theta = (theta_s, theta_ns)`` (the
    loaded model's joint map, :class:`~compass_dmoc.model.loading.JointMap`), velocities
    ``A^{-1} dtheta``, efforts ``A^T tau`` (the joint torques doing the same work as the
    generalized forces ``tau``); the left/right labelling of the walk does not enter.

    Attributes
    ----------
    names : (ankle joint, hip joint), the URDF's names
    absolute_from_joint : (2, 2) ``A``;  offset : (2,) rad, ``theta_0``
    """

    names: tuple[str, str]
    absolute_from_joint: Array
    offset: Array

    @classmethod
    def of(cls, model: Any) -> RobotJoints:
        """The joints of a :class:`~compass_dmoc.model.pinocchio.PinocchioCompassModel`."""
        ident = model.identification
        jm = model.joint_map
        return cls(
            (str(ident.ankle_joint), str(ident.hip_joint)),
            np.asarray(jm.absolute_from_joint, dtype=float),
            np.asarray(jm.offset, dtype=float),
        )

    def joint_state(
        self, s: WalkingSample
    ) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """``(position [rad], velocity [rad/s], effort [N m])`` of the two joints at ``s``."""
        a = self.absolute_from_joint

        def stance_swing(leg_values: tuple[float, ...]) -> Array:
            left, right = leg_values[2], leg_values[3]
            return np.array([left, right] if s.left_stance else [right, left])

        ainv = np.linalg.inv(a)
        phi = ainv @ (stance_swing(s.position) - self.offset)
        dphi = ainv @ stance_swing(s.velocity)
        tau = a.T @ stance_swing(s.effort)
        return (
            (float(phi[0]), float(phi[1])),
            (float(dphi[0]), float(dphi[1])),
            (float(tau[0]), float(tau[1])),
        )

    def joint_states(self, s: WalkingSamples) -> tuple[Array, Array, Array]:
        """:meth:`joint_state` of every sample: ``(position, velocity, effort)``, (n, 2) each."""
        left = s.left_stance[:, None]
        ainv = np.linalg.inv(self.absolute_from_joint)

        def stance_swing(legs: Array) -> Array:
            return np.where(left, legs, legs[:, ::-1])

        return (
            (stance_swing(s.position[:, 2:]) - self.offset) @ ainv.T,
            stance_swing(s.velocity[:, 2:]) @ ainv.T,
            stance_swing(s.effort[:, 2:]) @ self.absolute_from_joint,
        )

    def trajectory(self, points: TrajectoryPoints, walk: Walk) -> TrajectoryPoints:
        """``points`` (:meth:`Walk.trajectory`) in these joints' coordinates."""
        left = walk.left_is_stance(points.step)[:, None]
        ainv = np.linalg.inv(self.absolute_from_joint)

        def stance_swing(legs: Array) -> Array:
            return np.where(left, legs, legs[:, ::-1])

        return TrajectoryPoints(
            time_from_start=points.time_from_start,
            position=(stance_swing(points.position) - self.offset) @ ainv.T,
            velocity=stance_swing(points.velocity) @ ainv.T,
            effort=stance_swing(points.effort) @ self.absolute_from_joint,
            step=points.step,
        )


def periodicity_gap(gait: Gait) -> float:
    """``max |S q_N - q_0|`` [rad]: zero for a periodic gait (continuous leg angles)."""
    return float(np.max(np.abs(LEG_SWAP @ gait.q[-1] - gait.q[0])))


def _check_leg(leg: str) -> str:
    if leg not in LEGS:
        raise WalkingError(f"stance leg must be one of {list(LEGS)}, got {leg!r}")
    return leg


class Walk:
    """A gait repeated step after step with the leg swap at each heel strike.

    Parameters
    ----------
    gait : Gait
        One step; ideally periodic (``q_0 = S q_N``).
    first_stance : {"left", "right"}
        Stance leg of step 0.
    """

    def __init__(self, gait: Gait, first_stance: str = LEFT) -> None:
        self.gait = gait
        self.first_stance = _check_leg(first_stance)
        length = gait.params.leg_length
        th_s, th_ns = gait.q[-1]
        #: Swing-foot position at heel strike relative to the stance foot, (2,) m.
        self.step_advance: Array = length * np.array(
            [math.sin(th_ns) - math.sin(th_s), math.cos(th_s) - math.cos(th_ns)]
        )
        # Actuator torques (ankle, hip_on_swing) = A^{-T} B u.
        self._actuators_from_inputs: Array = ABSOLUTE_FROM_JOINT.T @ gait.input_map
        # Tables of :meth:`sample_at`, one row per node or interval, as Python floats: one
        # sample then costs a bisection and a few float operations instead of ~40 small
        # NumPy calls (the node samples at clock times, which are not known in advance).
        u_bar = gait.interval_inputs()
        self._node_times: list[float] = gait.time.tolist()
        self._node_q: list[list[float]] = gait.q.tolist()
        self._node_dq: list[list[float]] = gait.dq.tolist()
        self._interval_forces: list[list[float]] = (u_bar @ gait.input_map.T).tolist()
        self._interval_actuators: list[list[float]] = (
            u_bar @ self._actuators_from_inputs.T
        ).tolist()

    @property
    def step_time(self) -> float:
        """``T`` [s]."""
        return self.gait.step_time

    def left_is_stance(self, step: ArrayLike) -> NDArray[np.bool_]:
        """True where the left leg is the stance leg of step ``step``."""
        even = np.asarray(step) % 2 == 0
        return even if self.first_stance == LEFT else ~even

    def stance_leg(self, step: int) -> str:
        """``"left"`` or ``"right"``: the stance leg of step ``step``."""
        return LEFT if bool(self.left_is_stance(step)) else RIGHT

    def stance_foot(self, step: ArrayLike) -> Array:
        """Stance-foot position ``k d`` of step ``k`` [m], shape ``step.shape + (2,)``."""
        return np.asarray(step, dtype=float)[..., None] * self.step_advance

    def step_and_phase(
        self, t: ArrayLike, steps: int | None = None
    ) -> tuple[NDArray[np.int64], Array]:
        """Step index ``k = floor(t / T)`` and local time ``tau = t - k T`` in ``[0, T]``.

        With ``steps = K`` the walk ends at heel strike of step ``K - 1``: ``t = K T`` maps
        to ``(K - 1, T)`` (pre-impact) and later times are an error. Otherwise a time ``k T``
        is the start (post-impact) of step ``k``.
        """
        tt = np.asarray(t, dtype=float)
        big_t = self.step_time
        if np.any(tt < 0) or not np.all(np.isfinite(tt)):
            raise WalkingError("walking times must be finite and >= 0 s")
        if steps is not None:
            if steps < 1:
                raise WalkingError(f"steps must be >= 1, got {steps}")
            if np.any(tt > steps * big_t * (1 + 1e-12)):
                raise WalkingError(f"walking times must lie in [0, {steps * big_t}] s")
        k = np.floor(tt / big_t).astype(np.int64)
        if steps is not None:
            k = np.minimum(k, steps - 1)
        tau = np.clip(tt - k * big_t, 0.0, big_t)
        return k, tau

    def sample(self, t: ArrayLike, steps: int | None = None) -> WalkingSamples:
        """The walking biped at walking times ``t`` (1-D, s); see :meth:`step_and_phase`."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.ndim != 1:
            raise WalkingError("walking times must be a scalar or a 1-D array")
        k, tau = self.step_and_phase(tt, steps)
        q, dq, u = self.gait.sample(tau)
        left = self.left_is_stance(k)
        tau_theta = u @ self.gait.input_map.T
        length = self.gait.params.leg_length
        th_s, dth_s = q[:, 0], dq[:, 0]

        def legs(x: Array) -> Array:
            # Leg-indexed (left, right) from stance/swing (theta_s, theta_ns) by the swap.
            return np.where(left[:, None], x, x[:, ::-1])

        hip = self.stance_foot(k) + length * np.stack([-np.sin(th_s), np.cos(th_s)], axis=1)
        dhip = length * np.stack([-np.cos(th_s), -np.sin(th_s)], axis=1) * dth_s[:, None]
        n = tt.shape[0]
        zeros = np.zeros((n, 2))
        act = u @ self._actuators_from_inputs.T  # (ankle, hip_on_swing)
        ankle, hip_on_swing = act[:, 0], act[:, 1]
        actuator_torques = np.stack(
            [
                np.where(left, ankle, 0.0),
                np.where(left, 0.0, ankle),
                np.where(left, hip_on_swing, -hip_on_swing),
            ],
            axis=1,
        )
        return WalkingSamples(
            time=tt,
            step=k,
            left_stance=left,
            position=np.hstack([hip, legs(q)]),
            velocity=np.hstack([dhip, legs(dq)]),
            effort=np.hstack([zeros, legs(tau_theta)]),
            actuator_torques=actuator_torques,
            inputs=u,
        )

    def sample_at(self, t: float, steps: int | None = None) -> WalkingSample:
        """The walking biped at one walking time ``t`` [s]: :meth:`sample` for a scalar.

        Evaluates the same formulas on the same operands in the same order (bisection for
        ``searchsorted``), so its values equal :meth:`sample`'s to the last bits of ``sin``
        and ``cos``; it costs a few microseconds instead of about half a millisecond.
        """
        tt = float(t)
        big_t = self.step_time
        if not (math.isfinite(tt) and tt >= 0):
            raise WalkingError("walking times must be finite and >= 0 s")
        if steps is not None:
            if steps < 1:
                raise WalkingError(f"steps must be >= 1, got {steps}")
            if tt > steps * big_t * (1 + 1e-12):
                raise WalkingError(f"walking times must lie in [0, {steps * big_t}] s")
        k = math.floor(tt / big_t)
        if steps is not None:
            k = min(k, steps - 1)
        tau = min(max(tt - k * big_t, 0.0), big_t)
        times = self._node_times
        n = len(times) - 1
        j = min(max(bisect_right(times, tau) - 1, 0), n - 1)
        s = (tau - times[j]) / (times[j + 1] - times[j])
        r = 1.0 - s
        qa, qb = self._node_q[j], self._node_q[j + 1]
        va, vb = self._node_dq[j], self._node_dq[j + 1]
        th_s, th_ns = r * qa[0] + s * qb[0], r * qa[1] + s * qb[1]
        dth_s, dth_ns = r * va[0] + s * vb[0], r * va[1] + s * vb[1]
        f_s, f_ns = self._interval_forces[j]
        ankle, hip_on_swing = self._interval_actuators[j]
        length = self.gait.params.leg_length
        foot_x, foot_z = float(k) * self.step_advance[0], float(k) * self.step_advance[1]
        hip_x = foot_x + length * -math.sin(th_s)
        hip_z = foot_z + length * math.cos(th_s)
        dhip_x = length * -math.cos(th_s) * dth_s
        dhip_z = length * -math.sin(th_s) * dth_s
        left = (k % 2 == 0) == (self.first_stance == LEFT)
        if left:
            position = (hip_x, hip_z, th_s, th_ns)
            velocity = (dhip_x, dhip_z, dth_s, dth_ns)
            effort = (0.0, 0.0, f_s, f_ns)
            torques = (ankle, 0.0, hip_on_swing)
        else:
            position = (hip_x, hip_z, th_ns, th_s)
            velocity = (dhip_x, dhip_z, dth_ns, dth_s)
            effort = (0.0, 0.0, f_ns, f_s)
            torques = (0.0, ankle, -hip_on_swing)
        return WalkingSample(tt, int(k), left, position, velocity, effort, torques)

    def trajectory(self, steps: int = 1) -> TrajectoryPoints:
        """The nodes of ``steps`` steps (see :class:`TrajectoryPoints`)."""
        if steps < 1:
            raise WalkingError(f"steps must be >= 1, got {steps}")
        g = self.gait
        n = g.intervals
        tau_theta = g.interval_inputs() @ g.input_map.T  # (N, 2)
        times, pos, vel, eff, idx = [], [], [], [], []
        for k in range(steps):
            last = k == steps - 1
            j = np.arange(n + 1 if last else n)
            swap = not bool(self.left_is_stance(k))
            order = [1, 0] if swap else [0, 1]
            times.append(k * g.step_time + g.time[j])
            pos.append(g.q[j][:, order])
            vel.append(g.dq[j][:, order])
            eff.append(tau_theta[np.minimum(j, n - 1)][:, order])
            idx.append(np.full(j.shape, k, dtype=np.int64))
        return TrajectoryPoints(
            time_from_start=np.concatenate(times),
            position=np.concatenate(pos),
            velocity=np.concatenate(vel),
            effort=np.concatenate(eff),
            step=np.concatenate(idx),
        )


def sample_times(rate: float, duration: float) -> Array:
    """Walking times ``t_i = i / rate`` for ``i = 0, 1, ...`` while ``t_i <= duration`` [s].

    The instants of an ideal timer (the bag exporter's); the ROS node samples at its
    clock's actual times instead, which a late tick moves but never slows down.
    """
    if not (math.isfinite(rate) and rate > 0):
        raise WalkingError(f"rate must be a positive finite number of Hz, got {rate!r}")
    if not (math.isfinite(duration) and duration >= 0):
        raise WalkingError(f"duration must be finite and >= 0 s, got {duration!r}")
    count = math.floor(duration * rate * (1 + 1e-12)) + 1
    return np.arange(count, dtype=float) / rate


def sample_count(rate: float, steps: int, step_time: float) -> int:
    """Number of samples ``i / rate <= steps T`` of a walk of ``steps`` steps."""
    return int(sample_times(rate, steps * step_time).shape[0])
