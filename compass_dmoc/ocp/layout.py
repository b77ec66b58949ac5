"""The layout of the periodic-gait NLP: which columns of ``z`` and which rows of ``c`` hold
what (:class:`GaitLayout`, the block names of :mod:`compass_dmoc.ocp.periodic_gait`), and the
COO triplets its Jacobian and Hessian are assembled from (:class:`Triplets`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..conventions import Actuation, input_map
from ..model import AnalyticCompassModel
from .settings import GaitRequestError, GaitSettings

Array = NDArray[Any]


class Triplets:
    """Collects COO blocks ``(rows, cols, values)`` in a fixed order."""

    def __init__(self) -> None:
        self.r: list[Array] = []
        self.c: list[Array] = []
        self.v: list[Array] = []

    def add(self, rows: ArrayLike, cols: ArrayLike, vals: ArrayLike, sym: bool = False) -> None:
        rr, cc, vv = np.broadcast_arrays(
            np.asarray(rows, dtype=np.int64),
            np.asarray(cols, dtype=np.int64),
            np.asarray(vals, dtype=float),
        )
        self.r.append(rr.ravel())
        self.c.append(cc.ravel())
        self.v.append(vv.ravel())
        if sym:
            self.r.append(cc.ravel())
            self.c.append(rr.ravel())
            self.v.append(vv.ravel())

    def arrays(self) -> tuple[Array, Array, Array]:
        return np.concatenate(self.r), np.concatenate(self.c), np.concatenate(self.v)


def consecutive_slices(sizes: Sequence[tuple[str, int]]) -> tuple[dict[str, slice], int]:
    """Named blocks laid end to end: ``{name: slice}`` and the total length."""
    slices: dict[str, slice] = {}
    o = 0
    for name, size in sizes:
        slices[name] = slice(o, o + size)
        o += size
    return slices, o


class GaitLayout:
    r"""Sizes, blocks and index maps of the periodic-gait NLP for one :class:`GaitSettings`
    (and the robot model and input map its rows use).

    Attributes
    ----------
    n_variables, n_equalities : sizes; intervals : N; n_u : inputs; B : (2, n_u)
    slices : dict name -> slice of the variable vector: ``q`` (rad), ``u`` (N m, nodal
        inputs), ``start_velocity``, ``end_velocity`` (``dq(0)``, ``dq(T)``, rad/s),
        ``step_time`` (s), ``work_positive``, ``work_negative`` (the slacks ``e^+, e^-``,
        J), ``step_length`` (``s_d``, m), ``impact_rate`` (``s_r``, m/s), ``clearance``
        (``s_k``, m) and ``interior_velocity`` (``dq_1..dq_{N-1}``, rad/s); empty blocks
        stay in the dict
    row_slices : dict name -> slice of the constraint vector (``dynamics``, ``gauge``,
        ``work``, ``guard``, ``reset_q``, ``reset_dq``, ``length``, ``rate``, ``clearance``,
        ``legendre``)
    """

    def __init__(self, settings: GaitSettings, crossing_node: int | None = None) -> None:
        settings.check()
        self.settings = settings
        self.params = settings.params
        # the robot's model when the settings carry one (a loaded URDF), else the analytic
        # general compass of the parameters
        self.model: Any = (
            settings.model if settings.model is not None else AnalyticCompassModel(self.params)
        )
        self.actuation = Actuation(settings.actuation)
        self.B = input_map(self.actuation)
        self.intervals = n = int(settings.intervals)
        self.n_u = nu = self.B.shape[1]
        self.clearance = bool(settings.bounds.foot_clearance)
        # a scuff allowance turns the clearance half-planes into H(q_k) - s_k = 0 with
        # s_k >= -depth: away from H = 0 the degenerate point (legs parallel and vertical,
        # grad H = 0) is strictly feasible, so the nonlinear rows are regular where active
        self.scuff = self.clearance and settings.bounds.scuff_depth > 0.0
        m_sc = n - 1 if self.scuff else 0
        if crossing_node is None:
            crossing_node = n // 2
        if not 0 <= int(crossing_node) <= n - 1:
            raise GaitRequestError(f"crossing_node must be in [0, {n - 1}], got {crossing_node}")
        self.crossing_node = int(crossing_node)
        # endpoint power needs the interior nodal velocities as variables (with their
        # Legendre rows) and two power slacks pairs per interval instead of one work pair
        self.endpoint_power = settings.cost_quadrature == "endpoint-power"
        # with work per actuator every (interval, end, input) has its own split
        self.per_actuator = bool(settings.work_per_actuator)
        n_w = (2 * n * (nu if self.per_actuator else 1)) if self.endpoint_power else n
        m_leg = 2 * (n - 1) if self.endpoint_power else 0
        sizes = [
            ("q", 2 * (n + 1)),
            ("u", nu * (n + 1)),
            ("start_velocity", 2),
            ("end_velocity", 2),
            ("step_time", 1),
            ("work_positive", n_w),
            ("work_negative", n_w),
            ("step_length", 1),
            ("impact_rate", 1),
            ("clearance", m_sc),
            ("interior_velocity", m_leg),
        ]
        self.slices, self.n_variables = consecutive_slices(sizes)
        rows = [
            ("dynamics", 2 * (n + 1)),
            ("gauge", nu),
            ("work", n_w),
            ("guard", 1),
            ("reset_q", 2),
            ("reset_dq", 2),
            ("length", 1),
            ("rate", 1),
            ("clearance", m_sc),
            ("legendre", m_leg),
        ]
        self.row_slices, self.n_equalities = consecutive_slices(rows)
        self.weight = self.params.weight

    @property
    def flat_columns(self) -> Array:
        """Columns of the work slacks ``e^+, e^-``: the objective is linear in them and
        ``e^+ = e^- + const`` is an exactly flat direction."""
        return np.concatenate(
            [
                np.arange(self.n_variables)[self.slices["work_positive"]],
                np.arange(self.n_variables)[self.slices["work_negative"]],
            ]
        )

    @property
    def positive_columns(self) -> Array:
        """Columns that must stay inside their bounds during a solve (``T > 0``)."""
        return np.arange(self.n_variables)[self.slices["step_time"]]

    # -- index helpers -------------------------------------------------------------------------
    def col(self, name: str, index: ArrayLike = 0) -> Array:
        """Column(s) of variable block ``name`` at flat position(s) ``index``."""
        return self.slices[name].start + np.asarray(index, dtype=np.int64)

    def slot_columns(self) -> Array:
        """(N, 4) columns of ``(q_j, q_j+1)`` of each interval j: the variables of its slot
        terms."""
        j = np.arange(self.intervals)
        return self.qcol(
            np.stack([j, j, j + 1, j + 1], 1), np.tile([0, 1, 0, 1], (self.intervals, 1))
        )

    def qcol(self, node: ArrayLike, comp: ArrayLike) -> Array:
        return 2 * np.asarray(node, dtype=np.int64) + np.asarray(comp, dtype=np.int64)

    def ucol(self, node: ArrayLike, comp: ArrayLike) -> Array:
        return (
            self.slices["u"].start
            + self.n_u * np.asarray(node, dtype=np.int64)
            + np.asarray(comp, dtype=np.int64)
        )

    def row(self, name: str, index: ArrayLike = 0) -> Array:
        return self.row_slices[name].start + np.asarray(index, dtype=np.int64)

    def vcol(self, node: ArrayLike, comp: ArrayLike) -> Array:
        """Column(s) of the nodal velocity ``dq_k`` (``dq(0)``, ``interior_velocity``, ``dq(T)``;
        endpoint-power quadrature only for the interior nodes)."""
        k = np.asarray(node, dtype=np.int64)
        c = np.asarray(comp, dtype=np.int64)
        inner = self.slices["interior_velocity"].start + 2 * (k - 1) + c
        first = self.slices["start_velocity"].start + c
        last = self.slices["end_velocity"].start + c
        return np.where(k == 0, first, np.where(k == self.intervals, last, inner))

    def unpack(self, z: ArrayLike) -> dict[str, Any]:
        """Named pieces of ``z`` (the blocks of :attr:`slices`): ``q`` (N+1, 2), ``u`` (N+1,
        n_u), ``start_velocity``, ``end_velocity`` (2,), ``step_time``, ``work_positive``,
        ``work_negative`` (N, or 2N with the endpoint-power quadrature), ``step_length``,
        ``impact_rate``, ``clearance`` (N-1 with a scuff allowance, else 0),
        ``interior_velocity`` (N-1, 2) interior nodal velocities
        (endpoint-power quadrature, else (0, 2))."""
        za = np.asarray(z, dtype=float)
        if za.shape != (self.n_variables,):
            raise ValueError(f"z must have shape ({self.n_variables},), got {za.shape}")
        s = self.slices
        return {
            "q": za[s["q"]].reshape(self.intervals + 1, 2),
            "u": za[s["u"]].reshape(self.intervals + 1, self.n_u),
            "start_velocity": za[s["start_velocity"]],
            "end_velocity": za[s["end_velocity"]],
            "step_time": float(za[s["step_time"]][0]),
            "work_positive": za[s["work_positive"]],
            "work_negative": za[s["work_negative"]],
            "step_length": float(za[s["step_length"]][0]),
            "impact_rate": float(za[s["impact_rate"]][0]),
            "clearance": za[s["clearance"]],
            "interior_velocity": za[s["interior_velocity"]].reshape(-1, 2),
        }

    @staticmethod
    def velocities(v: dict[str, Any]) -> Array:
        """Nodal velocity variables (N+1, 2) rad/s: ``dq(0)``, ``interior_velocity``, ``dq(T)``."""
        return np.concatenate(
            [v["start_velocity"][None, :], v["interior_velocity"], v["end_velocity"][None, :]]
        )
