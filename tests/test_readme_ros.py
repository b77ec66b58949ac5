"""The README's ROS 2 section, command for command: the pip-installed node's lines and the
bag lines run here as printed; the workspace lines run in ``test_ros_node.py``."""

from __future__ import annotations

import re
import shlex
import signal
import sys
from pathlib import Path

import pytest
from conftest_ros import Process, ros_env

pytest.importorskip("rclpy")

from rosbags.highlevel import AnyReader  # noqa: E402

from compass_dmoc.gaits.registry import load_gait  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def _ros_section_commands() -> list[list[str]]:
    """Every command line of the bash blocks of the README's ROS 2 section, split as a shell
    would (comments dropped), except the workspace block's."""
    text = (REPO / "README.md").read_text()
    section = re.search(r"^## ROS 2.*?(?=^## |\Z)", text, flags=re.S | re.M)
    assert section, "README has no ROS 2 section"
    blocks = re.findall(r"```bash\n(.*?)```", section.group(0), flags=re.S)
    workspace = [b for b in blocks if "colcon build" in b]
    assert len(workspace) == 1, "the workspace block is run by test_ros_node.py"
    commands = []
    for block in blocks:
        if block in workspace:
            continue
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if words:
                commands.append(words)
    return commands


COMMANDS = _ros_section_commands()


def test_every_command_of_the_section_is_run_here() -> None:
    programs = {c[0] for c in COMMANDS}
    assert programs == {"compass-dmoc-node", "compass-dmoc"}, programs
    assert all(c[1] == "export-bag" for c in COMMANDS if c[0] == "compass-dmoc")


@pytest.fixture
def workdir(tmp_path: Path) -> Path:
    """A directory holding ``results/gait.npz``, as the README's lines expect."""
    load_gait("optimal-full").save(tmp_path / "results" / "gait.npz")
    return tmp_path


@pytest.mark.parametrize(
    "command",
    [c for c in COMMANDS if c[0] == "compass-dmoc-node"],
    ids=lambda c: " ".join(c[1:]),
)
def test_node_line_publishes_and_stops_on_sigint(command: list[str], workdir: Path) -> None:
    env = ros_env(workdir)
    with Process([str(BIN / command[0]), *command[1:]], env, cwd=workdir) as node:
        node.wait_for_line("publishing", 60.0, stream="stderr")
        node.proc.send_signal(signal.SIGINT)
        assert node.wait(20.0) == 0, node.err
    assert "Traceback" not in node.out + node.err


@pytest.mark.parametrize(
    "command", [c for c in COMMANDS if c[0] == "compass-dmoc"], ids=lambda c: " ".join(c[1:])
)
def test_bag_line_writes_the_walk(command: list[str], workdir: Path) -> None:
    env = ros_env(workdir)
    with Process([str(BIN / command[0]), *command[1:]], env, cwd=workdir) as run:
        assert run.wait(300.0) == 0, run.err
    out = workdir / command[command.index("--out") + 1]
    gait_arg = command[2]
    gait = load_gait(str(workdir / gait_arg) if gait_arg.endswith(".npz") else gait_arg)
    with AnyReader([out]) as reader:
        states = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/JointState"]
        count = sum(1 for _ in reader.messages(connections=states))
    if "--steps" in command and "--rate" in command:
        steps = int(command[command.index("--steps") + 1])
        rate = float(command[command.index("--rate") + 1])
        # samples at i / rate over the walk of `steps` steps, its end included
        assert abs(count - steps * gait.step_time * rate) <= 2, count
    else:
        assert count > 1
