"""eta against the step-length floor, both actuations, in one figure.

Issue "Simple Hybrid DMOC", beyond the paper's two points: for each floor d_min in
0.1..0.6 m a multi-start search (:func:`compass_dmoc.hybrid_dmoc.sweep_step_length`), its
lowest converged optimum's discrete eta (validated or not), the continuous-time eta of its
replayed torques, T and speed, and the impact-loss lower bound beside it.
Fully actuated on N = 24 intervals with the default bounds; hip only on N = 60 with the
swing foot allowed 1 cm below the ground (``GaitBounds.scuff_depth``, why: its docstring).
Both with the default endpoint-power cost (``GaitSettings.cost_quadrature``).
Writes ``bench/results/gait_sweep_{full,under}.json`` and ``bench/results/gait_sweep.png``.

    .venv/bin/python bench/gait_sweep.py [--starts 1] [--points 6] [--actuation full|under]
    .venv/bin/python bench/gait_sweep.py --replot    # the figure from the JSON files
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from compass_dmoc.hybrid_dmoc import (
    GaitBounds,
    GaitSettings,
    plot_eta_sweep,
    sweep_step_length,
)
from compass_dmoc.io import atomic_write_json

CASES: dict[str, GaitSettings] = {
    "full": GaitSettings(actuation="full", intervals=24),
    "under": GaitSettings(
        actuation="under", intervals=60, bounds=replace(GaitBounds(), scuff_depth=0.01)
    ),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=1, help="initial guesses per floor")
    ap.add_argument("--points", type=int, default=6, help="floors from 0.1 to 0.6 m")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument(
        "--actuation", choices=(*CASES, "both"), default="both", help="which sweep to run"
    )
    ap.add_argument(
        "--replot", action="store_true", help="only redraw the figure from the JSON files"
    )
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lengths = [float(d) for d in np.linspace(0.1, 0.6, args.points)]
    cases = {} if args.replot else {
        k: v for k, v in CASES.items() if args.actuation in (k, "both")
    }  # fmt: skip
    for key, settings in cases.items():
        pts = sweep_step_length(
            settings, lengths, args.starts, 0, progress=lambda m: print(m, file=sys.stderr)
        )
        doc = {
            "actuation": key,
            "points": [p.to_dict() for p in pts],
            "settings": settings.to_dict(),
        }
        print(f"wrote {atomic_write_json(out / f'gait_sweep_{key}.json', doc)}")
        for p in pts:
            low = p.to_dict()["lowest_converged"] or {}
            print(
                f"  {key:5s} d >= {p.min_step_length:.2f} m: eta {low.get('eta', np.nan):.6f} "
                f"(replayed {low.get('eta_replay', np.nan):.6f}, bound "
                f"{low.get('impact_loss_lower_bound', np.nan):.6f}), "
                f"T {low.get('step_time_s', np.nan):.3f} s, valid {low.get('valid')}"
            )
    # the figure always comes from the files, so one actuation can be re-run alone
    sweeps = {}
    for key in CASES:
        path = out / f"gait_sweep_{key}.json"
        if path.is_file():
            sweeps[key] = json.loads(path.read_text())["points"]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    plot_eta_sweep(ax, sweeps)
    fig.tight_layout()
    tmp = out / ".gait_sweep.png.tmp"
    fig.savefig(tmp, format="png", dpi=130)
    tmp.replace(out / "gait_sweep.png")
    plt.close(fig)
    print(f"wrote {out / 'gait_sweep.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
