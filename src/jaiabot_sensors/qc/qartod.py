"""QARTOD real-time QC, streaming and causal: one sample in, its flags out.

The tests are ``ioos_qc.qartod``'s (the reference implementation, 3.0.0),
rewritten for one sample at a time in plain Python: ``ioos_qc`` costs about a
millisecond per call however short the series (numpy masked arrays,
specs/libraries.md §10), which on the bot would be half a core for seven variables at
10 Hz. ``tests/test_science_qartod.py`` checks that the flags of a recorded
series equal ``ioos_qc``'s on the same series with the same configuration.

Flags are IOOS's (:data:`PASS` 1, :data:`NOT_EVALUATED` 2, :data:`SUSPECT` 3,
:data:`FAIL` 4, :data:`MISSING` 9). What each test does, exactly as
``ioos_qc`` does it:

* ``gross_range_test``: missing 9; outside ``fail_span`` 4, else outside
  ``suspect_span`` 3 (bounds inclusive), else 1.
* ``spike_test`` ("average"): ``|x[n] - (x[n-1] + x[n+1]) / 2|`` above
  ``fail_threshold`` 4, above ``suspect_threshold`` 3, else 1; the first
  sample 2; a neighbour missing 2; the sample itself missing 9. **The test is
  centred: sample n's flag needs sample n + 1, so it lags by one sample**:
  the ``spike_test`` flag that :meth:`VariableQartod.update` returns for
  sample n is the flag of sample n - 1 (2 for the first sample). The
  exporter moves it back onto its sample (:func:`realign_spike`).
* ``rate_of_change_test``: ``|x[n] - x[n-1]| / (t[n] - t[n-1])`` (per second)
  above ``threshold`` 3 (above ``fail_threshold``, if set, 4); the first
  sample 1; missing 9; a missing previous sample 1 (no rate). Times are
  the record's own in seconds; ``ioos_qc`` truncates each interval to whole
  seconds first (``timedelta64[s]``), so the two agree on series sampled at
  whole seconds and ``ioos_qc`` divides by zero below 1 s (every change then
  looks infinitely fast): that is not copied.
* ``flat_line_test``: the thresholds are seconds, turned into a count of
  samples with the series' sampling ``interval`` (``ioos_qc`` takes the
  median interval of the whole series, which a causal test cannot know, so
  the interval is given, and may be changed as the series goes on:
  :meth:`VariableQartod.set_interval`). Sample n is 3
  (or 4) when ``max - min < tolerance`` over the ``count + 1`` samples ending
  at n (missing ones skipped), for ``count = floor(threshold / interval)``;
  the first ``count`` samples pass; missing 9.
* ``aggregate``: ``ioos_qc.qartod.qartod_compare``: the flag of highest
  precedence among the tests, FAIL > SUSPECT > PASS > NOT_EVALUATED > MISSING.
  Streamed, it covers the tests known for the sample (all but the lagging
  spike test); after :func:`realign_spike` it covers all four.

Nothing here reads a clock or does I/O; state is bounded (the flat line
keeps at most ``count + 1`` samples of the larger threshold).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence

from jaiabot_sensors.qc.config import VariableQc

__all__ = [
    "AGGREGATE",
    "FAIL",
    "FLAG_MEANINGS",
    "MISSING",
    "NOT_EVALUATED",
    "PASS",
    "SUSPECT",
    "TESTS",
    "VariableQartod",
    "aggregate",
    "realign_spike",
]

PASS = 1
NOT_EVALUATED = 2
SUSPECT = 3
FAIL = 4
MISSING = 9

#: flag -> IOOS meaning, for ``flag_values`` / ``flag_meanings``.
FLAG_MEANINGS: Mapping[int, str] = {
    PASS: "pass",
    NOT_EVALUATED: "not_evaluated",
    SUSPECT: "suspect",
    FAIL: "fail",
    MISSING: "missing",
}

#: The tests, in the order results list them.
TESTS: tuple[str, ...] = ("gross_range_test", "spike_test", "rate_of_change_test", "flat_line_test")
AGGREGATE = "aggregate"

# qartod_compare's precedence: a later one overrides an earlier one.
_RANK = {MISSING: 0, NOT_EVALUATED: 1, PASS: 2, SUSPECT: 3, FAIL: 4}


def aggregate(flags: Iterable[int]) -> int:
    """The aggregate flag, as ``ioos_qc.qartod.qartod_compare``; MISSING for no tests."""
    best = MISSING
    rank = 0
    for f in flags:
        r = _RANK.get(f, 0)
        if r > rank:
            best, rank = f, r
    return best


class _FlatRun:
    """The start of the longest run ending now whose range is below ``tolerance``.

    ``max - min`` over a window only grows with the window, so the last
    ``k + 1`` samples are flat exactly when the flat run ending at sample n
    starts at or before n - k: one run serves both thresholds. Monotonic
    deques of (position, value) keep its minimum and maximum, O(1) amortised
    per sample; missing samples change nothing. No run is followed further
    back than ``longest`` samples (the larger threshold's count), which
    bounds the deques.
    """

    __slots__ = ("_hi", "_lo", "longest", "start", "tolerance")

    def __init__(self, tolerance: float, longest: int) -> None:
        self.tolerance = tolerance
        self.longest = longest
        self.start = 0
        self._lo: deque[tuple[int, float]] = deque()
        self._hi: deque[tuple[int, float]] = deque()

    def push(self, n: int, x: float) -> int:
        """Add sample ``x`` at position ``n``; the run's start."""
        lo, hi = self._lo, self._hi
        if self.start < n - self.longest:
            self.start = n - self.longest
            while lo and lo[0][0] < self.start:
                lo.popleft()
            while hi and hi[0][0] < self.start:
                hi.popleft()
        item = (n, x)
        while lo and lo[-1][1] >= x:
            lo.pop()
        lo.append(item)
        while hi and hi[-1][1] <= x:
            hi.pop()
        hi.append(item)
        tol = self.tolerance
        while hi[0][1] - lo[0][1] >= tol:
            # The older of the two extremes cannot be in a flat run ending at n.
            self.start = min(hi[0][0], lo[0][0]) + 1
            while lo[0][0] < self.start:
                lo.popleft()
            while hi[0][0] < self.start:
                hi.popleft()
        return self.start


class VariableQartod:
    """The streaming QARTOD tests of one variable.

    The configuration is read once, here: each test's thresholds become
    plain floats in slots, so a sample costs the comparisons and one dict.

    Args:
        config: the tests to run and their thresholds.
        interval: the series' sampling interval, seconds (> 0), for the
            flat line test's sample counts.
    """

    __slots__ = (
        "_config",
        "_fail_n",
        "_flat_run",
        "_gross",
        "_n",
        "_prev",
        "_prev2",
        "_prev_t",
        "_rate",
        "_spike",
        "_suspect_n",
    )

    def __init__(self, config: VariableQc, interval: float) -> None:
        if not (math.isfinite(interval) and interval > 0):
            raise ValueError(f"interval must be > 0 s, got {interval}")
        self._config = config
        g = config.gross_range_test
        # (fail low, fail high, suspect low, suspect high); no suspect span: none is
        # outside it (the sample is finite when compared).
        self._gross: tuple[float, float, float, float] | None = None
        if g is not None:
            s = g.suspect_span if g.suspect_span is not None else (-math.inf, math.inf)
            self._gross = (g.fail_span[0], g.fail_span[1], s[0], s[1])
        sp = config.spike_test
        self._spike = None if sp is None else (sp.suspect_threshold, sp.fail_threshold)
        r = config.rate_of_change_test
        self._rate = None if r is None else (r.threshold, r.fail_threshold)
        self._suspect_n = self._fail_n = 0
        self._counts(interval)
        self.reset()

    @property
    def config(self) -> VariableQc:
        return self._config

    def set_interval(self, interval: float) -> None:
        """Count the flat line test's thresholds in samples ``interval`` s apart from now on.

        The flat run followed so far is kept, as far back as the old counts
        followed it. Raises ValueError unless ``interval`` is a number > 0.
        """
        if not (math.isfinite(interval) and interval > 0):
            raise ValueError(f"interval must be > 0 s, got {interval}")
        self._counts(interval)
        if self._flat_run is not None:
            self._flat_run.longest = max(self._suspect_n, self._fail_n)

    def _counts(self, interval: float) -> None:
        flat = self._config.flat_line_test
        if flat is not None:
            # ioos_qc: count = int(threshold) / interval, as an int (floor).
            self._suspect_n = int(int(flat.suspect_threshold) / interval)
            self._fail_n = int(int(flat.fail_threshold) / interval)

    def reset(self) -> None:
        """Forget the series (a new mission, a board reset)."""
        self._n = 0
        # The spike test's two previous samples: (seen, value); value None = missing.
        self._prev: tuple[bool, float | None] = (False, None)
        self._prev2: tuple[bool, float | None] = (False, None)
        self._prev_t: float | None = None
        flat = self._config.flat_line_test
        longest = max(self._suspect_n, self._fail_n)
        self._flat_run = _FlatRun(flat.tolerance, longest) if flat is not None else None

    def update(self, t: float, x: float | None) -> dict[str, int]:
        """Add the sample ``x`` (None or NaN: missing) at ``t`` seconds; its flags.

        Returns test name -> flag for every configured test, plus
        ``"aggregate"``. ``spike_test`` is the previous sample's (module
        docstring), so the aggregate here is over this sample's other tests;
        :func:`realign_spike` and :func:`aggregate` give the full one once
        the next sample is known.
        """
        if x is not None and not math.isfinite(x):
            x = None
        out: dict[str, int] = {}
        # The other tests flag a sample 1, 3 or 4 and a missing one 9 (all of
        # them then), so qartod_compare's precedence over them is the largest
        # flag; with none of them configured, MISSING (as aggregate()).
        worst = MISSING if x is None else 0
        if (g := self._gross) is not None:
            if x is None:
                f = MISSING
            elif x < g[0] or x > g[1]:
                f = FAIL
            elif x < g[2] or x > g[3]:
                f = SUSPECT
            else:
                f = PASS
            out["gross_range_test"] = f
            worst = f if f > worst else worst
        if self._spike is not None:
            out["spike_test"] = self._spike_flag(self._spike, x)
        if self._rate is not None:
            f = self._rate_flag(self._rate, t, x)
            out["rate_of_change_test"] = f
            worst = f if f > worst else worst
        if self._flat_run is not None:
            f = self._flat(self._flat_run, x)
            out["flat_line_test"] = f
            worst = f if f > worst else worst
        self._prev2 = self._prev
        self._prev = (True, x)
        self._prev_t = t
        self._n += 1
        out[AGGREGATE] = worst or MISSING
        return out

    def _spike_flag(self, thresholds: tuple[float | None, float | None], x: float | None) -> int:
        seen, centre = self._prev
        if not seen:
            return NOT_EVALUATED  # no previous sample to report on yet
        if centre is None:
            return MISSING
        seen2, before = self._prev2
        if not seen2 or before is None or x is None:
            return NOT_EVALUATED  # the first sample, or a neighbour missing
        suspect, fail = thresholds
        diff = abs(centre - (before + x) / 2)
        # ioos_qc tests `if threshold:`: a threshold of 0 (or none) is no test.
        if fail and diff > fail:
            return FAIL
        if suspect and diff > suspect:
            return SUSPECT
        return PASS

    def _rate_flag(self, thresholds: tuple[float, float | None], t: float, x: float | None) -> int:
        if x is None:
            return MISSING
        prev = self._prev[1]
        prev_t = self._prev_t
        if prev is None or prev_t is None:
            return PASS
        threshold, fail = thresholds
        dt = t - prev_t
        if dt <= 0:
            # Same or earlier time: ioos_qc's division gives inf (or NaN for
            # no change); an infinite rate exceeds any threshold.
            if x == prev:
                return PASS
            return FAIL if fail is not None else SUSPECT
        roc = abs(x - prev) / dt
        if fail is not None and roc > fail:
            return FAIL
        return SUSPECT if roc > threshold else PASS

    def _flat(self, run: _FlatRun, x: float | None) -> int:
        if x is None:
            return MISSING
        n = self._n
        flat = n - run.push(n, x)  # samples before n in the flat run
        if flat >= self._fail_n:
            return FAIL
        if flat >= self._suspect_n:
            return SUSPECT
        return PASS


def realign_spike(flags: Sequence[int], last: float | None) -> list[int]:
    """Move a series of streamed ``spike_test`` flags back onto their samples.

    The streamed flag of sample n is sample n-1's. The last sample's flag,
    never streamed, is what ``ioos_qc`` gives it: MISSING if ``last`` (the
    last sample's value) is missing, else NOT_EVALUATED.
    """
    if not flags:
        return []
    missing = last is None or not math.isfinite(last)
    return [*flags[1:], MISSING if missing else NOT_EVALUATED]
