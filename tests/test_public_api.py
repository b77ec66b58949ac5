"""The public API of ``compass_dmoc``: every name resolves to its defining module, and the
package import stays light (the layers above the model load on first use)."""

from __future__ import annotations

import subprocess
import sys

import pytest

import compass_dmoc


@pytest.mark.parametrize("name", sorted(compass_dmoc._LAZY))
def test_public_name_comes_from_its_module(name: str) -> None:
    obj = getattr(compass_dmoc, name)
    module = sys.modules[compass_dmoc._LAZY[name]]
    assert getattr(module, name) is obj
    if hasattr(obj, "__module__") and callable(obj):
        assert obj.__module__ == compass_dmoc._LAZY[name]


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        compass_dmoc.not_a_name  # noqa: B018


def test_package_import_does_not_load_the_solvers() -> None:
    code = (
        "import sys, compass_dmoc; "
        "print(any(m.startswith(('compass_dmoc.solvers', 'compass_dmoc.design', "
        "'proxsuite', 'matplotlib')) for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
