"""feed.py: readings carry their board epoch; it turns at a port opening and a board reset."""

from __future__ import annotations

from jaiabot_sensors.events import BoardReset, HostState, HostStateChanged, ResetCause
from jaiabot_sensors.feed import Epoch, ItemFeed
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.processing import Reading
from jaiabot_sensors.runtime import Item
from jaiabot_sensors.settings import SensorKey

EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))


def reading(tick: int) -> Reading:
    return Reading(key=EC, mcu_time_ms=tick, host_time=0.0)


def test_the_epoch_turns_at_each_opening_and_reset_and_counts_the_reboots() -> None:
    feed = ItemFeed()
    opened = HostStateChanged(0.0, HostState.IDLE, HostState.DISCOVERY, "port opened")
    reset = BoardReset(5.0, ResetCause.TICK_BACKWARDS, 9000, 10)
    labels = []
    items: list[Item] = [reading(1), opened, reading(2), reset, reading(3)]
    for item in items:
        labels += [epoch for _, epoch in feed.add(item)]
    run = feed.run
    assert labels == [
        Epoch(run, 0, 0),
        None,
        Epoch(run, 1, 0),
        None,
        Epoch(run, 2, 1),
    ]
    assert Epoch(run, 2, 1).to_json() == {"run": run, "epoch": 2, "reboots": 1}
    assert feed.finish() == []
