"""The ``jaiabot-sensors`` command's entry point: a Ctrl-C while it loads is no traceback.

Importing the CLI loads numpy, gsw and protobuf, which takes most of a second on
a Pi; a Ctrl-C in that time would otherwise end in a KeyboardInterrupt
traceback. This module imports nothing heavy itself (the package's
``__init__`` is lazy), so it can catch it and exit as the CLI does (130).
"""

from __future__ import annotations

import sys

#: 128 + SIGINT, as a shell reports a command ended by Ctrl-C.
EXIT_INTERRUPTED = 130


def main() -> None:
    try:
        from jaiabot_sensors.cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("jaiabot-sensors: interrupted while starting\n")
        raise SystemExit(EXIT_INTERRUPTED) from None
    cli_main()
