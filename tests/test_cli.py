"""The shared command-line pieces: physical-parameter options and help defaults from code."""

from __future__ import annotations

import pytest

from compass_dmoc.cli import build_parser, main, parameters_from_args
from compass_dmoc.ocp import GaitBounds
from compass_dmoc.parameters import CompassParameters


@pytest.mark.parametrize("command", ["limit-cycle", "gait"])
def test_physical_parameter_options_reach_the_parameters(command: str) -> None:
    args = build_parser().parse_args(
        [command, "--mass-leg", "6", "--mass-hip", "12", "--leg-length", "0.9", "--gravity", "9.81"]
    )
    params = parameters_from_args(args, slope=0.02)
    assert params == CompassParameters(
        mass_leg=6.0, mass_hip=12.0, leg_length=0.9, gravity=9.81, slope=0.02
    )


@pytest.mark.parametrize("command", ["limit-cycle", "gait"])
def test_defaults_are_the_papers(command: str) -> None:
    args = build_parser().parse_args([command])
    assert args.slope is None
    assert parameters_from_args(args, slope=0.0) == CompassParameters()


def test_gait_help_shows_the_bounds_defaults_from_code(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["gait", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    b = GaitBounds()
    assert (
        "--max-step-time S step-time ceiling [s]; longer open-loop steps fail the replay "
        f"(default: {b.max_step_time})" in text
    )
    assert f"(default {b.torque_limit:g} N m full," in text
    assert "(default: None)" not in text


@pytest.mark.parametrize(
    "argv, message",
    [
        (["gait", "--mass-leg", "-1"], "mass_leg must be a positive finite number"),
        (["limit-cycle", "--leg-length", "nan"], "leg_length"),
    ],
)
def test_bad_physical_parameters_exit_2_with_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
