"""``--scheduler``: the gait command's starts and sweeps on a Dask cluster give the results
of the local process pool; a bad address is one error line, quickly."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from distributed import LocalCluster  # noqa: E402

from compass_dmoc.cli import build_parser, executors, main  # noqa: E402

#: A tiny, fast problem: 8 intervals, the paper's interval-work quadrature.
GAIT = ["gait", "--intervals", "8", "--max-step-time", "0.8", "--cost-quadrature", "interval-work"]


@pytest.fixture(scope="module")
def scheduler():
    """A TCP scheduler address of a local cluster: two worker processes of one thread each,
    as the README starts them (tasks and results cross process boundaries, pickled)."""
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        yield cluster.scheduler_address


def _run(args, tmp_path, name, capsys):
    out = tmp_path / f"{name}.json"
    code = main([*args, "--json", str(out)])
    captured = capsys.readouterr()
    # Not a terminal: the plain progress lines, one per start, no bar.
    assert "\r" not in captured.err
    if "--starts" in args and "--sweep-step-length" not in args:
        assert "compass-dmoc gait: start 1/2 (controlled-symmetries): " in captured.err
    return code, json.loads(out.read_text()), captured.out


def test_multi_start_on_a_cluster_equals_the_process_pool(scheduler, tmp_path, capsys):
    args = [*GAIT, "--starts", "2", "--seed", "3"]
    code_pool, pool, out_pool = _run(args, tmp_path, "pool", capsys)
    code_dask, dask, out_dask = _run([*args, "--scheduler", scheduler], tmp_path, "dask", capsys)
    assert code_pool == code_dask
    assert dask["eta"] == pytest.approx(pool["eta"], rel=1e-9)
    assert dask["valid"] == pool["valid"]
    for key in ("start_state", "end_state"):  # {field: value}
        assert dask[key].keys() == pool[key].keys()
        np.testing.assert_allclose(
            list(dask[key].values()), list(pool[key].values()), rtol=0, atol=1e-8
        )
    # The same distinct optima, in the same order.
    optima = [line for line in out_pool.splitlines() if "distinct local optima" in line]
    assert optima == [line for line in out_dask.splitlines() if "distinct local optima" in line]


def test_sweep_on_a_cluster_equals_the_process_pool(scheduler, tmp_path, capsys):
    args = [*GAIT, "--sweep-step-length", "0.35:0.35:1", "--starts", "2"]
    _, pool, _ = _run(args, tmp_path, "pool", capsys)
    _, dask, _ = _run([*args, "--scheduler", scheduler], tmp_path, "dask", capsys)
    assert [p["min_step_length_m"] for p in pool["points"]] == [0.35]
    for a, b in zip(pool["points"], dask["points"], strict=True):
        assert a["valid_found"] == b["valid_found"]
        low_a, low_b = a["lowest_converged"], b["lowest_converged"]
        assert (low_a is None) == (low_b is None)
        if low_a is not None:
            assert low_b["eta"] == pytest.approx(low_a["eta"], rel=1e-9)
            assert low_b["step_time_s"] == pytest.approx(low_a["step_time_s"], rel=1e-9)
    assert pool["points"][0]["lowest_converged"] is not None  # the comparison compared gaits


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("tcp://127.0.0.1:1", "no Dask scheduler answered at 'tcp://127.0.0.1:1' within 0.5 s"),
        ("nonsense", "is not a Dask address"),
        ("http://127.0.0.1:8786", "is not a Dask address"),
    ],
)
def test_bad_scheduler_is_one_error_line(address, message, monkeypatch, capsys):
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT", 0.5)
    assert main([*GAIT, "--starts", "2", "--scheduler", address]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("compass-dmoc gait: error: ") and message in err[0]


def test_scheduler_needs_several_starts_or_a_sweep(capsys):
    assert main([*GAIT, "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--starts K > 1" in capsys.readouterr().err


def test_readme_cluster_sweep_is_a_valid_command():
    """The README's three lines: a scheduler, a worker, and a gait sweep sent to it."""
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    (block,) = [b for b in re.findall(r"```bash\n(.*?)```", readme, re.S) if "--scheduler" in b]
    lines = [line.split("#")[0].strip() for line in block.strip().splitlines()]
    assert len(lines) == 3
    assert lines[0].startswith("dask scheduler --port 8786")
    assert lines[1].startswith("dask worker tcp://HEAD:8786")
    argv = shlex.split(lines[2])
    assert argv[0] == "compass-dmoc"
    args = build_parser().parse_args(argv[1:])
    assert (args.command, args.scheduler) == ("gait", "tcp://HEAD:8786")
    assert args.sweep_step_length == "0.2:0.5:7" and args.starts == 4


def _stability(args, tmp_path, name, capsys):
    out = tmp_path / f"{name}.json"
    assert main(["stability", "controlled-symmetries", *args, "--json", str(out)]) == 0
    captured = capsys.readouterr()
    return json.loads(out.read_text()), captured.out


def test_stability_bounds_on_a_cluster_equal_the_local_run(scheduler, tmp_path, capsys):
    args = ["--rho-max", "0.5,0.45", "--knots", "3", "--iterations", "1"]
    local, out_local = _stability(args, tmp_path, "local", capsys)
    dask, out_dask = _stability([*args, "--scheduler", scheduler], tmp_path, "dask", capsys)
    assert [r["rho_max"] for r in local["stability_aware"]] == [0.5, 0.45]
    for a, b in zip(local["stability_aware"], dask["stability_aware"], strict=True):
        assert a["status"] == b["status"]
        for key in ("eta", "spectral_radius", "step_length_m", "step_time_s"):
            assert b[key] == pytest.approx(a[key], rel=1e-9), key
    assert out_local == out_dask  # the same table


def test_stability_controllers_on_a_cluster_equal_the_local_run(scheduler, tmp_path, capsys):
    args = ["--controller", "all", "--quick", "--steps", "2"]
    local, out_local = _stability(args, tmp_path, "local", capsys)
    dask, out_dask = _stability([*args, "--scheduler", scheduler], tmp_path, "dask", capsys)
    assert [r["controller"] for r in local["table"]] == [r["controller"] for r in dask["table"]]
    assert len(local["table"]) >= 2
    for a, b in zip(local["reports"], dask["reports"], strict=True):
        fa, fb = a["floquet"], b["floquet"]
        assert fb["spectral_radius"] == pytest.approx(fa["spectral_radius"], rel=1e-9)
        assert b["nominal"]["eta"] == pytest.approx(a["nominal"]["eta"], rel=1e-9)
    # Same summaries, up to each report's elapsed time.
    strip = lambda text: re.sub(r"\(\d+\.\d s\)", "", text)  # noqa: E731
    assert strip(out_local) == strip(out_dask)


def test_one_controller_walks_on_a_cluster_equal_the_local_run(scheduler, tmp_path, capsys):
    # One analysis: its basin slices, pushes and model errors are the cluster's jobs.
    args = ["--controller", "pd-time", "--steps", "2"]
    local, out_local = _stability(args, tmp_path, "local", capsys)
    dask, out_dask = _stability([*args, "--scheduler", scheduler], tmp_path, "dask", capsys)
    assert dask["basin"] == local["basin"] and dask["push"] == local["push"]
    assert len(local["model_errors"]) > 0
    assert dask["model_errors"] == local["model_errors"]
    strip = lambda text: re.sub(r"\(\d+\.\d s\)", "", text)  # noqa: E731
    assert strip(out_local) == strip(out_dask)
