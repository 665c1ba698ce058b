"""The asyncio front end: the sans-I/O engine on the event loop (specs/aio.md).

:class:`AsyncSensorLink` is :class:`~jaiabot_sensors.runtime.SensorLink` for a
supervisor written with asyncio: the same engine, the same port opening and
its classified errors, the same backoff, the same queue policy and batching,
the same :class:`~jaiabot_sensors.runtime.LinkHealth`. Only the I/O differs.

The port is opened with pyserial (its settings, its exclusive lock, its
errors, specs/libraries.md §3) and then watched by the event loop on its file
descriptor (``loop.add_reader``): no thread, no new dependency
(specs/libraries.md §13 has the measurements that chose it). One task, the
reader, owns the port. It waits until the descriptor is readable, the
engine's next deadline comes, or a command wakes it; reads everything the
tty holds; makes one engine call; writes what the engine paces out; and hands
the events (with their readings) over as one batch. After a read that
brought data it waits ``batch_window`` with the descriptor *not* watched, so
a burst costs one wake-up, not one per frame.

Everything runs on the loop's thread: the engine needs no lock, and every
public method is called from that loop. Cancelling any await leaves the link
as it was (a command already queued is still sent); leaving ``async with``
closes the port before its first await, so a cancelled exit leaks nothing.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import TYPE_CHECKING, Any, Final, Self

import serial

from jaiabot_sensors import calibration as cal
from jaiabot_sensors._log import get_logger
from jaiabot_sensors.calibration_session import PortNeverOpened, _asks_calibration
from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import (
    Command,
    CommandSent,
    CompensationCommand,
    Event,
    HostState,
    SensorAnnounced,
)
from jaiabot_sensors.runtime import (
    _FULL_READ,
    _MAX_READ,
    BATCH_WINDOW,
    CLOSED_BY_HOST,
    PORT_LOST,
    READ_TIMEOUT,
    READER_FAILED,
    LinkFailure,
    LinkHealth,
    PortError,
    QueuePolicy,
    Recorder,
    SampleProcessor,
    _BoundedItems,
    _check_link_args,
    _Handoff,
    _open_serial,
    _PortOpens,
    _read_timeout,
)
from jaiabot_sensors.settings import EngineSettings
from jaiabot_sensors.wire import DEFAULT_MAX_FRAME_SIZE

if TYPE_CHECKING:
    from jaiabot_sensors.runtime import Item

__all__ = ["AsyncSensorLink", "CommandLost"]

_log = get_logger("jaiabot_sensors.aio")

#: Seconds :meth:`AsyncSensorLink.calibrate` and ``compensate`` wait by
#: default: the request may wait behind a metadata request and the cfgs (one
#: frame per ``min_send_interval``), then the board settles ≈ 1 s before its
#: burst (§4.11).
COMMAND_TIMEOUT: Final = 30.0


class CommandLost(ConnectionError):
    """The port closed (an unplug, the link stopping) before the reply came.

    The engine forgets its queued commands with the port (the board it was
    meant for may not be the one that comes back), so nothing more will come.
    """


def _answering_sensor(calibration_type: int) -> int | None:
    """The sensor whose announcement answers ``calibration_type`` (§4.8: every
    calibration command is answered by a metadata burst carrying the chip's
    confirmation register); None for STOP_CALIBRATION, which every sensor's
    announcement answers."""
    for procedure in cal.PROCEDURES.values():
        for step in procedure.steps:
            if step.calibration_type == calibration_type and step.name != "stop":
                return procedure.sensor
    return None


@dataclass(slots=True, eq=False)
class _Reply:
    """A command waiting for its request to leave, then (``answered``) for
    the announcement of ``sensor`` (None: of any sensor)."""

    sent: Callable[[Command], bool]
    answered: bool
    sensor: int | None
    future: asyncio.Future[SensorAnnounced | None]
    left: bool = field(default=False)

    def see(self, event: Event) -> bool:
        """Take ``event`` into account; True once it settled the reply."""
        if not self.left:
            if isinstance(event, CommandSent) and self.sent(event.command):
                self.left = True
                if not self.answered:
                    self.future.set_result(None)
                    return True
            return False
        if isinstance(event, SensorAnnounced) and (
            self.sensor is None or event.info.key.sensor == self.sensor
        ):
            self.future.set_result(event)
            return True
        return False


class _AsyncItems:
    """The link's bounded queue (``runtime._BoundedItems``: the same drop
    policy as SensorLink's) for consumers on the loop: they wait on an event
    that each batch and the close set."""

    __slots__ = ("_buffer", "_ready", "closed")

    def __init__(self, maxsize: int, policy: QueuePolicy) -> None:
        self._buffer: _BoundedItems[Item] = _BoundedItems(maxsize, policy)
        self._ready = asyncio.Event()
        self.closed = False

    @property
    def buffer(self) -> _BoundedItems[Item]:
        return self._buffer

    def put_batch(self, batch: list[Item]) -> None:
        self._buffer.put_batch(batch)
        self._ready.set()

    def close(self) -> None:
        self.closed = True
        self._ready.set()

    async def wait(self) -> bool:
        """Until an item is queued (True) or the queue is closed and empty (False)."""
        while not self._buffer:
            if self.closed:
                return False
            self._ready.clear()
            await self._ready.wait()
        return True


class _Items:
    """``async for item in link.items()``: one item at a time from the
    queue, so an iteration cancelled or abandoned loses nothing (the items
    stay queued for the next reader). An iterator object, not an async
    generator: abandoning it leaves no generator for the loop to finalise."""

    __slots__ = ("_link",)

    def __init__(self, link: AsyncSensorLink) -> None:
        self._link = link

    def __aiter__(self) -> Self:
        return self

    async def __anext__(self) -> Item:
        q = self._link._items_queue()
        if not await q.wait():
            self._link.check()
            raise StopAsyncIteration
        return q.buffer.take_one()


def _settle(future: asyncio.Future[bool], value: bool) -> None:
    if not future.done():
        future.set_result(value)


class AsyncSensorLink:
    """The board link for an asyncio supervisor.

    ::

        async with AsyncSensorLink("/dev/bio-payload", processor=processor) as link:
            async for item in link.items():
                ...

    An object made by the constructor is not open: ``async with`` (or
    :meth:`start` and :meth:`stop`) runs it once; it cannot be restarted.
    Every method is called from the event loop that started it.

    Args:
        port, baudrate, settings, processor, on_item, queue_size,
        queue_policy, batch_window, reconnect_backoff, recorder, clock,
        wall_clock, max_frame_size: as :class:`~jaiabot_sensors.runtime.SensorLink`
            (``on_item`` is called on the loop, with every item, before it
            is queued).
        open_timeout: seconds :meth:`start` waits for the port to open the
            first time before it raises :class:`PortNeverOpened`; None
            waits as long as it takes (the link retries as SensorLink does:
            a permanent cause at the longest backoff, someone may fix it).

    Raises:
        TypeError, ValueError: a bad argument, as SensorLink; nothing is opened.
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 115200,
        settings: EngineSettings | None = None,
        processor: SampleProcessor | None = None,
        on_item: Callable[[Item], None] | None = None,
        queue_size: int = 10_000,
        queue_policy: QueuePolicy = "drop_oldest",
        batch_window: float = BATCH_WINDOW,
        reconnect_backoff: tuple[float, float] = (0.5, 5.0),
        open_timeout: float | None = None,
        recorder: Recorder | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        max_frame_size: int = DEFAULT_MAX_FRAME_SIZE,
    ) -> None:
        self._backoff = _check_link_args(
            port,
            baudrate,
            queue_size=queue_size,
            queue_policy=queue_policy,
            batch_window=batch_window,
            reconnect_backoff=reconnect_backoff,
        )
        if open_timeout is not None and not open_timeout > 0:
            raise ValueError(f"open_timeout must be > 0 s or None: {open_timeout!r}")
        self.port = port
        self.baudrate = baudrate
        self._clock = clock
        self._wall = wall_clock
        self._epoch_offset = wall_clock() - clock()
        self._max_frame_size = max_frame_size
        self._engine = Engine(
            settings, epoch_offset=self._epoch_offset, max_frame_size=max_frame_size
        )
        self._queue = _AsyncItems(queue_size, queue_policy) if queue_size > 0 else None
        self._handoff = _Handoff(
            processor, on_item, self._queue.put_batch if self._queue is not None else None
        )
        self._batch_window = batch_window
        self._open_timeout = open_timeout
        self._recorder = recorder
        self._opens = _PortOpens(port)
        self._serial: serial.Serial | None = None
        self._fd: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task[None] | None = None
        #: What the reader task waits on (readable, a deadline, a command).
        self._waiter: asyncio.Future[bool] | None = None
        #: Settled at the first open (True) or when the link ends first (False).
        self._first_open: asyncio.Future[bool] | None = None
        self._replies: list[_Reply] = []
        self._error: BaseException | None = None
        self._finished = False

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    async def start(self) -> None:
        """Start the reader task and wait until the port has opened once.

        Cancelled (or timed out, ``open_timeout``), it stops the link again
        before it raises: nothing is left open or running.

        Raises:
            RuntimeError: the link runs, or ran (create a new one).
            PortNeverOpened: ``open_timeout`` passed without an open; the
                problem is the runtime's classification of the last failure.
            LinkFailure: the reader task failed before the port opened.
        """
        if self._finished:
            raise RuntimeError("a stopped AsyncSensorLink cannot be restarted; create a new one")
        if self._task is not None:
            raise RuntimeError("AsyncSensorLink already started")
        loop = self._loop = asyncio.get_running_loop()
        if self._recorder is not None:
            from jaiabot_sensors.capture import encode_engine_config

            self._record(
                "engine",
                self._clock(),
                self._wall(),
                encode_engine_config(
                    self._engine.settings,
                    epoch_offset=self._epoch_offset,
                    max_frame_size=self._max_frame_size,
                ),
            )
        first = self._first_open = loop.create_future()
        self._task = loop.create_task(self._main(), name="jaiabot-sensors-aio-reader")
        try:
            async with asyncio.timeout(self._open_timeout):
                opened = await asyncio.shield(first)
        except TimeoutError:
            await self.stop()
            error = self._opens.port_error
            raise PortNeverOpened(
                error.message if error is not None else f"{self.port} never opened"
            ) from None
        except BaseException:
            await self.stop()
            raise
        if not opened:
            await self.stop()  # raises the reader's failure

    async def stop(self) -> None:
        """Close the port (the engine is told ``"closed by host"``), the
        recorder and the queue, and end the reader task. Harmless twice.

        The port is closed before the first await: even a cancelled stop
        leaves nothing open; the task then ends at the loop's next turn.

        Raises:
            LinkFailure: the reader task had failed.
        """
        self._finish(CLOSED_BY_HOST)
        task = self._task
        if task is not None and not task.done():
            task.cancel()
            await asyncio.wait([task])
        self.check()

    def check(self) -> None:
        """Raise :class:`LinkFailure` if the reader task failed."""
        if self._error is not None:
            raise LinkFailure(f"reader task failed: {self._error!r}") from self._error

    @property
    def alive(self) -> bool:
        return self._task is not None and not self._task.done()

    # ------------------------------------------------------------------ supervisor API

    def items(self) -> _Items:
        """Events and readings as they come, until the link stops (``async for``).

        Raises (from the iteration):
            LinkFailure: the reader task failed (after what it delivered).
            RuntimeError: the queue is disabled (``queue_size=0``).
        """
        self._items_queue()
        return _Items(self)

    async def get_batch(self) -> list[Item]:
        """Every queued item, oldest first (at least one); one call per read.

        Raises:
            EOFError: the link has stopped and everything was taken.
            LinkFailure: as :meth:`items`.
        """
        q = self._items_queue()
        if not await q.wait():
            self.check()
            raise EOFError("the link has stopped")
        return q.buffer.take_all()

    def _items_queue(self) -> _AsyncItems:
        if self._queue is None:
            raise RuntimeError("queue disabled (queue_size=0)")
        return self._queue

    def health(self) -> LinkHealth:
        """A snapshot of the link, the port and every sensor (as SensorLink's)."""
        q = self._queue
        return LinkHealth(
            engine=self._engine.health(self._clock()),
            port=self.port,
            connected=self._serial is not None,
            reconnects=self._opens.reconnects,
            open_failures=self._opens.open_failures,
            last_open_error=self._opens.last_open_error,
            port_error=self._opens.port_error,
            items_dropped=q.buffer.dropped if q is not None else 0,
            events_dropped=q.buffer.events_dropped if q is not None else 0,
            callback_errors=self._handoff.callback_errors,
            processing_errors=self._handoff.processing_errors,
            queue_size=len(q.buffer) if q is not None else 0,
            reader_alive=self.alive,
            error=repr(self._error) if self._error is not None else None,
        )

    @property
    def host_state(self) -> HostState:
        return self._engine.host_state

    async def calibrate(
        self, calibration_type: int, value: float | None = None, *, timeout: float = COMMAND_TIMEOUT
    ) -> SensorAnnounced:
        """Send a calibration command; resolves with the board's answer.

        The board answers every calibration command with a metadata burst
        (§4.8, ≈ 1 s after it took the request, §4.11); the result is the
        announcement of the calibrated chip (any sensor's for
        STOP_CALIBRATION), whose ``info.calibration_confirmation`` is the
        confirmation register (``calibration.decode_confirmation``).

        Cancelling stops the wait, not the command: once accepted it is sent.

        Raises:
            CommandRefused: from the engine, at once (no board, an unknown
                firmware version, a bad value, a full queue).
            TimeoutError: no answer within ``timeout`` (the message says
                whether the request had left).
            CommandLost: the port closed first.
            LinkFailure: the reader task failed meanwhile.
        """
        reply = self._send(
            "calibrate",
            (calibration_type, value),
            lambda c: _asks_calibration(c, calibration_type),
            answered=True,
            sensor=_answering_sensor(calibration_type),
        )
        answer = await self._await_reply(reply, timeout)
        assert answer is not None  # answered=True settles only with an announcement
        return answer

    async def compensate(
        self, compensation_type: int, value: float, *, timeout: float = COMMAND_TIMEOUT
    ) -> None:
        """Send a compensation; resolves once the board has taken it.

        The board never answers a compensation (§4.8). What can be known is
        that the request left and that the board, which takes one queued
        request per second (specs/protocol.md §3), had one request slot
        (``min_send_interval``) to take it (§4.12: each applied within one).

        Raises:
            CommandRefused, TimeoutError, CommandLost, LinkFailure: as
                :meth:`calibrate` (the timeout bounds the wait for the send).
        """
        reply = self._send(
            "compensate",
            (compensation_type, value),
            lambda c: (
                isinstance(c, CompensationCommand) and c.compensation_type == compensation_type
            ),
            answered=False,
            sensor=None,
        )
        await self._await_reply(reply, timeout)
        await asyncio.sleep(self._engine.settings.min_send_interval)

    def request_metadata(self) -> None:
        """See :meth:`Engine.request_metadata` (no reply is awaited)."""
        self._command("request_metadata")

    def enter_bootloader(self, confirm: str) -> None:
        """See :meth:`Engine.enter_bootloader`: erases the board's application."""
        self._command("enter_bootloader", confirm)

    def call(self, fn: Callable[[Engine], Any]) -> Any:
        """Run ``fn(engine)`` (for views not wrapped here)."""
        return fn(self._engine)

    def _command(self, method: str, *args: bool | int | float | str | None) -> None:
        getattr(self._engine, method)(*args)
        if self._recorder is not None:
            # After it returned: a refused command changed nothing.
            from jaiabot_sensors.capture import encode_call

            self._record("call", self._clock(), self._wall(), encode_call(method, *args))
        self._wake()

    def _send(
        self,
        method: str,
        args: tuple[int, float | None],
        sent: Callable[[Command], bool],
        *,
        answered: bool,
        sensor: int | None,
    ) -> _Reply:
        if not self.alive:
            self.check()
            raise RuntimeError("the link is not running")
        self._command(method, *args)
        loop = self._loop
        assert loop is not None  # alive
        reply = _Reply(sent, answered, sensor, loop.create_future())
        self._replies.append(reply)
        return reply

    async def _await_reply(self, reply: _Reply, timeout: float) -> SensorAnnounced | None:
        try:
            async with asyncio.timeout(timeout):
                return await reply.future
        except TimeoutError:
            what = "no answer came" if reply.left else "the request did not leave"
            raise TimeoutError(f"{what} in {timeout:g} s") from None
        finally:
            with contextlib.suppress(ValueError):
                self._replies.remove(reply)

    # ------------------------------------------------------------------ the reader task

    def _wake(self) -> None:
        if self._waiter is not None:
            _settle(self._waiter, False)

    async def _main(self) -> None:
        try:
            await self._run()
        except asyncio.CancelledError:
            pass  # stop(): the only one that cancels this task
        except Exception as exc:  # reaches the caller through check()/stop()/items()
            self._error = exc
            _log.exception("reader_failed")
        finally:
            self._finish(READER_FAILED if self._error is not None else CLOSED_BY_HOST)

    async def _run(self) -> None:
        delay = self._backoff[0]
        while True:
            if self._fd is None:
                if self._engine.host_state is HostState.BOOTLOADER:
                    # The board erased its application: nothing to reconnect to.
                    await asyncio.sleep(READ_TIMEOUT)
                    continue
                error = self._open()
                if error is not None:
                    # A permanent cause waits the longest: someone has to fix it.
                    await asyncio.sleep(self._backoff[1] if error.permanent else delay)
                    delay = min(delay * 2, self._backoff[1])
                    continue
                delay = self._backoff[0]
            timeout = _read_timeout(self._engine.next_deadline(), self._clock())
            readable = await self._wait(timeout, watch=True)
            if self._step(readable):
                # Let the rest of the burst arrive, unwatched: the next read takes it all.
                await self._wait(self._batch_window, watch=False)

    async def _wait(self, timeout: float, *, watch: bool) -> bool:
        """Until the port is readable (True; only if ``watch``), ``timeout``
        passes or a command wakes the task (False)."""
        loop = self._loop
        fd = self._fd
        assert loop is not None
        assert fd is not None
        waiter: asyncio.Future[bool] = loop.create_future()
        self._waiter = waiter
        if watch:
            loop.add_reader(fd, _settle, waiter, True)
        timer = loop.call_later(timeout, _settle, waiter, False)
        try:
            return await waiter
        finally:
            timer.cancel()
            self._waiter = None
            if watch and self._fd == fd:  # closed meanwhile: _close unwatched it
                loop.remove_reader(fd)

    def _step(self, readable: bool) -> bool:
        """One read (or tick), one engine call, one write, one hand-off.
        True when the batch window should follow."""
        fd = self._fd
        assert fd is not None
        try:
            data = self._read(fd) if readable else b""
        except OSError as exc:  # unplug: EIO, or readable with nothing to read
            _log.warning("port_lost", port=self.port, error=str(exc))
            self._close(PORT_LOST)
            return False
        now = self._clock()
        wall = self._wall()
        # Every engine input is recorded with the `now` it is given, so a
        # capture replays exactly (specs/capture.md §3).
        if data:
            self._record("rx", now, wall, data)
            events = self._engine.receive_data(data, now)
        else:
            self._record("tick", now, wall)
            events = self._engine.tick(now)
        out = self._engine.data_to_send()
        if out:
            self._record("tx", now, wall, out)
        written = self._write(fd, out)
        self._deliver(events, wall)  # before the close: what was read is delivered
        if not written:
            self._close(PORT_LOST)
            return False
        return bool(data) and self._batch_window > 0 and len(data) < _FULL_READ

    def _read(self, fd: int) -> bytes:
        """Everything the tty holds now (up to _MAX_READ); it said it is readable."""
        data = bytearray()
        while len(data) < _MAX_READ:
            try:
                chunk = os.read(fd, _MAX_READ - len(data))
            except BlockingIOError:
                break
            if not chunk:
                if data:
                    break  # the hang-up shows again at the next read
                # What pyserial calls "device reports readiness to read but
                # returned no data": the device is gone (specs/libraries.md §3).
                raise OSError(errno.EIO, "readable but no data (hang-up)")
            data += chunk
        return bytes(data)

    def _write(self, fd: int, out: bytes) -> bool:
        """Write ``out`` whole (one frame, < 128 bytes, a second apart: a tty's
        4 kB output buffer always has room unless the line is stuck); False if
        the port is gone or stuck (the caller closes it)."""
        if not out:
            return True
        try:
            written = os.write(fd, out)
        except BlockingIOError:
            written = 0
        except OSError as exc:
            _log.warning("port_lost", port=self.port, error=str(exc))
            return False
        if written < len(out):
            _log.warning("port_lost", port=self.port, error="the output buffer is full")
            return False
        return True

    def _open(self) -> PortError | None:
        try:
            port = _open_serial(self.port, self.baudrate)
        except (serial.SerialException, OSError, ValueError) as exc:
            return self._opens.failed(exc)
        now = self._clock()
        self._opens.opened()
        fd = port.fileno()
        os.set_blocking(fd, False)  # pyserial opens it O_NONBLOCK; the reads rely on it
        self._serial, self._fd = port, fd
        wall = self._wall()
        self._record("open", now, wall)
        events = self._engine.connection_made(now)
        out = self._engine.data_to_send()
        if out:
            self._record("tx", now, wall, out)
        written = self._write(fd, out)
        self._deliver(events, wall)
        if not written:
            self._close(PORT_LOST)
            return self._opens.lost_at_first_write()
        if self._first_open is not None and not self._first_open.done():
            self._first_open.set_result(True)
        return None

    def _close(self, reason: str) -> None:
        port, fd = self._serial, self._fd
        if port is None or fd is None:
            return
        self._serial = self._fd = None
        if self._loop is not None:
            self._loop.remove_reader(fd)  # before the close: the number may be reused
        with contextlib.suppress(Exception):
            port.close()
        now = self._clock()
        wall = self._wall()
        # A lost port records no data (the engine's default reason); any
        # other reason is recorded so that replay says the same.
        self._record("close", now, wall, b"" if reason == PORT_LOST else reason.encode())
        events = self._engine.connection_lost(now, reason=reason)
        self._deliver(events, wall)
        self._fail_replies(CommandLost(f"{self.port}: the port closed ({reason})"))

    def _deliver(self, events: list[Event], wall: float) -> None:
        self._handoff(events, wall)
        if self._replies and events:
            for event in events:
                for reply in self._replies:
                    if not reply.future.done() and reply.see(event):
                        break  # one event settles one reply: the oldest that wants it

    def _fail_replies(self, error: Exception) -> None:
        for reply in self._replies:
            if not reply.future.done():
                reply.future.set_exception(error)
                # Retrieved by _await_reply; marked here so that a reply whose
                # waiter was cancelled leaves no "never retrieved" warning.
                reply.future.exception()

    def _finish(self, reason: str) -> None:
        """End the run, synchronously: the port, waiting replies, the recorder,
        the queue. Called by stop() and by the reader task's end."""
        if self._finished:
            return
        self._finished = True
        try:
            self._close(reason)
        except Exception as exc:  # the engine failed on the close: still reported
            if self._error is None:
                self._error = exc
            _log.exception("reader_failed")
        if self._error is not None:
            failure = LinkFailure(f"reader task failed: {self._error!r}")
            failure.__cause__ = self._error
            self._fail_replies(failure)
        else:
            self._fail_replies(CommandLost(f"{self.port}: the link stopped"))
        if self._first_open is not None and not self._first_open.done():
            self._first_open.set_result(False)
        if self._recorder is not None:
            with contextlib.suppress(Exception):
                self._recorder.close()
        if self._queue is not None:
            self._queue.close()  # ends items() once it has drained the queue

    def _record(self, kind: str, now: float, wall: float, data: bytes = b"") -> None:
        if self._recorder is not None:
            self._recorder.record(kind, now, wall, data)
