"""The search of the gait optimizer: guesses re-timed to move the crossing of the legs (a
search dimension of the strict-clearance problem), the hip-only guesses of a multi-start
search, and the per-start table of what it found."""

from __future__ import annotations

import numpy as np
import pytest

from compass_dmoc.design import (
    controlled_symmetries_guess,
    crossing_fraction,
    crossing_shifted,
    initial_guesses,
)
from compass_dmoc.ocp import GaitBounds, GaitSettings, crossing_node, resample_path


@pytest.mark.parametrize("fraction", [0.2, 0.3, 0.45, 0.6])
def test_crossing_shifted_moves_the_crossing_and_keeps_the_path(fraction: float) -> None:
    g = controlled_symmetries_guess()
    sc = crossing_fraction(g)
    # the paper's controlled-symmetries step: the legs pass each other at ~0.4 T
    assert 0.3 < sc < 0.5
    h = crossing_shifted(g, fraction)
    s = h.time / h.step_time
    diff = h.q[:, 0] - h.q[:, 1]
    # swing leg behind before the new crossing, ahead after it (away from the ends, where
    # both legs are at the heel-strike configuration)
    assert np.all(diff[(s > 0.02) & (s < fraction - 0.01)] > 0.0)
    assert np.all(diff[(s > fraction + 0.01) & (s < 0.98)] < 0.0)
    # the same step time, boundary configurations and path (the warp only re-times it)
    assert h.step_time == g.step_time
    np.testing.assert_allclose(h.q[[0, -1]], g.q[[0, -1]], atol=1e-12)
    assert h.q[:, 0].min() >= g.q[:, 0].min() - 1e-12
    assert h.q[:, 0].max() <= g.q[:, 0].max() + 1e-12
    # its N = 30 crossing node is the node just before the requested crossing time
    assert crossing_node(resample_path(h, 30)) == int(np.floor(fraction * 30 - 1e-9))


def test_crossing_shifted_velocities_are_the_retimed_path_rates() -> None:
    g = controlled_symmetries_guess()
    h = crossing_shifted(g, 0.25)
    # dq' = d/dt q(T psi(t/T)) by central differences of the re-timed path, inside each
    # linear piece of the warp
    t = h.time
    dq_fd = np.gradient(h.q, t, axis=0)
    inside = (np.abs(t / h.step_time - 0.25) > 0.02) & (t > t[2]) & (t < t[-3])
    np.testing.assert_allclose(h.dq[inside], dq_fd[inside], atol=0.05)


def test_bad_crossing_fraction_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="crossing fraction"):
        crossing_shifted(controlled_symmetries_guess(), 1.0)


def test_strict_hip_only_guesses_move_the_crossing_scuffed_ones_do_not() -> None:
    strict = GaitSettings(actuation="under", intervals=30)
    scuffed = strict.with_(bounds=GaitBounds(scuff_depth=0.01))
    a = initial_guesses(strict, 8, seed=3)
    assert [x[0] for x in a] == [x[0] for x in initial_guesses(strict, 8, seed=3)]
    moved = [g for label, g in a if "legs cross at" in label]
    assert len(moved) == 2
    for g in moved:
        assert 0.25 <= crossing_fraction(g) <= 0.45
    assert any(label.startswith("passive") for label, _ in a)
    b = initial_guesses(scuffed, 8, seed=3)
    assert not any("legs cross at" in label for label, _ in b)
    assert any(label.startswith("passive") for label, _ in b)
