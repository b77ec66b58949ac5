"""``compass-dmoc reproduce``: outputs, the report as a pure function of results.json, cache."""

from __future__ import annotations

import copy
import dataclasses
import json
import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from compass_dmoc import plots
from compass_dmoc import reproduce as rp
from compass_dmoc.cli import main
from compass_dmoc.control.symmetries import controlled_symmetries_limit_cycle
from compass_dmoc.conventions import STATE_FIELDS
from compass_dmoc.hybrid import closed_form_impact_map
from compass_dmoc.paper import PAPER
from compass_dmoc.parallel import default_executor, run_jobs
from compass_dmoc.parameters import CompassParameters
from compass_dmoc.reproduce import stage as rp_stage

# -- helpers --------------------------------------------------------------------------------------


def _numbers_and_strings(obj: Any) -> Iterator[Any]:
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            yield str(k)
            yield from _numbers_and_strings(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from _numbers_and_strings(v)
    else:
        yield obj


# A number standing alone in the text (not part of an identifier such as N40.status or fig2).
_TOKEN = re.compile(r"(?<![\w.^/-])-?\d+(?:\.\d+)?(?:e[-+]\d+)?(?![\w^])")


def _tokens(text: str) -> set[str]:
    return {m.group(0).rstrip(".") for m in _TOKEN.finditer(text)}


def _allowed_tokens(results: Mapping[str, Any]) -> set[str]:
    """Every way a number of results.json can be printed, and tokens inside its strings."""
    allowed: set[str] = set()
    paper_decimals = {v["decimals"] for v in results["paper"].values()}
    for x in _numbers_and_strings(results):
        if isinstance(x, str):
            allowed |= _tokens(x)
        elif isinstance(x, (int, float)) and not isinstance(x, bool):
            allowed |= {rp.fmt(x), rp.fmt_rel(x), rp.fmt_time(x)}
            allowed |= {rp.fmt_paper(float(x), d) for d in paper_decimals}
        elif isinstance(x, list):
            allowed.add(rp.fmt(x))
    return allowed


def _assert_numbers_come_from_results(report: str, results: Mapping[str, Any]) -> None:
    # The title's year and the paper's figure numbers are text, not results.
    text = re.sub(r"\(2007\)|Fig\. \d", "", report)
    stray = _tokens(text) - _allowed_tokens(results)
    assert not stray, f"numbers in the report that are not in results.json: {sorted(stray)}"


# -- the machinery, with stages defined here ------------------------------------------------------


def _toy_stages(calls: list[str], fail: bool = False) -> list[rp.Stage]:
    def run_a(ctx: rp.StageContext) -> None:
        calls.append("a")
        ctx.value("step_time", 0.7431 + ctx.settings["shift"], "s", "a step time")
        ctx.compare("step_time", "cs.step_time", "duration")
        fig = plots.new_figure(3, 2)
        ax = fig.add_subplot()
        ax.plot([0, 1], [0, 1])
        ax.set_xlabel("t [s]")
        ax.set_ylabel("x [m]")
        ctx.save_figure(fig, "toy", "A toy figure.")

    def run_b(ctx: rp.StageContext) -> None:
        calls.append("b")
        if fail:
            raise RuntimeError("deliberate failure")
        t = ctx.upstream_value("a", "step_time")
        ctx.value("twice", 2 * t, "s", "twice a's step time")
        ctx.table(
            "toy_table", "A toy table", ["name", "x [s]"], [["double", 2 * t], ["none", None]]
        )
        ctx.warn("a toy warning")

    def summary_a(r: Mapping[str, Any]) -> str:
        c = r["comparisons"][0]
        return f"Step time {rp.fmt(c['ours'])} s vs {rp.fmt_paper(c['paper'], 4)} s."

    return [
        rp.Stage(
            "a", "Stage A", "test", lambda q: {"shift": 0.0, "n": 3 if q else 5}, run_a, summary_a
        ),
        rp.Stage("b", "Stage B", "test", lambda q: {}, run_b, lambda r: "B ran.", requires=("a",)),
    ]


@pytest.fixture
def toy(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    calls: list[str] = []
    monkeypatch.setattr(rp_stage, "STAGES", _toy_stages(calls))
    return calls


def _quiet(msg: str) -> None:
    pass


def test_report_rebuilds_from_results_and_cache_is_used(toy: list[str], tmp_path: Path) -> None:
    res = rp.run_reproduce(tmp_path, quick=True, log=_quiet)
    assert toy == ["a", "b"]
    for name in ("report.md", "report.html", "results.json", "figures/toy.png", "figures/toy.svg"):
        assert (tmp_path / name).stat().st_size > 100, name
    loaded = json.loads((tmp_path / "results.json").read_text())
    assert loaded["format"] == rp.RESULTS_FORMAT
    report = (tmp_path / "report.md").read_text()
    assert rp.render_report(loaded) == report
    assert "Step time 0.7431 s vs 0.7433 s." in report  # the summary paragraph
    # a table of raw values, formatted when the report is rendered
    assert "### A toy table" in report and "| double | 1.4862 |" in report
    assert "| none | n/a |" in report
    assert "Warning: a toy warning" in report and loaded["stages"][1]["warnings"] == [
        "a toy warning"
    ]
    row = loaded["stages"][0]["comparisons"][0]
    assert row["rel_diff"] == pytest.approx(abs(0.7431 - 0.7433) / 0.7433)
    assert row["within_printed_digits"] is False
    _assert_numbers_come_from_results(report, loaded)
    # the HTML embeds the figure inline (SVG) and needs no other file
    page = (tmp_path / "report.html").read_text()
    assert "<svg" in page and "figures/toy" not in page.split("<svg", 1)[1].split("</svg>")[0]

    # second run: both stages from the cache, the files restored if deleted
    (tmp_path / "figures" / "toy.png").unlink()
    res2 = rp.run_reproduce(tmp_path, quick=True, log=_quiet)
    assert toy == ["a", "b"]
    assert [s["cached"] for s in res2["stages"]] == [True, True]
    assert (tmp_path / "figures" / "toy.png").stat().st_size > 100
    assert res2["stages"][0]["values"] == res["stages"][0]["values"]

    # other settings (full instead of quick): a miss for a, and so for b, which depends on it
    rp.run_reproduce(tmp_path, quick=False, log=_quiet)
    assert toy == ["a", "b", "a", "b"]
    # --no-cache recomputes
    rp.run_reproduce(tmp_path, quick=True, use_cache=False, log=_quiet)
    assert toy == ["a", "b", "a", "b", "a", "b"]


def test_only_runs_a_stage_and_what_it_requires(toy: list[str], tmp_path: Path) -> None:
    res = rp.run_reproduce(tmp_path, only=["a"], log=_quiet)
    assert [s["name"] for s in res["stages"]] == ["a"] and toy == ["a"]
    res = rp.run_reproduce(tmp_path, only=["b"], use_cache=False, log=_quiet)
    assert [s["name"] for s in res["stages"]] == ["a", "b"]
    with pytest.raises(ValueError, match="unknown stages"):
        rp.run_reproduce(tmp_path, only=["nope"], log=_quiet)


def test_cli_only_selects_stages_and_names_the_known_ones(
    toy: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r"
    assert main(["reproduce", "--out", str(out), "--only", "a", "--quiet-solver"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert toy == ["a"] and [s["name"] for s in res["stages"]] == ["a"]
    # a comma list and a repeated option are the same request; b pulls in a (cached now)
    argv = ["reproduce", "--out", str(out), "--only", "b", "--only", "a,b", "--quiet-solver"]
    assert main(argv) == 0
    res = json.loads((out / "results.json").read_text())
    assert toy == ["a", "b"] and [s["name"] for s in res["stages"]] == ["a", "b"]
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "--out", str(out), "--only", "a,nope"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "unknown stage 'nope'; stages: a, b" in err
    assert toy == ["a", "b"]  # nothing ran


def test_stage_records_count_the_cpu_time_of_worker_processes(tmp_path: Path) -> None:
    # a stage whose work is all in two worker processes: its CPU time is theirs (a busy
    # loop of known CPU time each), not the near-zero CPU of the process that waits
    def spin(seconds: float) -> float:
        import time

        t0 = time.process_time()
        while time.process_time() - t0 < seconds:
            pass
        return time.process_time() - t0

    def run(ctx: rp.StageContext) -> None:
        pool = default_executor(max_workers=2)
        try:
            spent = run_jobs(pool, [(spin, (0.4,)), (spin, (0.4,))])
        finally:
            pool.shutdown()
        ctx.value("spent", sum(spent), "s", "CPU time the workers measured")

    stage = rp.Stage("w", "Workers", "test", lambda q: {}, run, lambda r: "")
    res = rp.run_reproduce(tmp_path, stages=[stage], use_cache=False, log=_quiet)
    rec = res["stages"][0]
    spent = rec["values"]["spent"]["value"]
    assert spent >= 0.8
    assert rec["cpu_time_s"] >= 0.95 * spent
    assert res["run"]["total_cpu_time_s"] >= rec["cpu_time_s"]


def test_cache_key_follows_settings_code_and_upstream() -> None:
    stage = _toy_stages([])[0]
    k = rp.cache_key(stage, {"n": 1}, [], "code")
    assert k == rp.cache_key(stage, {"n": 1}, [], "code")
    assert k != rp.cache_key(stage, {"n": 2}, [], "code")
    assert k != rp.cache_key(stage, {"n": 1}, ["up"], "code")
    assert k != rp.cache_key(stage, {"n": 1}, [], "other code")
    assert len(rp.code_hash()) == 64


def test_a_failing_stage_is_reported_and_dependents_skipped(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    calls: list[str] = []
    stages = _toy_stages(calls, fail=True)
    stages.append(
        rp.Stage("c", "Stage C", "test", lambda q: {}, lambda ctx: None, lambda r: "", ("b",))
    )
    monkeypatch.setattr(rp_stage, "STAGES", stages)
    res = rp.run_reproduce(tmp_path, quick=True, log=_quiet)
    status = {s["name"]: s["status"] for s in res["stages"]}
    assert status == {"a": "ok", "b": "failed", "c": "skipped"}
    b = res["stages"][1]
    assert b["error"] == "RuntimeError: deliberate failure"
    report = (tmp_path / "report.md").read_text()
    assert "Status: failed. RuntimeError: deliberate failure" in report
    # a failed stage is not cached: it runs again
    rp.run_reproduce(tmp_path, quick=True, log=_quiet)
    assert calls.count("b") == 2 and calls.count("a") == 1


def test_report_changes_when_a_result_changes(toy: list[str], tmp_path: Path) -> None:
    res = rp.run_reproduce(tmp_path, quick=True, log=_quiet)
    changed = copy.deepcopy(res)
    changed["stages"][0]["comparisons"][0]["ours"] = 0.1234567
    changed["stages"][0]["values"]["step_time"]["value"] = 0.1234567
    text = rp.render_report(changed)
    assert "0.123457" in text and text != rp.render_report(res)


def test_register_stage_rejects_duplicates(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rp_stage, "STAGES", [])
    stage = _toy_stages([])[0]
    rp.register_stage(stage)
    with pytest.raises(ValueError, match="already registered"):
        rp.register_stage(stage)
    rp.register_stage(stage, replace=True)
    assert len(rp_stage.STAGES) == 1


# The numbers as the paper prints them (Pekarek, Ames & Marsden 2007), typed from its text:
# Sec. III "(theta*, dtheta*) ~ (-0.2884, 0.2884, -1.6009, -1.9762)", "R_2D(theta*, dtheta*) ~
# (0.2884, -0.2884, -1.1235, -0.2830)", "(tau_1 - tau_0) ~ 0.7433 s", "J_d = 8.0032 Nms",
# "J_d = 6.5192 Nms"; Sec. V "J~_d = 0.013", "J~_d = 0.027", "u_2(0) = 38.44 Nm"; Fig. 5
# "~0.18 s apart", "35% of its height"; Fig. 7 "~0.20 s apart", "37% of its height".
PRINTED = {
    "cs.pre_impact.theta_s": "-0.2884",
    "cs.pre_impact.theta_ns": "0.2884",
    "cs.pre_impact.dtheta_s": "-1.6009",
    "cs.pre_impact.dtheta_ns": "-1.9762",
    "cs.post_impact.theta_s": "0.2884",
    "cs.post_impact.theta_ns": "-0.2884",
    "cs.post_impact.dtheta_s": "-1.1235",
    "cs.post_impact.dtheta_ns": "-0.2830",
    "cs.step_time": "0.7433",
    "cs.int_norm_u": "8.0032",
    "dmoc.int_norm_u": "6.5192",
    "opt_full.cost_of_transport": "0.013",
    "opt_full.step_length_ratio": "0.35",
    "opt_full.snapshot_spacing": "0.18",
    "opt_under.cost_of_transport": "0.027",
    "opt_under.step_length_ratio": "0.37",
    "opt_under.u_hip_0": "38.44",
    "opt_under.snapshot_spacing": "0.20",
}


def test_paper_table_prints_what_the_paper_prints() -> None:
    """Every entry of the table, formatted with its decimals, is the paper's printed text;
    the one derived entry follows from two printed ones."""
    assert set(PAPER) == set(PRINTED) | {"dmoc.reduction"}
    for key, printed in PRINTED.items():
        entry = PAPER[key]
        assert rp.fmt_paper(entry.value, entry.decimals) == printed, key
        assert entry.value == float(printed), key
    assert PAPER["dmoc.reduction"].value == pytest.approx(1.0 - 6.5192 / 8.0032, rel=1e-15)


def test_controlled_symmetries_limit_cycle_reproduces_the_paper() -> None:
    """The code's controlled-symmetries gait against the paper's printed numbers: the
    heel-strike state to its printed digits, the step time to 2 units of the last digit, the
    post-impact velocities to 2e-3 (the plastic impact of the paper's own printed heel-strike
    state lands 1.3e-3 from its printed post-impact state)."""
    lc = controlled_symmetries_limit_cycle(CompassParameters(), actuation="full")
    for name, pre, post in zip(STATE_FIELDS, lc.pre_impact, lc.post_impact, strict=True):
        assert pre == pytest.approx(float(PRINTED[f"cs.pre_impact.{name}"]), abs=1e-4), name
        assert post == pytest.approx(float(PRINTED[f"cs.post_impact.{name}"]), abs=2e-3), name
    assert lc.step_time == pytest.approx(float(PRINTED["cs.step_time"]), abs=2e-4)
    # the gait is periodic: the reset of its heel-strike state is its start
    np.testing.assert_allclose(
        closed_form_impact_map(CompassParameters(), lc.pre_impact), lc.post_impact, atol=1e-9
    )


# -- the real stages, quick ------------------------------------------------------------------------


def _counting_runs(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Wrap every registered stage's ``run`` so that the names of the stages that computed
    are recorded (the cache key does not involve ``run``, so caching is unaffected)."""
    computed: list[str] = []

    def counted(stage: rp.Stage) -> rp.Stage:
        def run(ctx: rp.StageContext) -> None:
            computed.append(stage.name)
            stage.run(ctx)

        return dataclasses.replace(stage, run=run)

    monkeypatch.setattr(rp_stage, "STAGES", [counted(s) for s in rp_stage.STAGES])
    return computed


def test_quick_reproduction_end_to_end(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "results"
    computed = _counting_runs(monkeypatch)
    code = main(["reproduce", "--out", str(out), "--quick", "--quiet-solver"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert computed == [s.name for s in rp_stage.STAGES]  # a fresh directory: every stage computes
    for i, stage in enumerate(rp_stage.STAGES, 1):  # progress names every stage
        assert f"stage {i}/{len(rp_stage.STAGES)}: {stage.name}" in err
    res = json.loads((out / "results.json").read_text())
    assert [s["status"] for s in res["stages"]] == ["ok"] * len(rp_stage.STAGES)
    # every figure, gait and animation the stages list exists with a plausible size
    listed = [f for s in res["stages"] for f in s["artifacts"]]
    assert any(f.endswith(".gif") for f in listed) and any(f.endswith(".svg") for f in listed)
    for rel in listed:
        size = (out / rel).stat().st_size
        lo = {".png": 20_000, ".svg": 20_000, ".gif": 20_000, ".npz": 2_000}[Path(rel).suffix]
        assert lo < size < 5_000_000, f"{rel}: {size} bytes"
    for key in ("fig2_hybrid_flow", "fig3_cs_vs_dmoc", "mesh_convergence", "energy_vi_vs_rk4"):
        assert f"figures/{key}.png" in listed and f"figures/{key}.svg" in listed
    report = (out / "report.md").read_text()
    assert rp.render_report(res) == report
    _assert_numbers_come_from_results(report, res)
    html_page = (out / "report.html").read_text()
    assert html_page.count("<svg") >= 4 and "data:image/gif;base64," in html_page
    # self-contained: every image source is embedded, no link to another file
    sources = re.findall(r'src="([^"]*)"', html_page)
    assert sources and all(src.startswith("data:") for src in sources)
    # the Markdown report links only files that exist
    for target in re.findall(r"\]\(([^)]+)\)", report):
        assert (out / target).is_file(), target
    # the physics the report rests on
    stages = {s["name"]: s for s in res["stages"]}
    dm = stages["dmoc_comparison"]["values"]
    assert dm["status"]["value"] == "converged"
    assert dm["dmoc.int_norm_u"]["value"] < dm["cs.int_norm_u"]["value"]
    assert dm["residual_recheck"]["value"] < 1e-9
    cs = stages["controlled_symmetries"]
    assert all(abs(c["abs_diff"]) < 2e-3 for c in cs["comparisons"] if c["unit"] == "rad")
    st = stages["stability"]
    assert st["tables"] and st["tables"][0]["key"] == "stability_table"
    sv = st["values"]
    # the endpoint-power optimum is open-loop stable (measured: max |multiplier| 0.73; the
    # interval-work optimum had 1.19); the LQR tracker keeps it stable at the same cost (its
    # feedback vanishes on the replay's cycle)
    assert sv["optimal-full.feedforward.max_abs_multiplier"]["value"] < 0.9
    assert sv["optimal-full.lqr-time.stable"]["value"] is True
    assert sv["optimal-full.lqr-time.eta_nominal"]["value"] == pytest.approx(
        sv["optimal-full.feedforward.eta_nominal"]["value"], rel=1e-6
    )
    assert "figures/stability_multipliers.png" in listed
    en = stages["energy"]["values"]
    assert en["vi.max_error_last_half"]["value"] <= 1.5 * en["vi.max_error_first_tenth"]["value"]
    assert en["rk4.max_error_last_half"]["value"] > 3 * en["rk4.max_error_first_tenth"]["value"]

    # second run: no stage computes, every one is loaded from the cache, the same report. The
    # key holds the package's source hash, so an edit to compass_dmoc/*.py between the runs
    # (other work in the same tree) is a legitimate miss: then run again, up to twice.
    for _ in range(3):
        computed.clear()
        assert main(["reproduce", "--out", str(out), "--quick", "--quiet-solver"]) == 0
        res2 = json.loads((out / "results.json").read_text())
        if res2["run"]["code_hash"] == res["run"]["code_hash"]:
            break
        res = res2
    assert computed == []
    assert [s["name"] for s in res2["stages"] if not s["cached"]] == []
    for s, s2 in zip(res["stages"], res2["stages"], strict=True):
        assert s2["values"] == s["values"] and s2["comparisons"] == s["comparisons"]
    assert rp.render_report(res2) == (out / "report.md").read_text()
    assert "(cached)" in (out / "report.md").read_text()
