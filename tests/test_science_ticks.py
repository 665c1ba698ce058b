"""The board's 32-bit tick, unwrapped (§6.2 #10)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from jaiabot_sensors.ticks import TICK_WRAP_MS, TickUnwrap


def test_a_wrap_adds_the_range_and_keeps_adding_it() -> None:
    unwrap = TickUnwrap()
    ticks = [TICK_WRAP_MS - 200, TICK_WRAP_MS - 100, 0, 100, 50]
    assert [unwrap(t) for t in ticks] == [
        TICK_WRAP_MS - 200,
        TICK_WRAP_MS - 100,
        TICK_WRAP_MS,
        TICK_WRAP_MS + 100,
        TICK_WRAP_MS + 50,  # a step back within the range is passed on
    ]


def test_a_step_back_of_up_to_half_the_range_is_not_a_wrap() -> None:
    half = TICK_WRAP_MS // 2
    unwrap = TickUnwrap()
    assert unwrap(half + 10) == half + 10
    assert unwrap(10) == 10  # exactly half the range back: a reset, not a wrap
    assert unwrap(half + 11) == half + 11
    assert unwrap(10) == TICK_WRAP_MS + 10  # one more: a wrap


@given(st.lists(st.integers(0, 60_000), min_size=1, max_size=50), st.integers(0, TICK_WRAP_MS - 1))
def test_a_stream_that_moves_on_is_unwrapped_to_its_true_count(
    steps: list[int], first: int
) -> None:
    unwrap = TickUnwrap()
    true = first
    assert unwrap(first) == first
    for step in steps:
        true += step
        assert unwrap(true % TICK_WRAP_MS) == true


def test_each_wrap_adds_the_range_again() -> None:
    unwrap = TickUnwrap()
    quarter = TICK_WRAP_MS // 4
    true = [quarter * i for i in range(10)]  # 2.25 times round the counter
    assert [unwrap(t % TICK_WRAP_MS) for t in true] == true


def test_a_late_frame_from_before_the_wrap_unwraps_to_where_it_belongs() -> None:
    unwrap = TickUnwrap()
    w = TICK_WRAP_MS
    ticks = [w - 200, w - 100, 0, w - 150, 100]
    assert [unwrap(t) for t in ticks] == [w - 200, w - 100, w, w - 150, w + 100]


def test_a_board_reset_comes_out_as_steps_back_until_it_passes_the_latest() -> None:
    unwrap = TickUnwrap()
    assert [unwrap(t) for t in (5000, 6000, 0, 100, 7000)] == [5000, 6000, 0, 100, 7000]
