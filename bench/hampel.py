"""False-alarm rate of the Hampel flagger on Gaussian white noise.

Usage::

    python bench/hampel.py [--samples N] [--seed S]

Feeds the same seeded white noise through ``processing.qa.Hampel`` for each
(window, threshold) pair and prints the fraction of samples (after the
warm-up) flagged as outliers. Noise has no outliers, so every flag is a
false alarm. For comparison, a test of |x - mean| > t sigma with sigma known
flags 2 (1 - Phi(t)) of the samples: 0.27 % for t = 3, 0.0063 % for t = 4.

Last, for the defaults, how often ``Hampel.update`` computes the exact MAD
(its lower bound did not decide) on the same noise.
"""

from __future__ import annotations

import argparse
import math
import random

from jaiabot_sensors.processing import qa
from jaiabot_sensors.processing.qa import DEFAULT_THRESHOLD, DEFAULT_WINDOW, Hampel

PAIRS = ((7, 3.0), (7, 5.0), (11, 4.0), (15, 4.0), (15, 5.0), (21, 3.0), (21, 4.0), (31, 4.0))


def rate(noise: list[float], window: int, threshold: float) -> float:
    h = Hampel(window, threshold)
    flagged = sum(h.update(x) for x in noise)
    return flagged / (len(noise) - window + 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    noise = [rng.gauss(0.0, 1.0) for _ in range(args.samples)]
    print(f"samples: {args.samples:,} of N(0, 1), seed {args.seed}")
    for window, threshold in PAIRS:
        r = rate(noise, window, threshold)
        # The binomial standard error of the estimate.
        se = math.sqrt(r * (1 - r) / (args.samples - window + 1))
        mark = "  <- default" if (window, threshold) == (DEFAULT_WINDOW, DEFAULT_THRESHOLD) else ""
        mark = mark or ("  <- hampel_filter.h (§3.6)" if (window, threshold) == (7, 3.0) else "")
        print(f"window {window:2d}, {threshold:.1f} MADs: {100 * r:6.3f} % ± {100 * se:.3f}{mark}")
    print(f"exact MAD computed for {100 * exact_mad_share(noise):.2f} % of the samples (defaults)")


def exact_mad_share(noise: list[float]) -> float:
    """Share of samples for which the defaults' Hampel computed the exact MAD."""
    calls = 0
    median = qa.median

    def counting(values: list[float]) -> float:
        nonlocal calls
        calls += 1
        return median(values)

    qa.median = counting  # type: ignore[assignment]
    try:
        h = Hampel()
        for x in noise:
            h.update(x)
    finally:
        qa.median = median
    return calls / len(noise)


if __name__ == "__main__":
    main()
