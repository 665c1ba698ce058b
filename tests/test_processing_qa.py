"""The causal Hampel flagger (§3.6), its false-alarm rate, and the range check."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaiabot_sensors.processing.qa import (
    DEFAULT_THRESHOLD,
    DEFAULT_WINDOW,
    MAD_SCALE,
    Hampel,
    median,
)


def naive_is_outlier(window: list[float], x: float, threshold: float) -> bool:
    """The definition, as hampel_filter.h computes it: window includes x."""
    s = sorted(window)
    n = len(s)

    def median(v: list[float]) -> float:
        v = sorted(v)
        return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])

    med = median(s)
    scaled_mad = MAD_SCALE * median([abs(v - med) for v in s])
    return scaled_mad > 0.0 and abs(x - med) > threshold * scaled_mad


def test_flags_nothing_until_the_window_is_full() -> None:
    h = Hampel(window=7, threshold=3.0)
    results = [h.update(v) for v in (1.0, 1.1, 0.9, 1.0, 1.05, 1000.0)]
    assert results == [False] * 6
    assert not h.warmed_up
    assert h.update(1.0) is False
    assert h.warmed_up


def test_flags_a_spike_once_full() -> None:
    h = Hampel(window=7, threshold=3.0)
    for v in (1.0, 1.1, 0.9, 1.0, 1.05, 0.95, 1.02):
        assert not h.update(v)
    assert h.update(5.0)
    assert not h.update(1.01)


def test_accepts_everything_when_mad_is_zero() -> None:
    h = Hampel(window=7, threshold=3.0)
    for _ in range(7):
        h.update(2.0)
    # Four equal values of seven: the MAD is 0 whatever the other three are.
    assert not h.update(1e9)


def test_every_sample_enters_the_window_flagged_or_not() -> None:
    h = Hampel(window=3)
    for v in (0.0, 1.0, 2.0):
        h.update(v)
    assert h.update(100.0)  # window [1, 2, 100]: median 2, MAD 1
    assert not h.update(101.0)  # window [2, 100, 101]: the spike counts now


def test_reset_empties_the_window() -> None:
    h = Hampel(window=7, threshold=3.0)
    for v in (1.0, 1.1, 0.9, 1.0, 1.05, 0.95, 1.02):
        h.update(v)
    h.reset()
    assert not h.warmed_up
    assert not h.update(1e6)


def test_non_finite_samples_are_refused() -> None:
    h = Hampel(window=7, threshold=3.0)
    for v in (1.0, 1.1, 0.9, 1.0, 1.05, 0.95):
        h.update(v)
    assert not h.update(math.nan)
    assert not h.update(math.inf)
    assert not h.warmed_up  # neither entered the window
    assert not h.update(1.02)
    assert h.warmed_up


def test_none_is_no_sample() -> None:
    h = Hampel(window=3)
    for v in (0.0, 1.0, None, 2.0):
        assert not h.update(v)
    assert h.warmed_up  # three samples, the None not among them
    assert h.update(100.0)


def test_an_even_window_takes_the_mean_of_the_middle_two() -> None:
    # window [0, 1, 2, 9]: median 1.5, deviations 1.5, 0.5, 0.5, 7.5, MAD 1.0:
    # |9 - 1.5| = 7.5 flags just above the threshold 7.5 / 1.4826, not just below.
    h = Hampel(window=4, threshold=7.5 / MAD_SCALE - 1e-9)
    for v in (0.0, 1.0, 2.0):
        h.update(v)
    assert h.update(9.0)
    h = Hampel(window=4, threshold=7.5 / MAD_SCALE + 1e-9)
    for v in (0.0, 1.0, 2.0):
        h.update(v)
    assert not h.update(9.0)


def test_median() -> None:
    assert median([3.0, 1.0, 2.0]) == 2.0
    assert median([4.0, 1.0, 3.0, 2.0]) == 2.5
    assert median([5.0]) == 5.0


def test_the_threshold_is_strict() -> None:
    # window [0, 1, 2]: median 1, MAD 1; |2 - 1| = 1 = threshold * 1.4826 * 1
    # is not an outlier, a hair more is.
    h = Hampel(window=3, threshold=1.0 / MAD_SCALE)
    for v in (0.0, 1.0):
        h.update(v)
    assert not h.update(2.0)
    h = Hampel(window=3, threshold=0.999 / MAD_SCALE)
    for v in (0.0, 1.0):
        h.update(v)
    assert h.update(2.0)


def false_alarm_rate(window: int, threshold: float, n: int = 20_000) -> float:
    """The fraction of flagged samples of seeded Gaussian white noise (after warm-up)."""
    rng = random.Random(20261216)
    h = Hampel(window, threshold)
    flagged = sum(h.update(rng.gauss(5.0, 0.1)) for _ in range(n))
    return flagged / (n - window + 1)


def test_the_defaults_rarely_flag_white_noise() -> None:
    # Seeded, so the numbers are fixed; the bounds leave room for nothing but
    # a change of the flagger. bench/hampel.py measures the table over 200,000
    # samples: 0.30 % for the defaults, 4.77 % for window 7 and 3 MADs.
    assert (DEFAULT_WINDOW, DEFAULT_THRESHOLD) == (21, 4.0)
    rate = false_alarm_rate(DEFAULT_WINDOW, DEFAULT_THRESHOLD)
    assert 0.0015 < rate < 0.006
    # The original host's window 7 and 3 MADs (§3.6): about one in twenty.
    assert 0.04 < false_alarm_rate(7, 3.0) < 0.06


def test_the_defaults_flag_a_spike() -> None:
    rng = random.Random(7)
    h = Hampel()
    for _ in range(DEFAULT_WINDOW):
        h.update(rng.gauss(5.0, 0.1))
    assert h.update(5.0 + 1.0)  # a 10-sigma spike
    assert not h.update(5.0)


def test_bad_parameters_raise() -> None:
    with pytest.raises(ValueError, match=r"^window must be >= 1, got 0$"):
        Hampel(window=0)
    with pytest.raises(ValueError, match=r"^window must be >= 1, got True$"):
        Hampel(window=True)
    with pytest.raises(ValueError, match=r"^threshold must be > 0, got 0.0$"):
        Hampel(threshold=0.0)
    with pytest.raises(ValueError, match="threshold"):
        Hampel(threshold=math.nan)


def test_the_smallest_parameters_are_taken() -> None:
    h = Hampel(window=1, threshold=1e-9)
    assert (h.window, h.threshold) == (1, 1e-9)
    assert not h.update(5.0)  # one sample: the MAD is 0, nothing is flagged
    assert h.warmed_up
    h = Hampel(window=2, threshold=0.5)
    h.update(0.0)
    assert h.update(10.0)  # [0, 10]: median 5, MAD 5; 5 > 0.5 * 1.4826 * 5


def test_parameters_are_kept() -> None:
    h = Hampel(window=9, threshold=2.5)
    assert (h.window, h.threshold) == (9, 2.5)
    assert (Hampel().window, Hampel().threshold) == (DEFAULT_WINDOW, DEFAULT_THRESHOLD)


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@settings(deadline=None)
@given(
    values=st.lists(st.one_of(finite, st.integers(-3, 3).map(float)), min_size=1, max_size=60),
    window=st.integers(1, 25),
    threshold=st.floats(0.5, 5.0),
)
def test_matches_the_definition(values: list[float], window: int, threshold: float) -> None:
    # Any window, any threshold: the verdict of the definition written out above.
    h = Hampel(window, threshold)
    for i, x in enumerate(values):
        expected = i + 1 >= window and naive_is_outlier(
            values[i + 1 - window : i + 1], x, threshold
        )
        assert h.update(x) is expected


# A skewed window of 21: five far below, five at -1, 0, five at 1, five at 2.
# Its median is 0 and its MAD 1; the bound of qa.py (the nearer of s[4] and
# s[15]) is also 1, while the farther of them is 100.
SKEWED = [-100.0] * 5 + [-1.0] * 5 + [0.0] + [1.0] * 5 + [2.0] * 4


@pytest.mark.parametrize("threshold", [1.0, 1.0 / MAD_SCALE, 2.0 / MAD_SCALE, 1.349, 1.35])
@pytest.mark.parametrize("x", [1.0, 2.0])
def test_the_mad_bound_never_hides_an_outlier(threshold: float, x: float) -> None:
    # x enters last. At threshold 1 a sample at 2 is an outlier (2 > 1.4826
    # MAD); 1/1.4826 and 2/1.4826 put 1 and 2 exactly on the threshold (not
    # outliers: the test is strict). A bound taken from the wrong order
    # statistics (the farther one, 100) would call every one of them normal.
    h = Hampel(21, threshold)
    for v in SKEWED:
        assert h.update(v) is False  # the window fills
    window = [*SKEWED, x]
    assert h.update(x) is naive_is_outlier(window, x, threshold)
    if threshold == 1.0 and x == 2.0:
        assert naive_is_outlier(window, x, threshold)  # the case the bound must not decide


def test_the_threshold_is_strict_where_the_bound_is_below_the_mad() -> None:
    # Window 5 of 0, 1, 10, 11, 20: median 10, deviations 10, 9, 0, 1, 10, so
    # MAD 9 while the bound (the nearer of s[0] and s[3]) is 1: the exact
    # test decides. At a threshold that puts 20 exactly on it (T * 1.4826 * 9
    # == 10 in floats), 20 is not an outlier; a step below that, it is.
    values, x = [0.0, 1.0, 10.0, 11.0], 20.0
    threshold = 10.0 / (MAD_SCALE * 9.0)
    for _ in range(8):  # a float or two away at most
        if threshold * (MAD_SCALE * 9.0) == 10.0:
            break
        threshold = math.nextafter(threshold, 0.0 if threshold * (MAD_SCALE * 9.0) > 10 else 9.0)
    assert threshold * (MAD_SCALE * 9.0) == 10.0
    for t, outlier in ((threshold, False), (math.nextafter(threshold, 0.0), True)):
        h = Hampel(5, t)
        for v in values:
            h.update(v)
        assert h.update(x) is outlier
        assert naive_is_outlier([*values, x], x, t) is outlier
