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

from bisect import insort
from collections import deque
from collections.abc import Sequence

__all__ = ["MAD_SCALE", "Hampel", "HampelBank", "check_range"]

#: 1 / Phi^-1(3/4): makes the MAD a consistent estimator of sigma for normal data.
MAD_SCALE = 1.4826


class HampelBank:
    """Causal Hampel flaggers for several quantities of one sensor, updated together.

    One call per reading instead of one per quantity, in the pipeline's
    hottest loop. Each quantity keeps its window twice: in arrival order (to
    know which sample leaves) and sorted (kept sorted by one remove and one
    insort per sample, C calls both, instead of sorting the window again
    each time: 150 ns against 270 ns for seven floats).
    """

    __slots__ = ("_fast", "_hi", "_lo", "_mid", "_odd", "_wins", "threshold", "window")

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
        mid = window // 2
        self._mid = mid
        self._odd = window % 2 == 1
        # The fast path's lower bound of the MAD (see update()): indices of
        # s[m-1-j] and s[m+1+j] with j = (m-1)//2.
        j = (mid - 1) // 2
        self._lo = mid - 1 - j
        self._hi = mid + 1 + j
        # Its threshold, a hair below the exact test's so that rounding can
        # only send a borderline sample to the exact test, never past it.
        self._fast = threshold * MAD_SCALE * (1.0 - 1e-12)
        # Per quantity: (the window in arrival order, the same values sorted).
        self._wins: list[tuple[deque[float], list[float]]] = [
            (deque(maxlen=window), []) for _ in range(size)
        ]

    def reset(self) -> None:
        """Forget every sample (between missions, after a board reset)."""
        for buf, s in self._wins:
            buf.clear()
            s.clear()

    def filled(self, i: int) -> int:
        """Samples in quantity ``i``'s window."""
        return len(self._wins[i][0])

    def update(self, values: Sequence[float | None]) -> list[int] | None:
        """Add one sample per quantity (None: none this time); the outliers' indices.

        Returns None when nothing is an outlier (the usual case, no list built).
        """
        n = self.window
        mid = self._mid
        lo = self._lo
        hi = self._hi
        fast = self._fast
        odd = self._odd
        wins = self._wins
        out: list[int] | None = None
        for i, x in enumerate(values):
            if x is None or x - x:  # absent, or NaN or infinite (x - x is NaN: true)
                continue
            buf, s = wins[i]
            if len(s) == n:
                # The oldest leaves both (maxlen drops it from buf). NaN never
                # enters, so remove finds it, or an equal value (the same
                # multiset: a 0.0 for a -0.0 changes no comparison, no |v - med|).
                s.remove(buf[0])
                buf.append(x)
                insort(s, x)
            else:
                buf.append(x)
                insort(s, x)
                if len(s) < n:
                    continue
            if odd:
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
                a = med - s[lo]
                b = s[hi] - med
                if dev <= fast * (a if a < b else b):
                    continue
                # The MAD itself, without sorting the deviations: the m-th
                # smallest of two rising sequences is the least, over the
                # m + 1 ways of taking k of the a and m - k of the b, of the
                # larger of the last ones taken (a_{k-1} = med - s[m-k],
                # b_{m-k-1} = s[2m-k] - med; both exactly |v - med|).
                mad = s[n - 1] - med  # k = 0
                for k in range(1, mid):
                    a = med - s[mid - k]
                    b = s[n - 1 - k] - med
                    c = a if a > b else b
                    if c < mad:  # noqa: PLR1730 (min() is a call, on the hot path)
                        mad = c
                a = med - s[0]  # k = m
                if a < mad:  # noqa: PLR1730
                    mad = a
            else:
                med = 0.5 * (s[mid - 1] + s[mid])
                dev = abs(x - med)
                d = sorted([abs(v - med) for v in s])
                mad = 0.5 * (d[mid - 1] + d[mid])
            # hampel_filter.h: |x - median| > num_mads * (1.4826 * MAD).
            if mad > 0.0 and dev > self.threshold * (MAD_SCALE * mad):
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
