"""QA/QC that annotates and never alters: range checks and a Hampel flagger.

The Hampel filter here is the causal outlier *flagger* of the original
host's doc page 015 and ``hampel_filter.h`` (§3.6), which no driver there
ever used: a window of the latest ``window`` samples, this one included; once
the window is full, a sample more than ``threshold`` scaled MADs from the
window median is an outlier, with MAD = median(|x - median|) scaled by 1.4826
so that it estimates the standard deviation of normal data (Hampel 1974;
Pearson 2002, "Outliers in process modeling and identification", IEEE Trans.
Control Systems Technology 10(1)). Every sample enters the window, flagged or
not; a MAD of zero (a constant window) flags nothing.
"""

from __future__ import annotations

import math

__all__ = ["MAD_SCALE", "Hampel", "check_range"]

#: 1 / Phi^-1(3/4): makes the MAD a consistent estimator of sigma for normal data.
MAD_SCALE = 1.4826


class Hampel:
    """A causal Hampel outlier flagger for one quantity.

    Non-finite samples are refused by :meth:`update` (they return False and
    do not enter the window): a NaN has no order, so one in the window would
    make the median meaningless for the next ``window`` samples. They are
    flagged ``nonfinite`` elsewhere.
    """

    __slots__ = ("_buf", "_limit", "_mid", "_next", "_odd", "threshold", "window")

    def __init__(self, window: int = 7, threshold: float = 3.0) -> None:
        """Args:
        window: samples in the window, >= 1.
        threshold: outlier threshold in scaled MADs, > 0.

        Raises:
            ValueError: for a window < 1 or a threshold <= 0.
        """
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if not threshold > 0:
            raise ValueError(f"threshold must be > 0, got {threshold}")
        self.window = window
        self.threshold = threshold
        self._limit = threshold * MAD_SCALE
        self._mid = window // 2
        self._odd = window % 2 == 1
        self._buf: list[float] = []
        self._next = 0

    @property
    def warmed_up(self) -> bool:
        """True once the window is full and outliers can be flagged."""
        return len(self._buf) == self.window

    def reset(self) -> None:
        """Forget every sample (between missions, after a board reset)."""
        self._buf.clear()
        self._next = 0

    def update(self, x: float) -> bool:
        """Add one sample; True if it is an outlier against its window."""
        if not math.isfinite(x):
            return False
        buf = self._buf
        n = self.window
        if len(buf) < n:
            buf.append(x)
            if len(buf) < n:
                return False
        else:
            buf[self._next] = x
            self._next = (self._next + 1) % n
        s = sorted(buf)
        mid = self._mid
        if self._odd:
            med = s[mid]
            d = sorted([abs(v - med) for v in s])
            mad = d[mid]
        else:
            med = 0.5 * (s[mid - 1] + s[mid])
            d = sorted([abs(v - med) for v in s])
            mad = 0.5 * (d[mid - 1] + d[mid])
        return mad > 0.0 and abs(x - med) > self._limit * mad


def check_range(value: float, limits: tuple[float, float] | None) -> bool:
    """True if ``value`` is within ``limits`` (inclusive), or there are none."""
    return limits is None or limits[0] <= value <= limits[1]
