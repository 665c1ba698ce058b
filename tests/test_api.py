"""The package's public face: __all__, its static imports and what __getattr__ finds agree."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import jaiabot_sensors


def _static_face() -> dict[str, str]:
    """Name -> module of the ``if TYPE_CHECKING:`` imports of ``__init__.py``."""
    tree = ast.parse(Path(jaiabot_sensors.__file__).read_text(encoding="utf-8"))
    (block,) = [
        n for n in tree.body if isinstance(n, ast.If) and ast.unparse(n.test) == "TYPE_CHECKING"
    ]
    face: dict[str, str] = {}
    for node in block.body:
        assert isinstance(node, ast.ImportFrom)
        assert node.module is not None
        for alias in node.names:
            face[alias.asname or alias.name] = node.module
    return face


def test_every_public_name_is_the_object_its_defining_module_holds() -> None:
    face = _static_face()
    assert sorted(face) == sorted(n for n in jaiabot_sensors.__all__ if n != "__version__")
    assert face == jaiabot_sensors._EXPORTS
    for name, module in face.items():
        assert getattr(jaiabot_sensors, name) is getattr(importlib.import_module(module), name), (
            name
        )


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no_such_name"):
        jaiabot_sensors.no_such_name  # noqa: B018 - the access is the test


def test_a_public_name_loads_only_its_own_modules() -> None:
    # SensorLink (or AsyncSensorLink) without a processor needs no driver, numpy
    # or gsw: looking it up on the package must not import them as a side effect.
    import subprocess
    import sys

    code = (
        "import sys, jaiabot_sensors; jaiabot_sensors.SensorLink; jaiabot_sensors.AsyncSensorLink; "
        "print('jaiabot_sensors.processing' in sys.modules, 'gsw' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
