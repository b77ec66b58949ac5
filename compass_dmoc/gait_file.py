"""The library's gait file: one step of a periodic gait on a time grid, as NPZ.

Every gait the library produces (controlled-symmetries and passive limit cycles,
DMOC optima, optimal periodic gaits) is written in this one format, and the ROS 2
node, the bag exporter and the stability tools read it.

How a gait is sampled between nodes (the way DMOC defines it)
-------------------------------------------------------------
* positions: linear in time on each interval ``[t_k, t_{k+1}]`` (the midpoint rule of
  the discrete Lagrangian takes ``q`` linear and ``dq = (q_{k+1} - q_k)/h`` there);
* velocities: linear between the nodal velocities ``dq_k`` stored in the file (for DMOC
  gaits those are the discrete Legendre transforms, for simulated gaits the ODE state);
* inputs: constant on each interval, equal to the interval average
  ``(u_k + u_{k+1})/2``: with ``delta q`` linear on the interval, that constant force does
  exactly the virtual work ``(h/4)(u_k + u_{k+1}) . (delta q_k + delta q_{k+1})`` of the
  discrete forces ``u_k^- = u_k^+``.

File fields (NPZ)
-----------------
``format`` (str), ``name`` (str), ``time`` [s] (N+1,), ``theta_s``, ``theta_ns`` [rad]
(N+1,), ``dtheta_s``, ``dtheta_ns`` [rad/s] (N+1,), ``u`` [N m] (N+1, n_u),
``input_names`` (n_u,), ``input_map`` (2, n_u), ``actuation`` (str), and JSON strings
``params`` (physical parameters, SI), ``meta`` (free summary: costs, solver status...),
``conventions`` (angle convention, units, sampling rule), and for a robot loaded from a
URDF ``robot`` (JSON: the URDF text and the model's identity, :func:`robot_record`).

The robot travels with the gait: :meth:`Gait.load` rebuilds a URDF robot and refuses the
file when the rebuilt model's identity or identified parameters differ from the recorded
ones; :meth:`Gait.model` returns the model. A file without ``robot`` is a robot whose
``params`` say everything (the generated compass; old files: the paper's robot).
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .conventions import LEG_SWAP, STATE_FIELDS, Actuation, input_map, input_names
from .io import atomic_save_npz
from .model import AnalyticCompassModel, PinocchioCompassModel
from .model.loading import URDFModelError
from .parameters import CompassParameters

Array = NDArray[Any]

FORMAT = "compass_dmoc.gait/1"

CONVENTIONS_TEXT = (
    "absolute leg angles, counter-clockwise from the upward gravity vertical, biped walks "
    "toward +x; q = (theta_s, theta_ns) [rad], dq [rad/s], time [s], u [N m] mapped to "
    "generalized forces by input_map; positions linear and inputs constant (interval "
    "average) between nodes; velocities linear between nodal values; the last node is the "
    "pre-impact state, after which the legs swap (theta^+ = (theta_ns^-, theta_s^-))."
)


class GaitFileError(ValueError):
    """A gait file is missing, corrupt, or not a compass_dmoc gait."""


def robot_record(model: Any) -> dict[str, Any] | None:
    """What a gait file records of ``model``'s robot: for a URDF robot its text and the
    model's identity (``{"urdf": ..., "identity": ...}``); None when the parameters say
    everything (the analytic compass, the generated URDF)."""
    identity = getattr(model, "identity", None)
    if identity is None or identity.get("source") != "urdf":
        return None
    return {"urdf": str(model.urdf), "identity": dict(identity)}


def model_from_record(params: CompassParameters, robot: dict[str, Any] | None) -> Any:
    """The model of a gait's robot: :class:`PinocchioCompassModel` of the recorded URDF
    (with the recorded names, ``params``' gravity and slope), else the analytic compass of
    ``params``. Raises :class:`GaitFileError` when the rebuilt robot is not the recorded one."""
    if robot is None:
        return AnalyticCompassModel(params)
    try:
        ident = robot["identity"]
        model = PinocchioCompassModel(
            urdf=str(robot["urdf"]),
            ankle_joint=ident["ankle_joint"],
            hip_joint=ident["hip_joint"],
            foot_frame=ident["foot_frame"],
            gravity=params.gravity,
            slope=params.slope,
        )
    except (KeyError, TypeError, URDFModelError) as exc:
        raise GaitFileError(f"the gait's robot record cannot be rebuilt: {exc}") from exc
    if model.identity != ident:
        diff = ", ".join(
            f"{k} {model.identity.get(k)!r} (recorded {ident.get(k)!r})"
            for k in sorted(set(model.identity) | set(ident))
            if model.identity.get(k) != ident.get(k)
        )
        raise GaitFileError(f"the gait's robot does not match its record: rebuilt {diff}")
    got, want = model.params.to_dict(), params.to_dict()
    gap = max(
        abs(got.get(k, 0.0) - want.get(k, 0.0)) / max(1.0, abs(want.get(k, 0.0))) for k in want
    )
    if set(got) != set(want) or gap > 1e-12:
        raise GaitFileError(
            f"the gait's params {params} are not its robot's {model.params} (identified from "
            "the recorded URDF)"
        )
    return model


@dataclass(frozen=True)
class Gait:
    """One step of a periodic gait on nodes ``t_0 = 0 < ... < t_N = T``.

    Attributes
    ----------
    name : str
    time : (N+1,) s
    q : (N+1, 2) rad, ``(theta_s, theta_ns)``
    dq : (N+1, 2) rad/s
    u : (N+1, n_u) N m, nodal inputs for ``actuation``
    actuation : str, see :class:`~compass_dmoc.conventions.Actuation`
    params : CompassParameters
    meta : dict, JSON-serializable summary (costs, solver status, ...)
    robot : dict or None, the URDF robot's record (:func:`robot_record`); None: ``params``
    """

    name: str
    time: Array
    q: Array
    dq: Array
    u: Array
    actuation: str
    params: CompassParameters = field(default_factory=CompassParameters)
    meta: dict[str, Any] = field(default_factory=dict)
    robot: dict[str, Any] | None = None
    #: The model of the robot, built once (by :meth:`load`, which verifies it, or by the
    #: first :meth:`model` call); not part of the gait's value.
    _model: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.time, dtype=float)
        n = t.shape[0] if t.ndim == 1 else -1
        if n < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0) or abs(t[0]) > 1e-12:
            raise GaitFileError(
                "time must be a strictly increasing (N+1,) array from 0 with N >= 1"
            )
        act = Actuation(self.actuation)
        nu = input_map(act).shape[1]
        for label, arr, cols in (("q", self.q, 2), ("dq", self.dq, 2), ("u", self.u, nu)):
            a = np.asarray(arr, dtype=float)
            if a.shape != (n, cols):
                raise GaitFileError(f"{label} must have shape ({n}, {cols}), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise GaitFileError(f"{label} has non-finite entries")
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "q", np.asarray(self.q, dtype=float))
        object.__setattr__(self, "dq", np.asarray(self.dq, dtype=float))
        object.__setattr__(self, "u", np.asarray(self.u, dtype=float))
        object.__setattr__(self, "actuation", act.value)

    # -- derived quantities ------------------------------------------------------------------
    @property
    def intervals(self) -> int:
        """Number of intervals ``N``."""
        return int(self.time.shape[0] - 1)

    @property
    def step_time(self) -> float:
        """``T`` [s]."""
        return float(self.time[-1])

    @property
    def input_map(self) -> Array:
        """``B`` (2, n_u)."""
        return input_map(self.actuation)

    @property
    def input_names(self) -> tuple[str, ...]:
        return input_names(self.actuation)

    @property
    def start_state(self) -> Array:
        """Post-impact state at ``t = 0``, ``(theta_s, theta_ns, dtheta_s, dtheta_ns)``."""
        return np.concatenate([self.q[0], self.dq[0]])

    @property
    def end_state(self) -> Array:
        """Pre-impact state at ``t = T``."""
        return np.concatenate([self.q[-1], self.dq[-1]])

    def interval_inputs(self) -> Array:
        """Interval averages ``(u_k + u_{k+1})/2`` [N m], shape (N, n_u)."""
        return 0.5 * (self.u[:-1] + self.u[1:])

    # -- sampling ------------------------------------------------------------------------------
    def sample(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """``(q, dq, u)`` at times ``t`` in ``[0, T]`` by the rule in the module docstring.

        Returns arrays of shapes ``t.shape + (2,)``, ``t.shape + (2,)``, ``t.shape + (n_u,)``.
        At an interior node the input of the interval that starts there is returned; at
        ``t = T`` that of the last interval.
        """
        tt = np.asarray(t, dtype=float)
        if np.any(tt < -1e-12) or np.any(tt > self.step_time + 1e-12):
            raise ValueError(f"sample times must lie in [0, {self.step_time}] s")
        tt = np.minimum(np.maximum(tt, 0.0), self.step_time)
        k = np.clip(np.searchsorted(self.time, tt, side="right") - 1, 0, self.intervals - 1)
        s = ((tt - self.time[k]) / (self.time[k + 1] - self.time[k]))[..., None]
        q = (1.0 - s) * self.q[k] + s * self.q[k + 1]
        dq = (1.0 - s) * self.dq[k] + s * self.dq[k + 1]
        u = self.interval_inputs()[k]
        return q, dq, u

    def generalized_forces(self) -> Array:
        """Nodal generalized forces ``B u_k`` [N m], shape (N+1, 2)."""
        return self.u @ self.input_map.T

    def model(self) -> Any:
        """The model of the gait's robot (:func:`model_from_record`), built and verified once
        per gait: every later call returns the same object."""
        if self._model is None:
            object.__setattr__(self, "_model", model_from_record(self.params, self.robot))
        return self._model

    def next_step_start(self) -> Array:
        """Configuration after the leg swap at the end of the step, ``S q_N``."""
        return LEG_SWAP @ self.q[-1]

    # -- files -----------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the gait to ``path`` (NPZ, atomically)."""
        arrays: dict[str, Any] = {
            "format": np.array(FORMAT),
            "name": np.array(self.name),
            "time": self.time,
            "u": self.u,
            "input_names": np.array(self.input_names),
            "input_map": self.input_map,
            "actuation": np.array(self.actuation),
            "params": np.array(json.dumps(self.params.to_dict())),
            "meta": np.array(json.dumps(self.meta)),
            "conventions": np.array(CONVENTIONS_TEXT),
        }
        if self.robot is not None:
            arrays["robot"] = np.array(json.dumps(self.robot))
        x = np.hstack([self.q, self.dq])
        for i, fname in enumerate(STATE_FIELDS):
            arrays[fname] = x[:, i]
        return atomic_save_npz(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Gait:
        """Read a gait file; raises :class:`GaitFileError` saying what is wrong.

        Everything read is checked before use: the file is a zip archive whose members are
        plain (never pickled) NPY arrays, ``format`` is :data:`FORMAT`, the text fields are
        strings, the node arrays are finite numbers of one length ``N + 1 >= 2``, ``u`` has
        ``N + 1`` rows, ``params`` / ``meta`` (and ``robot``, when present) are JSON objects,
        and a recorded URDF robot rebuilds to the recorded identity (:func:`model_from_record`).
        """
        p = Path(path)
        if not p.is_file():
            raise GaitFileError(f"gait file {str(p)!r} does not exist")
        data = _read_npz(p)

        def invalid(why: str) -> GaitFileError:
            return GaitFileError(f"gait file {str(p)!r} is not a valid gait file: {why}")

        fmt = _text(data, "format", invalid) if "format" in data else None
        if fmt != FORMAT:
            found = "no 'format' field" if fmt is None else f"format {fmt!r}"
            raise invalid(f"{found}, expected format {FORMAT!r}")
        missing = [
            k
            for k in ("name", "time", "u", "actuation", "params", "meta", *STATE_FIELDS)
            if k not in data
        ]
        if missing:
            raise invalid(f"it lacks the fields {missing}")
        name = _text(data, "name", invalid)
        actuation = _text(data, "actuation", invalid)
        if actuation not in {a.value for a in Actuation}:
            raise invalid(
                f"'actuation' is {actuation!r}, expected one of {[a.value for a in Actuation]}"
            )
        nodes = {k: _numbers(data, k, invalid) for k in ("time", *STATE_FIELDS)}
        for key, arr in nodes.items():
            if arr.ndim != 1:
                raise invalid(f"{key!r} must be a 1-D array, got shape {arr.shape}")
        n = nodes["time"].shape[0]
        uneven = {k: a.shape[0] for k, a in nodes.items() if a.shape[0] != n}
        if n < 2 or uneven:
            raise invalid(
                f"'time' and {list(STATE_FIELDS)} must have one length N + 1 >= 2, got "
                + ", ".join(f"{k} {a.shape[0]}" for k, a in nodes.items())
            )
        u = _numbers(data, "u", invalid)
        nu = input_map(actuation).shape[1]
        if u.shape != (n, nu) and not (nu == 1 and u.shape == (n,)):
            raise invalid(
                f"'u' must have shape ({n}, {nu}) for actuation {actuation!r}, got {u.shape}"
            )
        params_json = _json_object(data, "params", invalid)
        try:
            params = CompassParameters(**params_json)
        except (TypeError, ValueError) as exc:
            raise invalid(f"'params' are not compass parameters: {exc}") from exc
        robot = _json_object(data, "robot", invalid) if "robot" in data else None
        try:
            model = model_from_record(params, robot)
        except GaitFileError as exc:
            raise GaitFileError(f"gait file {str(p)!r}: {exc}") from exc
        x = np.stack([nodes[f] for f in STATE_FIELDS], axis=1)
        try:
            gait = cls(
                name=name,
                time=nodes["time"],
                q=x[:, :2],
                dq=x[:, 2:],
                u=u.reshape(n, nu),
                actuation=actuation,
                params=params,
                meta=_json_object(data, "meta", invalid),
                robot=robot,
            )
        except GaitFileError as exc:
            raise invalid(str(exc)) from exc
        object.__setattr__(gait, "_model", model)
        return gait


#: How a zip archive starts (an NPZ file is one).
_ZIP_MAGIC = b"PK\x03\x04"


def _read_npz(p: Path) -> dict[str, Array]:
    """Every member of the NPZ file ``p``, refusing anything but plain NPY arrays."""

    def unreadable(why: str) -> GaitFileError:
        return GaitFileError(
            f"gait file {str(p)!r} is not a valid gait file: not a readable NPZ file ({why})"
        )

    with p.open("rb") as fh:
        head = fh.read(len(_ZIP_MAGIC))
    if not head:
        raise unreadable("the file is empty")
    if head != _ZIP_MAGIC:
        # numpy would try to unpickle it and talk about allow_pickle.
        raise unreadable(f"no zip archive: it starts with {head!r}, not {_ZIP_MAGIC!r}")
    try:
        with zipfile.ZipFile(p) as archive:
            damaged = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, zlib.error) as exc:
        raise unreadable(f"damaged or truncated zip archive: {exc}") from exc
    except NotImplementedError as exc:  # zipfile's "compression method not supported"
        raise unreadable(
            f"its members use a compression that Python's zipfile cannot read ({exc}); "
            "gait files are written by numpy.savez_compressed (deflate)"
        ) from exc
    if damaged is not None:
        raise unreadable(f"member {damaged!r} is damaged (CRC mismatch)")
    data: dict[str, Array] = {}
    try:
        with np.load(p, allow_pickle=False) as z:
            for key in z.files:
                try:
                    data[key] = z[key]
                except ValueError as exc:
                    if "pickle" in str(exc) or "Object arrays" in str(exc):
                        why = f"field {key!r} holds Python objects, which gait files never do"
                    else:
                        why = f"field {key!r} is not an NPY array: {exc}"
                    raise unreadable(why) from exc
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise unreadable(str(exc)) from exc
    return data


InvalidGait = Callable[[str], GaitFileError]


def _text(data: dict[str, Array], key: str, invalid: InvalidGait) -> str:
    arr = data[key]
    if arr.shape != () or arr.dtype.kind != "U":
        raise invalid(f"{key!r} must be a string, got a {arr.dtype} array of shape {arr.shape}")
    return str(arr)


def _numbers(data: dict[str, Array], key: str, invalid: InvalidGait) -> Array:
    arr = data[key]
    if arr.dtype.kind not in "fiu" or arr.dtype == np.bool_:
        raise invalid(f"{key!r} must hold real numbers, got dtype {arr.dtype}")
    out = arr.astype(np.float64)
    if not np.all(np.isfinite(out)):
        raise invalid(f"{key!r} has non-finite entries")
    return out


def _json_object(data: dict[str, Array], key: str, invalid: InvalidGait) -> dict[str, Any]:
    text = _text(data, key, invalid)
    try:
        obj = json.loads(text)
    except ValueError as exc:
        raise invalid(f"{key!r} is not JSON: {exc}") from exc
    if not isinstance(obj, dict):
        raise invalid(f"{key!r} must be a JSON object, got {type(obj).__name__}")
    return obj
