"""Capture files: every byte the link read and wrote, with both clocks, for replay.

A capture is what the runtime saw, in the order the engine saw it: the port
opening and closing, each chunk read (``rx``), each chunk written (``tx``),
each timer call with nothing read (``tick``), each supervisor command
(``call``), and the engine's configuration (``engine``). Each record keeps the
monotonic time the engine was given (``now``) and the wall time, both as exact
IEEE-754 doubles, so :mod:`jaiabot_sensors.replay` feeds a fresh engine the
very same floats and gets the very same events. ``specs/capture.md`` is the
normative description of the format; in short::

    file   := header record*
    header := MAGIC (8 bytes) version (u16 BE) flags (u16 BE, 0) meta
    meta   := length (LEB128) JSON CRC32 (u32 BE)      (version 2; none in version 1)
    record := kind (u8) now (f64 BE) wall (f64 BE) length (LEB128) data CRC32 (u32 BE)

The header's ``meta`` names the session that wrote the file (a random id
shared by all the files one writer rotates through, and the file's index in
it) and the processing settings of the live run, so that ``replay`` neither
mixes in files left by an earlier run nor processes with other settings.

The CRC covers the record from its kind byte to the end of its data, so a
torn or corrupted record is told apart from a good one.

:class:`CaptureWriter` implements the runtime's ``Recorder``: it is bounded
(rotation by size: ``path`` is moved to ``path.<session>.<n>``, only this
run's files are ever renamed or deleted, the oldest of them dropped; a path
that holds anything but an earlier capture is refused), each file
self-contained (its own header, the engine configuration again, and a
``resume`` marker saying whether the port was open), and it never lets a
disk problem reach the link: a write error stops the capture, is logged once
and counted. :func:`read_capture` reads one file; a last record cut short
by a crash is reported (:attr:`CaptureReader.truncated`), not raised.
"""

from __future__ import annotations

import contextlib
import enum
import fcntl
import json
import os
import re
import stat
import struct
import threading
import uuid
import zlib
from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Final, Self

from jaiabot_sensors._context import Closing
from jaiabot_sensors._log import get_logger
from jaiabot_sensors._version import __version__
from jaiabot_sensors.binding import bind, unbind
from jaiabot_sensors.processing.settings import ProcessingSettings
from jaiabot_sensors.settings import EngineSettings
from jaiabot_sensors.wire import DEFAULT_MAX_FRAME_SIZE

__all__ = [
    "CALLS",
    "DEFAULT_BACKUPS",
    "DEFAULT_MAX_BYTES",
    "MAGIC",
    "MAX_RECORD_DATA",
    "MAX_SKIPS_KEPT",
    "READABLE_VERSIONS",
    "VERSION",
    "BadMagic",
    "CaptureError",
    "CaptureMeta",
    "CaptureReader",
    "CaptureStats",
    "CaptureWriter",
    "CorruptCapture",
    "EngineConfig",
    "Record",
    "RecordKind",
    "Skip",
    "TruncatedCapture",
    "Truncation",
    "UnsupportedVersion",
    "capture_files",
    "decode_call",
    "decode_engine_config",
    "decode_processing",
    "encode_call",
    "encode_engine_config",
    "encode_processing",
    "read_capture",
    "session_files",
]

_log = get_logger("jaiabot_sensors.capture")

#: First 8 bytes of every capture file. The high byte, CR LF and the SUB
#: (0x1a) catch a file mangled by a text-mode or 7-bit transfer, as PNG's do.
MAGIC: Final = b"\x8aJSC\r\n\x1a\n"
#: The format version this module writes.
VERSION: Final = 2
#: The versions it reads: 1 has no ``meta`` in its header.
READABLE_VERSIONS: Final = frozenset({1, 2})
#: Largest ``meta`` of a header; anything bigger is corruption.
MAX_META = 64 * 1024

#: Rotate when a file would grow past this (a record larger than it still
#: gets a file of its own). 64 MiB holds about 4 h of a P3 board streaming
#: seven sensors at 10 Hz, or about 3 days of an idle link.
DEFAULT_MAX_BYTES: Final = 64 * 1024 * 1024
#: Rotated files kept besides ``path``: at most (1 + 4) x 64 MiB on disk.
DEFAULT_BACKUPS: Final = 4
#: Largest data of one record; anything bigger in a file is corruption.
MAX_RECORD_DATA: Final = 16 * 1024 * 1024
#: The smallest ``max_bytes`` accepted: room for the header, the prologue and records.
_MIN_MAX_BYTES = 4096

_HEADER = struct.Struct(">8sHH")
_HEAD = struct.Struct(">Bdd")
_CRC = struct.Struct(">I")
_MAX_VARINT = 10


class RecordKind(enum.StrEnum):
    """What a record says happened. The values are the ``Recorder`` kind strings."""

    #: The port opened; the engine's ``connection_made(now)``.
    OPEN = "open"
    #: The port closed or vanished; ``connection_lost(now)``. Data: the
    #: reason (UTF-8) when the host closed it itself, e.g. ``closed by host``;
    #: none for a lost port.
    CLOSE = "close"
    #: Bytes read; ``receive_data(data, now)``.
    RX = "rx"
    #: Bytes the engine handed out to be written (``data_to_send()``).
    TX = "tx"
    #: A read timed out with nothing read; ``tick(now)``.
    TICK = "tick"
    #: A supervisor command that the engine accepted (:func:`encode_call`).
    CALL = "call"
    #: The engine's settings, epoch offset and frame bound (:func:`encode_engine_config`).
    ENGINE = "engine"
    #: Written by :class:`CaptureWriter` at the start of a rotated file: the
    #: capture continues from the previous file; data ``b"\x01"`` if the port
    #: was open then, ``b"\x00"`` if not.
    RESUME = "resume"


# The codes are the format; never renumber (specs/capture.md).
_CODE: Final[Mapping[RecordKind, int]] = {
    RecordKind.OPEN: 1,
    RecordKind.CLOSE: 2,
    RecordKind.RX: 3,
    RecordKind.TX: 4,
    RecordKind.TICK: 5,
    RecordKind.CALL: 6,
    RecordKind.ENGINE: 7,
    RecordKind.RESUME: 8,
}
_KIND: Final[Mapping[int, RecordKind]] = {code: kind for kind, code in _CODE.items()}
_WITH_DATA: Final = frozenset(
    {RecordKind.RX, RecordKind.TX, RecordKind.CALL, RecordKind.ENGINE, RecordKind.CLOSE}
)


@dataclass(frozen=True, slots=True)
class Record:
    """One record of a capture.

    ``now`` is the monotonic time the engine was given, ``wall`` the wall
    clock (Unix seconds) read beside it; both exactly as recorded.
    """

    kind: RecordKind
    now: float
    wall: float
    data: bytes = b""


# --------------------------------------------------------------------------- errors


class CaptureError(Exception):
    """A capture file that cannot be read (base of the errors below)."""


class BadMagic(CaptureError):
    """The file does not start with :data:`MAGIC`: not a capture file."""


class UnsupportedVersion(CaptureError):
    """The file is a capture of a format version this module does not read."""

    def __init__(self, path: Path, version: int) -> None:
        readable = ", ".join(str(v) for v in sorted(READABLE_VERSIONS))
        super().__init__(f"{path}: capture format version {version}; this reads {readable}")
        self.version = version


@dataclass(frozen=True, slots=True)
class Truncation:
    """A file that ends inside a record (or its header): a crash while writing.

    ``offset`` is where the incomplete record starts, ``size`` how many of its
    bytes are there, ``records`` how many complete records came before it.
    """

    offset: int
    size: int
    records: int

    def __str__(self) -> str:
        return (
            f"truncated: {self.size} byte(s) of an incomplete record at offset "
            f"{self.offset}, after {self.records} complete record(s)"
        )


class TruncatedCapture(CaptureError):
    """Raised instead of reporting a :class:`Truncation` when reading with ``strict=True``."""

    def __init__(self, path: Path, truncation: Truncation) -> None:
        super().__init__(f"{path}: {truncation}")
        self.truncation = truncation


#: How many :class:`Skip` a reader keeps (it counts them all).
MAX_SKIPS_KEPT: Final = 32


@dataclass(frozen=True, slots=True)
class Skip:
    """A damaged stretch a resyncing reader skipped: ``size`` bytes at ``offset``.

    ``records`` good records came before it; ``reason`` is what was wrong
    with the record that started there.
    """

    offset: int
    size: int
    records: int
    reason: str

    def __str__(self) -> str:
        return (
            f"damaged: skipped {self.size} byte(s) at offset {self.offset}, after "
            f"{self.records} good record(s) ({self.reason})"
        )


class CorruptCapture(CaptureError):
    """A complete record that is not valid (bad CRC, unknown kind, bad length).

    The records before it were good and have been yielded already.
    """

    def __init__(self, path: Path, offset: int, records: int, reason: str) -> None:
        super().__init__(f"{path}: corrupt record at offset {offset} (after {records}): {reason}")
        self.offset = offset
        self.records = records
        self.reason = reason


# --------------------------------------------------------------------------- encoding


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        if n:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _header(meta: bytes) -> bytes:
    return _HEADER.pack(MAGIC, VERSION, 0) + _varint(len(meta)) + meta + _CRC.pack(zlib.crc32(meta))


@dataclass(frozen=True, slots=True)
class CaptureMeta:
    """The ``meta`` of a version-2 file header.

    Attributes:
        session: random id shared by every file of one :class:`CaptureWriter`.
        file: the file's index in its session: 0 for the first, +1 per rotation.
        library_version: the version of this library that wrote it.
        processing: the live run's processing settings (JSON, see
            :func:`decode_processing`), or None when none were given.
        bot: the bot the live run was (``--bot-id``), or None: with
            ``session``, the identity replay gives the run's records again
            (``specs/json.md`` §9).
    """

    session: str
    file: int
    library_version: str
    processing: Mapping[str, Any] | None = None
    bot: int | None = None

    def to_json(self) -> bytes:
        doc = {
            "session": self.session,
            "file": self.file,
            "library_version": self.library_version,
            "processing": self.processing,
            "bot": self.bot,
        }
        return json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()

    @classmethod
    def from_json(cls, data: bytes) -> CaptureMeta:
        """Raises ValueError for data that is not a valid meta."""
        try:
            doc = json.loads(data)
            processing = doc.get("processing")
            if processing is not None and not isinstance(processing, dict):
                raise ValueError("processing is not an object")
            bot = doc.get("bot")  # absent before identities (specs/json.md §9)
            if bot is not None and (not isinstance(bot, int) or isinstance(bot, bool) or bot < 0):
                raise ValueError(f"bot is not an integer >= 0: {bot!r}")
            return cls(
                session=str(doc["session"]),
                file=int(doc["file"]),
                library_version=str(doc.get("library_version", "")),
                processing=processing,
                bot=bot,
            )
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise ValueError(f"bad header meta: {exc}") from exc


def encode_processing(settings: ProcessingSettings) -> dict[str, Any]:
    """Processing settings as JSON values (floats read back bit for bit).

    The settings binder's JSON spelling (:func:`jaiabot_sensors.binding.unbind`):
    a sensor is ``[sensor, instance]``, the ranges are ``[sensor, field, low,
    high]`` rows (``null, null`` for no check). The QC is not written.
    """
    return unbind(settings, form="json")


def decode_processing(doc: Mapping[str, Any]) -> ProcessingSettings:
    """The inverse of :func:`encode_processing`; a field left out takes its default.

    Raises:
        SettingsError: a document that is not valid processing settings (a
            ValueError; its key is ``processing.<field>``).
    """
    return bind(ProcessingSettings, doc, key="processing", form="json")


def _encode_record(kind: RecordKind, now: float, wall: float, data: bytes) -> bytes:
    body = _HEAD.pack(_CODE[kind], now, wall) + _varint(len(data)) + data
    return body + _CRC.pack(zlib.crc32(body))


def _check_record(kind: str, now: float, wall: float, data: bytes) -> RecordKind:
    try:
        k = RecordKind(kind)
    except ValueError:
        raise ValueError(f"unknown capture record kind {kind!r}") from None
    if not isinstance(data, bytes | bytearray | memoryview):
        raise TypeError(f"record data must be bytes, got {type(data).__name__}")
    if data and k not in _WITH_DATA:
        raise ValueError(f"a {k.value!r} record carries no data")
    if len(data) > MAX_RECORD_DATA:
        raise ValueError(f"record data of {len(data)} bytes exceeds {MAX_RECORD_DATA}")
    if not isinstance(now, int | float) or not isinstance(wall, int | float):
        raise TypeError("now and wall must be numbers")
    return k


# --------------------------------------------------------------------------- engine config


@dataclass(frozen=True, slots=True)
class EngineConfig:
    """What an ``engine`` record holds: enough to build the same :class:`Engine`.

    ``Engine(settings, epoch_offset=epoch_offset, max_frame_size=max_frame_size)``.
    """

    settings: EngineSettings
    epoch_offset: float
    max_frame_size: int
    library_version: str = __version__


def encode_engine_config(
    settings: EngineSettings | None = None,
    *,
    epoch_offset: float = 0.0,
    max_frame_size: int = DEFAULT_MAX_FRAME_SIZE,
) -> bytes:
    """The data of an ``engine`` record: the arguments the runtime built its engine with.

    JSON, with floats written by ``repr`` so that they read back bit for bit.

    Raises:
        TypeError: if ``settings`` holds a value this format cannot encode.
    """
    doc = {
        "library_version": __version__,
        "settings": unbind(settings if settings is not None else EngineSettings(), form="json"),
        "epoch_offset": float(epoch_offset),
        "max_frame_size": int(max_frame_size),
    }
    return json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()


def decode_engine_config(data: bytes) -> EngineConfig:
    """Parse the data of an ``engine`` record.

    Raises:
        ValueError: if it is not a valid engine configuration.
    """
    try:
        doc = json.loads(bytes(data))
        return EngineConfig(
            settings=bind(EngineSettings, doc["settings"], key="settings", form="json"),
            epoch_offset=float(doc["epoch_offset"]),
            max_frame_size=int(doc["max_frame_size"]),
            library_version=str(doc.get("library_version", "")),
        )
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise ValueError(f"bad engine record: {exc}") from exc


#: The engine commands a ``call`` record may name, and so replay may make.
CALLS: Final = frozenset({"request_metadata", "calibrate", "compensate", "enter_bootloader"})

_Arg = bool | int | float | str | None


def encode_call(method: str, *args: _Arg) -> bytes:
    """The data of a ``call`` record: an engine command and its arguments.

    Record it after the command returned (a refused command changes nothing).

    Raises:
        ValueError: for a method not in :data:`CALLS`.
        TypeError: for an argument that is not a JSON scalar.
    """
    if method not in CALLS:
        raise ValueError(f"{method!r} is not a recordable engine call ({', '.join(sorted(CALLS))})")
    for arg in args:
        if not isinstance(arg, bool | int | float | str | type(None)):
            raise TypeError(f"call argument {arg!r} is not a JSON scalar")
    return json.dumps({"method": method, "args": list(args)}, separators=(",", ":")).encode()


def decode_call(data: bytes) -> tuple[str, tuple[_Arg, ...]]:
    """Parse the data of a ``call`` record: ``(method, args)``.

    Raises:
        ValueError: if it is not a valid call.
    """
    try:
        doc = json.loads(bytes(data))
        method = doc["method"]
        args = tuple(doc["args"])
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"bad call record: {exc}") from exc
    if method not in CALLS:
        raise ValueError(f"bad call record: {method!r} is not a recordable engine call")
    return method, args


# --------------------------------------------------------------------------- writer


@dataclass(frozen=True, slots=True)
class CaptureStats:
    """A snapshot of a :class:`CaptureWriter`'s counters."""

    path: Path
    records: int
    bytes_written: int
    rotations: int
    #: Records not written: after :meth:`CaptureWriter.close`, or after a write error.
    records_dropped: int
    error: str | None


class CaptureWriter(Closing):
    """Writes a capture, rotating by size; a ``Recorder`` for :class:`SensorLink`.

    Files are ``path`` (the newest) and ``path.<session>.<n>`` (file ``n`` of
    this writer's session, at most ``backups`` of them; specs/capture.md §4);
    each starts with its own header. A rotated file starts with the
    last ``engine`` record again and a ``resume`` record, so that it can be read
    and replayed alone (replay then knows it starts mid-session). A capture
    already at ``path`` when the writer opens is moved to its own rotated name,
    not overwritten; anything else at ``path`` (a device, a symbolic link, a
    directory, a file that is not a capture, a capture another writer holds)
    is refused with :class:`FileExistsError` and left untouched.

    Records reach the OS at least every ``flush_interval`` seconds of record
    time, and at once for ``open``, ``close``, ``call`` and ``engine``; files are
    fsync'ed when rotated and closed. One lock serialises :meth:`record`, so
    the reader thread and a supervisor thread may both record.

    A write error (disk full, card removed) never reaches the caller: it is
    logged once, kept in :meth:`stats`, and the capture stops; the link goes on.

    Args:
        path: the capture file.
        max_bytes: rotate before a file would grow past this.
        backups: rotated files kept; 0 keeps only ``path`` (its old content is
            dropped when it is full).
        flush_interval: seconds (of record ``now``) between flushes.
        processing: the live run's processing settings, kept in every file's
            header for replay (:attr:`CaptureReader.meta`).
        session: the id in every file's header; a random one by default.
        bot: the bot's number in every file's header, or None.

    Raises:
        ValueError: for ``max_bytes`` below 4096, a negative ``backups`` or a
            ``session`` that cannot be part of a file name.
        FileExistsError: ``path`` holds something that is not an earlier capture.
        OSError: if the file cannot be created.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        max_bytes: int = DEFAULT_MAX_BYTES,
        backups: int = DEFAULT_BACKUPS,
        flush_interval: float = 1.0,
        processing: ProcessingSettings | None = None,
        session: str | None = None,
        bot: int | None = None,
    ) -> None:
        if max_bytes < _MIN_MAX_BYTES:
            raise ValueError(f"max_bytes must be >= {_MIN_MAX_BYTES}, got {max_bytes}")
        if backups < 0:
            raise ValueError(f"backups must be >= 0, got {backups}")
        self._path = Path(path)
        self._max = max_bytes
        self._backups = backups
        self._interval = flush_interval
        self._session = session if session is not None else uuid.uuid4().hex
        if not _SESSION_ID.fullmatch(self._session):
            raise ValueError(
                f"session must be 1-64 of [0-9A-Za-z_-] (it names files), got {session!r}"
            )
        self._processing = encode_processing(processing) if processing is not None else None
        self._bot = bot
        self._lock = threading.Lock()
        self._file: IO[bytes] | None = None
        self._size = 0
        self._prologue_size = 0
        self._engine_record: bytes | None = None
        self._connected = False
        self._last_flush: float | None = None
        self._records = 0
        self._bytes = 0
        self._rotations = 0
        self._dropped = 0
        self._error: str | None = None
        self._closed = False
        #: (dev, inode) of the file open at ``path``; the rotated files this
        #: writer made, oldest first, with theirs: the only files it ever
        #: renames or deletes.
        self._ident: tuple[int, int] | None = None
        self._owned: deque[tuple[Path, tuple[int, int]]] = deque()
        self._move_aside()
        self._open(resume=None)

    @property
    def path(self) -> Path:
        return self._path

    @property
    def session(self) -> str:
        """The id in the header of every file this writer writes."""
        return self._session

    def stats(self) -> CaptureStats:
        """The counters as they stand now."""
        with self._lock:
            return CaptureStats(
                path=self._path,
                records=self._records,
                bytes_written=self._bytes,
                rotations=self._rotations,
                records_dropped=self._dropped,
                error=self._error,
            )

    def record(self, kind: str, now: float, wall: float, data: bytes = b"") -> None:
        """Append one record (the runtime's ``Recorder.record``).

        Raises:
            ValueError: for an unknown kind, data on a kind that carries none,
                or data over :data:`MAX_RECORD_DATA` (misuse, not I/O).
            TypeError: for data that is not bytes.
        """
        k = _check_record(kind, now, wall, data)
        if k is RecordKind.RESUME:
            raise ValueError("'resume' records are written by the CaptureWriter itself")
        encoded = _encode_record(k, float(now), float(wall), bytes(data))
        with self._lock:
            if self._file is None:
                self._dropped += 1
                return
            try:
                if self._size + len(encoded) > self._max and self._size > self._prologue_size:
                    self._rotate(now, wall)
                    if self._file is None:  # pragma: no cover - a failed rotation
                        self._dropped += 1
                        return
                self._file.write(encoded)
                self._size += len(encoded)
                self._bytes += len(encoded)
                self._records += 1
                if k is RecordKind.ENGINE:
                    self._engine_record = encoded
                elif k is RecordKind.OPEN:
                    self._connected = True
                elif k is RecordKind.CLOSE:
                    self._connected = False
                if (
                    k in (RecordKind.OPEN, RecordKind.CLOSE, RecordKind.CALL, RecordKind.ENGINE)
                    or self._last_flush is None
                    or not 0 <= now - self._last_flush < self._interval
                ):
                    self._file.flush()
                    self._last_flush = now
            except OSError as exc:
                self._fail(exc)
                self._dropped += 1

    def flush(self) -> None:
        """Push buffered records to the OS now."""
        with self._lock:
            if self._file is not None:
                try:
                    self._file.flush()
                except OSError as exc:
                    self._fail(exc)

    def close(self) -> None:
        """Flush, fsync and close. Later records are dropped (counted). Idempotent."""
        with self._lock:
            self._closed = True
            self._close_file()

    # ------------------------------------------------------------------ internals

    def _open(self, resume: tuple[float, float] | None) -> None:
        # "x": never opened through a link or onto a file someone else made.
        f = open(self._path, "xb", buffering=64 * 1024)  # noqa: SIM115 - kept open across calls
        info = os.fstat(f.fileno())
        self._ident = (info.st_dev, info.st_ino)
        with contextlib.suppress(OSError):  # a second writer on this path sees it in use
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        meta = CaptureMeta(self._session, self._rotations, __version__, self._processing, self._bot)
        prologue = _header(meta.to_json())
        if resume is not None:
            if self._engine_record is not None:
                prologue += self._engine_record
            flag = b"\x01" if self._connected else b"\x00"
            prologue += _encode_record(RecordKind.RESUME, resume[0], resume[1], flag)
        f.write(prologue)
        f.flush()
        self._file = f
        self._size = self._prologue_size = len(prologue)
        self._bytes += len(prologue)

    def _close_file(self) -> None:
        f = self._file
        self._file = None
        if f is None:
            return
        try:
            f.flush()
            os.fsync(f.fileno())
        except OSError as exc:
            self._fail(exc)
        finally:
            with contextlib.suppress(OSError):
                f.close()

    def _move_aside(self) -> None:
        """Move an earlier run's capture at ``path`` to its rotated name; refuse anything else.

        Only a regular file whose version-2 header names a session is moved
        (to ``path.<its session>.<its index>``, the name it would have had if
        its writer had rotated it), and only if no writer holds it. Nothing is
        ever deleted here, and a device, a symbolic link, a directory or a
        file that is not a capture is left as it is: the writer refuses it.
        """
        path = self._path
        try:
            info = os.lstat(path)
        except FileNotFoundError:
            return
        if not stat.S_ISREG(info.st_mode):  # never opened: a device may act on an open
            raise FileExistsError(_refusal(path, f"is {_file_kind(info.st_mode)}"))
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
        with os.fdopen(fd, "rb"):
            now = os.fstat(fd)
            if (now.st_dev, now.st_ino) != (info.st_dev, info.st_ino):
                raise FileExistsError(_refusal(path, "changed while it was checked"))
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise FileExistsError(
                    f"{path}: another run is writing this capture; give another path"
                ) from None
            except OSError:
                pass  # no locks here (some network file systems): go on without
            meta = _session_of(path)
            if meta is None:
                raise FileExistsError(_refusal(path, "is not a capture file with a session"))
            target = _rotated_name(path, meta.session, meta.file)
            if os.path.lexists(target):
                raise FileExistsError(
                    f"{path}: an earlier capture is there and {target.name} exists too; "
                    "move one of them away"
                )
            os.rename(path, target)

    def _rotate_name(self) -> None:
        """Move the file just closed out of ``path``, then drop the oldest of this session."""
        path = self._path
        ident = self._ident
        self._ident = None
        try:
            info = os.lstat(path)
        except FileNotFoundError:
            return  # removed under us: nothing of ours to move
        if ident is None or (info.st_dev, info.st_ino) != ident:
            raise FileExistsError(_refusal(path, "was replaced by another file while recording"))
        if self._backups == 0:
            path.unlink()
            return
        target = _rotated_name(path, self._session, self._rotations)
        if os.path.lexists(target):
            raise FileExistsError(f"{target}: exists; the capture does not overwrite it")
        os.rename(path, target)
        self._owned.append((target, ident))
        while len(self._owned) > self._backups:
            old, old_ident = self._owned.popleft()
            with contextlib.suppress(OSError):
                got = os.lstat(old)
                if (got.st_dev, got.st_ino) == old_ident:  # still the file this writer made
                    old.unlink()

    def _rotate(self, now: float, wall: float) -> None:
        self._close_file()
        if self._error is not None:
            return
        self._rotate_name()
        self._rotations += 1
        self._open(resume=(float(now), float(wall)))

    def _fail(self, exc: OSError) -> None:
        if self._error is None:
            self._error = f"{type(exc).__name__}: {exc}"
            _log.error("capture_failed", path=str(self._path), error=self._error)
        f = self._file
        self._file = None
        if f is not None:
            with contextlib.suppress(OSError):
                f.close()


#: What a session id may hold: it is part of the rotated files' names.
_SESSION_ID: Final = re.compile(r"[0-9A-Za-z_-]{1,64}")


def _rotated_name(path: Path, session: str, index: int) -> Path:
    """``path.<session>.<index>``: file ``index`` of ``session`` once it left ``path``."""
    return path.with_name(f"{path.name}.{session}.{index}")


def _file_kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a named pipe"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def _refusal(path: Path, what: str) -> str:
    return (
        f"{path} {what}; a capture is written only to a new file or over an earlier "
        "capture (which it moves aside, never deletes)"
    )


def _session_of(path: Path) -> CaptureMeta | None:
    """The header meta of a version-2 capture at ``path``; None if it is none."""
    try:
        with CaptureReader(path) as reader:
            return reader.meta
    except (CaptureError, OSError):
        return None


# --------------------------------------------------------------------------- reader


class CaptureReader(Closing, Iterator[Record]):
    """The records of one capture file, in order. Use :func:`read_capture`.

    After the iteration ends, :attr:`truncated` tells whether the file ended
    inside a record. The file is closed when the iteration ends (or on
    :meth:`close` / leaving a ``with`` block).
    """

    def __init__(
        self, path: str | os.PathLike[str], *, strict: bool = False, resync: bool = False
    ) -> None:
        self.path = Path(path)
        self.strict = strict
        self.resync = resync and not strict
        #: Complete records read so far.
        self.records = 0
        #: Set when the file ended inside a record (non-strict mode).
        self.truncated: Truncation | None = None
        #: With ``resync``: the damaged stretches skipped (each held at least
        #: one record), and their bytes; the first few are kept in :attr:`skips`.
        self.damaged = 0
        self.skipped_bytes = 0
        self.skips: list[Skip] = []
        #: The file's format version (None if its header is cut short).
        self.version: int | None = None
        #: The header's session and settings (None in a version-1 file).
        self.meta: CaptureMeta | None = None
        self._offset = 0
        self._f: IO[bytes] | None = open(self.path, "rb", buffering=1024 * 1024)  # noqa: SIM115
        try:
            head = self._f.read(_HEADER.size)
            if len(head) < _HEADER.size:
                if not MAGIC.startswith(head[: len(MAGIC)]):
                    raise BadMagic(f"{self.path}: not a capture file (bad magic)")
                self._truncate(len(head))
                return
            magic, version, _flags = _HEADER.unpack(head)
            if magic != MAGIC:
                raise BadMagic(f"{self.path}: not a capture file (bad magic)")
            if version not in READABLE_VERSIONS:
                raise UnsupportedVersion(self.path, version)
            self._offset = _HEADER.size
            if version >= 2 and not self._read_meta(self._f):
                return
            self.version = version
        except BaseException:
            self.close()
            raise

    def __iter__(self) -> Self:
        return self

    def __next__(self) -> Record:
        f = self._f
        if f is None:
            raise StopIteration
        try:
            record = self._read(f)
        except BaseException:
            self.close()
            raise
        if record is None:
            self.close()
            raise StopIteration
        return record

    def close(self) -> None:
        f = self._f
        self._f = None
        if f is not None:
            f.close()

    def _read(self, f: IO[bytes]) -> Record | None:
        while True:
            start = self._offset
            status, record, got, reason = _parse(f)
            if status is _Parsed.OK:
                assert record is not None
                self._offset += len(got)
                self.records += 1
                return record
            if status is _Parsed.END:
                return None
            if status is _Parsed.BAD and not any(got) and _rest_is_zero(f):
                # A power cut after the file grew but before its data reached
                # the disk leaves zeros (ext4 delayed allocation): a crash tail.
                status = _Parsed.SHORT
            elif self.resync and (found := _next_record(f, start + 1)) is not None:
                # Damage, not the end: go on at the next whole record (specs/capture.md §6).
                self._skip(Skip(start, found - start, self.records, reason or "record cut short"))
                f.seek(found)
                self._offset = found
                continue
            elif self.resync and status is _Parsed.BAD:
                # The last record is whole but damaged (its CRC fails): skipped
                # like any other, the damage running to the end of the file.
                end = f.seek(0, os.SEEK_END)
                self._skip(Skip(start, end - start, self.records, reason or "damaged record"))
                self._offset = end
                return None
            if status is _Parsed.SHORT:
                self._truncate(len(got))
                return None
            raise CorruptCapture(self.path, start, self.records, reason)

    def _skip(self, skip: Skip) -> None:
        self.damaged += 1
        self.skipped_bytes += skip.size
        if len(self.skips) < MAX_SKIPS_KEPT:
            self.skips.append(skip)

    def _read_meta(self, f: IO[bytes]) -> bool:
        """Read the header's meta; False if the file ends inside it (a truncation)."""
        got = bytearray()
        length = 0
        for shift in range(0, 7 * _MAX_VARINT, 7):
            b = f.read(1)
            if not b:
                self._offset = 0  # the header itself is incomplete
                self._truncate(_HEADER.size + len(got))
                return False
            got += b
            length |= (b[0] & 0x7F) << shift
            if not b[0] & 0x80:
                break
        else:
            raise CorruptCapture(self.path, _HEADER.size, 0, "header meta length is not a varint")
        if length > MAX_META:
            raise CorruptCapture(self.path, _HEADER.size, 0, f"header meta of {length} bytes")
        rest = f.read(length + _CRC.size)
        if len(rest) < length + _CRC.size:
            self._offset = 0
            self._truncate(_HEADER.size + len(got) + len(rest))
            return False
        data = rest[:length]
        (crc,) = _CRC.unpack_from(rest, length)
        if zlib.crc32(data) != crc:
            raise CorruptCapture(self.path, _HEADER.size, 0, "header meta CRC mismatch")
        try:
            self.meta = CaptureMeta.from_json(data)
        except ValueError as exc:
            raise CorruptCapture(self.path, _HEADER.size, 0, str(exc)) from None
        self._offset = _HEADER.size + len(got) + len(rest)
        return True

    def _truncate(self, size: int) -> None:
        truncation = Truncation(self._offset, size, self.records)
        if self.strict:
            raise TruncatedCapture(self.path, truncation)
        self.truncated = truncation
        self.close()


class _Parsed(enum.Enum):
    OK = "ok"
    END = "end"  # the file ends here, between records
    SHORT = "short"  # the file ends inside this record
    BAD = "bad"  # a complete record that is not valid


def _parse(f: IO[bytes]) -> tuple[_Parsed, Record | None, bytes, str]:
    """The record at ``f``'s position: (status, record, its bytes read, why it is bad)."""
    head = f.read(_HEAD.size)
    if not head:
        return _Parsed.END, None, b"", ""
    got = bytearray(head)
    if len(head) < _HEAD.size:
        return _Parsed.SHORT, None, bytes(got), ""
    length = 0
    for shift in range(0, 7 * _MAX_VARINT, 7):
        b = f.read(1)
        if not b:
            return _Parsed.SHORT, None, bytes(got), ""
        got += b
        length |= (b[0] & 0x7F) << shift
        if not b[0] & 0x80:
            break
    else:
        return _Parsed.BAD, None, bytes(got), "record length is not a varint"
    if length > MAX_RECORD_DATA:
        return _Parsed.BAD, None, bytes(got), f"record length {length} > {MAX_RECORD_DATA}"
    rest = f.read(length + _CRC.size)
    got += rest
    if len(rest) < length + _CRC.size:
        return _Parsed.SHORT, None, bytes(got), ""
    body = bytes(got[: -_CRC.size])
    (crc,) = _CRC.unpack_from(got, len(got) - _CRC.size)
    code, now, wall = _HEAD.unpack_from(body)
    kind = _KIND.get(code)
    if zlib.crc32(body) != crc:
        return _Parsed.BAD, None, bytes(got), "CRC mismatch"
    if kind is None:
        return _Parsed.BAD, None, bytes(got), f"unknown record kind {code}"
    return _Parsed.OK, Record(kind, now, wall, body[len(body) - length :]), bytes(got), ""


def _next_record(f: IO[bytes], offset: int) -> int | None:
    """The offset of the first whole, valid record at or after ``offset``; None if none.

    A candidate starts with a known kind byte; it is taken only if its CRC
    holds (a false match is a 1 in 2**32 chance per candidate).
    """
    pos = offset
    while True:
        f.seek(pos)
        chunk = f.read(64 * 1024)
        if not chunk:
            return None
        for i, b in enumerate(chunk):
            if b in _KIND:
                f.seek(pos + i)
                if _parse(f)[0] is _Parsed.OK:
                    return pos + i
        pos += len(chunk)


def _rest_is_zero(f: IO[bytes]) -> bool:
    while chunk := f.read(64 * 1024):
        if any(chunk):
            return False
    return True


def read_capture(
    path: str | os.PathLike[str], *, strict: bool = False, resync: bool = False
) -> CaptureReader:
    """Open one capture file and check its header; iterate it for its records.

    A file that ends inside a record (the writer was killed) yields every
    complete record, then sets :attr:`CaptureReader.truncated` (or, with
    ``strict=True``, raises :class:`TruncatedCapture`).

    With ``resync=True`` (and not ``strict``) a damaged record does not end
    the file: the reader skips to the next whole record whose CRC holds and
    goes on, counting what it skipped (:attr:`CaptureReader.damaged`,
    ``skipped_bytes``, ``skips``); without it, it raises
    :class:`CorruptCapture` there, as replay wants.

    Raises:
        BadMagic: the file is not a capture.
        UnsupportedVersion: a capture of another format version.
        CorruptCapture: (while iterating) a complete record is not valid.
        OSError: the file cannot be read.
    """
    return CaptureReader(path, strict=strict, resync=resync)


def capture_files(path: str | os.PathLike[str]) -> list[Path]:
    """The files of a rotated capture, oldest first: ``path.<session>.<n>`` ..., ``path``.

    Every rotated file left beside ``path`` (named ``path.<session>.<n>``,
    specs/capture.md §4), of any session: each session's in the order of
    ``n``, the sessions in the order they were written (the oldest
    modification time of their files first), ``path``'s own session last, and
    then ``path`` itself if it exists. Replaying them in this order replays
    the whole capture that is left; :func:`session_files` keeps ``path``'s.
    """
    base = Path(path)
    name = re.compile(re.escape(base.name) + r"\.([0-9A-Za-z_-]{1,64})\.([0-9]{1,9})")
    sessions: dict[str, list[tuple[int, Path]]] = {}
    try:
        entries = list(os.scandir(base.parent))
    except OSError:
        entries = []
    for entry in entries:
        m = name.fullmatch(entry.name)
        if m is not None and entry.is_file(follow_symlinks=False):
            sessions.setdefault(m.group(1), []).append((int(m.group(2)), base.parent / entry.name))
    own = _session_of(base) if base.exists() else None

    def order(session: str) -> tuple[int, float, str]:
        if own is not None and session == own.session:
            return (1, 0.0, session)
        times = []
        for _, p in sessions[session]:
            with contextlib.suppress(OSError):
                times.append(p.stat().st_mtime)
        return (0, min(times, default=0.0), session)

    files = [p for s in sorted(sessions, key=order) for _, p in sorted(sessions[s])]
    if base.exists():
        files.append(base)
    return files


def session_files(path: str | os.PathLike[str]) -> tuple[list[Path], list[Path]]:
    """The files of the session that wrote ``path``, oldest first, and the others.

    ``capture_files(path)`` lists every rotated file left beside ``path``; those
    whose header names another session than ``path``'s (an earlier run's, shifted
    away when this one started) are returned second, not to be replayed with it.
    A version-1 ``path`` names no session: every file is taken, as before.

    Raises:
        CaptureError, OSError: ``path`` cannot be read as a capture.
    """
    files = capture_files(path)
    with read_capture(path) as newest:
        meta = newest.meta
    if meta is None:
        return files, []
    mine: list[Path] = []
    others: list[Path] = []
    for f in files:
        try:
            with read_capture(f) as reader:
                same = reader.meta is not None and reader.meta.session == meta.session
        except (CaptureError, OSError):
            same = False
        (mine if same else others).append(f)
    return mine, others
