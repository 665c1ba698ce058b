"""Redraw the configuration reference in config.py's docstring from the settings classes.

    python scripts/gen_config_schema.py

The reference sits between ``# BEGIN SCHEMA`` and ``# END SCHEMA`` in the
module docstring of ``src/jaiabot_sensors/config.py``; it is
:func:`jaiabot_sensors.config.schema`, drawn from the fields of the settings
classes (their defaults and :func:`jaiabot_sensors.binding.setting`
metadata). tests/test_config.py fails when what is checked in differs.
"""

from __future__ import annotations

import re
import sys
import textwrap
from pathlib import Path

from jaiabot_sensors.config import schema

CONFIG = Path(__file__).resolve().parent.parent / "src" / "jaiabot_sensors" / "config.py"
_BLOCK = re.compile(r"    # BEGIN SCHEMA\n.*?    # END SCHEMA\n", re.S)


def render(text: str) -> str:
    """``text`` (config.py) with its schema block redrawn."""
    if not _BLOCK.search(text):
        raise SystemExit(f"{CONFIG}: no BEGIN SCHEMA / END SCHEMA block")
    block = textwrap.indent(f"# BEGIN SCHEMA\n{schema()}# END SCHEMA\n", "    ")
    return _BLOCK.sub(lambda _: block, text, count=1)


def main() -> int:
    text = CONFIG.read_text(encoding="utf-8")
    new = render(text)
    if new != text:
        CONFIG.write_text(new, encoding="utf-8")
        print(f"rewrote the schema in {CONFIG}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
