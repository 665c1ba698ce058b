"""The committed generated code is exactly what scripts/gen_proto.py makes now.

Regenerates into a temporary folder with the pinned grpcio-tools (extra
"dev") and fails on any difference, so a .proto edit without a regeneration,
a hand edit of _proto/, or a different grpcio-tools cannot land unnoticed.
"""

from __future__ import annotations

import difflib
import importlib.util
import os
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "src" / "jaiabot_sensors" / "_proto"


def _gen_proto() -> ModuleType:
    if not os.getenv("CI"):  # in CI the dev extra is installed: a missing tool is a failure
        pytest.importorskip("grpc_tools", reason="needs the dev extra (grpcio-tools)")
    spec = importlib.util.spec_from_file_location("gen_proto", ROOT / "scripts" / "gen_proto.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_code_is_up_to_date(tmp_path: Path) -> None:
    written = _gen_proto().generate(tmp_path)
    assert written, "gen_proto wrote nothing"
    fresh = {p.name: p.read_text() for p in tmp_path.iterdir() if p.is_file()}
    committed = {p.name: p.read_text() for p in COMMITTED.iterdir() if p.is_file()}
    assert sorted(fresh) == sorted(committed), "files added or missing: run scripts/gen_proto.py"
    for name, text in fresh.items():
        if text != committed[name]:
            diff = "".join(
                difflib.unified_diff(
                    committed[name].splitlines(keepends=True),
                    text.splitlines(keepends=True),
                    f"committed/{name}",
                    f"regenerated/{name}",
                )
            )
            pytest.fail(f"{name} differs from scripts/gen_proto.py's output:\n{diff}")


def test_every_proto_has_its_module() -> None:
    protos = {p.stem for p in (ROOT / "proto" / "jaiabot" / "messages" / "sensor").glob("*.proto")}
    modules = {p.name.removesuffix("_pb2.py") for p in COMMITTED.glob("*_pb2.py")}
    assert protos == modules
