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


def _rewrite(src: Path, dst: Path, **fields: object) -> Path:
    """``src``'s arrays with ``fields`` replaced (``None`` drops one), saved as NPZ."""
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    for key, value in fields.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    np.savez(dst, **arrays)
    return dst


@pytest.mark.parametrize(
    ("corrupt", "reason"),
    [
        ("empty", "not a readable NPZ file (the file is empty)"),
        ("random", "not a readable NPZ file (no zip archive: it starts with"),
        ("npy", "not a readable NPZ file (no zip archive"),
        ("truncated", "not a readable NPZ file (damaged or truncated zip archive"),
        ("flipped", "damaged"),
        ("imploded", "compression that Python's zipfile cannot read"),
        ("pickled", "field 'meta' holds Python objects, which gait files never do"),
        ("no_format", "no 'format' field, expected format 'compass_dmoc.gait/1'"),
        ("no_theta_s", "it lacks the fields ['theta_s']"),
        ("time_2d", "'time' must be a 1-D array, got shape (11, 1)"),
        ("short_dq", "must have one length N + 1 >= 2, got time 11, theta_s 11"),
        ("u_shape", "'u' must have shape (11, 2) for actuation 'full', got (11, 3)"),
        ("time_text", "'time' must hold real numbers, got dtype <U"),
        ("u_complex", "'u' must hold real numbers, got dtype complex128"),
        ("theta_nan", "'theta_ns' has non-finite entries"),
        ("name_number", "'name' must be a string, got a float64 array of shape ()"),
        ("actuation", "'actuation' is 'legs', expected one of"),
        ("params_json", "'params' is not JSON"),
        ("params_keys", "'params' are not compass parameters"),
        ("meta_list", "'meta' must be a JSON object, got list"),
        ("time_backwards", "time must be a strictly increasing"),
    ],
)
def test_corrupt_gait_file_says_it_is_not_a_gait_file_and_why(
    corrupt: str, reason: str, tmp_path: Path
) -> None:
    good = make_gait().save(tmp_path / "good.npz")
    bad = tmp_path / "bad.npz"
    raw = good.read_bytes()
    rng = np.random.default_rng(3)
    n = make_gait().intervals + 1
    if corrupt == "empty":
        bad.write_bytes(b"")
    elif corrupt == "random":
        bad.write_bytes(rng.bytes(2000))
    elif corrupt == "npy":
        np.save(bad.with_suffix(".npy"), np.zeros(3))
        bad.with_suffix(".npy").rename(bad)
    elif corrupt == "truncated":
        bad.write_bytes(raw[: len(raw) // 2])
    elif corrupt == "flipped":
        # One byte inside the data of a member: its CRC no longer matches.
        mid = raw.index(b"theta_s.npy") + 200
        bad.write_bytes(raw[:mid] + bytes([raw[mid] ^ 0xFF]) + raw[mid + 1 :])
    elif corrupt == "imploded":
        # PKWARE's "implode" (method 6) in every header: a zip that zipfile cannot decode.
        stored = tmp_path / "stored.npz"
        np.savez(stored, theta_s=np.zeros(3))
        data = bytearray(stored.read_bytes())
        for magic, offset in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):
            start = data.find(magic)
            while start >= 0:
                data[start + offset : start + offset + 2] = (6).to_bytes(2, "little")
                start = data.find(magic, start + 4)
        bad.write_bytes(bytes(data))
    elif corrupt == "pickled":
        _rewrite(good, bad, meta=np.array([{"eta": 1}], dtype=object))
    else:
        fields: dict[str, object] = {
            "no_format": {"format": None},
            "no_theta_s": {"theta_s": None},
            "time_2d": {"time": np.linspace(0, 0.7, n)[:, None]},
            "short_dq": {"dtheta_s": np.zeros(n - 1)},
            "u_shape": {"u": np.zeros((n, 3))},
            "time_text": {"time": np.array([str(v) for v in range(n)])},
            "u_complex": {"u": np.zeros((n, 2), dtype=complex)},
            "theta_nan": {"theta_ns": np.full(n, np.nan)},
            "name_number": {"name": np.array(3.0)},
            "actuation": {"actuation": np.array("legs")},
            "params_json": {"params": np.array("{mass")},
            "params_keys": {"params": np.array('{"wings": 2}')},
            "meta_list": {"meta": np.array("[1, 2]")},
            "time_backwards": {"time": np.linspace(0.7, 0, n)},
        }[corrupt]
        _rewrite(good, bad, **fields)
    with pytest.raises(GaitFileError) as info:
        Gait.load(bad)
    message = str(info.value)
    assert message.startswith(f"gait file {str(bad)!r} is not a valid gait file: "), message
    assert reason in message, message
    assert "allow_pickle" not in message and "pickle.load" not in message
