"""QARTOD cost: one ioos_qc call per sample (its functions on the last few points) vs the stream.

    .venv/bin/python bench/science_qc.py

The bot needs each sample's flags as it arrives. With ``ioos_qc`` that is one
call of each test per sample on a short tail of the series (the shortest it
accepts: 3 points; the flat line test needs its whole window); the streaming
tests of ``jaiabot_sensors.qc.qartod`` do one update per sample. Both
run the four tests of the default temperature configuration. Best of 5,
microseconds per sample for one variable; seven variables at 10 Hz is 70
samples a second.
"""

from __future__ import annotations

import math
import random
import sys
import time
import warnings

from _machine import machine

from jaiabot_sensors.qc.config import DEFAULTS
from jaiabot_sensors.qc.qartod import VariableQartod


def _series(n: int) -> list[float]:
    rng = random.Random(1)
    return [15.0 + 2.0 * math.sin(i / 50) + rng.gauss(0, 0.01) for i in range(n)]


def bench_stream(n: int = 20_000) -> float:
    xs = _series(n)
    best = math.inf
    for _ in range(5):
        qc = VariableQartod(DEFAULTS["temperature"], 1.0)
        t0 = time.perf_counter()
        for i, x in enumerate(xs):
            qc.update(float(i), x)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def bench_ioos(n: int = 200, tail: int = 3) -> float:
    import numpy as np
    from ioos_qc import qartod

    cfg = DEFAULTS["temperature"].to_ioos()
    xs = _series(n + tail)
    t = (np.arange(n + tail) * 1000 + 1_800_000_000_000).astype("datetime64[ms]")
    best = math.inf
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(5):
            t0 = time.perf_counter()
            for i in range(tail, n + tail):
                window = xs[i - tail : i]
                times = t[i - tail : i]
                qartod.gross_range_test(window, **cfg["gross_range_test"])
                qartod.spike_test(window, **cfg["spike_test"])
                qartod.rate_of_change_test(window, times, **cfg["rate_of_change_test"])
                qartod.flat_line_test(window, times, **cfg["flat_line_test"])
            best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main() -> int:
    print(machine())
    ours = bench_stream()
    print(f"streaming (jaiabot_sensors.qc.qartod): {ours:8.1f} µs per sample, four tests")
    try:
        theirs = bench_ioos()
    except ImportError:
        print("ioos_qc not installed (pip install 'jaiabot-sensors[science]')")
        return 0
    print(f"ioos_qc 3.0, one call per test on 3 points: {theirs:8.1f} µs per sample, four tests")
    print(f"ratio {theirs / ours:.0f}x; per call ioos_qc costs {theirs / 4:.0f} µs")
    print(
        f"seven variables at 10 Hz (70 samples/s): ours {ours * 70 / 1e4:.2f} % of a core, "
        f"ioos_qc {theirs * 70 / 1e4:.1f} %"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
