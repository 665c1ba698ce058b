"""feed.py: every record carries its identity, and a reading its board epoch.

The epoch turns at a port opening and a board reset; the ``seq`` of each kind
counts on through both, with no gap (specs/json.md §9).
"""

from __future__ import annotations

from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import (
    BoardReset,
    HostState,
    HostStateChanged,
    ResetCause,
    Sample,
    restarts_ticks,
)
from jaiabot_sensors.feed import Epoch, ItemFeed, Label
from jaiabot_sensors.fleet.identity import Session
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.processing import Processor, Reading
from jaiabot_sensors.record import ScienceRecord, ScienceRecorder
from jaiabot_sensors.runtime import Item
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.sim import Scenario, SimConfig, SimulatedBoard
from jaiabot_sensors.sim.pair import LinkPair

EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
SESSION = Session(4, "65f0a1b2c3d4e5f6")


def reading(tick: int) -> Reading:
    return Reading(key=EC, mcu_time_ms=tick, host_time=0.0)


def test_the_epoch_turns_at_each_opening_and_reset_and_counts_the_reboots() -> None:
    feed = ItemFeed(session=SESSION)
    opened = HostStateChanged(0.0, HostState.IDLE, HostState.DISCOVERY, "port opened")
    reset = BoardReset(5.0, ResetCause.TICK_BACKWARDS, 9000, 10)
    labels = []
    items: list[Item] = [reading(1), opened, reading(2), reset, reading(3)]
    for item in items:
        labels += [label for _, label in feed.add(item)]
    assert labels == [
        Label(SESSION.stamp("reading", 1), Epoch(0, 0)),
        None,
        Label(SESSION.stamp("reading", 2), Epoch(1, 0)),
        None,
        Label(SESSION.stamp("reading", 3), Epoch(2, 1)),
    ]
    assert labels[4] is not None
    assert labels[4].to_json() == {
        "bot": 4,
        "session": "65f0a1b2c3d4e5f6",
        "seq": 3,
        "epoch": 2,
        "reboots": 1,
    }
    assert feed.finish() == []


def test_a_feed_without_a_session_makes_one_with_no_bot() -> None:
    feed = ItemFeed()
    ((_, label),) = feed.add(reading(1))
    assert label is not None
    assert label.to_json()["bot"] is None
    assert label.to_json()["session"] == feed.session.session_id
    assert ItemFeed().session != feed.session  # each start its own


def _dive_items(reset_at: tuple[float, ...], until: float) -> list[Item]:
    """What a link hands over in a simulated dive whose board resets at each
    time of ``reset_at`` (events, and a reading per sample)."""
    board = SimulatedBoard(SimConfig(profile="p3", scenario=Scenario(kind="dive"), seed=3))
    pair = LinkPair(Engine(), board)
    pair.connect()
    assert pair.run_until(lambda p: p.engine.host_state is HostState.STREAMING, timeout=60)
    for when in reset_at:
        pair.run(when - pair.now)
        pair.reset_board()
    pair.run(until - pair.now)
    processor = Processor()
    items: list[Item] = []
    for event in pair.events:
        if restarts_ticks(event):
            processor.reset()
        if isinstance(event, Sample):
            items.append(processor.process(event, 1.8e9 + event.now))
        else:
            items.append(event)
    return items


def test_each_kind_counts_its_own_series_with_no_gap_across_resets() -> None:
    items = _dive_items(reset_at=(40.0, 80.0), until=120.0)
    assert sum(isinstance(i, BoardReset) for i in items) == 2
    feed = ItemFeed(ScienceRecorder(), session=SESSION)
    out = []
    health = []
    for n, item in enumerate(items):
        out += feed.add(item)
        if n % 500 == 0:
            health.append(feed.health().seq)
    out += feed.finish()
    seqs: dict[str, list[int]] = {"reading": [], "science": []}
    epochs = set()
    for emitted, label in out:
        if isinstance(emitted, Reading | ScienceRecord):
            assert label is not None
            assert label.stamp.session == SESSION
            seqs[label.stamp.kind].append(label.stamp.seq)
            if label.epoch is not None:
                epochs.add(label.epoch)
            assert (label.epoch is not None) == isinstance(emitted, Reading)
        else:
            assert label is None
    assert Epoch(3, 2) in epochs  # the opening, then two resets: one series through them
    readings = sum(isinstance(i, Reading) for i in items)
    assert seqs["reading"] == list(range(1, readings + 1))
    assert len(seqs["science"]) > 100
    assert seqs["science"] == list(range(1, len(seqs["science"]) + 1))
    assert health == list(range(1, len(health) + 1))
    assert feed.seq.last("reading") == readings
    assert feed.seq.last("health") == len(health)
