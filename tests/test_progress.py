"""Progress of long commands: a tqdm bar with elapsed time and an estimate on a terminal
(a real pseudo-terminal here), the plain lines, unchanged, anywhere else."""

from __future__ import annotations

import fcntl
import io
import os
import pty
import re
import select
import struct
import termios
import time

import pytest

from compass_dmoc.cli import main
from compass_dmoc.cli.progress import Progress, is_iteration, is_terminal
from compass_dmoc.cli.reproduce import _stage_counter

GAIT = ["gait", "--intervals", "8", "--max-step-time", "0.8", "--cost-quadrature", "interval-work"]


class Terminal:
    """A pseudo-terminal: ``stream`` is its text side, :meth:`output` what it displayed."""

    def __init__(self) -> None:
        self.master, slave = pty.openpty()
        # 24 rows x 100 columns (a new pseudo-terminal has 0 x 0: tqdm would draw nothing).
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
        self.stream = os.fdopen(slave, "w", buffering=1)
        self.chunks: list[bytes] = []

    def drain(self) -> None:
        while select.select([self.master], [], [], 0.05)[0]:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            if not data:
                return
            self.chunks.append(data)

    def output(self) -> str:
        self.stream.flush()
        self.drain()
        return b"".join(self.chunks).decode(errors="replace")

    def close(self) -> None:
        self.stream.close()
        os.close(self.master)


@pytest.fixture
def terminal():
    term = Terminal()
    yield term
    term.close()


def test_plain_lines_when_not_a_terminal() -> None:
    out = io.StringIO()
    assert not is_terminal(out)
    with Progress("compass-dmoc gait: ", 2, unit="start", stream=out) as bar:
        bar("start 1/2 (a): converged")
        bar("start 2/2 (b): converged")
        assert bar.bar is None
    assert out.getvalue() == (
        "compass-dmoc gait: start 1/2 (a): converged\ncompass-dmoc gait: start 2/2 (b): converged\n"
    )


def test_bar_with_elapsed_time_and_estimate_on_a_terminal(terminal) -> None:
    assert is_terminal(terminal.stream)
    with Progress("compass-dmoc gait: ", 3, unit="start", stream=terminal.stream) as bar:
        for k in (1, 2, 3):
            bar(f"start {k}/3: converged")
            terminal.drain()
            time.sleep(0.15)  # tqdm redraws at most every 0.1 s
        assert bar.bar is not None and bar.bar.n == 3
    shown = terminal.output()
    for k in (1, 2, 3):
        assert f"compass-dmoc gait: start {k}/3: converged" in shown  # the lines, above the bar
    # "1/3 [00:00<00:00, ...]": done/total, elapsed < estimated time left.
    assert re.search(r"\b1/3 \[\d\d:\d\d<\d\d:\d\d", shown), shown
    assert re.search(r"100%\|.*\| 3/3 \[", shown), shown


def test_counts_only_the_messages_that_end_a_unit(terminal) -> None:
    with Progress("", 4, unit="iteration", counts=is_iteration, stream=terminal.stream) as bar:
        bar("initial gait 'x': eta = 0.1, open-loop rho = 1.2")
        bar("  iteration 1: eta = 0.1, rho = 0.9, d = 0.4 m, radius = 0.5 N m")
        bar("  iteration 2: eta = 0.1, rho = 0.8, d = 0.4 m, radius = 0.5 N m")
        assert bar.bar is not None and bar.bar.n == 2


def test_reproduce_stage_lines_move_the_bar(terminal) -> None:
    with Progress(
        "reproduce: ", unit="stage", counts=lambda _m: False, stream=terminal.stream
    ) as bar:
        log = _stage_counter(bar)
        log("stage 1/4: limit_cycle -- the passive limit cycle")
        assert bar.bar is not None and (bar.bar.n, bar.bar.total) == (0, 4)
        log("limit_cycle: ok in 1.00 s")
        log("stage 3/4: dmoc -- DMOC")
        assert (bar.bar.n, bar.bar.total) == (2, 4)
    assert re.search(r"2/4 \[\d\d:\d\d<", terminal.output())


def test_gait_command_on_a_terminal_and_off_it(terminal, monkeypatch, capsys, tmp_path) -> None:
    """The one-start gait: a bar of elapsed time on a terminal, today's lines otherwise."""
    assert main([*GAIT, "--json", str(tmp_path / "a.json")]) in (0, 1)
    plain = capsys.readouterr().err.splitlines()
    assert plain[0].startswith("compass-dmoc gait: optimizing (full, N = 8), then validating")
    assert re.fullmatch(r"compass-dmoc gait: done in \d+\.\d s", plain[1]) and len(plain) == 2
    monkeypatch.setattr("sys.stderr", terminal.stream)
    assert main([*GAIT, "--json", str(tmp_path / "b.json")]) in (0, 1)
    shown = terminal.output()
    assert re.search(r"compass-dmoc gait: 0 gait\(s\) done \[\d\d:\d\d\]", shown), shown
    assert "compass-dmoc gait: done in" in shown
