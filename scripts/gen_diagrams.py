"""Redraw the state diagrams in specs/protocol.md from the tables in machines.py.

    python scripts/gen_diagrams.py

Each diagram sits between ``<!-- BEGIN HOST DIAGRAM -->`` and
``<!-- END HOST DIAGRAM -->`` (and the same for SENSOR); the test
tests/test_machines.py fails when what is checked in differs from the tables.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from jaiabot_sensors.machines import mermaid

SPEC = Path(__file__).resolve().parent.parent / "specs" / "protocol.md"


def render(text: str) -> str:
    for kind in ("host", "sensor"):
        tag = kind.upper()
        block = (
            f"<!-- BEGIN {tag} DIAGRAM -->\n```mermaid\n{mermaid(kind)}\n```\n"
            f"<!-- END {tag} DIAGRAM -->"
        )
        pattern = re.compile(rf"<!-- BEGIN {tag} DIAGRAM -->.*?<!-- END {tag} DIAGRAM -->", re.S)
        if not pattern.search(text):
            raise SystemExit(f"{SPEC}: no {tag} DIAGRAM block")
        text = pattern.sub(block.replace("\\", "\\\\"), text)
    return text


def main() -> int:
    SPEC.write_text(render(SPEC.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
