"""What the engine says when it refuses an input, rejects a frame, or moves a sensor on
announcement: the details an operator reads, each pinned (specs/mutation.md)."""

from __future__ import annotations

import pytest
from test_engine import BAR30, EC, PH, md

from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import (
    Event,
    FrameRejected,
    HostState,
    SensorState,
    SensorStateChanged,
)
from jaiabot_sensors.machines import ProtocolStateError
from jaiabot_sensors.settings import EngineSettings, SensorSettings
from jaiabot_sensors.wire import FrameError

S = SensorState


def _changes(events: list[Event]) -> list[tuple[object, ...]]:
    return [
        (x.now, x.key, x.old, x.new, x.reason) for x in events if isinstance(x, SensorStateChanged)
    ]


def test_bytes_with_no_port_open_are_refused_by_name() -> None:
    with pytest.raises(ProtocolStateError) as info:
        Engine().receive_data(b"\x00", 1.0)
    assert (info.value.machine, info.value.state, info.value.trigger) == (
        "host",
        HostState.IDLE,
        "receive_data",
    )
    assert str(info.value) == "host: 'receive_data' is not allowed in state HostState.IDLE"


def test_a_rejected_frame_says_when_and_what() -> None:
    e = Engine()
    e.connection_made(0.0)
    rejected = [x for x in e.receive_data(b"\x05\x01\x00", 2.0) if isinstance(x, FrameRejected)]
    assert len(rejected) == 1
    assert rejected[0].now == 2.0
    assert isinstance(rejected[0].error, FrameError)


def test_a_disabled_or_failed_announcement_says_why_and_when() -> None:
    e = Engine(EngineSettings(sensors={PH: SensorSettings(enabled=False)}))
    e.connection_made(0.0)
    events = e.receive_data(md(1000, PH) + md(1000, BAR30, failed=True), 0.5)
    assert _changes(events) == [
        (0.5, PH, None, S.ANNOUNCED, "announced"),
        (0.5, PH, S.ANNOUNCED, S.DISABLED, "disabled in settings"),
        (0.5, BAR30, None, S.ANNOUNCED, "announced"),
        (0.5, BAR30, S.ANNOUNCED, S.FAILED, "board reports init_failed"),
    ]


def test_a_sensor_back_after_a_loss_is_announced_anew() -> None:
    e = Engine()
    e.connection_made(0.0)
    e.receive_data(md(1000, EC), 0.5)
    e.connection_lost(1.0)
    e.connection_made(2.0)
    events = e.receive_data(md(1000, EC), 2.5)
    assert _changes(events) == [(2.5, EC, S.LOST, S.ANNOUNCED, "announced")]
