"""The README's Python example runs as printed and shows what its comments promise."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from compass_dmoc.gait_file import Gait
from compass_dmoc.hybrid import closed_form_impact_map, swing_foot_height

README = Path(__file__).resolve().parent.parent / "README.md"
NUMBER = r"-?\d+\.\d+(?:e[-+]\d+)?"


def test_readme_example_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no Python example"
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0], str(README), "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3, lines
    # the heel-strike state, the step time and cost: the paper's (Sec. III) to its digits
    pre = [float(v) for v in re.findall(NUMBER, lines[0])]
    np.testing.assert_allclose(pre, [-0.2884, 0.2884, -1.6009, -1.9762], atol=1e-4)
    step_time, cost = (float(v) for v in re.findall(NUMBER, lines[1]))
    assert step_time == pytest.approx(0.7433, abs=2e-4)
    assert cost == pytest.approx(8.0032, rel=1e-3)
    multipliers = [float(v) for v in re.findall(NUMBER, lines[2])]
    assert len(multipliers) == 3 and max(multipliers) < 1.0  # "all < 1: the gait is stable"
    # the saved file is one step of that gait: it ends on the guard and resets to its start
    gait = Gait.load(tmp_path / "cs_gait.npz")
    assert gait.name == "controlled-symmetries" and gait.intervals == 100
    assert gait.step_time == pytest.approx(step_time, rel=1e-12)
    np.testing.assert_allclose(gait.end_state, pre, atol=1e-8)
    assert abs(float(swing_foot_height(gait.params, gait.q[-1]))) < 1e-8
    np.testing.assert_allclose(
        closed_form_impact_map(gait.params, gait.end_state), gait.start_state, atol=1e-8
    )
