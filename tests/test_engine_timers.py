"""The engine's timer list: one (due, action) per timer, the deadline and the tick from it."""

from __future__ import annotations

from collections.abc import Iterator

from jaiabot_sensors.engine.timers import Timer, earliest, run_due


def test_the_earliest_of_no_timers_is_none() -> None:
    assert earliest([]) is None
    assert earliest([Timer(3.0, print), Timer(2.0, print), Timer(5.0, print)]) == 2.0


def test_a_tick_runs_exactly_the_due_timers_in_order_the_deadline_included() -> None:
    ran: list[tuple[str, float]] = []
    timers = [
        Timer(1.0, lambda now: ran.append(("a", now))),
        Timer(2.5, lambda now: ran.append(("late", now))),
        Timer(2.0, lambda now: ran.append(("b", now))),
    ]
    run_due(timers, 2.0)
    assert ran == [("a", 2.0), ("b", 2.0)]


def test_each_timer_is_judged_on_the_state_the_earlier_ones_left() -> None:
    # The engine's list is a generator: a later timer is made only after the
    # earlier ones ran (a silence is judged after the stale sensors).
    state = {"streaming": True}
    ran: list[str] = []

    def stale(now: float) -> None:
        state["streaming"] = False
        ran.append("stale")

    def timers() -> Iterator[Timer]:
        yield Timer(1.0, stale)
        if state["streaming"]:
            yield Timer(1.0, lambda now: ran.append("silence"))

    assert earliest(timers()) == 1.0
    run_due(timers(), 5.0)
    assert ran == ["stale"]
