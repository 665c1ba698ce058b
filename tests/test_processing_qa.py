"""The causal Hampel flagger (§3.6) and the range check."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaiabot_sensors.processing.qa import MAD_SCALE, Hampel, HampelBank, check_range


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
    h = Hampel()
    for v in (1.0, 1.1, 0.9, 1.0, 1.05, 0.95, 1.02):
        assert not h.update(v)
    assert h.update(5.0)
    assert not h.update(1.01)


def test_accepts_everything_when_mad_is_zero() -> None:
    h = Hampel()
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
    h = Hampel()
    for v in (1.0, 1.1, 0.9, 1.0, 1.05, 0.95, 1.02):
        h.update(v)
    h.reset()
    assert not h.warmed_up
    assert not h.update(1e6)


def test_non_finite_samples_are_refused() -> None:
    h = Hampel()
    for v in (1.0, 1.1, 0.9, 1.0, 1.05, 0.95):
        h.update(v)
    assert not h.update(math.nan)
    assert not h.update(math.inf)
    assert not h.warmed_up  # neither entered the window
    assert not h.update(1.02)
    assert h.warmed_up


def test_bank_reports_indices_and_skips_none() -> None:
    bank = HampelBank(2)
    for i in range(7):
        assert bank.update((1.0 + 0.01 * (i % 3), None)) is None
    assert bank.filled(1) == 0
    assert bank.update((9.0, 3.0)) == [0]


def test_bad_parameters_raise() -> None:
    with pytest.raises(ValueError, match="window"):
        Hampel(window=0)
    with pytest.raises(ValueError, match="threshold"):
        Hampel(threshold=0.0)


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@settings(deadline=None)
@given(
    values=st.lists(st.one_of(finite, st.integers(-3, 3).map(float)), min_size=1, max_size=40),
    window=st.integers(1, 9),
    threshold=st.floats(0.5, 5.0),
)
def test_matches_the_definition(values: list[float], window: int, threshold: float) -> None:
    # The fast path (a lower bound of the MAD) must never change a verdict.
    h = Hampel(window, threshold)
    for i, x in enumerate(values):
        expected = i + 1 >= window and naive_is_outlier(
            values[i + 1 - window : i + 1], x, threshold
        )
        assert h.update(x) is expected


def test_check_range() -> None:
    assert check_range(1.0, (0.0, 1.0))
    assert not check_range(1.5, (0.0, 1.0))
    assert not check_range(math.nan, (0.0, 1.0))
    assert check_range(1e300, None)


@settings(deadline=None)
@given(
    rows=st.lists(
        st.tuples(
            st.one_of(st.none(), finite, st.sampled_from([0.0, -0.0, 1.0, math.nan, math.inf])),
            st.one_of(st.none(), st.integers(-2, 2).map(float)),
        ),
        max_size=60,
    ),
    window=st.integers(1, 9),
    threshold=st.floats(0.5, 5.0),
    reset_at=st.integers(0, 60),
)
def test_bank_matches_the_definition_per_quantity(
    rows: list[tuple[float | None, float | None]], window: int, threshold: float, reset_at: int
) -> None:
    # The bank keeps each window sorted incrementally (bisect out, insort
    # in); each quantity must still get the verdict of the plain computation
    # over its own last `window` finite values, with absent and non-finite
    # samples skipped, and a reset forgetting everything.
    bank = HampelBank(2, window, threshold)
    seen: list[list[float]] = [[], []]
    for n, row in enumerate(rows):
        if n == reset_at:
            bank.reset()
            seen = [[], []]
        expected = []
        for i, x in enumerate(row):
            if x is None or not math.isfinite(x):
                continue
            seen[i].append(x)
            last = seen[i][-window:]
            if len(last) == window and naive_is_outlier(last, x, threshold):
                expected.append(i)
        assert bank.update(row) == (expected or None)
        assert [bank.filled(i) for i in (0, 1)] == [min(len(v), window) for v in seen]
