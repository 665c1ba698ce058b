"""A line at the board's full rate (11.5 kB/s) for a minute: no false reset, the reader keeps up.

    python bench/line_rate.py [--seconds 60]

The CLI's link (0.5 s batches) reads a pty that a writer thread fills at
115200 baud, 10 bits a byte, with TSYS01 samples whose ticks are the time
they would leave a board whose UART never rests. Prints the resets the
engine reported (0 expected), the bytes read per second, and the age of the
last sample read when the feed stopped (the reader's backlog; under a
second expected). tests/test_runtime_pty.py runs the same for 20 s.
"""

from __future__ import annotations

import argparse
import sys

from _machine import ROOT

sys.path.insert(0, str(ROOT / "tests"))

from test_runtime_pty import LINE_RATE, run_at_line_rate


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0)
    args = p.parse_args(argv)
    resets, health, age = run_at_line_rate(args.seconds)
    print(f"seconds {args.seconds:g}, line {LINE_RATE} B/s")
    print(f"resets reported: {len(resets)} (engine: {health.engine.resets})")
    print(f"bytes read: {health.engine.bytes_in / args.seconds:.0f} B/s")
    print(f"age of the last sample read: {age:.3f} s")
    return 0 if not resets and age < 1.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
