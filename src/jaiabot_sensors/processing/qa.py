"""QA/QC that annotates and never alters: a Hampel outlier flagger.

The Hampel filter here is the causal outlier *flagger* of the original
host's doc page 015 and ``hampel_filter.h`` (§3.6), which no driver there
ever used: a window of the latest ``window`` samples, this one included; once
the window is full, a sample more than ``threshold`` scaled MADs from the
window median is an outlier, with MAD = median(|x - median|) scaled by 1.4826
so that it estimates the standard deviation of normal data (Hampel 1974,
J. Amer. Statist. Assoc. 69, 383-393; Pearson 2002, IEEE Trans. Control
Systems Technology 10, 55-63). Every sample enters the window, flagged or
not; a MAD of zero (a constant window) flags nothing.

False alarms: the MAD of a few samples is a noisy estimate of sigma, so the
ratio |x - median| / (1.4826 MAD) has far heavier tails than a normal
variable. On Gaussian white noise, ``hampel_filter.h``'s window 7 and
3 MADs flag about 4.8 % of the samples, not the 0.27 % a 3-sigma test with
a known sigma would. The defaults here, window 21 and 4 MADs
(:data:`DEFAULT_WINDOW`, :data:`DEFAULT_THRESHOLD`), flag about 0.3 %
(``bench/hampel.py`` measures the table; ``tests/test_processing_qa.py``
checks it on a seeded series).

Non-finite samples are refused (they do not enter the window and are never
outliers): a NaN has no order, so one in the window would make the median
meaningless for the next ``window`` samples. They are flagged ``nonfinite``
by the driver instead.
"""

from __future__ import annotations

import math
from bisect import bisect_left, insort
from collections import deque
from collections.abc import Iterable

__all__ = ["DEFAULT_THRESHOLD", "DEFAULT_WINDOW", "MAD_SCALE", "Hampel", "median"]

#: 1 / Phi^-1(3/4): makes the MAD a consistent estimator of sigma for normal data.
MAD_SCALE = 1.4826

#: Samples in the window, this one included (2.1 s of a 10 Hz sensor).
DEFAULT_WINDOW = 21
#: Outlier threshold, in scaled MADs: with DEFAULT_WINDOW, about 0.3 % of
#: Gaussian white noise is flagged (see the module docstring).
DEFAULT_THRESHOLD = 4.0


def median(values: Iterable[float]) -> float:
    """The median of non-empty values (the mean of the middle two for an even count)."""
    return _middle(sorted(values))


def _middle(s: list[float]) -> float:
    """The median of sorted, non-empty values."""
    mid = len(s) // 2
    return s[mid] if len(s) % 2 else 0.5 * (s[mid - 1] + s[mid])


class Hampel:
    """A causal Hampel outlier flagger for one quantity.

    The window is kept twice: in arrival order (which sample leaves next)
    and sorted (``bisect``: the median is its middle, no sort per sample).
    """

    __slots__ = ("_sorted", "_window", "threshold", "window")

    def __init__(self, window: int = DEFAULT_WINDOW, threshold: float = DEFAULT_THRESHOLD) -> None:
        """Args:
        window: samples in the window, >= 1.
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
        self._window: deque[float] = deque()
        self._sorted: list[float] = []

    @property
    def warmed_up(self) -> bool:
        """True once the window is full and outliers can be flagged."""
        return len(self._window) == self.window

    def reset(self) -> None:
        """Forget every sample."""
        self._window.clear()
        self._sorted.clear()

    def update(self, x: float | None) -> bool:
        """Add one sample (None: none this time); True if it is an outlier against its window."""
        if x is None or not math.isfinite(x):
            return False
        window, s = self._window, self._sorted
        if len(window) == self.window:
            # The oldest sample leaves; any one of its equal values in s will do.
            del s[bisect_left(s, window.popleft())]
        window.append(x)
        insort(s, x)
        if len(s) < self.window:
            return False
        med = _middle(s)
        dev = abs(x - med)
        n = len(s)
        if n >= 3:
            # A lower bound of the MAD first, from two order statistics: with
            # q = (n - 1) // 2, the values strictly between s[a] and s[b]
            # (b - a = q + 1) are the only ones nearer the median than both,
            # so fewer than q + 1 deviations are below their smaller
            # distance, which is at most the MAD (the (q + 1)-th smallest
            # deviation, or the mean of it and the next). The same float
            # operations as the exact test below, which is monotone in the
            # MAD: under the bound's threshold, not an outlier, exactly as the
            # MAD would say. On Gaussian noise at the defaults the bound's
            # median is 0.89 MAD, and only 2 % of the samples need the MAD
            # (bench/hampel.py).
            a = (n - 2 - (n - 1) // 2) // 2
            b = a + (n - 1) // 2 + 1
            bound = min(med - s[a], s[b] - med)
            if dev <= self.threshold * (MAD_SCALE * bound):
                return False
        # |v - med| over the sorted window is a falling run then a rising
        # one: the sort in median() merges the two.
        mad = median([abs(v - med) for v in s])
        # hampel_filter.h: |x - median| > num_mads * (1.4826 * MAD).
        return mad > 0.0 and dev > self.threshold * (MAD_SCALE * mad)
