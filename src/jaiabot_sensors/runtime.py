"""The serial runtime: drives the sans-I/O engine over a real port with pyserial.

One reader thread owns the port. It blocks in ``read`` with a short timeout
(no busy polling: an idle link costs a few wake-ups a second), feeds what it
reads and the monotonic time to the :class:`~jaiabot_sensors.engine.Engine`,
writes what the engine paces out, and hands events and readings to the
supervisor through a bounded queue and/or a callback. The supervisor's calls
(commands, health) take a lock shared with the reader; a command wakes the
reader (``cancel_read``, or the end of its pause) so it goes out at once.

The cost of a link is its wake-ups, not its parsing (bench/cpu_table.py): a
frame costs a few µs to decode, a wake-up with its reads and hand-offs ten
times that. So the reader works per read, not per frame: after a read that
brought data it pauses ``batch_window`` seconds (woken early by a command or
:meth:`SensorLink.stop`), then takes everything that arrived meanwhile in one
read, one engine call and one hand-off to the queue, however many frames it
holds. The price is latency: a reading waits up to ``batch_window`` longer.

The queue is bounded in items. When it is full, readings (samples, processed
readings) and per-frame noise (rejected frames, requests sent) make room,
oldest first by default (``queue_policy``); state changes, announcements and
board resets are kept, so a slow consumer still sees an unplug and the
reconnect. Only a queue holding nothing but those loses its oldest ones
(counted in ``LinkHealth.events_dropped``).

Opening the port can fail for good (a typo in the path, a directory, a file
that is not a tty, no permission, a port held by another program) or for a
while (the device is being re-plugged, busy, an I/O error): each failure is
classified as a :class:`PortError`, logged once per cause, kept in
:class:`LinkHealth`, and retried with backoff, at the longest delay for a
permanent one (it may still be fixed by hand: a udev rule, a chmod).

On an unplug pyserial raises ``SerialException`` or a bare ``OSError``
(``in_waiting``, specs/libraries.md §3); both end the connection, the engine is told,
and the reader reopens the path with backoff until it comes back. A framing
glitch never closes the port (the original host did, §6.2 #4).

Nothing here dies silently: an unexpected exception in the reader thread ends
the run, is kept, and is raised again from :meth:`SensorLink.stop` and
:meth:`SensorLink.check`.

The asyncio link (``aio.AsyncSensorLink``, specs/aio.md) shares what is not
about threads, written once here: the queue's drop policy
(:class:`_BoundedItems`), the port-open record (:class:`_PortOpens`), the
hand-off of a read's events (:class:`_Handoff`), the argument checks and the
read timeout.
"""

from __future__ import annotations

import contextlib
import enum
import errno
import math
import queue
import termios
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, Literal, Protocol, TypeAlias, TypeVar

import serial

from jaiabot_sensors._context import Running
from jaiabot_sensors._log import get_logger
from jaiabot_sensors.engine import FULL_READ, Engine, EngineHealth
from jaiabot_sensors.events import (
    BoardReset,
    Event,
    HostState,
    HostStateChanged,
    Sample,
    SensorAnnounced,
    SensorStateChanged,
    UnknownSensor,
    restarts_ticks,
)
from jaiabot_sensors.jsonform import JSON_VERSION
from jaiabot_sensors.settings import EngineSettings
from jaiabot_sensors.wire import DEFAULT_MAX_FRAME_SIZE

if TYPE_CHECKING:
    from jaiabot_sensors.processing import Reading

    #: What the link hands over: an engine event, or the reading its processor
    #: made of a sample (at run time too, through __getattr__ below).
    Item: TypeAlias = Event | Reading

__all__ = [
    "MAX_BAUDRATE",
    "MIN_RECONNECT_DELAY",
    "Item",
    "LinkFailure",
    "LinkHealth",
    "PortError",
    "PortErrorKind",
    "Recorder",
    "SampleProcessor",
    "SensorLink",
    "classify_open_error",
]

_log = get_logger("jaiabot_sensors.runtime")

#: Seconds a read blocks at most while the engine has a deadline soon: the
#: resolution of its timers.
READ_TIMEOUT = 0.1
#: The read timeouts the reader picks from (see _read_timeout): a few fixed
#: values, so that pyserial reconfigures the port (a termios call) rarely.
_TIMEOUT_STEPS = (READ_TIMEOUT, 0.25, 0.5, 1.0)
#: Default pause after a read that brought data (see the module docstring).
#: The board's frames come one by one, ~15 ms apart (each sensor on its own
#: phase), so only a pause of that order gathers several: at 0.2 s the CLI
#: uses about two thirds of a minimal host's CPU, at 0.1 s as much as it
#: (bench/cpu_table.py; README). The engine's timers are in seconds.
BATCH_WINDOW = 0.2
#: Bytes one read takes at most (the rest waits for the next one): a bound,
#: far above the ~6 kB the line carries in a 0.5 s batch window.
_MAX_READ = 65_536
#: A read at least FULL_READ large (engine/clock.py) probably left bytes behind: a
#: tty's line discipline holds 4 kB and refills from the driver only after it
#: is read, so ``in_waiting`` says at most that much. The reader then reads
#: again at once instead of pausing, or a line at full rate (11.5 kB/s, §2.1)
#: fills faster than reads of 4 kB a batch window empty it.
_FULL_READ = FULL_READ
#: The highest baud rate a link accepts: Linux's highest standard rate
#: (B4000000). The board runs at 115200 (§2.1); a rate beyond a C int made
#: pyserial's termios call raise OverflowError in the reader thread.
MAX_BAUDRATE = 4_000_000
#: The shortest first delay between two open attempts (s): a zero delay
#: retried a missing port in a busy loop (100 % CPU, 233 k opens in 5 s).
MIN_RECONNECT_DELAY = 0.01

#: The reasons the engine's events give for a closed port.
CLOSED_BY_HOST = "closed by host"
PORT_LOST = "port lost"
READER_FAILED = "reader failed"

QueuePolicy = Literal["drop_oldest", "drop_newest"]


class LinkFailure(RuntimeError):
    """The reader thread ended on an unexpected exception (its ``__cause__``)."""


class PortErrorKind(enum.Enum):
    """Why the port could not be opened."""

    #: The path does not exist and never did for this link (a typo?).
    NOT_FOUND = "not_found"
    #: The path is a directory.
    IS_DIRECTORY = "is_directory"
    #: The path is not a terminal (a regular file, /dev/null...).
    NOT_A_TTY = "not_a_tty"
    #: No permission to open it (the user is not in the ``dialout`` group?).
    PERMISSION = "permission"
    #: Another program holds the port's exclusive lock.
    LOCKED = "locked"
    #: The device was there and went away (unplugged): it should come back.
    VANISHED = "vanished"
    #: The device is busy (EBUSY) or timed out: try again.
    BUSY = "busy"
    #: An I/O error from the driver (EIO): try again.
    IO = "io"
    #: A setting pyserial refused (e.g. the baud rate).
    SETTINGS = "settings"
    #: Anything else.
    OTHER = "other"


_PERMANENT = frozenset(
    {
        PortErrorKind.NOT_FOUND,
        PortErrorKind.IS_DIRECTORY,
        PortErrorKind.NOT_A_TTY,
        PortErrorKind.PERMISSION,
        PortErrorKind.LOCKED,
        PortErrorKind.SETTINGS,
    }
)

_CAUSES = {
    PortErrorKind.NOT_FOUND: "the port does not exist (check the path)",
    PortErrorKind.IS_DIRECTORY: "the port is a directory, not a serial device",
    PortErrorKind.NOT_A_TTY: "the port is not a serial device (not a tty)",
    PortErrorKind.PERMISSION: "no permission to open the port (the dialout group?)",
    PortErrorKind.LOCKED: "the port is held by another program (exclusive lock)",
    PortErrorKind.VANISHED: "the device went away (unplugged?); waiting for it",
    PortErrorKind.BUSY: "the device is busy; retrying",
    PortErrorKind.IO: "I/O error from the device; retrying",
    PortErrorKind.SETTINGS: "pyserial refused the port settings",
    PortErrorKind.OTHER: "the port could not be opened",
}


@dataclass(frozen=True, slots=True)
class PortError:
    """One failure to open the port, classified.

    Attributes:
        kind: the cause.
        errno: the OS error number, when there is one.
        message: what happened, naming the cause and the port.
        permanent: True when retrying cannot help until someone fixes
            something (the link still retries, at its longest backoff).
    """

    kind: PortErrorKind
    errno: int | None
    message: str
    permanent: bool

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind.value, "permanent": self.permanent, "message": self.message}


def _os_errno(exc: BaseException) -> int | None:
    """The errno of ``exc`` or of the error it was raised from (pyserial
    wraps termios errors, which carry it in ``args[0]``)."""
    seen: BaseException | None = exc
    for _ in range(4):
        if seen is None:
            break
        number = getattr(seen, "errno", None)
        if isinstance(number, int):
            return number
        if isinstance(seen, termios.error) and seen.args and isinstance(seen.args[0], int):
            return int(seen.args[0])
        seen = seen.__cause__ or seen.__context__
    return None


def classify_open_error(exc: BaseException, port: str, *, connected_before: bool) -> PortError:
    """Classify an exception from opening ``port`` (see :class:`PortErrorKind`).

    ``connected_before``: the link had this port open once; a missing path is
    then a device that went away (transient), not a typo (permanent).
    """
    number = _os_errno(exc)
    text = str(exc)
    if isinstance(exc, ValueError):
        kind = PortErrorKind.SETTINGS
    elif number in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
        kind = PortErrorKind.VANISHED if connected_before else PortErrorKind.NOT_FOUND
    elif number == errno.EISDIR:
        kind = PortErrorKind.IS_DIRECTORY
    elif number == errno.ENOTTY or (number is None and "Could not configure port" in text):
        kind = PortErrorKind.NOT_A_TTY
    elif number in (errno.EACCES, errno.EPERM):
        kind = PortErrorKind.PERMISSION
    elif number in (errno.EAGAIN, errno.EWOULDBLOCK) and "lock" in text.lower():
        kind = PortErrorKind.LOCKED
    elif number in (errno.EBUSY, errno.EAGAIN, errno.ETIMEDOUT, errno.EINTR):
        kind = PortErrorKind.BUSY
    elif number == errno.EIO:
        kind = PortErrorKind.IO
    else:
        kind = PortErrorKind.OTHER
    return PortError(
        kind=kind,
        errno=number,
        message=f"{port}: {_CAUSES[kind]} ({text})",
        permanent=kind in _PERMANENT,
    )


class SampleProcessor(Protocol):
    """Turns a raw :class:`Sample` into a processed reading (see ``processing``)."""

    def process(self, sample: Sample, host_time: float) -> Reading: ...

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
    #: The last open failure, classified; None once the port is open.
    port_error: PortError | None
    #: Readings and per-frame events the full queue dropped (queue_policy).
    items_dropped: int
    #: State events dropped: only when the queue held nothing else.
    events_dropped: int
    callback_errors: int
    processing_errors: int
    queue_size: int
    reader_alive: bool
    error: str | None

    def to_json(self) -> dict[str, Any]:
        """The health line (``specs/json.md`` §6): the link's and the engine's counters."""
        engine = self.engine.to_json()
        sensors = engine.pop("sensors")
        return {
            "event": "health",
            "v": JSON_VERSION,
            **engine,
            "connected": self.connected,
            "port": self.port,
            "reconnects": self.reconnects,
            "open_failures": self.open_failures,
            "last_open_error": self.last_open_error,
            "port_error": self.port_error.to_json() if self.port_error is not None else None,
            "items_dropped": self.items_dropped,
            "events_dropped": self.events_dropped,
            "processing_errors": self.processing_errors,
            "callback_errors": self.callback_errors,
            "reader_alive": self.reader_alive,
            "sensors": sensors,
        }


_T = TypeVar("_T")


def __getattr__(name: str) -> Any:
    # Item as a real union (isinstance works) needs the drivers' Reading: it is
    # built when asked for, so that a link without a processor never loads them.
    if name == "Item":
        from jaiabot_sensors.processing import Reading

        item = globals()["Item"] = Event | Reading
        return item
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: Events a full queue keeps: what a supervisor needs to follow the link's
#: state (an unplug, the reconnect, a reset). Everything else (samples,
#: readings, rejected frames, requests sent) can be dropped.
_KEPT = (HostStateChanged, SensorStateChanged, SensorAnnounced, BoardReset, UnknownSensor)


class _BoundedItems(Generic[_T]):
    """A bounded FIFO of items, filled one batch (one read) at a time; no locking.

    The drop policy of both links' queues (the threaded :class:`_ItemQueue`
    and the asyncio one in ``aio.py``), written once. Bounded in items. Over
    the bound, droppable items go first (the oldest with ``drop_oldest``;
    with ``drop_newest`` the batch coming in loses its own, and a kept event
    of that batch that still finds no room takes the place of the oldest
    queued reading: state events always get room before readings keep
    theirs), then, if only kept events remain, the oldest of those. Kept
    events found while dropping move to ``_head``: they are older than
    anything left in ``_items``, so the order the consumer sees stays the
    order of events, and no item is scanned twice.
    """

    __slots__ = ("_head", "_items", "_maxsize", "_policy", "dropped", "events_dropped")

    def __init__(self, maxsize: int, policy: QueuePolicy) -> None:
        self._maxsize = maxsize
        self._policy = policy
        self._head: deque[_T] = deque()
        self._items: deque[_T] = deque()
        self.dropped = 0
        self.events_dropped = 0

    def put_batch(self, batch: list[_T]) -> None:
        size = len(self._head) + len(self._items)
        if self._policy == "drop_newest" and size + len(batch) > self._maxsize:
            room = self._maxsize - size
            kept: list[_T] = []
            for item in batch:
                if room > 0:
                    kept.append(item)
                    room -= 1
                elif isinstance(item, _KEPT):
                    kept.append(item)
                else:
                    self.dropped += 1
            batch = kept
        self._items.extend(batch)
        excess = len(self._head) + len(self._items) - self._maxsize
        if excess > 0:
            self._make_room(excess)

    def _make_room(self, excess: int) -> None:
        items, head = self._items, self._head
        while excess > 0 and items:
            item = items.popleft()
            if isinstance(item, _KEPT):
                head.append(item)
            else:
                self.dropped += 1
                excess -= 1
        while excess > 0 and head:
            head.popleft()
            self.events_dropped += 1
            excess -= 1

    def __len__(self) -> int:
        return len(self._head) + len(self._items)

    def take_one(self) -> _T:
        """The oldest item (the caller checked there is one)."""
        return self._head.popleft() if self._head else self._items.popleft()

    def take_all(self) -> list[_T]:
        """Every item, oldest first."""
        batch = [*self._head, *self._items]
        self._head.clear()
        self._items.clear()
        return batch


class _ItemQueue(Generic[_T]):
    """:class:`_BoundedItems` shared between the reader thread and its consumers."""

    def __init__(self, maxsize: int, policy: QueuePolicy) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._buffer: _BoundedItems[_T] = _BoundedItems(maxsize, policy)
        #: Set when the reader has ended: nothing more will come.
        self.closed = False

    @property
    def dropped(self) -> int:
        return self._buffer.dropped

    @property
    def events_dropped(self) -> int:
        return self._buffer.events_dropped

    def put_batch(self, batch: list[_T]) -> None:
        with self._cond:
            self._buffer.put_batch(batch)
            self._cond.notify()

    def close(self) -> None:
        """No more items will come: wake every waiting consumer."""
        with self._cond:
            self.closed = True
            self._cond.notify_all()

    def _wait(self, timeout: float | None) -> None:
        # Once closed, an empty queue stays empty: no point in waiting.
        self._cond.wait_for(lambda: len(self._buffer) > 0 or self.closed, timeout)
        if not self._buffer:
            raise queue.Empty

    def get(self, timeout: float | None) -> _T:
        with self._cond:
            self._wait(timeout)
            return self._buffer.take_one()

    def get_batch(self, timeout: float | None) -> list[_T]:
        with self._cond:
            self._wait(timeout)
            return self._buffer.take_all()

    def qsize(self) -> int:
        with self._cond:
            return len(self._buffer)


def _check_port(port: object) -> None:
    if not isinstance(port, str):
        raise TypeError(f"port must be a device path (str): {port!r}")
    if not port or "\0" in port:
        raise ValueError(f"port must be a non-empty device path without NUL: {port!r}")


def _check_backoff(backoff: object) -> tuple[float, float]:
    if not isinstance(backoff, tuple | list) or len(backoff) != 2:
        raise TypeError(f"reconnect_backoff must be (first, max) seconds: {backoff!r}")
    first, most = backoff
    for v in (first, most):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise TypeError(f"reconnect_backoff must be two finite numbers: {backoff!r}")
    if not MIN_RECONNECT_DELAY <= first <= most:
        raise ValueError(
            f"reconnect_backoff must be (first, max) with {MIN_RECONNECT_DELAY} <= first <= max: "
            f"{backoff!r}"
        )
    return (float(first), float(most))


def _check_link_args(
    port: object,
    baudrate: object,
    *,
    queue_size: int,
    queue_policy: str,
    batch_window: float,
    reconnect_backoff: object,
) -> tuple[float, float]:
    """Refuse a link's bad arguments before anything runs; the checked backoff."""
    if queue_policy not in ("drop_oldest", "drop_newest"):
        raise ValueError(f"queue_policy must be 'drop_oldest' or 'drop_newest': {queue_policy!r}")
    if not 0 <= batch_window <= 1.0:
        raise ValueError(f"batch_window must be between 0 and 1 s: {batch_window!r}")
    if queue_size < 0:
        raise ValueError(f"queue_size must be >= 0: {queue_size!r}")
    _check_port(port)
    if isinstance(baudrate, bool) or not isinstance(baudrate, int):
        raise TypeError(f"baudrate must be an integer: {baudrate!r}")
    if not 1 <= baudrate <= MAX_BAUDRATE:
        raise ValueError(f"baudrate must be 1..{MAX_BAUDRATE}: {baudrate!r}")
    return _check_backoff(reconnect_backoff)


def _read_timeout(deadline: float | None, now: float) -> float:
    """How long a wait for data may last: until the engine's next deadline,
    rounded up to one of a few steps (see _TIMEOUT_STEPS); an idle or silent
    link wakes about once a second, a busy one as its data arrives."""
    if deadline is None:
        return _TIMEOUT_STEPS[-1]
    wait = deadline - now
    for step in _TIMEOUT_STEPS:
        if wait <= step:
            return step
    return _TIMEOUT_STEPS[-1]


def _open_serial(port: str, baudrate: int) -> serial.Serial:
    """The port, opened as both links open it."""
    return serial.Serial(
        port,
        baudrate,
        timeout=READ_TIMEOUT,
        write_timeout=1.0,
        exclusive=True,  # a second reader would corrupt the framing
    )


class _PortOpens:
    """A link's record of opening its port: failures classified and logged
    once per cause, the reconnects, the last error (what :class:`LinkHealth`
    reports)."""

    __slots__ = (
        "connected_once",
        "last_open_error",
        "open_failures",
        "port",
        "port_error",
        "reconnects",
    )

    def __init__(self, port: str) -> None:
        self.port = port
        self.connected_once = False
        self.reconnects = 0
        self.open_failures = 0
        self.last_open_error: str | None = None
        self.port_error: PortError | None = None

    def failed(self, exc: BaseException) -> PortError:
        """Opening failed on ``exc``: classify it, count it, log a new cause."""
        error = classify_open_error(exc, self.port, connected_before=self.connected_once)
        self.open_failures += 1
        previous = self.port_error
        if previous is None or (previous.kind, previous.errno) != (error.kind, error.errno):
            # Once per cause, not once per retry.
            _log.warning(
                "port_open_failed",
                port=self.port,
                cause=error.kind.value,
                permanent=error.permanent,
                error=error.message,
            )
        self.last_open_error = str(exc)
        self.port_error = error
        return error

    def opened(self) -> None:
        if self.connected_once:
            self.reconnects += 1
        self.connected_once = True
        self.last_open_error = None
        self.port_error = None
        _log.info("port_open", port=self.port)

    def lost_at_first_write(self) -> PortError:
        """Opened, then lost at its first write: a transient cause to back off on."""
        return PortError(
            PortErrorKind.VANISHED, None, f"{self.port}: lost at its first write", False
        )


class _Handoff:
    """Hands one read's events, with the readings the processor made of their
    samples, to the callback and the queue: one batch per read."""

    __slots__ = ("callback_errors", "on_item", "processing_errors", "processor", "put")

    def __init__(
        self,
        processor: SampleProcessor | None,
        on_item: Callable[[Item], None] | None,
        put: Callable[[list[Item]], None] | None,
    ) -> None:
        self.processor = processor
        self.on_item = on_item
        self.put = put
        self.processing_errors = 0
        self.callback_errors = 0

    def __call__(self, events: list[Event], wall: float) -> None:
        if not events:
            return
        processor = self.processor
        batch: list[Item] = []
        for event in events:
            batch.append(event)
            if processor is None:
                continue
            if isinstance(event, Sample):
                try:
                    batch.append(processor.process(event, wall))
                except Exception:
                    # One bad sample must not take the link down; it is counted
                    # and logged with its traceback.
                    self.processing_errors += 1
                    _log.exception("processing_failed", sensor=str(event.key))
            elif restarts_ticks(event):
                processor.reset()
        if self.on_item is not None:
            for item in batch:
                try:
                    self.on_item(item)
                except Exception:
                    self.callback_errors += 1
                    _log.exception("callback_failed")
        if self.put is not None:
            self.put(batch)


class SensorLink(Running):
    """The board link for a supervisor: start, stop, read events, send commands.

    A link runs once: :meth:`start`, then :meth:`stop`. A stopped link cannot
    be restarted (its engine, recorder and queue belong to that run); create
    a new one.

    Args:
        port: serial device path (e.g. ``/dev/bio-payload``).
        baudrate: 115200 on the real board (§2.1); 1..:data:`MAX_BAUDRATE`.
        settings: engine settings.
        processor: turns each :class:`Sample` into a reading delivered beside
            (after) the sample event; None delivers samples only.
        on_item: called in the reader thread with every event and reading;
            keep it quick. An exception in it is logged and counted, it does
            not stop the link.
        queue_size: bound, in items, of the queue read by :meth:`get`,
            :meth:`get_batch` and :meth:`items` (the reader never blocks on
            it). 0 disables the queue (callback only).
        queue_policy: which items a full queue drops to make room:
            ``"drop_oldest"`` (the oldest readings, so the consumer catches
            up with the present) or ``"drop_newest"`` (the readings coming
            in). Either way, state changes, announcements and board resets
            are kept; all drops are counted in :meth:`health`.
        batch_window: seconds the reader pauses after a read that brought
            data, to take what arrives meanwhile in one batch (one wake-up,
            one engine call, one hand-off). Each reading waits up to this
            long more, and its ``now``/``host_time`` is that of the read;
            0 reads each frame as it comes (lowest latency, most CPU).
        reconnect_backoff: first and maximum delay between open attempts
            (a permanent :class:`PortError` waits the maximum); finite, with
            :data:`MIN_RECONNECT_DELAY` <= first <= max.
        recorder: receives every byte read and written (capture/replay).
        clock, wall_clock: time sources (monotonic for the engine, wall time
            for readings' ``host_time``).
        max_frame_size: bound of the frame decoder (see ``wire.FrameDecoder``).

    Raises:
        TypeError: an argument of the wrong type (a port that is not a str).
        ValueError: an argument out of range; nothing is opened or started.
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
        recorder: Recorder | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        max_frame_size: int = DEFAULT_MAX_FRAME_SIZE,
    ) -> None:
        reconnect_backoff = _check_link_args(
            port,
            baudrate,
            queue_size=queue_size,
            queue_policy=queue_policy,
            batch_window=batch_window,
            reconnect_backoff=reconnect_backoff,
        )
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
        self._queue: _ItemQueue[Item] | None = (
            _ItemQueue(queue_size, queue_policy) if queue_size > 0 else None
        )
        self._batch_window = batch_window
        self._backoff = reconnect_backoff
        self._recorder = recorder
        self._lock = threading.Lock()
        self._stop = threading.Event()
        #: Ends the reader's pause early: set by a command and by stop().
        self._wakeup = threading.Event()
        self._thread: threading.Thread | None = None
        self._serial: serial.Serial | None = None
        self._error: BaseException | None = None
        self._opens = _PortOpens(port)
        self._handoff = _Handoff(
            processor, on_item, self._queue.put_batch if self._queue is not None else None
        )

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> SensorLink:
        """Start the reader thread (it opens the port, retrying until it exists).

        Raises:
            RuntimeError: the link is running, or was stopped (a stopped
                link cannot be restarted; create a new one).
        """
        if self._stop.is_set():
            raise RuntimeError("a stopped SensorLink cannot be restarted; create a new one")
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

        The engine is told the host closed the port: its state events give
        the reason ``"closed by host"``, not ``"port lost"``. Calling it again
        is harmless.

        Raises:
            LinkFailure: if the reader thread had died on an exception.
        """
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout)
        elif self._queue is not None:
            self._queue.close()  # never started: items() must end all the same
        self.check()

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
        return self._items_queue().get(timeout)

    def get_batch(self, timeout: float | None = None) -> list[Item]:
        """Every queued event and reading, oldest first (at least one).

        One call per read of the port rather than one per item: the cheap
        way to keep up. Raises ``queue.Empty`` after ``timeout``.
        """
        return self._items_queue().get_batch(timeout)

    def items(self, timeout: float | None = None) -> Iterator[Item]:
        """Events and readings as they come, until the link stops.

        Waits without polling: the reader wakes it with each batch and when
        it ends. ``timeout`` (seconds) only bounds each wait.

        Raises:
            LinkFailure: the reader thread died (after what it delivered).
        """
        q = self._items_queue()
        while True:
            try:
                batch = q.get_batch(timeout)
            except queue.Empty:
                if q.closed:
                    self.check()
                    return
                continue
            yield from batch

    def _items_queue(self) -> _ItemQueue[Item]:
        if self._queue is None:
            raise RuntimeError("queue disabled (queue_size=0)")
        return self._queue

    def health(self) -> LinkHealth:
        """A snapshot of the link, the port and every sensor."""
        now = self._clock()
        with self._lock:
            engine = self._engine.health(now)
        q = self._queue
        return LinkHealth(
            engine=engine,
            port=self.port,
            connected=self._serial is not None,
            reconnects=self._opens.reconnects,
            open_failures=self._opens.open_failures,
            last_open_error=self._opens.last_open_error,
            port_error=self._opens.port_error,
            items_dropped=q.dropped if q is not None else 0,
            events_dropped=q.events_dropped if q is not None else 0,
            callback_errors=self._handoff.callback_errors,
            processing_errors=self._handoff.processing_errors,
            queue_size=q.qsize() if q is not None else 0,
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
        self._wakeup.set()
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
            try:
                self._close(READER_FAILED if self._error is not None else CLOSED_BY_HOST)
            except BaseException as exc:  # the engine failed on the close: still reported
                if self._error is None:
                    self._error = exc
                _log.exception("reader_failed")
            if self._recorder is not None:
                with contextlib.suppress(Exception):
                    self._recorder.close()
            if self._queue is not None:
                self._queue.close()  # ends items() once it has drained the queue

    def _run(self) -> None:
        delay = self._backoff[0]
        while not self._stop.is_set():
            if self._serial is None:
                if self._engine.host_state is HostState.BOOTLOADER:
                    # The board erased its application: nothing to reconnect to.
                    self._stop.wait(READ_TIMEOUT)
                    continue
                error = self._open()
                if error is not None:
                    # A permanent cause waits the longest: someone has to fix it.
                    self._stop.wait(self._backoff[1] if error.permanent else delay)
                    delay = min(delay * 2, self._backoff[1])
                    continue
                delay = self._backoff[0]
            port = self._serial
            assert port is not None
            try:
                data = self._read(port)
            except (serial.SerialException, OSError) as exc:  # unplug; OSError: pyserial #401
                _log.warning("port_lost", port=self.port, error=str(exc))
                self._close(PORT_LOST)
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
                self._close(PORT_LOST)
            elif data and self._batch_window > 0 and len(data) < _FULL_READ:
                # Let the rest of the burst arrive: the next read takes it all.
                self._wakeup.wait(self._batch_window)
                self._wakeup.clear()

    def _read(self, port: serial.Serial) -> bytes:
        """What the port has (up to _MAX_READ); if nothing, block until a byte,
        a deadline or a wake."""
        waiting = port.in_waiting
        data = bytearray()
        if not waiting:
            timeout = self._read_timeout()
            if port.timeout != timeout:
                port.timeout = timeout
            data += port.read(1)
            if not data:
                return b""
            waiting = port.in_waiting
        # Until the port says it has no more: a tty hands over at most its
        # line discipline's 4 kB at a time (see _FULL_READ).
        while waiting and len(data) < _MAX_READ:
            data += port.read(min(waiting, _MAX_READ - len(data)))
            waiting = port.in_waiting
        return bytes(data)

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
        # A command from the supervisor wakes the read at once (cancel_read).
        with self._lock:
            deadline = self._engine.next_deadline()
        return _read_timeout(deadline, self._clock())

    def _open(self) -> PortError | None:
        """Open the port and tell the engine; the classified error if it failed
        (or if the port was lost at its first write)."""
        try:
            port = _open_serial(self.port, self.baudrate)
        except (serial.SerialException, OSError, ValueError) as exc:
            return self._opens.failed(exc)
        now = self._clock()
        self._opens.opened()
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
            # Opened, then lost at its first write (the device vanished right
            # after the open): port lost, and a transient cause to back off on.
            self._close(PORT_LOST)
            return self._opens.lost_at_first_write()
        return None

    def _close(self, reason: str) -> None:
        port = self._serial
        if port is None:
            return
        with contextlib.suppress(Exception):
            port.close()
        now = self._clock()
        wall = self._wall()
        with self._lock:
            self._serial = None
            # A lost port records no data (the engine's default reason); any
            # other reason is recorded so that replay says the same.
            self._record("close", now, wall, b"" if reason == PORT_LOST else reason.encode())
            events = self._engine.connection_lost(now, reason=reason)
        self._dispatch(events, wall)

    def _dispatch(self, events: list[Event], wall: float) -> None:
        """Hand one read's events (and their readings) over: one batch."""
        self._handoff(events, wall)
