"""Property: every ``compass-dmoc`` run ends, with exit code 0, 1 or 2, and no traceback.

Hypothesis draws each sub-command's options (valid values, nonsense strings, negatives,
NaN, infinities, huge numbers, unknown options) and corrupt gait files (truncated NPZ,
random bytes, flipped bytes, missing or ill-shaped fields, pickled object arrays, bad
JSON). Problem sizes stay tiny (a few intervals, one step, ``--quick``) so that a valid
request finishes in seconds; a run that exceeds :data:`CPU_LIMIT` counts as a hang.
Exit code 2 must come with one ``compass-dmoc CMD: error: ...`` line.

Most runs call :func:`compass_dmoc.cli.main` in this process (no interpreter start-up per
example); a few go through the installed console script in a subprocess. The examples
are derandomized, so CI draws the same ones on every run.

Failures whose fix belongs to another part of issue 14 are collected and turn the test
into an expected failure naming the owner (the corrupt-file messages of ``Gait.load``);
any other failure fails the test.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, currently_in_test_context, event, given, settings
from hypothesis import strategies as st

from compass_dmoc.cli import main
from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle

#: CPU seconds one in-process run may take (the valid requests drawn here take 0.1-5 s),
#: and wall-clock seconds, for a run that waits rather than computes.
CPU_LIMIT = 20.0
WALL_LIMIT = 180.0
#: The one-line error of exit code 2 (argparse's and :func:`compass_dmoc.cli.main`'s).
ERROR_LINE = re.compile(r"^compass-dmoc(?: [\w-]+)?: error: \S")
SETTINGS = settings(
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


# -- running the command line -----------------------------------------------------------------


class _Hang(BaseException):
    """Raised by the alarm in a run that exceeded a limit (a BaseException, so that the
    library's ``except Exception`` cannot swallow it)."""


@dataclass
class Run:
    argv: list[str]
    code: int | None  # None: the run raised (exception) or hung
    out: str
    err: str
    exception: BaseException | None = None
    frames: tuple[str, ...] = ()  # files of the raising traceback

    def describe(self) -> str:
        what = (
            f"raised {type(self.exception).__name__}: {self.exception}"
            if self.exception is not None
            else f"exit {self.code}"
        )
        return f"compass-dmoc {' '.join(self.argv)}: {what}\nstderr tail:\n{self.err[-1500:]}"


@contextlib.contextmanager
def _alarms(cpu_seconds: float, wall_seconds: float) -> Iterator[None]:
    """Raise _Hang after ``cpu_seconds`` of this process's CPU time (a limit that does not
    depend on the machine's load) or ``wall_seconds`` of real time (a run that waits).

    pytest-timeout's own real-time alarm, if armed, is put back afterwards with what is
    left of it."""

    def on_alarm(signum: int, frame: Any) -> None:
        raise _Hang(f"still running after {cpu_seconds:g} CPU s or {wall_seconds:g} s")

    previous = {sig: signal.signal(sig, on_alarm) for sig in (signal.SIGPROF, signal.SIGALRM)}
    start = time.monotonic()
    signal.setitimer(signal.ITIMER_PROF, cpu_seconds)
    outer, _ = signal.setitimer(signal.ITIMER_REAL, wall_seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0.0)
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if outer > 0.0:
            signal.setitimer(signal.ITIMER_REAL, max(outer - (time.monotonic() - start), 1e-3))


@contextlib.contextmanager
def _memory_cap(extra: int) -> Iterator[None]:
    """Cap this process's address space at its current size + ``extra`` bytes, so that a
    request that allocates without bound raises MemoryError instead of exhausting the
    machine (restored afterwards: the soft limit may rise back to the hard one)."""
    with open("/proc/self/statm") as f:
        size = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = size + extra if hard == resource.RLIM_INFINITY else min(hard, size + extra)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@contextlib.contextmanager
def _working_directory(path: Path) -> Iterator[None]:
    before = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(before)


def run_in_process(argv: list[str], cwd: Path) -> Run:
    """``main(argv)`` run in ``cwd`` with stdout/stderr captured, SystemExit read as the
    exit code, within the limits above and 3 GB more memory."""
    out, err = io.StringIO(), io.StringIO()
    code: int | None = None
    exception: BaseException | None = None
    frames: tuple[str, ...] = ()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), _working_directory(cwd):
        try:
            with _memory_cap(3 * 2**30), _alarms(CPU_LIMIT, WALL_LIMIT):
                code = main(argv)
        except SystemExit as exc:  # argparse: 2 for bad arguments, 0 for --help
            code = exc.code if isinstance(exc.code, int) else 1
        except (Exception, _Hang) as exc:  # noqa: BLE001 -- what the property looks for
            exception = exc
            frames = tuple(f.filename for f in traceback.extract_tb(exc.__traceback__))
    return Run(argv, code, out.getvalue(), err.getvalue(), exception, frames)


def run_subprocess(argv: list[str], cwd: Path, cpu_seconds: float = CPU_LIMIT) -> Run:
    """The installed console script, killed (SIGXCPU, then a hang) after ``cpu_seconds`` of
    its own CPU time or WALL_LIMIT seconds of real time."""
    exe = shutil.which("compass-dmoc") or str(Path(sys.executable).parent / "compass-dmoc")

    def limit_cpu() -> None:
        seconds = int(math.ceil(cpu_seconds))
        resource.setrlimit(resource.RLIMIT_CPU, (seconds, seconds + 1))

    try:
        proc = subprocess.run(
            [exe, *argv],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=WALL_LIMIT,
            preexec_fn=limit_cpu,
        )
    except subprocess.TimeoutExpired as exc:
        return Run(argv, None, "", str(exc.stderr or ""), _Hang(str(exc)))
    if proc.returncode in (-signal.SIGXCPU, -signal.SIGKILL):
        hang = _Hang(f"killed after {cpu_seconds:g} CPU s")
        return Run(argv, None, proc.stdout, proc.stderr, hang)
    return Run(argv, proc.returncode, proc.stdout, proc.stderr)


def check(run: Run) -> None:
    """The property: exit 0, 1 or 2, no traceback, and bad input said in one error line."""
    if run.exception is not None:
        pytest.fail(run.describe())
    assert run.code in (0, 1, 2), run.describe()
    if currently_in_test_context():
        event(f"{run.argv[0]}: exit {run.code}")
    text = run.out + run.err
    assert "Traceback (most recent call last)" not in text, run.describe()
    if run.code == 2:
        errors = [line for line in run.err.splitlines() if ERROR_LINE.match(line)]
        assert len(errors) == 1, run.describe()


# -- option values ------------------------------------------------------------------------------

# (Not "--": argparse 3.11 turns "--opt=--" into an empty list without calling the type.)
NONSENSE = st.sampled_from(["", "abc", "1e999x", "1,5", "0x10", "1e", "½", "nan nan"])
PARSEABLE_BAD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "-inf", "inf", "-1", "0", "-0.0", "1e308", "-1e308", "5e-324"]),
)


def number(valid: st.SearchStrategy[float]) -> st.SearchStrategy[str]:
    """A float option's token: valid half of the time, else a float the code must refuse or
    survive (negative, zero, NaN, infinite, huge, subnormal), sometimes not a number."""
    good = valid.map(lambda v: f"{v:.6g}")
    return st.one_of(good, good, PARSEABLE_BAD, PARSEABLE_BAD, NONSENSE)


def refused_or(valid: st.SearchStrategy[float]) -> st.SearchStrategy[str]:
    """A bound's token: a valid value or one the command must refuse (zero, negative, not
    finite, not a number). Valid but infeasible values are left to the explicit cases of
    test_infeasible_requests_end_within_seconds: their solves do not end in time yet."""
    refused = st.sampled_from(["0", "-1", "-1e308", "nan", "inf", "-inf", "abc", ""])
    good = valid.map(lambda v: f"{v:.6g}")
    return st.one_of(good, good, refused)


def count(lo: int, hi: int) -> st.SearchStrategy[str]:
    """An integer option's token: a small valid count half of the time, else zero, negative,
    huge or not an integer. (Valid counts stay small: a huge one is refused or a long
    request, not what this test can wait for.)"""
    good = st.integers(lo, hi).map(str)
    bad = st.one_of(st.integers(-(10**30), 0), st.integers(10**6, 10**30)).map(str)
    return st.one_of(good, good, bad, bad, st.sampled_from(["1.5", "1e3", "abc", "", "nan"]))


def choice(values: tuple[str, ...]) -> st.SearchStrategy[str]:
    good = st.sampled_from(values)
    return st.one_of(good, good, good, st.sampled_from(["", "bogus", "FULL", "none"]))


def argv_for(
    draw: Any,
    command: str,
    positional: list[str],
    options: dict[str, st.SearchStrategy[str] | None],
    base: list[str],
) -> list[str]:
    """``command positional base [random subset of options]`` (None: a flag), values as
    ``--option=VALUE`` so that negative numbers reach the code; now and then an unknown
    option or a stray argument. Later options override ``base`` (argparse)."""
    argv = [command, *positional, *base]
    names = sorted(options)
    for name in draw(st.lists(st.sampled_from(names), max_size=5, unique=True)):
        strategy = options[name]
        argv.append(name if strategy is None else f"{name}={draw(strategy)}")
    extra = draw(st.sampled_from([None] * 10 + ["--bogus", "stray"]))
    if extra is not None:
        argv.append(extra)
    return argv


def physical_options() -> dict[str, st.SearchStrategy[str] | None]:
    return {
        "--mass-leg": number(st.floats(0.5, 50.0)),
        "--mass-hip": number(st.floats(0.5, 50.0)),
        "--leg-length": number(st.floats(0.5, 2.0)),
        "--gravity": number(st.floats(1.0, 20.0)),
        "--slope": number(st.floats(-0.1, 0.1)),
    }


# -- fixtures -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory with a tiny valid gait file (the controlled-symmetries step, N = 8), a
    plain file and an unwritable-path marker, in which the runs write their outputs."""
    d = tmp_path_factory.mktemp("cli_properties")
    lc = controlled_symmetries_limit_cycle(actuation="full")
    lc.to_gait(8, "tiny controlled-symmetries").save(d / "tiny.npz")
    (d / "a_file").write_text("not a directory\n")
    return d


def paths(workdir: Path, suffix: str) -> st.SearchStrategy[str]:
    """An output path: writable, inside a regular file, in a missing directory, a directory."""
    return st.sampled_from(
        [
            str(workdir / f"out{suffix}"),
            str(workdir / "a_file" / f"x{suffix}"),
            str(workdir / "missing" / "deeper" / f"x{suffix}"),
            str(workdir),
            "",
        ]
    )


# -- the sub-commands ---------------------------------------------------------------------------


def test_limit_cycle_options(workdir: Path) -> None:
    @settings(SETTINGS, max_examples=14)
    @given(st.data())
    def prop(data: st.DataObject) -> None:
        options = {
            **physical_options(),
            "--controller": choice(("controlled-symmetries", "passive")),
            "--gamma": number(st.floats(0.01, 0.2)),
            "--json": paths(workdir, ".json"),
            "--npz": paths(workdir, ".npz"),
        }
        check(run_in_process(argv_for(data.draw, "limit-cycle", [], options, []), workdir))

    prop()


def test_dmoc_options(workdir: Path) -> None:
    @settings(SETTINGS, max_examples=10)
    @given(st.data())
    def prop(data: st.DataObject) -> None:
        options = {
            "--intervals": count(2, 4),
            "--objective": choice(("effort-squared", "effort")),
            "--actuation": choice(("generalized", "full", "under")),
            "--torque-limit": refused_or(st.floats(60.0, 1e4)),
            "--guess": choice(("controlled-symmetries", "straight-line")),
            "--json": paths(workdir, ".json"),
            "--npz": paths(workdir, ".npz"),
            "--verbose": None,
        }
        check(
            run_in_process(argv_for(data.draw, "dmoc", [], options, ["--intervals", "3"]), workdir)
        )

    prop()


def test_gait_options(workdir: Path) -> None:
    @settings(SETTINGS, max_examples=10)
    @given(st.data())
    def prop(data: st.DataObject) -> None:
        options = {
            "--actuation": choice(("full", "under")),
            "--intervals": count(4, 5),
            "--min-step-length": number(st.floats(0.3, 0.4)),
            "--max-step-length": number(st.floats(0.6, 0.9)),
            "--min-step-time": number(st.floats(0.2, 0.4)),
            "--max-step-time": number(st.floats(1.2, 2.0)),
            "--torque-limit": refused_or(st.floats(60.0, 500.0)),
            "--scuff-depth": number(st.floats(0.0, 0.01)),
            "--starts": count(1, 1),
            "--seed": count(0, 3),
            "--formulation": st.sampled_from(["one-shot", "bogus", ""]),
            "--cost-quadrature": choice(("endpoint-power", "interval-work")),
            "--work-per-actuator": None,
            "--sweep-step-length": st.sampled_from(["0.35:0.4:0", "a:b:c", "0.4:0.3:2", "1:2"]),
            "--max-spectral-radius": number(st.floats(0.5, 1.5)),
            "--stability-knots": count(2, 3),
            "--stability-iterations": count(0, 1),
            "--json": paths(workdir, ".json"),
            "--npz": paths(workdir, ".npz"),
            **physical_options(),
        }
        # the stability-aware search at its smallest (its defaults take minutes)
        base = ["--intervals", "4", "--stability-knots", "2", "--stability-iterations", "1"]
        check(run_in_process(argv_for(data.draw, "gait", [], options, base), workdir))

    prop()


def test_stability_options(workdir: Path) -> None:
    tiny = str(workdir / "tiny.npz")

    @settings(SETTINGS, max_examples=12)
    @given(st.data())
    def prop(data: st.DataObject) -> None:
        options = {
            "--controller": choice(
                ("feedforward", "feedforward-phase", "pd-time", "phase", "lqr-time", "all")
            ),
            "--interpolation": choice(("auto", "spline", "piecewise-constant")),
            "--phase": choice(("auto", "stance", "linear")),
            "--actuation": choice(("full", "under")),
            "--kp": st.sampled_from(["10", "10", "10,20", "abc", "nan", "-1", "1e308,1", ","]),
            "--kd": st.sampled_from(["1", "1", "1,2", "", "inf", "-1"]),
            "--kv": number(st.floats(0.0, 5.0)),
            "--lqr-q": st.sampled_from(
                ["1,1,1,1", "1,1,1", "-1,1,1,1", "nan,1,1,1", "1e308,0,0,0"]
            ),
            "--lqr-r": number(st.floats(0.1, 10.0)),
            "--torque-limit": number(st.floats(10.0, 200.0)),
            "--steps": count(1, 2),
            "--rho-max": st.sampled_from(["0", "-1", "nan", "a,b", "0.9,", ""]),
            "--knots": count(3, 3),
            "--iterations": count(1, 1),
            "--json": paths(workdir, ".json"),
        }
        base = ["--quick", "--steps", "1", "--controller", "feedforward"]
        check(run_in_process(argv_for(data.draw, "stability", [tiny], options, base), workdir))

    prop()


def test_export_bag_options(workdir: Path) -> None:
    tiny = str(workdir / "tiny.npz")

    @settings(SETTINGS, max_examples=20)
    @given(st.data())
    def prop(data: st.DataObject) -> None:
        gait = data.draw(st.sampled_from([tiny, "controlled-symmetries", "no-such-gait", ""]))
        out = data.draw(st.sampled_from([".mcap", ".db3", "_dir"]))
        target = workdir / f"bag{data.draw(st.integers(0, 10**9))}{out}"
        options = {
            "--steps": count(1, 2),
            "--rate": number(st.floats(1.0, 400.0)),
            "--first-stance": choice(("left", "right")),
            "--frame-id": st.sampled_from(["world", "", "odom"]),
            "--start-time": number(st.floats(0.0, 2e9)),
            "--n-intervals": count(3, 8),
            "--storage": choice(("mcap", "sqlite3")),
            "--out": paths(workdir, ".mcap"),
        }
        base = ["--out", str(target), "--n-intervals", "6", "--rate", "20"]
        check(run_in_process(argv_for(data.draw, "export-bag", [gait], options, base), workdir))

    prop()


def test_reproduce_refuses_bad_requests(workdir: Path) -> None:
    """Only requests that fail before any stage runs (a valid ``reproduce`` takes a minute:
    test_reproduce.py runs it)."""

    @settings(SETTINGS, max_examples=8)
    @given(st.data())
    def prop(data: st.DataObject) -> None:
        out = data.draw(
            st.sampled_from([str(workdir / "a_file"), str(workdir / "a_file" / "sub"), ""])
        )
        options = {
            "--only": st.sampled_from(["bogus", "", "energy;rm"]),
            "--quick": None,
            "--no-cache": None,
            "--quiet-solver": None,
        }
        argv = argv_for(data.draw, "reproduce", [], options, ["--out", out])
        run = run_in_process(argv, workdir)
        check(run)
        assert run.code == 2, run.describe()

    prop()


# -- corrupt gait files -------------------------------------------------------------------------


def _npz_bytes(arrays: dict[str, Any], allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays, allow_pickle=allow_pickle)
    return buf.getvalue()


def _fields(path: Path) -> dict[str, Any]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


ODD_ARRAYS = st.sampled_from(
    [
        np.zeros(0),
        np.zeros((3, 3, 3)),
        np.array(1.5),
        np.array("text"),
        np.array([np.nan, 1.0, 2.0]),
        np.arange(5, dtype=np.int8),
        np.array([b"\x00\xff"]),
        np.array([1 + 2j, 3j]),
        np.ones(100),
        np.array(["a", "b"]),
    ]
)


@st.composite
def corrupt_gait_file(draw: Any, valid: bytes, fields: dict[str, Any]) -> bytes:
    """The bytes of a broken gait file, built from a valid one."""
    kind = draw(
        st.sampled_from(
            ["truncate", "random", "flip", "drop", "reshape", "pickled", "json", "value"]
        )
    )
    if kind == "truncate":
        return valid[: draw(st.integers(0, len(valid) - 1))]
    if kind == "random":
        return draw(st.binary(max_size=2000))
    if kind == "flip":
        data = bytearray(valid)
        for i in draw(st.lists(st.integers(0, len(data) - 1), min_size=1, max_size=8)):
            data[i] ^= draw(st.integers(1, 255))
        return bytes(data)
    arrays = dict(fields)
    name = draw(st.sampled_from(sorted(arrays)))
    if kind == "drop":
        del arrays[name]
    elif kind == "reshape":
        arrays[name] = draw(ODD_ARRAYS)
    elif kind == "pickled":
        arrays[name] = np.array([{"a": 1}, None, "x"], dtype=object)
        return _npz_bytes(arrays, allow_pickle=True)
    elif kind == "json":
        key = draw(st.sampled_from(["params", "meta"]))
        arrays[key] = np.array(
            draw(st.sampled_from(['{"mass_leg": -1}', "{", "[]", '{"bogus": 1}', "null", "1e999"]))
        )
    else:
        key = draw(st.sampled_from(["format", "actuation", "name", "time", "u"]))
        arrays[key] = draw(
            st.sampled_from(
                [
                    np.array("compass_dmoc.gait/9"),
                    np.array("sideways"),
                    np.array(""),
                    fields["time"][::-1].copy(),
                    np.full_like(fields["time"], np.nan),
                    np.zeros((2, 2)),
                ]
            )
        )
    return _npz_bytes(arrays)


def test_corrupt_gait_files(workdir: Path) -> None:
    """export-bag (cheap) on every corrupt file; stability on a few of them."""
    tiny = workdir / "tiny.npz"
    valid, fields = tiny.read_bytes(), _fields(tiny)
    counter = iter(range(10**6))

    @settings(SETTINGS, max_examples=30)
    @given(corrupt_gait_file(valid, fields), st.integers(0, 14))
    def prop(blob: bytes, which: int) -> None:
        i = next(counter)
        path = workdir / f"corrupt{i}.npz"
        path.write_bytes(blob)
        if which == 0:
            argv = ["stability", str(path), "--quick", "--steps", "1"]
        else:
            argv = ["export-bag", str(path), "--out", str(workdir / f"c{i}.mcap"), "--rate", "10"]
        check(run_in_process(argv, workdir))

    prop()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("u", np.zeros((3, 3, 3))),
        ("time", np.zeros((2, 2))),
        ("params", np.array(1.5)),
        ("meta", np.array(["a", "b"])),
        ("theta_s", np.ones(100)),
        ("theta_ns", np.array(1.5)),
        ("actuation", np.array("sideways")),
        ("u", np.array([1 + 2j, 3j])),
    ],
    ids=["u-3d", "time-2d", "params-scalar", "meta-list", "theta_s-long", "theta_ns-scalar",
         "actuation-unknown", "u-too-short"],
)  # fmt: skip
def test_ill_shaped_gait_file_fields(field: str, value: Any, workdir: Path) -> None:
    """The corruptions the property test met, each on its own: exit 2, one error line."""
    arrays = _fields(workdir / "tiny.npz")
    arrays[field] = value
    path = workdir / f"ill_{field}_{value.shape}.npz"
    path.write_bytes(_npz_bytes(arrays))
    run = run_in_process(["export-bag", str(path), "--out", str(workdir / "ill.mcap")], workdir)
    check(run)
    assert run.code == 2, run.describe()


# -- the console script itself, and requests the solver cannot meet -------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["dmoc", "--intervals", "abc"],
        ["limit-cycle", "--mass-leg", "1e300"],
        ["export-bag", "a_file", "--out", "x.mcap"],
        ["stability", "tiny.npz", "--quick", "--steps", "1", "--controller", "feedforward"],
    ],
    ids=["dmoc-bad-int", "limit-cycle-huge-mass", "export-bag-not-a-gait", "stability-tiny"],
)
def test_console_script(argv: list[str], workdir: Path) -> None:
    check(run_subprocess(argv, workdir))


@pytest.mark.parametrize(
    "argv",
    [
        ["dmoc", "--intervals", "4", "--torque-limit", "0.5"],
        ["gait", "--intervals", "6", "--min-step-length", "0.9", "--torque-limit", "5"],
    ],
    ids=["dmoc", "gait"],
)
def test_infeasible_requests_end_within_seconds(argv: list[str], tmp_path: Path) -> None:
    """A subprocess with 8 s of CPU (start-up takes 1-2 s): ProxQP's time inside one
    subproblem cannot be cut by a signal in this process."""
    run = run_subprocess(argv, tmp_path, cpu_seconds=8.0)
    check(run)
    assert run.code == 1, run.describe()
