"""Compare two fingerprints of scripts/fingerprint.py, item by item.

``python scripts/fingerprint_compare.py before.json after.json [--rtol 1e-9] [--skip GLOB]``

Each item is reported as

* ``identical``: every recorded value (hashes of the exact float64 bytes included) equal;
* ``equal to 1e-9``: a hash differs, but every number agrees to the relative tolerance
  (a list of numbers as a vector: ``max|a - b| <= rtol max(max|a|, max|b|)``; a scalar:
  ``|a - b| <= rtol max(|a|, |b|)``) and every string, verdict and integer is the same;
* ``different``: anything else, or an item present on one side only.

Exit status 0 if nothing is different, 1 otherwise, 2 for unreadable input. ``--skip``
leaves out items whose names match a glob (e.g. ``'*sqp/*'``, the iterate histories, when a
merged near-copy changes rounding and only the optima are expected to agree).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import sys
from pathlib import Path
from typing import Any

IDENTICAL, CLOSE, DIFFERENT = "identical", "equal to {rtol:g}", "different"


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _close(a: Any, b: Any, rtol: float, where: str, notes: list[str]) -> bool:
    """Whether ``a`` and ``b`` agree: hashes are skipped (they are judged by identity
    only), floats to ``rtol``, everything else exactly; the first disagreements go to
    ``notes``."""
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            notes.append(f"{where}: keys {sorted(set(a) ^ set(b))} on one side only")
            return False
        ok = True
        for key in a:
            if key.endswith("sha256"):
                continue
            ok = _close(a[key], b[key], rtol, f"{where}.{key}", notes) and ok
        return ok
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            notes.append(f"{where}: lengths {len(a)} and {len(b)}")
            return False
        if a and all(_is_number(v) for v in a + b) and any(isinstance(v, float) for v in a + b):
            scale = max(max(abs(v) for v in a), max(abs(v) for v in b))
            err = max(abs(x - y) for x, y in zip(a, b, strict=True))
            if err > rtol * scale:
                notes.append(f"{where}: max difference {err:.3g}, scale {scale:.3g}")
                return False
            return True
        ok = True
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            ok = _close(x, y, rtol, f"{where}[{k}]", notes) and ok
        return ok
    if isinstance(a, float) or isinstance(b, float):
        if not (_is_number(a) and _is_number(b)):
            notes.append(f"{where}: {a!r} vs {b!r}")
            return False
        if abs(a - b) > rtol * max(abs(a), abs(b)):
            notes.append(f"{where}: {a!r} vs {b!r}")
            return False
        return True
    if a != b:
        notes.append(f"{where}: {a!r} vs {b!r}")
        return False
    return True


def compare_item(a: Any, b: Any, rtol: float) -> tuple[str, list[str]]:
    """The verdict on one item and, unless identical, what differs."""
    if a == b:
        return IDENTICAL, []
    notes: list[str] = []
    if _close(a, b, rtol, "", notes):
        return CLOSE.format(rtol=rtol), ["hashes differ, numbers agree"]
    return DIFFERENT, notes


def _load(path: str) -> dict[str, Any]:
    doc = json.loads(Path(path).read_text())
    if not isinstance(doc, dict) or doc.get("format") != "compass_dmoc.fingerprint/1":
        raise ValueError(f"{path} is not a compass_dmoc fingerprint (format field)")
    items = doc["items"]
    if not isinstance(items, dict):
        raise ValueError(f"{path}: 'items' is not an object")
    return items


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before")
    parser.add_argument("after")
    parser.add_argument("--rtol", type=float, default=1e-9, help="relative tolerance [1e-9]")
    parser.add_argument("--skip", action="append", default=[], help="glob of items to skip")
    parser.add_argument("--notes", type=int, default=3, help="differences shown per item [3]")
    args = parser.parse_args(argv)
    try:
        before, after = _load(args.before), _load(args.after)
    except (OSError, ValueError, KeyError) as exc:
        print(f"fingerprint_compare: error: {exc}", file=sys.stderr)
        return 2
    counts: dict[str, int] = {}
    for name in sorted(set(before) | set(after)):
        if any(fnmatch.fnmatch(name, pattern) for pattern in args.skip):
            continue
        if name not in before or name not in after:
            verdict, notes = DIFFERENT, [f"only in {'after' if name in after else 'before'}"]
        else:
            verdict, notes = compare_item(before[name], after[name], args.rtol)
        counts[verdict] = counts.get(verdict, 0) + 1
        print(f"{verdict:16s} {name}")
        for note in notes[: args.notes]:
            print(f"{'':16s}   {note}")
    print(", ".join(f"{n} {v}" for v, n in sorted(counts.items())))
    return 1 if counts.get(DIFFERENT) else 0


if __name__ == "__main__":
    sys.exit(main())
