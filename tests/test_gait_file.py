"""The gait file: round trip, sampling rule, and clear errors on bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from compass_dmoc.gait_file import Gait, GaitFileError
from compass_dmoc.parameters import CompassParameters


def make_gait(n: int = 10) -> Gait:
    t = np.linspace(0.0, 0.7, n + 1)
    s = t / t[-1]
    q = np.stack([0.3 - 0.6 * s, -0.3 + 0.6 * s], axis=1)
    dq = np.gradient(q, t, axis=0)
    u = np.stack([np.sin(3 * t), np.cos(2 * t)], axis=1)
    return Gait("test", t, q, dq, u, "full", CompassParameters(mass_hip=12.0), {"eta": 0.01})


def test_round_trip(tmp_path: Path) -> None:
    g = make_gait()
    path = g.save(tmp_path / "g.npz")
    h = Gait.load(path)
    np.testing.assert_array_equal(h.q, g.q)
    np.testing.assert_array_equal(h.dq, g.dq)
    np.testing.assert_array_equal(h.u, g.u)
    assert h.params == g.params and h.meta == g.meta and h.actuation == "full"
    with np.load(path) as z:  # fields are named, not positional
        assert {"theta_s", "theta_ns", "dtheta_s", "dtheta_ns", "time", "u"} <= set(z.files)


def test_sampling_rule() -> None:
    g = make_gait()
    q, dq, u = g.sample(g.time)
    np.testing.assert_allclose(q, g.q, atol=1e-15)
    np.testing.assert_allclose(dq, g.dq, atol=1e-15)
    mid = 0.5 * (g.time[3] + g.time[4])
    qm, _, um = g.sample(mid)
    np.testing.assert_allclose(qm, 0.5 * (g.q[3] + g.q[4]), atol=1e-15)
    np.testing.assert_allclose(um, 0.5 * (g.u[3] + g.u[4]), atol=1e-15)  # interval average
    with pytest.raises(ValueError, match="sample times"):
        g.sample(1.0)


def test_bad_files_get_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(GaitFileError, match="does not exist"):
        Gait.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(GaitFileError, match="not a readable NPZ"):
        Gait.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(GaitFileError, match="format"):
        Gait.load(other)


def test_invalid_gait_rejected() -> None:
    g = make_gait()
    with pytest.raises(GaitFileError, match="u must have shape"):
        Gait("x", g.time, g.q, g.dq, g.u[:, :1], "full")
    with pytest.raises(GaitFileError, match="strictly increasing"):
        Gait("x", g.time[::-1], g.q, g.dq, g.u, "full")
    with pytest.raises(ValueError):
        Gait("x", g.time, g.q, g.dq, g.u, "sideways")
