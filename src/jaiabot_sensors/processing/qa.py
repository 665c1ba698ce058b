"""QA/QC that annotates and never alters: range checks and a Hampel flagger.

The Hampel filter here is the causal outlier *flagger* of the original
host's doc page 015 and ``hampel_filter.h`` (§3.6), which no driver there
ever used: a window of the latest ``window`` samples, this one included; once
the window is full, a sample more than ``threshold`` scaled MADs from the
window median is an outlier, with MAD = median(|x - median|) scaled by 1.4826
so that it estimates the standard deviation of normal data (Hampel 1974,
J. Amer. Statist. Assoc. 69, 383-393; Pearson 2002, IEEE Trans. Control
Systems Technology 10, 55-63). Every sample enters the window, flagged or
not; a MAD of zero (a constant window) flags nothing.

Non-finite samples are refused (they do not enter the window and are never
outliers): a NaN has no order, so one in the window would make the median
meaningless for the next ``window`` samples. They are flagged ``nonfinite``
by the driver instead.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

__all__ = ["MAD_SCALE", "Hampel", "HampelBank", "check_range"]

#: 1 / Phi^-1(3/4): makes the MAD a consistent estimator of sigma for normal data.
MAD_SCALE = 1.4826

_BIG = sys.float_info.max


class HampelBank:
    """Causal Hampel flaggers for several quantities of one sensor, updated together.

    One call per reading instead of one per quantity: the pipeline's hot
    loop (about 0.5 µs a quantity, most of it sorting seven floats).
    """

    __slots__ = ("_bound", "_bufs", "_mid", "_next", "_odd", "threshold", "window")

    def __init__(self, size: int, window: int = 7, threshold: float = 3.0) -> None:
        """Args:
        size: number of quantities.
        window: samples in each window, >= 1.
        threshold: outlier threshold in scaled MADs, > 0.

        Raises:
            ValueError: for a window < 1 or a threshold <= 0.
        """
        if isinstance(window, bool) or window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if not threshold > 0:
            raise ValueError(f"threshold must be > 0, got {threshold}")
        self.window = window
        self.threshold = threshold
        self._mid = window // 2
        self._odd = window % 2 == 1
        self._bound = (self._mid - 1) // 2
        self._bufs: list[list[float]] = [[] for _ in range(size)]
        self._next = [0] * size

    def reset(self) -> None:
        """Forget every sample (between missions, after a board reset)."""
        for buf in self._bufs:
            buf.clear()
        self._next = [0] * len(self._next)

    def filled(self, i: int) -> int:
        """Samples in quantity ``i``'s window."""
        return len(self._bufs[i])

    def update(self, values: Sequence[float | None]) -> list[int] | None:
        """Add one sample per quantity (None: none this time); the outliers' indices.

        Returns None when nothing is an outlier (the usual case, no list built).
        """
        n = self.window
        mid = self._mid
        k_mads = self.threshold
        out: list[int] | None = None
        bufs = self._bufs
        for i, x in enumerate(values):
            if x is None or not -_BIG <= x <= _BIG:  # NaN and infinities fail
                continue
            buf = bufs[i]
            if len(buf) < n:
                buf.append(x)
                if len(buf) < n:
                    continue
            else:
                k = self._next[i]
                buf[k] = x
                self._next[i] = k + 1 if k + 1 < n else 0
            s = sorted(buf)
            if self._odd:
                med = s[mid]
                dev = x - med if x >= med else med - x
                if dev == 0.0:
                    continue
                # Fast path for the usual sample. With s sorted and med = s[m],
                # the deviations are 0, a_i = med - s[m-1-i] and b_i = s[m+1+i] - med,
                # both rising in i, and the MAD is the m-th smallest of the 2m
                # values a, b. At most 2j of them lie below min(a_j, b_j), so
                # for 2j <= m - 1 that minimum bounds the MAD from below: a
                # sample within threshold x bound of the median is no outlier
                # and the MAD need not be computed. (Tested against the full
                # computation.)
                j = self._bound
                # Same association as the full test below, so rounding is
                # monotonic between the two.
                if dev <= k_mads * (MAD_SCALE * min(med - s[mid - 1 - j], s[mid + 1 + j] - med)):
                    continue
                mad = sorted([abs(v - med) for v in s])[mid]
            else:
                med = 0.5 * (s[mid - 1] + s[mid])
                dev = abs(x - med)
                d = sorted([abs(v - med) for v in s])
                mad = 0.5 * (d[mid - 1] + d[mid])
            # hampel_filter.h: |x - median| > num_mads * (1.4826 * MAD).
            if mad > 0.0 and dev > k_mads * (MAD_SCALE * mad):
                if out is None:
                    out = []
                out.append(i)
        return out


class Hampel:
    """A causal Hampel outlier flagger for one quantity."""

    __slots__ = ("_bank",)

    def __init__(self, window: int = 7, threshold: float = 3.0) -> None:
        """Args:
        window: samples in the window, >= 1.
        threshold: outlier threshold in scaled MADs, > 0.

        Raises:
            ValueError: for a window < 1 or a threshold <= 0.
        """
        self._bank = HampelBank(1, window, threshold)

    @property
    def window(self) -> int:
        return self._bank.window

    @property
    def threshold(self) -> float:
        return self._bank.threshold

    @property
    def warmed_up(self) -> bool:
        """True once the window is full and outliers can be flagged."""
        return self._bank.filled(0) == self._bank.window

    def reset(self) -> None:
        """Forget every sample."""
        self._bank.reset()

    def update(self, x: float) -> bool:
        """Add one sample; True if it is an outlier against its window."""
        return self._bank.update((x,)) is not None


def check_range(value: float, limits: tuple[float, float] | None) -> bool:
    """True if ``value`` is within ``limits`` (inclusive), or there are none."""
    return limits is None or limits[0] <= value <= limits[1]
