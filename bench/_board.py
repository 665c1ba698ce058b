"""A simulated board on a pty, in its own process, for the benchmarks (not one itself).

    python bench/_board.py [--profile p3] [--sensors all|none] [--no-aml] [--seed 0]

Prints the pty path on one line, then serves it until its stdin closes (or
SIGTERM). ``--sensors none`` is a board that never answers (its transmit line
stays silent): the host stays connected and hears nothing. A real board
always announces C-FLUOR and AML (§4.5), so "nothing fitted" would not be
silent. ``--no-aml``: no AML probe (announced, never sends, §4.12).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.sim import PtyBoard, SimConfig, SimulatedBoard

AML = Sensor.Value("AML__SENSOR")
_FOREVER = 10 * 365 * 86400.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--profile", choices=("p2", "p3"), default="p3")
    p.add_argument("--sensors", choices=("all", "none"), default="all")
    p.add_argument("--no-aml", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    fitted = SimConfig(profile=args.profile).fitted
    config = SimConfig(
        profile=args.profile,
        sensors=tuple(k for k in fitted if not (args.no_aml and k.sensor == AML)),
        seed=args.seed,
    )
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())

    def stdin_closed() -> None:
        sys.stdin.read()
        done.set()

    threading.Thread(target=stdin_closed, daemon=True).start()
    with PtyBoard(SimulatedBoard(config, now=time.monotonic())) as board:
        if args.sensors == "none":
            board.silence(_FOREVER)
        print(board.path, flush=True)
        done.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
