"""Behaviour fingerprint of compass_dmoc: one JSON to compare before and after a refactor.

``python scripts/fingerprint.py --out before.json`` (about a minute on one core), then the
same after the change and ``python scripts/fingerprint_compare.py before.json after.json``.

What is recorded, for fixed deterministic cases (no random numbers, no wall times):

* the DMOC NLP and the one-shot periodic-gait NLP (fully actuated and hip-only, N = 8 and
  12, a few settings variants) at fixed points: objective, gradient, constraint values,
  Jacobian, Lagrangian Hessian, bounds and linear inequality rows;
* the SQP's iterate history on a small DMOC and a small gait solve, and each final point;
* the passive and controlled-symmetries limit cycles (fixed point, Floquet multipliers),
  and the closed-loop fixed points of the shipped optima under two tracking controllers;
* the plastic impact map and its Jacobian (closed form and Pinocchio's impulse balance);
* the validation verdicts of the shipped gaits, with the ``eta_2N`` their files record
  (the 2N re-solve is skipped: it costs minutes);
* the SHA-256 of each shipped data file.

Every array is recorded twice: the SHA-256 of its exact float64 bytes (byte identity) and a
few numbers (norms, sums, fixed projections ``v^T A w``) from which near-equality is judged.

The library's names are resolved through :data:`NAMES` only: after a package
reorganization, that table is the one part of this script to change.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

#: Where each public name lives today: "module:attribute" (the only lines a package
#: reorganization changes).
NAMES: dict[str, str] = {
    "CompassParameters": "compass_dmoc.parameters:CompassParameters",
    "PAPER_GAMMA": "compass_dmoc.parameters:PAPER_GAMMA",
    "PinocchioCompassModel": "compass_dmoc.model.pinocchio:PinocchioCompassModel",
    "AnalyticCompassModel": "compass_dmoc.model.analytic:AnalyticCompassModel",
    "DMOCProblem": "compass_dmoc.ocp:DMOCProblem",
    "solve_dmoc": "compass_dmoc.design:solve_dmoc",
    "PAPER_CS_START": "compass_dmoc.paper:PAPER_CS_POST_IMPACT",
    "PAPER_CS_END": "compass_dmoc.paper:PAPER_CS_PRE_IMPACT",
    "PAPER_CS_STEP_TIME": "compass_dmoc.paper:PAPER_CS_STEP_TIME",
    "SQPOptions": "compass_dmoc.solvers:SQPOptions",
    "solve_sqp": "compass_dmoc.solvers:solve_sqp",
    "GaitSettings": "compass_dmoc.ocp:GaitSettings",
    "GaitBounds": "compass_dmoc.ocp:GaitBounds",
    "PeriodicGaitProblem": "compass_dmoc.ocp:PeriodicGaitProblem",
    "controlled_symmetries_guess": "compass_dmoc.design:controlled_symmetries_guess",
    "hip_only": "compass_dmoc.design:hip_only",
    "passive_seed": "compass_dmoc.design:passive_seed",
    "crossing_node": "compass_dmoc.ocp:crossing_node",
    "resample_path": "compass_dmoc.ocp:resample_path",
    "solve_nlp": "compass_dmoc.design:solve_nlp",
    "variable_scales": "compass_dmoc.design:variable_scales",
    "GAIT_SQP_OPTIONS": "compass_dmoc.design:GAIT_SQP_OPTIONS",
    "validate_gait": "compass_dmoc.analysis:validate_gait",
    "passive_limit_cycle": "compass_dmoc.hybrid.limit_cycle:passive_limit_cycle",
    "controlled_symmetries_limit_cycle": (
        "compass_dmoc.control.symmetries:controlled_symmetries_limit_cycle"
    ),
    "PASSIVE_SLOPE": "compass_dmoc.gaits.registry:PASSIVE_SLOPE",
    "DATA_DIR": "compass_dmoc.gaits.registry:DATA_DIR",
    "Gait": "compass_dmoc.gait_file:Gait",
    "closed_form_impact_map": "compass_dmoc.hybrid.impact:closed_form_impact_map",
    "closed_form_impact_jacobian": "compass_dmoc.hybrid.impact:closed_form_impact_jacobian",
    "impact_map": "compass_dmoc.hybrid.impact:impact_map",
    "gait_cost_of_transport": "compass_dmoc.analysis.cost_of_transport:gait_cost_of_transport",
    "named_gait": "compass_dmoc.gaits.registry:named_gait",
    "compass_gait_system": "compass_dmoc.hybrid.system:compass_gait_system",
    "make_controller": "compass_dmoc.control.factory:make_controller",
    "floquet_analysis": "compass_dmoc.analysis.floquet:floquet_analysis",
}


def lib(name: str) -> Any:
    """The library object :data:`NAMES` maps ``name`` to."""
    module, attr = NAMES[name].split(":")
    return getattr(importlib.import_module(module), attr)


# -- recording ---------------------------------------------------------------------------------
def _sha(*parts: bytes) -> str:
    digest = hashlib.sha256()
    for part in parts:
        digest.update(part)
    return digest.hexdigest()


def _probe(n: int, phase: float) -> np.ndarray:
    """A fixed dense direction of length n (no RNG: the same on every NumPy)."""
    return np.sin(0.7 * np.arange(n) + phase) + 0.5 * np.cos(1.3 * np.arange(n) + 2.0 * phase)


def vector(a: Any) -> dict[str, Any]:
    """Hash and summary numbers of a float vector (or any array, flattened)."""
    x = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    flat = x.ravel()
    out: dict[str, Any] = {"sha256": _sha(str(x.shape).encode(), flat.tobytes())}
    out["shape"] = list(x.shape)
    out["norm2"] = float(np.linalg.norm(flat))
    out["norm_inf"] = float(np.max(np.abs(flat), initial=0.0))
    out["sum"] = float(np.sum(flat))
    out["probe"] = float(_probe(flat.size, 0.1) @ flat) if flat.size else 0.0
    if flat.size <= 16:
        out["values"] = [float(v) for v in flat]
    return out


def matrix(a: Any) -> dict[str, Any]:
    """Hash (of the canonical CSC: duplicates summed, indices sorted) and summary numbers of
    a sparse or dense matrix."""
    m = sp.csc_matrix(a, dtype=np.float64, copy=True)
    m.sum_duplicates()
    m.sort_indices()
    out: dict[str, Any] = {
        "sha256": _sha(
            str(m.shape).encode(),
            m.indptr.astype(np.int64).tobytes(),
            m.indices.astype(np.int64).tobytes(),
            m.data.tobytes(),
        ),
        "values_sha256": _sha(m.data.tobytes()),
        "shape": list(m.shape),
        "nnz": int(m.nnz),
        "norm_fro": float(sp.linalg.norm(m)),
        "norm_inf": float(np.max(np.abs(m.data), initial=0.0)),
        "sum": float(m.data.sum()),
    }
    v, w = _probe(m.shape[0], 0.3), _probe(m.shape[1], 0.9)
    out["probe"] = float(v @ (m @ w))
    return out


def nlp_at(problem: Any, z: np.ndarray, lam: np.ndarray) -> dict[str, Any]:
    """Every callback of an NLP in the SQP's protocol at ``(z, lam)``."""
    rec: dict[str, Any] = {
        "n_variables": int(problem.n_variables),
        "n_equalities": int(problem.n_equalities),
        "z": vector(z),
        "objective": float(problem.objective(z)),
        "gradient": vector(problem.gradient(z)),
        "constraints": vector(problem.constraints(z)),
        "jacobian": matrix(problem.jacobian(z)),
        "hessian": matrix(problem.lagrangian_hessian(z, lam)),
    }
    lb, ub = problem.bounds()
    finite = np.where(np.isfinite(lb), lb, 0.0), np.where(np.isfinite(ub), ub, 0.0)
    rec["bounds"] = {
        "lower": vector(finite[0]),
        "upper": vector(finite[1]),
        "finite_lower": int(np.isfinite(lb).sum()),
        "finite_upper": int(np.isfinite(ub).sum()),
    }
    lin = problem.linear_inequalities() if hasattr(problem, "linear_inequalities") else None
    if lin is not None:
        rec["linear_inequalities"] = {
            "matrix": matrix(lin[0]),
            "lower": vector(np.where(np.isfinite(lin[1]), lin[1], 0.0)),
            "upper": vector(np.where(np.isfinite(lin[2]), lin[2], 0.0)),
        }
    return rec


def sqp_result(res: Any) -> dict[str, Any]:
    """Status, iterate history (no timings) and final point of an SQPResult."""
    keys = ("objective", "violation", "stationarity", "step", "alpha", "delta", "penalty")
    history = [[float(r.get(k, math.nan)) for k in keys] for r in res.history]
    return {
        "status": res.status,
        "iterations": int(res.iterations),
        "objective": float(res.objective),
        "violation": float(res.violation),
        "stationarity": float(res.stationarity),
        "x": vector(res.x),
        "multipliers_eq": vector(res.multipliers_eq),
        "history_keys": list(keys),
        "history": history,
    }


# -- cases -------------------------------------------------------------------------------------
def dmoc_cases(out: dict[str, Any]) -> None:
    start, end, t = lib("PAPER_CS_START"), lib("PAPER_CS_END"), lib("PAPER_CS_STEP_TIME")
    variants: list[tuple[str, int, dict[str, Any]]] = [
        ("generalized", 8, {}),
        ("full", 8, {}),
        ("under", 8, {}),
        ("full", 12, {}),
        ("under", 12, {}),
        ("full", 8, {"objective": "effort"}),
        ("full", 8, {"torque_limit": 5.0}),
        ("full", 8, {"model": lib("PinocchioCompassModel")()}),
    ]
    for actuation, n, extra in variants:
        prob = lib("DMOCProblem")(start, end, t, n, actuation=actuation, **extra)
        tag = "-".join(
            [actuation, f"N{n}"]
            + [f"{k}={type(v).__name__ if k == 'model' else v}" for k, v in extra.items()]
        )
        z0 = prob.initial_guess_linear()
        z = z0 + 0.05 * _probe(z0.size, 0.2)
        lam = _probe(prob.n_equalities, 0.5)
        out[f"dmoc_nlp/{tag}"] = nlp_at(prob, z, lam)
    prob = lib("DMOCProblem")(start, end, t, 8, actuation="full")
    out["dmoc_sqp/full-N8"] = sqp_result(lib("solve_dmoc")(prob).sqp)
    prob = lib("DMOCProblem")(start, end, t, 8, actuation="full", objective="effort")
    sol = lib("solve_dmoc")(prob)
    out["dmoc_sqp/full-N8-effort"] = sqp_result(sol.sqp)


def gait_cases(out: dict[str, Any]) -> None:
    settings_t, bounds_t = lib("GaitSettings"), lib("GaitBounds")
    guess_full = lib("controlled_symmetries_guess")(settings_t().params)
    guess_under = lib("hip_only")(guess_full)
    variants: list[tuple[str, int, dict[str, Any]]] = [
        ("full", 8, {}),
        ("under", 8, {}),
        ("full", 12, {}),
        ("under", 12, {}),
        ("full", 8, {"cost_quadrature": "interval-work"}),
        ("full", 8, {"work_per_actuator": True}),
        ("under", 8, {"bounds": bounds_t(scuff_depth=0.01)}),
    ]
    for actuation, n, extra in variants:
        guess = guess_full if actuation == "full" else guess_under
        settings = settings_t(actuation=actuation, intervals=n, **extra)
        node = lib("crossing_node")(lib("resample_path")(guess, n))
        prob = lib("PeriodicGaitProblem")(settings, crossing_node=node)
        z0 = prob.initial_guess(guess)
        z = z0 + 0.01 * _probe(z0.size, 0.4)
        lam = _probe(prob.n_equalities, 0.6)
        tag = "-".join([actuation, f"N{n}"] + [f"{k}={v}" for k, v in extra.items()])
        out[f"gait_nlp/{tag}"] = nlp_at(prob, z, lam)
        out[f"gait_nlp/{tag}"]["initial_guess"] = vector(z0)
        out[f"gait_nlp/{tag}"]["variable_scales"] = vector(lib("variable_scales")(prob))
    # the small solve of the SQP tests: fully actuated, N = 8, interval-work cost
    settings = settings_t(actuation="full", intervals=8, cost_quadrature="interval-work")
    node = lib("crossing_node")(lib("resample_path")(guess_full, 8))
    prob = lib("PeriodicGaitProblem")(settings, crossing_node=node)
    z0 = prob.initial_guess(guess_full)
    z, lam, report = lib("solve_nlp")(prob, z0, method="sqp")
    out["gait_solve/full-N8-interval-work"] = _nlp_solution(prob, z, lam, report)
    # the SQP's own iterate history on the unscaled problem (public solve_sqp with the gait
    # options; capped so that the run stays short whether or not it converges)
    capped = dataclasses.replace(lib("GAIT_SQP_OPTIONS"), max_iterations=40)
    out["gait_sqp/full-N8-interval-work"] = sqp_result(lib("solve_sqp")(prob, z0, options=capped))
    # hip-only: the default settings at N = 8 (our SQP alone stops there: a verdict worth
    # keeping), and with a 1 cm scuff allowance from two seeds (both converge)
    for tag, n, extra, seed in (
        ("under-N8", 8, {}, guess_under),
        ("under-N8-scuff", 8, {"bounds": bounds_t(scuff_depth=0.01)}, guess_under),
        ("under-N12-scuff-passive-seed", 12, {"bounds": bounds_t(scuff_depth=0.01)}, None),
    ):
        settings = settings_t(actuation="under", intervals=n, **extra)
        seed = seed if seed is not None else lib("passive_seed")(settings.params)
        node = lib("crossing_node")(lib("resample_path")(seed, n))
        prob_under = lib("PeriodicGaitProblem")(settings, crossing_node=node)
        z0 = prob_under.initial_guess(seed)
        z, lam, report = lib("solve_nlp")(prob_under, z0, method="sqp")
        out[f"gait_solve/{tag}"] = _nlp_solution(prob_under, z, lam, report)
        if tag == "under-N8-scuff":
            out[f"gait_sqp/{tag}"] = sqp_result(lib("solve_sqp")(prob_under, z0, options=capped))


def _nlp_solution(problem: Any, z: np.ndarray, lam: np.ndarray, report: Any) -> dict[str, Any]:
    return {
        "status": report.status,
        "method": report.method,
        "iterations": int(report.iterations),
        "objective": float(problem.objective(z)),
        "violation": float(report.violation),
        "stationarity": float(report.stationarity),
        "z": vector(z),
        "multipliers_eq": vector(lam),
    }


def limit_cycle_cases(out: dict[str, Any]) -> None:
    params_t = lib("CompassParameters")
    cycles = {
        "passive": lib("passive_limit_cycle")(params_t(slope=lib("PASSIVE_SLOPE"))),
        "controlled-symmetries": lib("controlled_symmetries_limit_cycle")(
            params_t(), lib("PAPER_GAMMA")
        ),
    }
    for name, cyc in cycles.items():
        mult = np.asarray(cyc.floquet_multipliers)
        out[f"limit_cycle/{name}"] = {
            "post_impact": vector(cyc.post_impact),
            "pre_impact": vector(cyc.pre_impact),
            "step_time": float(cyc.step_time),
            "step_length": float(cyc.step_length),
            "cost": {k: float(v) for k, v in sorted(cyc.cost.items())},
            "impact_energy_loss": float(cyc.impact_energy_loss),
            "floquet_real": vector(mult.real),
            "floquet_imag": vector(mult.imag),
            "floquet_modulus": vector(np.abs(mult)),
            "stable": bool(cyc.stable),
            "poincare_jacobian": vector(cyc.poincare_jacobian),
            "monodromy": vector(cyc.monodromy),
            "newton_iterations": int(cyc.newton_iterations),
            "gait_100": {
                "q": vector(cyc.to_gait(100).q),
                "dq": vector(cyc.to_gait(100).dq),
                "u": vector(cyc.to_gait(100).u),
            },
        }


def closed_loop_cases(out: dict[str, Any]) -> None:
    """Floquet analysis of the shipped optima under two tracking controllers."""
    for gait_name in ("optimal-full", "optimal-under"):
        gait = lib("named_gait")(gait_name)
        system = lib("compass_gait_system")(gait.params, actuation=gait.actuation)
        for controller_name in ("pd-time", "phase"):
            controller = lib("make_controller")(controller_name, gait)
            res = lib("floquet_analysis")(system, controller, gait.start_state)
            mult = np.asarray(res.multipliers)
            out[f"closed_loop/{gait_name}-{controller_name}"] = {
                "status": res.status,
                "stable": bool(res.stable),
                "spectral_radius": float(res.spectral_radius),
                "fixed_point": vector(res.fixed_point),
                "floquet_modulus": vector(np.abs(mult)),
                "floquet_real": vector(mult.real),
                "floquet_imag": vector(mult.imag),
            }


def impact_cases(out: dict[str, Any]) -> None:
    params = lib("CompassParameters")()
    pin = lib("PinocchioCompassModel")(params)
    for label, x in {
        "paper-cs-pre-impact": np.asarray(lib("PAPER_CS_END"), dtype=float),
        "asymmetric": np.array([0.25, -0.31, -1.1, 0.4]),
    }.items():
        out[f"impact/{label}"] = {
            "closed_form": vector(lib("closed_form_impact_map")(params, x)),
            "closed_form_jacobian": vector(lib("closed_form_impact_jacobian")(params, x)),
            "pinocchio": vector(lib("impact_map")(pin, x)),
        }


def shipped_gait_cases(out: dict[str, Any]) -> None:
    data_dir = Path(lib("DATA_DIR"))
    for path in sorted(data_dir.glob("*.npz")):
        out[f"data_file/{path.name}"] = {"sha256": _sha(path.read_bytes())}
        gait = lib("Gait").load(path)
        eta_n, eta_2n = float(gait.meta["eta"]), float(gait.meta["eta_2N"])
        v = lib("validate_gait")(gait, eta_2n, eta_n)
        out[f"validation/{path.stem}"] = {
            "valid": bool(v.valid),
            "reasons": list(v.reasons),
            "eta": float(lib("gait_cost_of_transport")(gait).eta),
            "eta_N": float(v.eta_N),
            "eta_2N": float(v.eta_2N),
            "eta_replay": float(v.eta_replay),
            "replay_status": str(v.replay_status),
            "replay_state_error": float(v.replay_state_error),
            "replay_step_time": float(v.replay_step_time),
            "premature_guard_node": v.premature_guard_node,
            "touch_nodes": [int(k) for k in v.touch_nodes],
            "note": "eta_2N read from the file's metadata; the 2N re-solve is skipped (minutes)",
        }


CASES = {
    "dmoc": dmoc_cases,
    "gait": gait_cases,
    "limit_cycle": limit_cycle_cases,
    "closed_loop": closed_loop_cases,
    "impact": impact_cases,
    "shipped": shipped_gait_cases,
}


def _finite_json(obj: Any) -> Any:
    """NaN and infinities as strings: strict JSON, and they compare as equal text."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    return obj


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="path of the JSON to write")
    parser.add_argument(
        "--only", nargs="*", choices=sorted(CASES), help="run only these groups of cases"
    )
    args = parser.parse_args(argv)
    items: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    for group, run in CASES.items():
        if args.only and group not in args.only:
            continue
        t0 = time.process_time()
        run(items)
        seconds[group] = round(time.process_time() - t0, 1)
    doc = {
        "format": "compass_dmoc.fingerprint/1",
        "environment": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "names": NAMES,
        },
        "cpu_seconds": seconds,
        "items": _finite_json(items),
    }
    path = Path(args.out)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)
    print(f"{len(items)} items, cpu seconds {seconds}: {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
