"""The serial runtime: drives the sans-I/O engine over a real port with pyserial.

One reader thread owns the port. It blocks in ``read`` with a short timeout
(no busy polling: an idle link costs a few wake-ups a second), feeds what it
reads and the monotonic time to the :class:`~jaiabot_sensors.engine.Engine`,
writes what the engine paces out, and hands events and readings to the
supervisor through a bounded queue and/or a callback. The supervisor's calls
(commands, health) take a lock shared with the reader; a command wakes the
reader with ``cancel_read`` so it goes out without waiting for a timeout.

On an unplug pyserial raises ``SerialException`` or a bare ``OSError``
(``in_waiting``, libraries.md §3); both end the connection, the engine is told,
and the reader reopens the path with backoff until it comes back. A framing
glitch never closes the port (the original host did, §6.2 #4).

Nothing here dies silently: an unexpected exception in the reader thread ends
the run, is kept, and is raised again from :meth:`SensorLink.stop` and
:meth:`SensorLink.check`.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Protocol

import serial

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.engine import Engine, EngineHealth
from jaiabot_sensors.events import BoardReset, Event, HostState, Sample
from jaiabot_sensors.settings import EngineSettings
from jaiabot_sensors.wire import DEFAULT_MAX_FRAME_SIZE

__all__ = [
    "LinkFailure",
    "LinkHealth",
    "Recorder",
    "SampleProcessor",
    "SensorLink",
]

_log = get_logger("jaiabot_sensors.runtime")

#: Seconds a read blocks at most while the engine has a deadline soon: the
#: resolution of its timers.
READ_TIMEOUT = 0.1
#: The read timeouts the reader picks from (see _read_timeout): a few fixed
#: values, so that pyserial reconfigures the port (a termios call) rarely.
_TIMEOUT_STEPS = (READ_TIMEOUT, 0.25, 0.5, 1.0)


class LinkFailure(RuntimeError):
    """The reader thread ended on an unexpected exception (its ``__cause__``)."""


class SampleProcessor(Protocol):
    """Turns a raw :class:`Sample` into a processed reading (see ``processing``)."""

    def process(self, sample: Sample, host_time: float) -> Any: ...

    def reset(self) -> None:
        """Forget history (called on a board reset: the Bar30 re-zeroes at boot, §4.7)."""


class Recorder(Protocol):
    """Receives every byte and connection change, with both clocks (capture)."""

    def record(self, kind: str, now: float, wall: float, data: bytes = b"") -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class LinkHealth:
    """The runtime's view: the engine's snapshot plus the port and the queue."""

    engine: EngineHealth
    port: str
    connected: bool
    reconnects: int
    open_failures: int
    last_open_error: str | None
    items_dropped: int
    callback_errors: int
    processing_errors: int
    queue_size: int
    reader_alive: bool
    error: str | None


Item = Any  # an engine Event, or a processed reading


class SensorLink:
    """The board link for a supervisor: start, stop, read events, send commands.

    Args:
        port: serial device path (e.g. ``/dev/bio-payload``) or pyserial URL.
        baudrate: 115200 on the real board (§2.1).
        settings: engine settings.
        processor: turns each :class:`Sample` into a reading delivered beside
            (after) the sample event; None delivers samples only.
        on_item: called in the reader thread with every event and reading;
            keep it quick. An exception in it is logged and counted, it does
            not stop the link.
        queue_size: bound of the queue read by :meth:`get`/:meth:`items`; when
            full, new items are dropped and counted (the reader never blocks).
            0 disables the queue (callback only).
        reconnect_backoff: first and maximum delay between open attempts.
        recorder: receives every byte read and written (capture/replay).
        clock, wall_clock: time sources (monotonic for the engine, wall time
            for readings' ``host_time``).
        max_frame_size: bound of the frame decoder (see ``wire.FrameDecoder``).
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
        reconnect_backoff: tuple[float, float] = (0.5, 5.0),
        recorder: Recorder | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        max_frame_size: int = DEFAULT_MAX_FRAME_SIZE,
    ) -> None:
        self.port = port
        self.baudrate = baudrate
        self._clock = clock
        self._wall = wall_clock
        self._epoch_offset = wall_clock() - clock()
        self._max_frame_size = max_frame_size
        self._engine = Engine(
            settings, epoch_offset=self._epoch_offset, max_frame_size=max_frame_size
        )
        self._processor = processor
        self._on_item = on_item
        self._queue: queue.Queue[Item] | None = (
            queue.Queue(maxsize=queue_size) if queue_size > 0 else None
        )
        self._backoff = reconnect_backoff
        self._recorder = recorder
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._serial: serial.Serial | None = None
        self._error: BaseException | None = None
        self._reconnects = 0
        self._open_failures = 0
        self._last_open_error: str | None = None
        self._dropped = 0
        self._callback_errors = 0
        self._processing_errors = 0
        self._connected_once = False

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> SensorLink:
        """Start the reader thread (it opens the port, retrying until it exists)."""
        if self._thread is not None:
            raise RuntimeError("SensorLink already started")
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
        self._thread = threading.Thread(
            target=self._main, name="jaiabot-sensors-reader", daemon=True
        )
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the reader, close the port and the recorder.

        Raises:
            LinkFailure: if the reader thread had died on an exception.
        """
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout)
        self.check()

    def __enter__(self) -> SensorLink:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def check(self) -> None:
        """Raise :class:`LinkFailure` if the reader thread died."""
        if self._error is not None:
            raise LinkFailure(f"reader thread failed: {self._error!r}") from self._error

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ supervisor API

    def get(self, timeout: float | None = None) -> Item:
        """The next event or reading; raises ``queue.Empty`` after ``timeout``."""
        if self._queue is None:
            raise RuntimeError("queue disabled (queue_size=0)")
        return self._queue.get(timeout=timeout)

    def items(self, timeout: float = 0.1) -> Iterator[Item]:
        """Events and readings as they come, until the link stops."""
        while True:
            try:
                yield self.get(timeout)
            except queue.Empty:
                self.check()
                if not self.alive and self._thread is not None:
                    return

    def health(self) -> LinkHealth:
        """A snapshot of the link, the port and every sensor."""
        now = self._clock()
        with self._lock:
            engine = self._engine.health(now)
        return LinkHealth(
            engine=engine,
            port=self.port,
            connected=self._serial is not None,
            reconnects=self._reconnects,
            open_failures=self._open_failures,
            last_open_error=self._last_open_error,
            items_dropped=self._dropped,
            callback_errors=self._callback_errors,
            processing_errors=self._processing_errors,
            queue_size=self._queue.qsize() if self._queue is not None else 0,
            reader_alive=self.alive,
            error=repr(self._error) if self._error is not None else None,
        )

    @property
    def host_state(self) -> HostState:
        with self._lock:
            return self._engine.host_state

    def calibrate(self, calibration_type: int, value: float | None = None) -> None:
        """See :meth:`Engine.calibrate`; raises :class:`~jaiabot_sensors.engine.CommandRefused`."""
        self._command("calibrate", calibration_type, value)

    def compensate(self, compensation_type: int, value: float) -> None:
        """See :meth:`Engine.compensate`."""
        self._command("compensate", compensation_type, value)

    def request_metadata(self) -> None:
        """See :meth:`Engine.request_metadata`."""
        self._command("request_metadata")

    def enter_bootloader(self, confirm: str) -> None:
        """See :meth:`Engine.enter_bootloader`: erases the board's application."""
        self._command("enter_bootloader", confirm)

    def _command(self, method: str, *args: bool | int | float | str | None) -> None:
        with self._lock:
            getattr(self._engine, method)(*args)
            if self._recorder is not None:
                # After it returned: a refused command changed nothing.
                from jaiabot_sensors.capture import encode_call

                self._record("call", self._clock(), self._wall(), encode_call(method, *args))
        self._wake()

    def call(self, fn: Callable[[Engine], Any]) -> Any:
        """Run ``fn(engine)`` under the reader's lock (for views not wrapped here)."""
        with self._lock:
            return fn(self._engine)

    # ------------------------------------------------------------------ reader thread

    def _wake(self) -> None:
        port = self._serial
        if port is not None:
            with contextlib.suppress(Exception):
                port.cancel_read()

    def _main(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # reaches the caller through check()/stop()
            self._error = exc
            _log.exception("reader_failed")
        finally:
            self._close(notify=True)
            if self._recorder is not None:
                with contextlib.suppress(Exception):
                    self._recorder.close()

    def _run(self) -> None:
        delay = self._backoff[0]
        while not self._stop.is_set():
            if self._serial is None:
                if self._engine.host_state is HostState.BOOTLOADER:
                    # The board erased its application: nothing to reconnect to.
                    self._stop.wait(READ_TIMEOUT)
                    continue
                if not self._open():
                    self._stop.wait(delay)
                    delay = min(delay * 2, self._backoff[1])
                    continue
                delay = self._backoff[0]
            port = self._serial
            assert port is not None
            try:
                timeout = self._read_timeout()
                if port.timeout != timeout:
                    port.timeout = timeout
                data = port.read(1)
                if data:
                    waiting = port.in_waiting
                    if waiting:
                        data += port.read(waiting)
            except (serial.SerialException, OSError) as exc:  # unplug; OSError: pyserial #401
                _log.warning("port_lost", port=self.port, error=str(exc))
                self._close(notify=True)
                continue
            now = self._clock()
            wall = self._wall()
            with self._lock:
                # Every engine input is recorded under the engine's lock, with
                # the `now` it is given, so a capture replays exactly
                # (specs/capture.md §3).
                if data:
                    self._record("rx", now, wall, data)
                    events = self._engine.receive_data(data, now)
                else:
                    self._record("tick", now, wall)
                    events = self._engine.tick(now)
                out = self._engine.data_to_send()
                if out:
                    self._record("tx", now, wall, out)
            written = self._write(port, out)
            self._dispatch(events, wall)  # before the close: what was read is delivered
            if not written:
                self._close(notify=True)

    def _write(self, port: serial.Serial, out: bytes) -> bool:
        """Write ``out`` (if any); False if the port is gone (the caller closes it)."""
        if not out:
            return True
        try:
            port.write(out)
        except (serial.SerialException, OSError) as exc:
            _log.warning("port_lost", port=self.port, error=str(exc))
            return False
        return True

    def _record(self, kind: str, now: float, wall: float, data: bytes = b"") -> None:
        if self._recorder is not None:
            self._recorder.record(kind, now, wall, data)

    def _read_timeout(self) -> float:
        # Block until the engine's next deadline (a command from the supervisor
        # wakes the read at once through cancel_read): an idle or silent link
        # wakes about once a second, a busy one as its data arrives.
        with self._lock:
            deadline = self._engine.next_deadline()
        if deadline is None:
            return _TIMEOUT_STEPS[-1]
        wait = deadline - self._clock()
        for step in _TIMEOUT_STEPS:
            if wait <= step:
                return step
        return _TIMEOUT_STEPS[-1]

    def _open(self) -> bool:
        try:
            port = serial.Serial(
                self.port,
                self.baudrate,
                timeout=READ_TIMEOUT,
                write_timeout=1.0,
                exclusive=True,  # a second reader would corrupt the framing
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            self._open_failures += 1
            message = str(exc)
            if message != self._last_open_error:
                _log.warning("port_open_failed", port=self.port, error=message)
            self._last_open_error = message
            return False
        now = self._clock()
        if self._connected_once:
            self._reconnects += 1
        self._connected_once = True
        self._last_open_error = None
        _log.info("port_open", port=self.port)
        wall = self._wall()
        with self._lock:
            self._serial = port
            self._record("open", now, wall)
            events = self._engine.connection_made(now)
            out = self._engine.data_to_send()
            if out:
                self._record("tx", now, wall, out)
        written = self._write(port, out)
        self._dispatch(events, wall)
        if not written:
            self._close(notify=True)
        return True

    def _close(self, *, notify: bool) -> None:
        port = self._serial
        if port is None:
            return
        with contextlib.suppress(Exception):
            port.close()
        now = self._clock()
        wall = self._wall()
        with self._lock:
            self._serial = None
            events: list[Event] = []
            if notify:
                self._record("close", now, wall)
                events = self._engine.connection_lost(now)
        self._dispatch(events, wall)

    def _dispatch(self, events: list[Event], wall: float) -> None:
        for event in events:
            self._deliver(event)
            if self._processor is not None and isinstance(event, BoardReset):
                self._processor.reset()
            if self._processor is not None and isinstance(event, Sample):
                try:
                    reading = self._processor.process(event, wall)
                except Exception:
                    # One bad sample must not take the link down; it is counted
                    # and logged with its traceback.
                    self._processing_errors += 1
                    _log.exception("processing_failed", sensor=str(event.key))
                    continue
                self._deliver(reading)

    def _deliver(self, item: Item) -> None:
        if self._on_item is not None:
            try:
                self._on_item(item)
            except Exception:
                self._callback_errors += 1
                _log.exception("callback_failed")
        if self._queue is not None:
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                self._dropped += 1
