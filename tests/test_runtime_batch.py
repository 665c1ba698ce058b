"""The reader hands over one batch per read: frames that arrive during its pause go together."""

from __future__ import annotations

import contextlib
import os
import queue
import time
import tty
from collections.abc import Callable, Iterator

import pytest

from jaiabot_sensors.events import HostState, Sample
from jaiabot_sensors.messages import SensorData
from jaiabot_sensors.runtime import SensorLink
from jaiabot_sensors.wire import encode_sensor_data

pytestmark = pytest.mark.pty


def frame(tick: int) -> bytes:
    msg = SensorData(time=tick)
    msg.bar30.pressure = 10.0
    msg.bar30.temperature = 12.5
    return encode_sensor_data(msg)


@pytest.fixture
def pty() -> Iterator[tuple[int, str]]:
    master, slave = os.openpty()
    tty.setraw(master)
    try:
        yield master, os.ttyname(slave)
    finally:
        os.close(master)
        os.close(slave)


def wait_for(predicate: object, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():  # type: ignore[operator]
            return True
        time.sleep(0.02)
    return bool(predicate())  # type: ignore[operator]


def sample_batches(link: SensorLink, expected: int) -> list[list[int]]:
    """The ticks of the samples in each batch taken, until ``expected`` samples came."""
    batches: list[list[int]] = []
    end = time.monotonic() + 20
    while sum(map(len, batches)) < expected and time.monotonic() < end:
        with contextlib.suppress(queue.Empty):
            ticks = [i.mcu_time_ms for i in link.get_batch(timeout=0.5) if isinstance(i, Sample)]
            if ticks:
                batches.append(ticks)
    return batches


def reads(samples: list[Sample]) -> list[list[int]]:
    """The samples' ticks grouped by the read that brought them: one engine
    call stamps all its events with the same ``now``."""
    groups: dict[float, list[int]] = {}
    for s in samples:
        groups.setdefault(s.now, []).append(s.mcu_time_ms)
    return list(groups.values())


def write_six(link: SensorLink, master: int, seen: list[Sample]) -> list[list[int]]:
    assert wait_for(lambda: link.host_state is HostState.DISCOVERY, 10)
    os.write(master, frame(1000))  # wakes the reader (which then pauses, if it does)
    assert wait_for(lambda: len(seen) >= 1, 10)
    for tick in range(1001, 1006):  # five separate writes, 20 ms apart
        os.write(master, frame(tick))
        time.sleep(0.02)
    assert wait_for(lambda: len(seen) >= 6, 10)
    assert [s.mcu_time_ms for s in seen] == list(range(1000, 1006))
    return reads(seen)


def collect(seen: list[Sample]) -> Callable[[object], None]:
    def on_item(item: object) -> None:
        if isinstance(item, Sample):
            seen.append(item)

    return on_item


def test_frames_arriving_during_the_pause_come_in_one_read(pty: tuple[int, str]) -> None:
    master, path = pty
    seen: list[Sample] = []
    # A sensor the link was never told about: its samples pass at once.
    with SensorLink(path, batch_window=1.0, on_item=collect(seen)) as link:
        groups = write_six(link, master, seen)
        batches = sample_batches(link, 6)
    assert groups == [[1000], [1001, 1002, 1003, 1004, 1005]]
    # The queue hands over whole reads, in order.
    assert [t for b in batches for t in b] == list(range(1000, 1006))


def test_without_a_pause_each_frame_is_its_own_read(pty: tuple[int, str]) -> None:
    # The same writes with batch_window=0: the guard that the test above
    # sees the pause, not the pty gluing writes together.
    master, path = pty
    seen: list[Sample] = []
    with SensorLink(path, batch_window=0.0, on_item=collect(seen)) as link:
        groups = write_six(link, master, seen)
    assert len(groups) >= 3


def test_a_command_ends_the_pause(pty: tuple[int, str]) -> None:
    master, path = pty
    with SensorLink(path, batch_window=1.0) as link:
        assert wait_for(lambda: link.host_state is HostState.DISCOVERY, 10)
        os.write(master, frame(1000))
        assert sample_batches(link, 1) == [[1000]]
        os.write(master, frame(1001))  # lands during the 1 s pause
        link.request_metadata()  # wakes the reader: the frame is read now
        batch = link.get_batch(timeout=0.8)
    assert [i.mcu_time_ms for i in batch if isinstance(i, Sample)] == [1001]
