"""AsyncSensorLink over a real pty against the simulated board, and cancelled at every await.

The same behaviours as SensorLink's tests (test_runtime_pty.py, test_runtime_ports.py), then
each await of the API cancelled in turn: what is left must be a consistent link, or a closed
one, with no task still pending and no file descriptor left open.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import threading
import time
from collections.abc import Callable, Coroutine, Iterator
from pathlib import Path
from typing import Any

import pytest
import serial

from jaiabot_sensors import runtime
from jaiabot_sensors.aio import AsyncSensorLink, CommandLost
from jaiabot_sensors.calibration_session import PortNeverOpened
from jaiabot_sensors.engine import CommandRefused
from jaiabot_sensors.events import (
    BoardReset,
    CalibrationCommand,
    CommandSent,
    HostState,
    HostStateChanged,
    Sample,
    SensorAnnounced,
)
from jaiabot_sensors.messages import CalibrationType, CompensationType, Sensor
from jaiabot_sensors.processing import Processor, Reading
from jaiabot_sensors.runtime import LinkFailure, PortErrorKind
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.sim import PtyBoard, SimConfig, SimulatedBoard

EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
BAR30 = SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30"))
SMALL = SimConfig(profile="p3", sensors=(EC, BAR30))
START_EC = CalibrationType.Value("START_EC_CALIBRATION")
STOP = CalibrationType.Value("STOP_CALIBRATION")
EC_TEMPERATURE = CompensationType.Value("SET_EC_TEMPERATURE_COMPENSATION")


@pytest.fixture
def board(tmp_path: Path) -> Iterator[PtyBoard]:
    with PtyBoard(
        SimulatedBoard(SMALL, now=time.monotonic()), symlink=tmp_path / "bio-payload"
    ) as b:
        yield b


#: Every port a link opened in this test (see the fixture below).
_PORTS: list[serial.Serial] = []
#: Their descriptors, taken at the open (pyserial forgets its own at the close).
_FDS: list[int] = []


@pytest.fixture(autouse=True)
def _record_ports(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    real = runtime._open_serial  # what aio imported

    def recorded(port: str, baudrate: int) -> serial.Serial:
        opened = real(port, baudrate)
        _PORTS.append(opened)
        _FDS.append(opened.fileno())
        return opened

    monkeypatch.setattr("jaiabot_sensors.aio._open_serial", recorded)
    yield
    _PORTS.clear()
    _FDS.clear()


def run(main: Callable[[], Coroutine[Any, Any, None]], *, board_fds_change: bool = False) -> None:
    """Run ``main`` in a fresh loop; it must leave no task pending, every port the
    link opened closed, and (unless an unplug replaced the board's pty) no new
    file descriptor."""

    async def checked() -> None:
        before = _open_fds()
        await main()
        others = asyncio.all_tasks() - {asyncio.current_task()}
        assert not others, f"tasks left pending: {others}"
        assert [p for p in _PORTS if p.is_open] == [], "a port left open"
        loop = asyncio.get_running_loop()
        assert not [fd for fd in _FDS if loop.remove_reader(fd)], "a descriptor left watched"
        if not board_fds_change:
            assert _open_fds() == before, "file descriptors left open"

    asyncio.run(checked())


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


async def until(predicate: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        await asyncio.sleep(0.05)
    return predicate()


def streaming(link: AsyncSensorLink) -> bool:
    return link.host_state is HostState.STREAMING


def take(link: AsyncSensorLink) -> list[Any]:
    """Every item queued now, without waiting."""
    q = link._items_queue()
    return q.buffer.take_all()


def port_is_free(path: str) -> bool:
    """The link's exclusive lock is gone: another exclusive open succeeds."""
    with serial.Serial(path, 115200, exclusive=True, timeout=0):
        return True


# ----------------------------------------------------------------------------- what SensorLink does


@pytest.mark.pty
def test_it_streams_from_the_board_and_ends_its_items_with_the_close(board: PtyBoard) -> None:
    link = AsyncSensorLink(str(board.symlink))
    got: list[Any] = []

    async def main() -> None:
        async with link:
            assert link.health().connected  # start() returned once the port was open
            async for item in link.items():
                got.append(item)
                if sum(isinstance(i, Sample) and i.key == BAR30 for i in got) >= 20:
                    break
            assert streaming(link) or await until(lambda: streaming(link), 15)
        got.extend([item async for item in link.items()])  # ends: the link is closed

    run(main)
    assert {i.key for i in got if isinstance(i, Sample)} >= {EC, BAR30}
    last = [i for i in got if isinstance(i, HostStateChanged)][-1]
    assert (last.new, last.reason) == (HostState.IDLE, "closed by host")
    assert not link.alive
    assert port_is_free(board.path)


@pytest.mark.pty
def test_a_processor_makes_a_reading_after_each_sample(board: PtyBoard) -> None:
    async def main() -> None:
        async with AsyncSensorLink(board.path, processor=Processor()) as link:
            seen: list[Any] = []
            async for item in link.items():
                seen.append(item)
                if sum(isinstance(i, Reading) for i in seen) >= 10:
                    break
        samples = [i for i in seen if isinstance(i, Sample)]
        readings = [i for i in seen if isinstance(i, Reading)]
        assert len(readings) in (len(samples), len(samples) - 1)
        follows = [b for a, b in itertools.pairwise(seen) if isinstance(a, Sample)]
        assert all(isinstance(r, Reading) for r in follows)
        assert link.health().processing_errors == 0

    run(main)


class _CountingProcessor(Processor):
    __slots__ = ("resets",)

    def __init__(self) -> None:
        super().__init__()
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1
        super().reset()


@pytest.mark.pty
def test_an_unplug_reconnects_with_backoff_and_streaming_resumes(board: PtyBoard) -> None:
    processor = _CountingProcessor()

    async def main() -> None:
        link = AsyncSensorLink(
            str(board.symlink), reconnect_backoff=(0.1, 0.5), processor=processor
        )
        async with link:
            assert await until(lambda: streaming(link), 15)
            board.unplug(1.0)
            assert await until(lambda: not streaming(link), 5)
            assert await until(lambda: link.health().port_error is not None, 5)
            error = link.health().port_error
            assert error is not None
            assert error.kind is PortErrorKind.VANISHED  # the symlink went away with the pty
            assert await until(lambda: streaming(link), 20)
            h = link.health()
            items = take(link)
        assert h.reconnects == 1
        assert h.engine.connections == 2
        assert h.port_error is None
        assert h.reader_alive
        changes = [(c.new, c.reason) for c in items if isinstance(c, HostStateChanged)]
        assert (HostState.IDLE, "port lost") in changes
        assert processor.resets == 2

    run(main, board_fds_change=True)


@pytest.mark.pty
def test_a_board_reset_is_detected_and_recovered(board: PtyBoard) -> None:
    async def main() -> None:
        async with AsyncSensorLink(board.path) as link:
            assert await until(lambda: streaming(link), 15)
            take(link)
            board.reset()
            seen: list[Any] = []

            def recovered() -> bool:
                seen.extend(take(link))
                return any(isinstance(i, BoardReset) for i in seen) and streaming(link)

            assert await until(recovered, 15)
            assert await until(lambda: any(isinstance(i, Sample) for i in take(link)), 5)
            assert link.health().engine.resets == 1

    run(main)


@pytest.mark.pty
def test_health_is_the_link_health_of_sensor_link(board: PtyBoard) -> None:
    async def main() -> None:
        async with AsyncSensorLink(board.path, queue_size=5) as link:
            assert await until(lambda: streaming(link), 15)
            assert await until(lambda: link.health().items_dropped > 0, 10)
            h = link.health()
            line = h.to_json()
        assert h.connected
        assert h.reader_alive
        assert h.queue_size == 5  # a consumer that does not read: bounded, counted
        assert h.error is None
        assert line["event"] == "health"
        assert line["port"] == board.path
        assert line["host_state"] == "streaming"
        assert {s["sensor"] for s in line["sensors"]} >= {"ATLAS_SCIENTIFIC__OEM_EC"}
        assert not link.health().connected
        assert not link.health().reader_alive

    run(main)


@pytest.mark.pty
def test_a_calibration_resolves_on_the_boards_answer_and_a_compensation_once_taken() -> None:
    board = SimulatedBoard(SMALL, now=time.monotonic())

    async def main() -> None:
        async with AsyncSensorLink(pty.path) as link:
            assert await until(lambda: streaming(link), 15)
            started = await link.calibrate(START_EC)
            assert isinstance(started, SensorAnnounced)
            assert started.info.key.sensor == EC.sensor
            assert started.info.calibration_confirmation == 0  # no point stored yet
            # The answer came after the request left, from the burst it caused.
            sent = [
                (i.now, i.command.calibration_type)
                for i in take(link)
                if isinstance(i, CommandSent) and isinstance(i.command, CalibrationCommand)
            ]
            assert [kind for _, kind in sent] == [START_EC]
            assert sent[0][0] <= started.now
            assert link.host_state is HostState.CALIBRATING
            dry = await link.calibrate(CalibrationType.Value("CALIBRATE_EC_DRY"))
            assert dry.info.calibration_confirmation == 1  # bit 0: dry (§4.11)
            stopped = await link.calibrate(STOP)
            assert isinstance(stopped, SensorAnnounced)
            await link.compensate(EC_TEMPERATURE, 21.5)
            assert link.health().engine.commands_queued == 0

    with PtyBoard(board) as pty:
        run(main)
    assert board.compensation[EC_TEMPERATURE] == 2150  # value x 100 in the register (§4.8)
    assert board.calibration_confirmation[EC.sensor] == 1


@pytest.mark.pty
def test_a_refused_command_raises_from_the_awaited_call_and_sends_nothing(
    board: PtyBoard,
) -> None:
    master, slave = os.openpty()  # a port with no board behind it: no firmware version

    async def main() -> None:
        async with AsyncSensorLink(os.ttyname(slave)) as silent:
            with pytest.raises(CommandRefused, match="version is unknown"):
                await silent.calibrate(START_EC)
            assert silent._replies == []
        async with AsyncSensorLink(board.path) as link:
            assert await until(lambda: streaming(link), 15)
            with pytest.raises(CommandRefused, match=">= 0"):
                await link.compensate(EC_TEMPERATURE, -1.0)
            with pytest.raises(CommandRefused, match="calibration_value must be finite"):
                await link.calibrate(START_EC, float("nan"))
            assert link._replies == []
            assert link.host_state is HostState.STREAMING
            sent = [i for i in take(link) if isinstance(i, CommandSent)]
            assert not [s for s in sent if isinstance(s.command, CalibrationCommand)]

    try:
        run(main)
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.pty
def test_a_stop_while_the_link_waits_for_data_unwatches_the_port_before_closing_it() -> None:
    # A silent port: the reader task sits in its wait with the descriptor
    # watched. Left watched once closed, the number's next owner (the next
    # open reuses it) would never be seen readable by the loop.
    master, slave = os.openpty()

    async def main() -> None:
        for _ in range(2):  # the second link gets the first one's descriptor number
            async with AsyncSensorLink(os.ttyname(slave)) as link:
                assert await until(lambda: link._waiter is not None, 5)
                os.write(master, b"\x00")  # a byte: the loop must see it readable
                assert await until(lambda: link.health().engine.bytes_in == 1, 5)
                await asyncio.sleep(2 * link._batch_window)  # back in its watched wait
                assert link._waiter is not None
        assert _FDS[0] == _FDS[1]

    try:
        run(main)
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.pty
def test_a_port_held_by_another_link_is_locked_and_never_opens(board: PtyBoard) -> None:
    async def main() -> None:
        async with AsyncSensorLink(board.path) as first:
            second = AsyncSensorLink(board.path, reconnect_backoff=(0.05, 0.05), open_timeout=0.5)
            with pytest.raises(PortNeverOpened, match="another program"):
                await second.start()
            h = second.health()
            assert h.port_error is not None
            assert h.port_error.kind is PortErrorKind.LOCKED
            assert h.open_failures >= 1
            assert not second.alive
            assert first.health().connected  # the holder is not disturbed

    run(main)


@pytest.mark.pty
def test_a_reader_failure_raises_from_items_and_from_the_exit(board: PtyBoard) -> None:
    async def main() -> None:
        link = AsyncSensorLink(board.path)

        def boom(data: bytes, now: float) -> list[Any]:
            raise RuntimeError("engine bug")

        link.call(lambda engine: setattr(engine, "receive_data", boom))
        failures: list[BaseException] = []
        try:
            async with link:
                try:
                    async for _ in link.items():
                        pass
                except LinkFailure as exc:
                    failures.append(exc)
        except LinkFailure as exc:
            failures.append(exc)
        assert len(failures) == 2  # from items(), then from the exit
        assert all(isinstance(f.__cause__, RuntimeError) for f in failures)
        h = link.health()
        assert not h.reader_alive
        assert h.error is not None
        assert "engine bug" in h.error
        with pytest.raises(RuntimeError, match="cannot be restarted"):
            await link.start()

    run(main)


@pytest.mark.pty
def test_a_line_at_full_rate_is_read_in_time_and_gives_no_false_reset() -> None:
    # As SensorLink's test of the same name: 0.5 s batches, the tty's 4 kB
    # line discipline refilled as it is read (runtime._FULL_READ).
    from test_runtime_pty import LINE_RATE, feed_at_line_rate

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
    duration = 20.0

    async def main() -> None:
        link = AsyncSensorLink(os.ttyname(slave), batch_window=0.5, queue_size=0, on_item=on_item)
        async with link:
            feeder.start()
            await asyncio.sleep(duration)
            stop.set()
            await asyncio.to_thread(feeder.join, 5)
            board_ms = (time.monotonic() - t0) * 1000
            await asyncio.sleep(0.1)
            health = link.health()
        assert resets == []
        assert health.engine.resets == 0
        assert (board_ms - last_tick[0]) / 1000 < 1.0  # it kept up
        assert health.engine.bytes_in > 0.9 * LINE_RATE * duration

    try:
        run(main)
    finally:
        stop.set()
        os.close(master)
        os.close(slave)


@pytest.mark.pty
def test_a_recorded_run_with_a_command_a_reset_and_an_unplug_replays_exactly(
    tmp_path: Path,
) -> None:
    # The Recorder protocol as SensorLink drives it (specs/capture.md §3): every engine
    # input with the `now` it was given, so a fresh engine gives the same events.
    from jaiabot_sensors.capture import CaptureWriter, RecordKind, read_capture
    from jaiabot_sensors.replay import Replayer

    board = SimulatedBoard(SMALL, now=time.monotonic())
    path = tmp_path / "live.capture"
    live: list[Any] = []

    def samples() -> int:
        return sum(isinstance(i, Sample) for i in live)

    async def main() -> None:
        link = AsyncSensorLink(
            str(tmp_path / "bio-payload"),
            on_item=live.append,
            queue_size=0,
            reconnect_backoff=(0.05, 0.2),
            recorder=CaptureWriter(path),
        )
        async with link:
            assert await until(lambda: samples() >= 20, 15)
            link.request_metadata()  # a "call" record
            pty.reset()
            n = samples()
            assert await until(lambda: samples() >= n + 20, 15)
            pty.unplug(0.3)
            n = samples()
            assert await until(lambda: samples() >= n + 20, 20)

    with PtyBoard(board, symlink=tmp_path / "bio-payload") as pty:
        run(main, board_fds_change=True)
    records = list(read_capture(path))
    kinds = [r.kind for r in records]
    assert kinds[0] is RecordKind.ENGINE
    assert kinds.count(RecordKind.OPEN) == 2
    assert RecordKind.TICK in kinds
    assert RecordKind.CALL in kinds
    replayer = Replayer(strict=True)
    assert [e for r in records for e in replayer.feed(r)] == live
    assert replayer.finish().tx_checked > 0


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"port": None}, TypeError, "port"),
        ({"port": ""}, ValueError, "port"),
        ({"baudrate": 0}, ValueError, "baudrate"),
        ({"reconnect_backoff": (0, 0)}, ValueError, "reconnect_backoff"),
        ({"queue_policy": "drop_all"}, ValueError, "queue_policy"),
        ({"batch_window": 2.0}, ValueError, "batch_window"),
        ({"open_timeout": 0}, ValueError, "open_timeout"),
    ],
)
def test_bad_arguments_are_refused_before_anything_runs(
    kwargs: dict[str, object], error: type[Exception], match: str
) -> None:
    args: dict[str, object] = {"port": "/dev/bio-payload", **kwargs}
    with pytest.raises(error, match=match):
        AsyncSensorLink(**args)  # type: ignore[arg-type]


def test_a_command_before_start_is_refused_by_the_link() -> None:
    async def main() -> None:
        link = AsyncSensorLink("/dev/bio-payload")
        with pytest.raises(RuntimeError, match="not running"):
            await link.calibrate(START_EC)
        await link.stop()  # never started: harmless, and items() ends
        assert [i async for i in link.items()] == []

    run(main)


# ------------------------------------------------------------------- cancelled at every await


async def cancel(task: asyncio.Task[Any]) -> None:
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task


@pytest.mark.pty
def test_cancelling_items_mid_iteration_loses_nothing_and_the_link_goes_on(
    board: PtyBoard,
) -> None:
    async def main() -> None:
        async with AsyncSensorLink(board.path) as link:
            got: list[Any] = []

            async def consume() -> None:
                async for item in link.items():
                    got.append(item)

            consumer = asyncio.create_task(consume())
            assert await until(lambda: sum(isinstance(i, Sample) for i in got) >= 5, 15)
            await cancel(consumer)
            # Cancelled while waiting for the next item: nothing was taken out
            # and dropped; the link streams on into the queue.
            taken = len(got)
            assert await until(lambda: link.health().queue_size > 0, 5)
            assert len(got) == taken
            assert link.alive
            more = await link.get_batch()
            assert any(isinstance(i, Sample) for i in more)
            assert link.health().items_dropped == 0

    run(main)


@pytest.mark.pty
def test_cancelling_a_calibration_waiting_for_its_answer_leaves_the_link_consistent(
    board: PtyBoard,
) -> None:
    async def main() -> None:
        seen: list[Any] = []
        async with AsyncSensorLink(board.path, on_item=seen.append) as link:
            assert await until(lambda: streaming(link), 15)
            waiting = asyncio.create_task(link.calibrate(START_EC))

            def left() -> bool:
                return any(
                    isinstance(i, CommandSent) and isinstance(i.command, CalibrationCommand)
                    for i in seen
                )

            assert await until(left, 15)  # the request is on the wire: the answer is awaited
            assert not waiting.done()
            await cancel(waiting)
            assert link._replies == []  # no waiter left behind
            # The command still did what it does: the board calibrates, and
            # the next command's answer is its own.
            assert await until(lambda: link.host_state is HostState.CALIBRATING, 10)
            stopped = await link.calibrate(STOP)
            assert isinstance(stopped, SensorAnnounced)
            assert link.alive

    run(main)


def test_cancelling_the_entry_while_the_port_is_missing_stops_the_link(tmp_path: Path) -> None:
    async def main() -> None:
        link = AsyncSensorLink(str(tmp_path / "ttyTYPO"), reconnect_backoff=(0.05, 0.05))
        entering = asyncio.create_task(link.__aenter__())
        assert await until(lambda: link.health().open_failures >= 3, 10)  # retrying
        assert not entering.done()
        await cancel(entering)
        assert not link.alive
        h = link.health()
        assert h.port_error is not None
        assert h.port_error.kind is PortErrorKind.NOT_FOUND
        with pytest.raises(RuntimeError, match="cannot be restarted"):
            await link.start()

    run(main)


def test_a_permanent_error_is_retried_at_the_longest_backoff(tmp_path: Path) -> None:
    # As SensorLink's test: counting attempts, not timing them. With backoff
    # (0.01, 1.0) a transient cause would try ~7 times in the first second.
    async def main() -> None:
        link = AsyncSensorLink(str(tmp_path / "missing"), reconnect_backoff=(0.01, 1.0))
        entering = asyncio.create_task(link.start())
        assert await until(lambda: link.health().open_failures >= 1, 5)
        await asyncio.sleep(0.5)
        failures = link.health().open_failures
        await cancel(entering)
        assert failures <= 2

    run(main)


def test_the_entry_gives_up_after_open_timeout_with_the_cause(tmp_path: Path) -> None:
    async def main() -> None:
        link = AsyncSensorLink(
            str(tmp_path / "ttyTYPO"), reconnect_backoff=(0.05, 0.05), open_timeout=0.3
        )
        with pytest.raises(PortNeverOpened, match="does not exist"):
            async with link:
                raise AssertionError("entered without a port")  # pragma: no cover
        assert not link.alive

    run(main)


@pytest.mark.pty
def test_cancelling_during_the_reconnect_backoff_closes_the_link(board: PtyBoard) -> None:
    link = AsyncSensorLink(str(board.symlink), reconnect_backoff=(0.1, 0.1))
    items: list[Any] = []

    async def supervise(unplugged: asyncio.Event) -> None:
        async with link:
            assert await until(lambda: streaming(link), 15)
            board.unplug(30.0)
            assert await until(lambda: link.health().open_failures >= 2, 10)
            unplugged.set()
            await asyncio.Event().wait()  # until cancelled

    async def main() -> None:
        unplugged = asyncio.Event()
        supervisor = asyncio.create_task(supervise(unplugged))
        await unplugged.wait()
        assert not link.health().connected
        await cancel(supervisor)
        assert not link.alive
        items.extend([i async for i in link.items()])

    run(main, board_fds_change=True)
    changes = [(c.new, c.reason) for c in items if isinstance(c, HostStateChanged)]
    assert changes[-1] == (HostState.IDLE, "port lost")  # closed while unplugged: no second close


@pytest.mark.pty
def test_a_cancelled_stop_has_closed_the_port_already(board: PtyBoard) -> None:
    async def main() -> None:
        link = AsyncSensorLink(board.path)
        await link.start()
        stopping = asyncio.create_task(link.stop())
        await asyncio.sleep(0)  # stop() runs to its await: the wait for the reader task
        assert not link.health().connected
        assert port_is_free(board.path)
        await cancel(stopping)
        assert await until(lambda: not link.alive, 5)  # the task ends at the next turn
        await link.stop()  # harmless again

    run(main)


@pytest.mark.pty
def test_cancelling_the_body_closes_the_port_and_fails_a_waiting_command(board: PtyBoard) -> None:
    link = AsyncSensorLink(board.path)

    async def main() -> None:
        entered = asyncio.Event()

        async def body() -> None:
            async with link:
                assert await until(lambda: streaming(link), 15)
                entered.set()
                await asyncio.Event().wait()  # until cancelled

        supervisor = asyncio.create_task(body())
        await entered.wait()
        waiter = asyncio.create_task(link.calibrate(START_EC))
        await asyncio.sleep(0)
        assert link._replies  # waiting for the request to leave, then for the answer
        await cancel(supervisor)
        assert not link.alive
        with pytest.raises(CommandLost, match="closed by host"):
            await waiter  # the port closed before its answer could come

    run(main)
    assert port_is_free(board.path)
