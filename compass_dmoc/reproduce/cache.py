"""The cache of stage results: a stage's record and files are kept in
``DIR/.cache/<stage>-<key>/``, the key (:func:`cache_key`) a SHA-256 of the stage's
settings, the keys of the stages it depends on, the package's source (:func:`code_hash`)
and the versions of :data:`DEPENDENCIES`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from ..io import atomic_write_bytes, atomic_write_json
from .stage import Stage


def code_hash() -> str:
    """SHA-256 over the source of every ``.py`` file of the package (path and content)."""
    root = Path(__file__).resolve().parents[1]  # compass_dmoc/
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


#: Distributions whose version changes numbers or figures; part of every cache key.
DEPENDENCIES = ("numpy", "scipy", "matplotlib", "proxsuite", "pin")


def dependency_versions() -> dict[str, str]:
    """Installed versions of :data:`DEPENDENCIES` (``"missing"`` if not installed)."""
    out = {}
    for name in DEPENDENCIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "missing"
    return out


def cache_key(
    stage: Stage, settings: Mapping[str, Any], upstream_keys: Sequence[str], code: str
) -> str:
    """The cache key of a stage run (hex SHA-256 of settings, upstream keys, code, library
    versions)."""
    blob = json.dumps(
        {
            "stage": stage.name,
            "settings": settings,
            "upstream": list(upstream_keys),
            "code": code,
            "dependencies": dependency_versions(),
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()


def cache_dir(out: Path, stage: Stage, key: str) -> Path:
    return out / ".cache" / f"{stage.name}-{key[:20]}"


def cache_load(out: Path, stage: Stage, key: str) -> dict[str, Any] | None:
    entry = cache_dir(out, stage, key)
    try:
        record = json.loads((entry / "record.json").read_text())
    except (OSError, ValueError):
        return None
    if record.get("cache_key") != key:
        return None
    for rel in record.get("artifacts", []):
        src = entry / "files" / rel
        if not src.is_file():
            return None
        data = src.read_bytes()
        dst = out / rel
        if not dst.is_file() or dst.read_bytes() != data:
            atomic_write_bytes(dst, data)
    return dict(record)


def cache_store(out: Path, stage: Stage, key: str, record: Mapping[str, Any]) -> None:
    entry = cache_dir(out, stage, key)
    for rel in record.get("artifacts", []):
        atomic_write_bytes(entry / "files" / rel, (out / rel).read_bytes())
    atomic_write_json(entry / "record.json", dict(record))
