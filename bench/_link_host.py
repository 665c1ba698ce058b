"""A supervisor on a SensorLink, in its own process, for bench/cpu_table.py (not a benchmark).

    python bench/_link_host.py PTY [--processor]

Runs a :class:`SensorLink` on ``PTY`` and consumes ``items()`` as a
supervisor would (counting samples and readings, nothing printed per item).
Each second it prints one line ``{"samples": N, "readings": M}`` with the
totals so far, so the benchmark can check that every frame got through.
Exits when stdin closes.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

from jaiabot_sensors.events import Sample
from jaiabot_sensors.runtime import SensorLink


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("port")
    p.add_argument("--processor", action="store_true", help="process samples as the CLI does")
    args = p.parse_args(argv)
    processor = None
    if args.processor:
        from jaiabot_sensors.config import load_config
        from jaiabot_sensors.processing import Processor

        processor = Processor(load_config(None).processing)
    link = SensorLink(args.port, processor=processor)
    done = threading.Event()

    def stdin_closed() -> None:
        sys.stdin.read()
        done.set()
        link.stop()

    threading.Thread(target=stdin_closed, daemon=True).start()
    samples = readings = 0
    last = time.monotonic()
    with link:
        for item in link.items():
            if isinstance(item, Sample):
                samples += 1
            elif hasattr(item, "csv_row"):
                readings += 1
            now = time.monotonic()
            if now - last >= 1.0:
                last = now
                print(json.dumps({"samples": samples, "readings": readings}), flush=True)
            if done.is_set():
                break
    return 0


if __name__ == "__main__":
    sys.exit(main())
