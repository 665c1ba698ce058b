"""The hub's archive files: appended, fsynced, rotated, read back on start (specs/fleet.md §7, §9).

Layout: ``DIR/<bot>/<kind>-<session>-<NNNN>.jsonl``, one file series per
stream (bot, session, kind), each line a record's payload exactly as the bot
published it; ``NNNN`` (1, 2, …, at least four digits) rises when a file would
pass the rotation size. ``DIR/hub.lock`` is held (``flock``) by the one hub
that writes the archive.

A batch is written with one ``write`` per file, then each file is fsynced,
and the directory too when a file (or a bot's directory) is new: only then
may the hub commit its ledger and acknowledge. A write that fails is cut back
to where the batch started, so that no half batch stays in a file.

:meth:`Archive.recover` reads the lines past each file's committed offset
(the ledger's, :mod:`.ledger`) back into the ledger: a crash between the
fsync and the ledger's commit then costs nothing and writes nothing twice. A
torn last line (a crash inside a write) is cut off.
"""

from __future__ import annotations

import collections
import contextlib
import fcntl
import json
import os
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.fleet.ledger import StreamKey
from jaiabot_sensors.fleet.topics import KINDS, Kind, ProtocolError, record_id

__all__ = [
    "LOCK_NAME",
    "Archive",
    "ArchiveInconsistent",
    "ArchiveLocked",
    "Recovery",
    "file_name",
    "safe_session",
]

log = get_logger(__name__)

LOCK_NAME: Final = "hub.lock"
#: A session id as it may stand in a file name (specs/json.md makes it 16
#: lowercase hex digits; anything else of letters and digits is taken too).
_SESSION: Final = re.compile(r"[0-9A-Za-z]{1,64}")
_NAME: Final = re.compile(
    r"(?P<kind>[a-z]+)-(?P<session>[0-9A-Za-z]{1,64})-(?P<index>\d{4,})\.jsonl"
)
#: Open files kept between batches; the least recently written is closed.
MAX_OPEN_FILES: Final = 64


class ArchiveLocked(RuntimeError):
    """Another hub holds this archive (one hub per archive)."""


class ArchiveInconsistent(RuntimeError):
    """A failed batch could not be cut back (its ``__cause__``): a file may
    hold lines the hub does not know of. The hub must stop; the next start
    reads them back (specs/fleet.md §9)."""


def safe_session(session: str) -> bool:
    """A session id that can name a file."""
    return _SESSION.fullmatch(session) is not None


def file_name(key: StreamKey, index: int) -> str:
    """A stream's archive file, relative to the archive: ``<bot>/<kind>-<session>-<NNNN>.jsonl``."""
    return f"{key.bot}/{key.kind}-{key.session}-{index:04d}.jsonl"


def _parse_name(bot_dir: str, name: str) -> tuple[StreamKey, int] | None:
    m = _NAME.fullmatch(name)
    if m is None or not bot_dir.isdigit() or m["kind"] not in KINDS:
        return None
    kind: Kind = m["kind"]  # checked against KINDS above
    return StreamKey(int(bot_dir), m["session"], kind), int(m["index"])


@dataclass(slots=True)
class Recovery:
    """What :meth:`Archive.recover` found past the committed offsets."""

    #: (stream, seq, file name, file mtime) of each complete line read back.
    records: list[tuple[StreamKey, int, str, float]] = field(default_factory=list)
    #: File name -> its new committed offset (the end of its last complete line).
    offsets: dict[str, int] = field(default_factory=dict)
    #: File name -> bytes of a torn last line that were cut off.
    torn: dict[str, int] = field(default_factory=dict)
    #: Lines that are not a record of the file's stream (kept, not counted).
    unreadable: int = 0
    #: Files shorter than the ledger says (data lost under the hub).
    short: dict[str, tuple[int, int]] = field(default_factory=dict)


@dataclass(slots=True)
class _Series:
    index: int
    size: int


class Archive:
    """The files of one archive directory; one writer (the hub's) at a time.

    Args:
        directory: the archive (created if missing).
        rotate_bytes: a file is closed for writing before a line would take
            it past this size (a single larger line still gets its own file).
    """

    def __init__(self, directory: Path, rotate_bytes: int) -> None:
        if rotate_bytes < 1:
            raise ValueError(f"rotate_bytes must be >= 1: {rotate_bytes}")
        self.directory = directory
        self.rotate_bytes = rotate_bytes
        self._lock_fd: int | None = None
        self._series: dict[StreamKey, _Series] = {}
        self._fds: collections.OrderedDict[str, int] = collections.OrderedDict()

    # ------------------------------------------------------------------ lock

    def lock(self) -> None:
        """Take the archive's lock.

        Raises:
            ArchiveLocked: another hub has it.
            OSError: the directory cannot be made or the lock file opened.
        """
        self.directory.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.directory / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ArchiveLocked(f"{self.directory}: another hub holds {LOCK_NAME}") from None
        self._lock_fd = fd

    def close(self) -> None:
        """Close every file and release the lock."""
        while self._fds:
            _, fd = self._fds.popitem()
            os.close(fd)
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    # ------------------------------------------------------------------ recovery

    def _files(self) -> Iterator[tuple[str, StreamKey, int]]:
        for bot_dir in sorted(self.directory.iterdir()):
            if not bot_dir.is_dir():
                continue
            for path in sorted(bot_dir.iterdir()):
                parsed = _parse_name(bot_dir.name, path.name)
                if parsed is not None and path.is_file():
                    yield f"{bot_dir.name}/{path.name}", *parsed

    def recover(self, committed: dict[str, int]) -> Recovery:
        """Find each stream's current file, and read back what lies past the
        ``committed`` offsets (file name -> bytes; a file not in it: 0).

        Cuts a torn last line off (truncate). Raises OSError when a file
        cannot be read or cut (the hub must not start on an archive it
        cannot make consistent).
        """
        found = Recovery()
        for name, key, index in self._files():
            path = self.directory / name
            size = path.stat().st_size
            series = self._series.get(key)
            if series is None or index > series.index:
                self._series[key] = _Series(index, size)
            done = committed.get(name, 0)
            if size < done:
                found.short[name] = (size, done)
                log.error("archive_file_short", file=name, size=size, committed=done)
                found.offsets[name] = size
                continue
            if size > done:
                self._read_tail(path, name, key, done, found)
        return found

    def _read_tail(
        self, path: Path, name: str, key: StreamKey, start: int, found: Recovery
    ) -> None:
        mtime = path.stat().st_mtime
        end = start
        with path.open("rb") as f:
            f.seek(start)
            for line in f:
                if not line.endswith(b"\n"):
                    break  # torn: cut below
                end += len(line)
                seq = _seq_of(line, key)
                if seq is None:
                    found.unreadable += 1
                    log.warning("archive_line_unreadable", file=name, offset=end - len(line))
                else:
                    found.records.append((key, seq, name, mtime))
        size = path.stat().st_size
        if size > end:
            os.truncate(path, end)
            found.torn[name] = size - end
            log.warning("archive_torn_line_cut", file=name, offset=end, bytes=size - end)
            series = self._series[key]
            if file_name(key, series.index) == name:
                series.size = end
        if end > start:
            # A hub killed between its write and its fsync left these lines in
            # the page cache only: durable before they count (and are acked).
            fd = os.open(path, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            if start == 0:  # a file the ledger never had: its name may not be durable yet
                _fsync_dir(path.parent)
                _fsync_dir(path.parent.parent)
        found.offsets[name] = end

    # ------------------------------------------------------------------ writing

    def size_of(self, name: str) -> int:
        return (self.directory / name).stat().st_size

    def append(self, lines: Iterable[tuple[StreamKey, bytes]]) -> dict[str, int]:
        """Append each line (its newline included) to its stream's file,
        rotating by size, then fsync every file written and every directory
        a new file appeared in.

        Returns:
            File name -> its size after the batch (the offsets to commit).

        Raises:
            OSError: a write or fsync failed; every file is cut back to its
                size before the batch.
            ArchiveInconsistent: and the cut failed too.
        """
        chunks: dict[str, bytearray] = {}
        before: dict[str, int] = {}
        new_dirs: set[Path] = set()
        series_before: dict[StreamKey, _Series | None] = {}
        for key, line in lines:
            series = self._series.get(key)
            if series is None:
                series_before[key] = None
                series = self._series[key] = _Series(1, 0)
            elif key not in series_before:
                series_before[key] = _Series(series.index, series.size)
            if series.size > 0 and series.size + len(line) > self.rotate_bytes:
                series.index += 1
                series.size = 0
            name = file_name(key, series.index)
            if name not in chunks:
                chunks[name] = bytearray()
                before[name] = series.size
                if series.size == 0:
                    new_dirs.add((self.directory / name).parent)
            chunks[name] += line
            series.size += len(line)
        try:
            for name, data in chunks.items():
                # Each file fsynced right after its write: the open-file cache
                # may close it to open the next one.
                fd = self._fd(name)
                self._write_all(fd, data)
                os.fsync(fd)
            for d in sorted(new_dirs):
                _fsync_dir(d)
                if d.parent != d:
                    _fsync_dir(d.parent)  # the bot's directory may be new too
        except OSError:
            try:
                self.rollback(before)
            except OSError as exc:
                raise ArchiveInconsistent(f"a failed batch could not be cut back: {exc}") from exc
            for key, old in series_before.items():
                if old is None:
                    del self._series[key]
                else:
                    self._series[key] = old
            raise
        return {name: before[name] + len(data) for name, data in chunks.items()}

    def rollback(self, sizes: dict[str, int]) -> None:
        """Cut files back to these sizes (a batch that failed)."""
        for name, size in sizes.items():
            fd = self._fds.pop(name, None)
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
            path = self.directory / name
            if path.exists():
                os.truncate(path, size)

    def _fd(self, name: str) -> int:
        fd = self._fds.get(name)
        if fd is not None:
            self._fds.move_to_end(name)
            return fd
        path = self.directory / name
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC, 0o644)
        self._fds[name] = fd
        while len(self._fds) > MAX_OPEN_FILES:
            _, old = self._fds.popitem(last=False)
            os.close(old)
        return fd

    @staticmethod
    def _write_all(fd: int, data: bytearray) -> None:
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _seq_of(line: bytes, key: StreamKey) -> int | None:
    """The seq of an archive line that is a record of ``key``'s stream, else None."""
    try:
        obj = json.loads(line)
    except (ValueError, UnicodeDecodeError):
        return None
    if not isinstance(obj, dict):
        return None
    try:
        rid = record_id(obj)
    except ProtocolError:
        return None
    if (rid.bot, rid.session, rid.kind) != (key.bot, key.session, key.kind):
        return None
    return rid.seq
