"""The runtime's item queue: bounded in items, state events kept, readings dropped by policy."""

from __future__ import annotations

import queue
import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaiabot_sensors.events import HostState, HostStateChanged
from jaiabot_sensors.runtime import QueuePolicy, SensorLink, _ItemQueue


def state(n: int) -> HostStateChanged:
    return HostStateChanged(float(n), HostState.IDLE, HostState.DISCOVERY, f"s{n}")


def test_drop_oldest_drops_the_oldest_readings_and_keeps_state_events() -> None:
    q: _ItemQueue[object] = _ItemQueue(4, "drop_oldest")
    q.put_batch(["r1", state(1), "r2"])
    q.put_batch(["r3", "r4", "r5"])
    assert q.qsize() == 4
    assert q.dropped == 2
    assert q.get_batch(0) == [state(1), "r3", "r4", "r5"]
    assert q.events_dropped == 0


def test_drop_newest_drops_the_readings_coming_in_but_not_their_state_events() -> None:
    q: _ItemQueue[object] = _ItemQueue(4, "drop_newest")
    q.put_batch(["r1", "r2", "r3"])
    q.put_batch(["r4", "r5", state(1), "r6"])
    # state(1) still enters: the oldest reading makes room for it.
    assert q.get_batch(0) == ["r2", "r3", "r4", state(1)]
    assert q.dropped == 3
    assert q.events_dropped == 0


def test_a_queue_of_state_events_only_loses_the_oldest_and_counts_them() -> None:
    q: _ItemQueue[object] = _ItemQueue(3, "drop_oldest")
    q.put_batch([state(1), state(2), "r1"])
    q.put_batch([state(3), state(4)])
    assert q.qsize() == 3
    assert q.get_batch(0) == [state(2), state(3), state(4)]
    assert (q.dropped, q.events_dropped) == (1, 1)


def test_get_takes_one_item_in_order_and_get_batch_all() -> None:
    q: _ItemQueue[object] = _ItemQueue(10, "drop_oldest")
    with pytest.raises(queue.Empty):
        q.get(0)
    with pytest.raises(queue.Empty):
        q.get_batch(0.01)
    q.put_batch(["a", "b"])
    q.put_batch(["c"])
    assert q.get(0) == "a"
    assert q.get_batch(None) == ["b", "c"]
    assert q.qsize() == 0


@settings(deadline=None)  # no machine-dependent deadline (HELPERS.md)
@given(
    policy=st.sampled_from(["drop_oldest", "drop_newest"]),
    bound=st.integers(1, 8),
    batches=st.lists(st.lists(st.booleans(), max_size=6), max_size=12),
)
def test_any_batches_stay_bounded_in_order_and_keep_what_fits(
    policy: QueuePolicy, bound: int, batches: list[list[bool]]
) -> None:
    # True = a state event, False = a reading; each item numbered in order.
    q: _ItemQueue[object] = _ItemQueue(bound, policy)
    n = 0
    sent: list[object] = []
    for batch in batches:
        items: list[object] = []
        for is_state in batch:
            items.append(state(n) if is_state else f"r{n}")
            n += 1
        sent += items
        q.put_batch(items)
        assert q.qsize() <= bound
    got = q.get_batch(0) if q.qsize() else []
    # A subsequence of what was sent, in order.
    position = iter(sent)
    assert all(any(x == y for y in position) for x in got)
    states = [x for x in sent if isinstance(x, HostStateChanged)]
    kept = [x for x in got if isinstance(x, HostStateChanged)]
    # State events are lost only when they alone overflow the bound, and
    # then only the oldest.
    assert kept == states[max(0, len(states) - bound) :]
    assert q.events_dropped == len(states) - len(kept)
    assert q.dropped + q.events_dropped + len(got) == len(sent)


def test_items_of_a_link_stopped_before_it_started_ends() -> None:
    link = SensorLink("/dev/null-never-opened")
    link.stop()
    got: list[object] = []
    consumer = threading.Thread(target=lambda: got.extend(link.items()), daemon=True)
    consumer.start()
    consumer.join(10)
    assert not consumer.is_alive(), "items() waits for ever on a link that never ran"
    assert got == []
