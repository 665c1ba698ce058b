"""The runtime over a real pty against the simulated board (pyserial end to end)."""

from __future__ import annotations

import itertools
import json
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from jaiabot_sensors.dryrun import run_dry
from jaiabot_sensors.engine import CommandRefused
from jaiabot_sensors.events import (
    BoardReset,
    HostState,
    HostStateChanged,
    Sample,
    SensorState,
    SensorStateChanged,
)
from jaiabot_sensors.messages import CalibrationType, Sensor
from jaiabot_sensors.processing import Processor
from jaiabot_sensors.runtime import LinkFailure, LinkHealth, QueuePolicy, SensorLink
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.sim import FaultConfig, PtyBoard, SimConfig, SimulatedBoard

pytestmark = pytest.mark.pty

EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
BAR30 = SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30"))
SMALL = SimConfig(profile="p3", sensors=(EC, BAR30))
# SMALL has no AML probe and no fluorometer: the faithful board announces both
# anyway (it cannot detect them, §4.5, §4.12); the unfitted C-FLUOR streams
# 0 V, the AML never sends and is reported "announced, no data" (optional).


@pytest.fixture
def board(tmp_path: Path) -> Iterator[PtyBoard]:
    with PtyBoard(
        SimulatedBoard(SMALL, now=time.monotonic()), symlink=tmp_path / "bio-payload"
    ) as b:
        yield b


def wait_for(predicate: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def drain(link: SensorLink) -> list[Any]:
    items = []
    try:
        while True:
            items.append(link.get(timeout=0))
    except queue.Empty:
        return items


def test_dry_run_against_the_simulated_board_passes(board: PtyBoard) -> None:
    with SensorLink(str(board.symlink)) as link:
        report = run_dry(link, timeout=15, settle=1.5)
    assert report.passed, report.reason
    states = {(s.sensor, s.instance): s.state for s in report.sensors if s.enabled}
    assert states == {
        ("ATLAS_SCIENTIFIC__OEM_EC", 1): "streaming",
        ("BLUE_ROBOTICS__BAR30", 1): "streaming",
        ("TURNER__C_FLUOR", 1): "streaming",
        ("AML__SENSOR", 1): "silent",
    }
    assert report.board_version == 5
    assert report.frame_errors == {}


class _CountingProcessor(Processor):
    """A Processor that counts its resets."""

    __slots__ = ("resets",)

    def __init__(self) -> None:
        super().__init__()
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1
        super().reset()


def test_unplug_and_replug_resume_streaming(board: PtyBoard) -> None:
    processor = _CountingProcessor()
    with SensorLink(str(board.symlink), reconnect_backoff=(0.1, 0.5), processor=processor) as link:
        assert wait_for(lambda: link.host_state is HostState.STREAMING, 15)
        board.unplug(1.0)
        assert wait_for(lambda: link.host_state is not HostState.STREAMING, 3)
        assert wait_for(lambda: link.host_state is HostState.STREAMING, 20)
        h = link.health()
    assert h.reconnects == 1
    assert h.engine.connections == 2
    # The replugged board booted afresh, unseen by the engine (a new port, a
    # new tick history): the readings' series restart with each connection.
    assert h.engine.resets == 0
    assert processor.resets == 2
    assert all(
        s.state.value == "streaming" for s in h.engine.sensors if s.enabled and s.required
    ), [(str(s.key), s.state) for s in h.engine.sensors]
    assert {s.state.value for s in h.engine.sensors if s.enabled and not s.required} == {"silent"}


def test_reset_is_detected_and_recovered(board: PtyBoard) -> None:
    with SensorLink(str(board.symlink)) as link:
        assert wait_for(lambda: link.host_state is HostState.STREAMING, 15)
        drain(link)
        board.reset()
        seen: list[Any] = []

        def recovered() -> bool:
            seen.extend(drain(link))
            return any(isinstance(i, BoardReset) for i in seen) and (
                link.host_state is HostState.STREAMING
            )

        assert wait_for(recovered, 15)
        samples = [i for i in seen if isinstance(i, Sample)]
    assert samples, "no data after the reset"
    assert link.health().engine.resets == 1


def test_faults_on_the_line_do_not_stop_the_link(tmp_path: Path) -> None:
    faults = FaultConfig(corrupt=0.05, garbage_text=0.05, duplicate=0.02)
    with (
        PtyBoard(SimulatedBoard(SMALL, faults, now=time.monotonic())) as board,
        SensorLink(board.path) as link,
    ):
        assert wait_for(lambda: link.host_state is HostState.STREAMING, 20)
        time.sleep(2.0)
        h = link.health()
    assert h.engine.frame_errors_total > 0
    assert h.reconnects == 0  # a bad frame never closes the port


def test_a_slow_consumer_is_counted_never_blocks(board: PtyBoard) -> None:
    with SensorLink(str(board.symlink), queue_size=5) as link:
        assert wait_for(lambda: link.host_state is HostState.STREAMING, 15)
        time.sleep(1.0)
        h = link.health()
    assert h.items_dropped > 0
    assert h.queue_size == 5
    assert h.engine.sensors[0].samples > 5  # the reader went on


def test_second_opener_is_refused_by_the_exclusive_lock(board: PtyBoard) -> None:
    with SensorLink(str(board.symlink)) as first:
        assert wait_for(lambda: first.host_state is not HostState.IDLE, 5)
        with SensorLink(str(board.symlink), reconnect_backoff=(0.1, 0.1)) as second:
            assert wait_for(lambda: second.health().open_failures >= 2, 5)
            assert second.host_state is HostState.IDLE
            assert "lock" in (second.health().last_open_error or "").lower()


def test_commands_are_gated_on_the_firmware_version(tmp_path: Path) -> None:
    missing = tmp_path / "nothing-here"
    with SensorLink(str(missing), reconnect_backoff=(0.1, 0.1)) as link:
        with pytest.raises(CommandRefused):
            link.calibrate(CalibrationType.Value("START_EC_CALIBRATION"))
        assert wait_for(lambda: link.health().open_failures >= 2, 3)


def test_an_exception_in_the_reader_reaches_the_caller(board: PtyBoard) -> None:
    link = SensorLink(str(board.symlink))

    def boom(data: bytes, now: float) -> list[Any]:
        raise RuntimeError("engine bug")

    link.call(lambda engine: setattr(engine, "receive_data", boom))
    link.start()
    assert wait_for(lambda: not link.alive, 10)
    with pytest.raises(LinkFailure) as info:
        link.stop()
    assert isinstance(info.value.__cause__, RuntimeError)


def test_cli_dry_run_json_exits_zero_and_lists_every_sensor() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "jaiabot_sensors", "--dry-run", "--json", "--timeout", "30"],
        capture_output=True,
        text=True,
        timeout=90,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    assert all("event" in line for line in lines)
    last = lines[-1]
    assert last["event"] == "dry_run"
    assert last["passed"] is True
    streaming = {(s["sensor"], s["instance"]) for s in last["sensors"] if s["state"] == "streaming"}
    # P3's built-in board: every sensor but the disabled second fluorometer and
    # the AML, whose probe it does not have (announced, no data, §4.12).
    assert len(streaming) == 6
    assert ("TURNER__C_FLUOR", 2) not in streaming
    states = {(s["sensor"], s["instance"]): s["state"] for s in last["sensors"]}
    assert states[("AML__SENSOR", 1)] == "silent"


def test_cli_usage_error_exits_two() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "jaiabot_sensors", "--baud", "fast"],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert proc.returncode == 2


def _host_changes(items: list[Any]) -> list[HostStateChanged]:
    return [i for i in items if isinstance(i, HostStateChanged)]


def test_stop_is_a_close_by_the_host_not_a_lost_port(board: PtyBoard) -> None:
    link = SensorLink(str(board.symlink))
    with link:
        assert wait_for(lambda: link.host_state is HostState.STREAMING, 15)
    items = drain(link)
    last = _host_changes(items)[-1]
    assert (last.new, last.reason) == (HostState.IDLE, "closed by host")
    lost = [i for i in items if isinstance(i, SensorStateChanged) and i.new is SensorState.LOST]
    # Every sensor the board announced but the disabled second fluorometer:
    # EC, Bar30, and the C-FLUOR/1 and AML the board always announces (§4.5).
    always = {Sensor.Value("TURNER__C_FLUOR"), Sensor.Value("AML__SENSOR")}
    assert {i.key.sensor for i in lost} == {EC.sensor, BAR30.sensor, *always}
    assert {i.reason for i in lost} == {"closed by host"}
    assert not [i for i in items if getattr(i, "reason", None) == "port lost"]


def test_a_stopped_link_cannot_be_restarted(tmp_path: Path) -> None:
    link = SensorLink(str(tmp_path / "missing"), reconnect_backoff=(0.05, 0.05))
    link.start()
    with pytest.raises(RuntimeError, match="already started"):
        link.start()
    link.stop()
    with pytest.raises(RuntimeError, match="cannot be restarted; create a new one"):
        link.start()
    assert not link.alive
    link.stop()  # a second stop is harmless


def samples(link: SensorLink) -> int:
    return sum(s.samples for s in link.health().engine.sensors)


#: Far fewer items than the run produces, but room to spare for the state events
#: a full queue keeps (about 50 in this run: announcements and state changes from
#: two connections, more when a loaded machine makes a sensor go stale and
#: back): at 60 those could take every slot, and no reading would be left to check.
QUEUE_SIZE = 120


def _unplug_with_a_consumer_that_does_not_read(
    board: PtyBoard, policy: QueuePolicy
) -> tuple[list[Any], LinkHealth]:
    # The queue holds far fewer items than the run produces; the consumer
    # reads nothing until the end: the slowest consumer there is.
    link = SensorLink(
        str(board.symlink),
        queue_size=QUEUE_SIZE,
        queue_policy=policy,
        reconnect_backoff=(0.1, 0.5),
    )
    with link:
        assert wait_for(lambda: link.host_state is HostState.STREAMING, 15)
        assert wait_for(lambda: link.health().items_dropped > 0, 15)
        board.unplug(1.0)
        assert wait_for(lambda: link.host_state is not HostState.STREAMING, 5)
        assert wait_for(lambda: link.host_state is HostState.STREAMING, 20)
        # Enough samples after the reconnect to fill the queue on their own.
        streamed = samples(link)
        assert wait_for(lambda: samples(link) > streamed + QUEUE_SIZE, 30)
    return drain(link), link.health()


def test_a_full_queue_keeps_the_unplug_and_drops_the_oldest_readings(board: PtyBoard) -> None:
    items, h = _unplug_with_a_consumer_that_does_not_read(board, "drop_oldest")
    assert h.items_dropped > 0
    assert h.events_dropped == 0
    assert len(items) <= QUEUE_SIZE
    changes = [(c.new, c.reason) for c in _host_changes(items)]
    lost = changes.index((HostState.IDLE, "port lost"))
    back = [i for i, (new, _) in enumerate(changes) if new is HostState.STREAMING and i > lost]
    assert back, f"the reconnect is missing: {changes}"
    assert changes[-1] == (HostState.IDLE, "closed by host")
    # The readings kept are the newest: all after the unplug.
    unplug = _host_changes(items)[lost]
    samples = [i for i in items if isinstance(i, Sample)]
    assert samples
    assert all(s.now > unplug.now for s in samples)


def test_drop_newest_keeps_the_first_readings_and_still_the_unplug(board: PtyBoard) -> None:
    items, h = _unplug_with_a_consumer_that_does_not_read(board, "drop_newest")
    assert h.items_dropped > 0
    assert h.events_dropped == 0
    changes = [(c.new, c.reason) for c in _host_changes(items)]
    assert (HostState.IDLE, "port lost") in changes
    assert changes[-1] == (HostState.IDLE, "closed by host")
    unplug = next(c for c in _host_changes(items) if c.reason == "port lost")
    samples = [i for i in items if isinstance(i, Sample)]
    assert samples
    assert all(s.now < unplug.now for s in samples)


def test_items_ends_after_stop_with_everything_delivered(board: PtyBoard) -> None:
    link = SensorLink(str(board.symlink))
    got: list[Any] = []

    def consume() -> None:
        for item in link.items():  # no timeout: woken by each batch and by the end
            got.append(item)
            if isinstance(item, Sample) and link.alive:
                link.stop()  # from the consumer itself

    link.start()
    consumer = threading.Thread(target=consume, daemon=True)
    consumer.start()
    consumer.join(30)
    assert not consumer.is_alive(), "items() did not end when the link stopped"
    last = _host_changes(got)[-1]
    assert (last.new, last.reason) == (HostState.IDLE, "closed by host")
    assert any(isinstance(i, Sample) for i in got)


# ----------------------------------------------------------------------------- a line at full rate


#: Bytes a second at 115200 baud, 10 bits a byte (specs/protocol.md §2.1).
LINE_RATE = 11_520


def feed_at_line_rate(master: int, stop: threading.Event, t0: float) -> None:
    """Write TSYS01 samples to ``master`` at the line's full rate until ``stop``.

    Each frame's tick is the time its last byte would leave a board whose
    UART never rests (booted at ``t0``), not the time the write happens: a
    host that falls behind sees ever older ticks, as from a real board (whose
    UART never waits for the host).
    """
    from jaiabot_sensors.messages import SensorData
    from jaiabot_sensors.wire import encode_sensor_data

    sent = 0
    while not stop.is_set():
        due = t0 + sent / LINE_RATE  # when the line would carry byte `sent`
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        chunk = bytearray()
        while len(chunk) < 256:  # a few frames at a time (~22 ms of line)
            tick = round((sent + len(chunk)) / LINE_RATE * 1000) + 40
            msg = SensorData(time=tick)
            msg.tsys01.temperature = 12.5
            chunk += encode_sensor_data(msg)
        try:
            os.write(master, chunk)
        except OSError:  # the test closed the pty
            return
        sent += len(chunk)


def run_at_line_rate(duration: float) -> tuple[list[BoardReset], LinkHealth, float]:
    """The CLI's link (0.5 s batches) on a pty fed at full line rate for ``duration``.

    The resets it reported, its health, and the age (s) of the last sample it
    read when the feed stopped.
    """
    master, slave = os.openpty()
    resets: list[BoardReset] = []
    last_tick = [0]

    def on_item(item: object) -> None:
        if isinstance(item, BoardReset):
            resets.append(item)
        elif isinstance(item, Sample):
            last_tick[0] = max(last_tick[0], item.mcu_time_ms)

    stop = threading.Event()
    t0 = time.monotonic()
    feeder = threading.Thread(target=feed_at_line_rate, args=(master, stop, t0), daemon=True)
    try:
        with SensorLink(os.ttyname(slave), batch_window=0.5, queue_size=0, on_item=on_item) as link:
            feeder.start()
            time.sleep(duration)
            stop.set()
            feeder.join(5)
            board_ms = (time.monotonic() - t0) * 1000
            time.sleep(0.1)
            health = link.health()
    finally:
        stop.set()
        os.close(master)
        os.close(slave)
    return resets, health, (board_ms - last_tick[0]) / 1000


def test_a_line_at_full_rate_is_read_in_time_and_gives_no_false_reset() -> None:
    # The reader took at most the tty's 4 kB per 0.5 s batch, 8 kB/s under
    # the line's 11.5: the backlog grew, the ticks read aged past
    # reset_tolerance and the board "reset" every few seconds. 20 s here
    # (the minute is bench/line_rate.py); 12 s were enough to show it.
    resets, health, age = run_at_line_rate(20.0)
    assert resets == []
    assert health.engine.resets == 0
    # it kept up: what it read last left the "board" well under a second before
    assert age < 1.0, age
    assert health.engine.bytes_in > 0.9 * LINE_RATE * 20.0


# ----------------------------------------------------------------------------- loss across unplugs


def test_two_unplugs_count_the_samples_they_cost_and_the_longest_gap(board: PtyBoard) -> None:
    # Two 3 s unplugs (the simulated board power-cycles, then waits for its
    # cfgs): health said samples_lost 0, longest_gap 0.101. Now each sensor's
    # loss is what its gaps cost at the rate it delivered, and longest_gap is
    # the longest of them, as the samples the host got show.
    samples: dict[SensorKey, list[tuple[float, int]]] = {}

    def on_item(item: object) -> None:
        if isinstance(item, Sample):
            samples.setdefault(item.key, []).append((item.now, item.mcu_time_ms))

    streaming = (EC, BAR30)
    with SensorLink(str(board.symlink), batch_window=0.5, queue_size=0, on_item=on_item) as link:

        def all_streaming() -> bool:
            h = {s.key: s.state for s in link.health().engine.sensors}
            return all(h.get(k) is SensorState.STREAMING for k in streaming)

        assert wait_for(all_streaming, 60)
        for _ in range(2):
            time.sleep(2.0)
            board.unplug(3.0)
            assert wait_for(lambda: not board.plugged, 5)
            assert wait_for(lambda: board.plugged, 10)
            assert wait_for(all_streaming, 60)
        time.sleep(2.0)
        health = {s.key: s for s in link.health().engine.sensors}
    for key in streaming:
        pairs = list(itertools.pairwise(samples[key]))
        big = [b[0] - a[0] for a, b in pairs if b[0] - a[0] > 1.0]
        assert len(big) == 2, (key, big)  # one a replug: the 3 s and the reconfiguration
        steps = sorted(b[1] - a[1] for a, b in pairs if 0 < b[1] - a[1] < 1000)
        period = steps[len(steps) // 2] / 1000.0  # the rate it delivered, by its ticks
        expected = sum(round(g / period) - 1 for g in big)
        h = health[key]
        assert h.samples_lost == pytest.approx(expected, abs=6), (key, big, period)
        assert h.samples_lost > 2 * 25, key
        assert h.longest_gap is not None
        assert h.longest_gap == pytest.approx(max(big), abs=0.002), key


# ----------------------------------------------------------------------------- an unknown tag


def test_data_on_an_unknown_tag_is_no_board_left_calibrating() -> None:
    # A freshly booted board whose TSYS01 payload comes under tag 19, which
    # this schema lacks: the TSYS01's cfgs look unanswered, and the engine
    # took it for a board left calibrating and sent STOP_CALIBRATION. Data on
    # any tag shows the board streams (specs/protocol.md §4): no STOP.
    from jaiabot_sensors.events import CommandSent

    tsys01 = SensorKey(Sensor.Value("TSYS01__SENSOR"))
    sent: list[str] = []

    def on_item(item: object) -> None:
        if isinstance(item, CommandSent):
            sent.append(item.what)

    board = SimulatedBoard(SimConfig(profile="p3", tsys01_tag=19), now=time.monotonic())
    with (
        PtyBoard(board) as pty,
        SensorLink(pty.path, batch_window=0.5, queue_size=0, on_item=on_item) as link,
    ):
        # two unanswered TSYS01 cfgs: 3 s + 6 s after the first, the cfgs paced ahead of it
        time.sleep(25.0)
        h = link.health().engine
    assert h.unknown_fields.get("19", 0) > 100
    assert h.calibrations_ended == 0
    assert not [w for w in sent if "STOP" in w], sent
    states = {s.key: s.state for s in h.sensors if s.enabled}
    streaming = [k for k, st in states.items() if st is SensorState.STREAMING]
    assert len(streaming) >= 6, states
    assert states[tsys01] is not SensorState.STREAMING
