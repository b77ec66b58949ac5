r"""Stability-aware gait selection: a family of gaits scored by ``(eta, rho)``.

:func:`stability_tradeoff` scores any family of gaits (the controlled-symmetries gaits
for several angles ``gamma``, :func:`controlled_symmetries_family`; optimal gaits for a sweep
of the step-length bound, :func:`optimal_gait_family`) by cost of transport ``eta`` and
spectral radius ``rho``, and :func:`pareto_front` / :func:`stability_constrained_choice`
select from it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..analysis.cost_of_transport import gait_eta
from ..analysis.floquet import floquet_analysis
from ..control.factory import make_controller
from ..control.reference import reference_system
from ..control.symmetries import controlled_symmetries_limit_cycle
from ..gait_file import Gait
from ..ocp import GaitBounds, GaitSettings
from ..parameters import CompassParameters
from .optimize import optimize_gait


@dataclass
class TradeoffPoint:
    """One gait of a family: its cost and the spectral radius of its closed loop.

    Attributes
    ----------
    label : str, what distinguishes this member (e.g. ``"min_step_length=0.35"``)
    gait : Gait
    eta : the gait's own discrete eta
    spectral_radius : max |multiplier| of ``controller_name`` tracking it (inf: no cycle)
    controller_name : str
    """

    label: str
    gait: Gait = field(repr=False)
    eta: float
    spectral_radius: float
    controller_name: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "eta": self.eta,
            "spectral_radius": self.spectral_radius
            if math.isfinite(self.spectral_radius)
            else None,
            "controller": self.controller_name,
            "step_time_s": self.gait.step_time,
        }


def stability_tradeoff(
    family: Sequence[tuple[str, Gait]],
    controller_name: str = "feedforward",
    *,
    progress: Callable[[str], None] | None = None,
) -> list[TradeoffPoint]:
    r"""``(eta, rho)`` of every gait of ``family`` under ``controller_name``.

    The outer loop of the stability-aware optimization: a parametrized family of gaits
    (optimal gaits for a sweep of a bound, or any other family) is scored by its cost of
    transport and by the spectral radius of the closed-loop (or, with ``"feedforward"``,
    the open-loop) Poincare map; :func:`pareto_front` and
    :func:`stability_constrained_choice` then trade one for the other,

    .. math::

        \min_{g \in \text{family}} \eta(g) \quad\text{s.t.}\quad \rho(g) \le \rho_\max .
    """
    out = []
    for label, gait in family:
        try:
            ctrl = make_controller(controller_name, gait)
            fl = floquet_analysis(reference_system(gait), ctrl, gait.start_state)
            rho = fl.spectral_radius
        except ValueError as exc:  # a gait the controller cannot take (e.g. no phase)
            rho = math.inf
            if progress is not None:
                progress(f"  {label}: {exc}")
        point = TradeoffPoint(label, gait, gait_eta(gait), rho, controller_name)
        if progress is not None:
            progress(f"  {label}: eta = {point.eta:.5f}, rho = {rho:.4f}")
        out.append(point)
    return out


def pareto_front(points: Sequence[TradeoffPoint]) -> list[TradeoffPoint]:
    """Members not dominated in (eta, rho) (both lower is better), sorted by rho."""
    finite = [p for p in points if math.isfinite(p.spectral_radius) and math.isfinite(p.eta)]
    front = [
        p
        for p in finite
        if not any(
            (q.eta <= p.eta and q.spectral_radius <= p.spectral_radius)
            and (q.eta < p.eta or q.spectral_radius < p.spectral_radius)
            for q in finite
        )
    ]
    return sorted(front, key=lambda p: p.spectral_radius)


def stability_constrained_choice(
    points: Sequence[TradeoffPoint], rho_max: float
) -> TradeoffPoint | None:
    """The lowest-eta member with ``rho <= rho_max``, or ``None`` if none qualifies."""
    ok = [p for p in points if p.spectral_radius <= rho_max and math.isfinite(p.eta)]
    return min(ok, key=lambda p: p.eta) if ok else None


def controlled_symmetries_family(
    gammas: Sequence[float], params: CompassParameters | None = None, intervals: int = 200
) -> list[tuple[str, Gait]]:
    """The controlled-symmetries gaits for several ``gamma`` [rad] (full actuation): a
    family always at hand for :func:`stability_tradeoff`."""
    params = params or CompassParameters()
    fam = []
    for g in gammas:
        lc = controlled_symmetries_limit_cycle(params, float(g), actuation="full")
        fam.append((f"gamma={g:.4g}", lc.to_gait(intervals, f"controlled-symmetries {g:.4g}")))
    return fam


def optimal_gait_family(
    min_step_lengths: Sequence[float],
    actuation: str = "full",
    *,
    intervals: int = 30,
    valid_only: bool = True,
    progress: Callable[[str], None] | None = None,
) -> list[tuple[str, Gait]]:
    """Optimal periodic gaits (:func:`compass_dmoc.design.optimize.optimize_gait`, one-shot,
    from the controlled-symmetries guess) for a sweep of the step-length bound [m]: the
    family over which :func:`stability_tradeoff` trades the optimizer's eta for rho.
    Gaits that fail the optimizer's validation are left out when ``valid_only``."""
    fam = []
    for d in min_step_lengths:
        settings = GaitSettings(
            actuation=actuation, intervals=intervals, bounds=GaitBounds(min_step_length=float(d))
        )
        res = optimize_gait(settings, validate=valid_only)
        if progress is not None:
            progress(f"  d >= {d:g} m: eta = {res.eta:.5f}, valid = {res.valid}")
        if res.valid or not valid_only:
            fam.append((f"min_step_length={d:g}", res.gait))
    return fam
