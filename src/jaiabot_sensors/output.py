"""Writing processed readings to a file: CSV or JSON Lines, chosen by the suffix.

One row (CSV) or one line (JSONL) per reading. Rows are buffered here and
written to the file ``flush_every`` at a time (and on :meth:`ReadingWriter.close`),
so a crash loses at most that many.

The file is never the reason a run dies (issue 9.2). A write that fails (a
full disk, a card pulled out) is logged once, counted, and the rows of that
batch are dropped (:meth:`ReadingWriter.stats`); the next batch tries again,
so writing resumes by itself when space comes back. A file that was deleted
under the writer (its directory removed) is noticed and created again when
its directory is back. And the file never ends mid-row: rows are written
with plain ``os.write`` calls whose byte counts are known, and a batch that
got only part of the way out is cut back to the last whole row
(``ftruncate``, which needs no free space); where that is impossible, the
next batch starts on a fresh line, so every row after it is whole.
"""

from __future__ import annotations

import csv
import errno
import fcntl
import io
import json
import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from jaiabot_sensors._context import Closing
from jaiabot_sensors._log import get_logger
from jaiabot_sensors.jsonform import dumps
from jaiabot_sensors.processing import csv_header

__all__ = ["IDENTITY_COLUMNS", "OutputStats", "ReadingWriter"]

#: The CSV's first columns: the reading's identity (``specs/json.md`` §9),
#: empty when the caller gave none (a ``bot`` of null is empty too).
IDENTITY_COLUMNS = ("bot", "session", "seq")

_log = get_logger("jaiabot_sensors.output")

_KINDS = {stat.S_IFIFO: "a named pipe", stat.S_IFSOCK: "a socket", stat.S_IFBLK: "a block device"}


class _Reading(Protocol):
    def to_json(self) -> dict[str, Any]: ...

    def csv_row(self) -> dict[str, str]: ...


@dataclass(frozen=True, slots=True)
class OutputStats:
    """A snapshot of a :class:`ReadingWriter`'s counters.

    Attributes:
        path: the file.
        rows: rows that reached the file.
        rows_dropped: rows lost to write errors.
        errors: failed writes (each failed batch counts once).
        error: the error of the outage going on now; None while writing works.
        last_error: the last error seen, even if writing has resumed since.
    """

    path: Path
    rows: int
    rows_dropped: int
    errors: int
    error: str | None
    last_error: str | None

    def to_json(self) -> dict[str, Any]:
        """The keys a health line carries for the file (``specs/json.md`` §6)."""
        return {
            "output_rows": self.rows,
            "output_errors": self.errors,
            "output_rows_dropped": self.rows_dropped,
            "output_error": self.error,
        }


def _describe(exc: OSError) -> str:
    name = errno.errorcode.get(exc.errno or 0, type(exc).__name__)
    return f"{name}: {exc.strerror or exc}"


class ReadingWriter(Closing):
    """Append readings to ``path`` (``.csv`` or ``.jsonl``).

    Args:
        path: the file; created if missing, appended to if it is a file of
            readings (a CSV header is written only to an empty file); a
            character device is written as a stream; anything else is refused
            (specs/capture.md §9).
        flush_every: rows per write to the file.

    Raises:
        ValueError: for another suffix.
        OSError: if the file cannot be opened for writing (a missing or
            read-only directory, a directory at ``path``), or
            :class:`FileExistsError` if ``path`` is not a file it may append to
            (another program's file, a pipe, a block device, a file another
            run is writing): the caller's usage error, told at start. Later
            write errors never raise.
    """

    def __init__(self, path: Path, *, flush_every: int = 50) -> None:
        suffix = path.suffix.lower()
        if suffix not in (".csv", ".jsonl"):
            raise ValueError(f"--output must end in .csv or .jsonl, got {path.name!r}")
        self.path = path
        self._csv = suffix == ".csv"
        self._flush_every = max(1, flush_every)
        self._pending: list[str] = []
        self._line = io.StringIO()
        self._rows_csv = csv.DictWriter(
            self._line,
            fieldnames=IDENTITY_COLUMNS + csv_header(),
            extrasaction="ignore",
            lineterminator="\r\n",
        )
        self.rows = 0
        self._dropped = 0
        self._errors = 0
        self._error: str | None = None
        self._last_error: str | None = None
        #: The file may end inside a row that could not be cut back: start
        #: the next write with a line break.
        self._torn = False
        self._rows_csv.writeheader()
        self._header = self._line.getvalue().encode("utf-8")
        self._need_header = False
        self._closed = False
        self._fd: int | None = self._open()  # raises: a usage error at start

    # ------------------------------------------------------------------ API

    @property
    def json_lines(self) -> bool:
        """The file is JSON Lines (else CSV)."""
        return not self._csv

    def write(
        self,
        reading: _Reading,
        text: str | None = None,
        identity: Mapping[str, Any] | None = None,
    ) -> None:
        """Queue one reading's row; writes the batch when it is full. Never raises OSError.

        ``text``: the reading's JSON line (no newline) when the caller has
        made it already, with more keys (the CLI's ``bot``, ``session``,
        ``seq``, ``epoch`` and ``reboots``, ``specs/json.md`` §9); a CSV row
        ignores it. ``identity``: the reading's ``bot``, ``session`` and
        ``seq``, for the CSV's first columns; a JSON line without ``text``
        gets them too.
        """
        if self._csv:
            line = self._line
            line.seek(0)
            line.truncate()
            row = reading.csv_row()
            if identity is not None:
                row.update(
                    (k, "" if identity.get(k) is None else str(identity[k]))
                    for k in IDENTITY_COLUMNS
                )
            self._rows_csv.writerow(row)
            self._pending.append(line.getvalue())
        else:
            if text is None:
                data = reading.to_json()
                if identity is not None:
                    data.update(identity)
                text = dumps(data)
            self._pending.append(text + "\n")
        if len(self._pending) >= self._flush_every:
            self.flush()

    def flush(self) -> None:
        """Write the queued rows now. Never raises OSError."""
        if not self._pending or self._closed:
            return
        rows = self._pending
        self._pending = []
        fd = self._usable_fd()
        if fd is None:
            self._dropped += len(rows)
            return
        head = (b"\n" if self._torn else b"") + (self._header if self._need_header else b"")
        data = [r.encode("utf-8") for r in rows]
        blob = head + b"".join(data)
        try:
            start: int | None = os.lseek(fd, 0, os.SEEK_END)
        except OSError:
            start = None  # not seekable: nothing to cut back
        written = 0
        try:
            while written < len(blob):
                written += os.write(fd, blob[written:])
        except OSError as exc:
            self._partial(fd, start, written, head, data)
            self._errors += 1
            if self._error is None:
                self._report(exc)
            return
        self._torn = self._need_header = False
        self.rows += len(rows)
        if self._error is not None:
            _log.warning("output_resumed", path=str(self.path), rows_dropped=self._dropped)
            self._error = None

    def stats(self) -> OutputStats:
        """The counters as they stand now."""
        return OutputStats(
            path=self.path,
            rows=self.rows,
            rows_dropped=self._dropped,
            errors=self._errors,
            error=self._error,
            last_error=self._last_error,
        )

    def close(self) -> None:
        """Write what is queued and close the file. Never raises OSError; idempotent."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        fd, self._fd = self._fd, None
        if fd is not None:
            try:
                os.close(fd)
            except OSError as exc:  # NFS and friends report a late write error here
                self._errors += 1
                if self._error is None:
                    self._report(exc)

    # ------------------------------------------------------------------ internals

    def _open(self) -> int:
        # What is at the path decides whether it may be written (specs/capture.md §9):
        # the target of a link, since that is what gets written.
        try:
            kind = _KINDS.get(stat.S_IFMT(os.stat(self.path).st_mode))
        except OSError:
            kind = None  # nothing there (or not reachable): open() says what is wrong
        if kind is not None:  # a pipe would block the run; a disk would be overwritten
            raise self._refuse(f"is {kind}")
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            info = os.fstat(fd)
            if stat.S_ISREG(info.st_mode):
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    raise self._refuse("is being written by another run") from None
                except OSError:
                    pass  # no locks here (some network file systems): go on without
                if info.st_size and not self._is_ours():
                    raise self._refuse(
                        "is not "
                        + (
                            "a CSV of readings (its first line is not the header)"
                            if self._csv
                            else "JSON Lines of readings"
                        )
                    )
            elif not stat.S_ISCHR(info.st_mode):
                raise self._refuse("is not a regular file")
            size = info.st_size if stat.S_ISREG(info.st_mode) else 0
            if size and self._ends_mid_line(size):
                self._torn = True  # an earlier run was cut short: keep its rows apart
            self._need_header = self._csv and size == 0
        except BaseException:
            os.close(fd)
            raise
        return fd

    def _refuse(self, why: str) -> FileExistsError:
        return FileExistsError(
            errno.EEXIST,
            f"{why}; --output appends only to a file of readings it wrote, never to another",
            str(self.path),
        )

    def _is_ours(self) -> bool:
        """Whether the non-empty file starts as this writer's files do."""
        try:
            with open(self.path, "rb") as f:
                first = f.readline(64 * 1024)
        except OSError:
            return False
        if self._csv:
            return first == self._header
        try:
            obj = json.loads(first)
        except ValueError:
            return False
        return isinstance(obj, dict) and "event" in obj

    def _ends_mid_line(self, size: int) -> bool:
        try:
            with open(self.path, "rb") as f:
                f.seek(size - 1)
                return f.read(1) != b"\n"
        except OSError:
            return False

    def _usable_fd(self) -> int | None:
        """The file to write to, reopened if it was deleted under us; None if it cannot be."""
        fd = self._fd
        if fd is not None:
            try:
                gone = os.fstat(fd).st_nlink == 0
            except OSError:
                gone = True
            if not gone:
                return fd
            # Deleted (its directory removed?): writing on would fill an
            # invisible file. Make a new one at the path when it can be.
            self._fd = None
            self._torn = False
            os.close(fd)
            if self._error is None:
                self._report(FileNotFoundError(errno.ENOENT, "the output file was removed"))
        try:
            self._fd = self._open()
        except OSError as exc:
            if self._error is None:
                self._report(exc)
            self._errors += 1
            return None
        return self._fd

    def _report(self, exc: OSError) -> None:
        # Once per outage: a full disk must not also flood the log.
        self._error = self._last_error = _describe(exc)
        _log.error("output_failed", path=str(self.path), error=self._error)

    def _partial(
        self, fd: int, start: int | None, written: int, head: bytes, rows: list[bytes]
    ) -> None:
        """Count what a failed write got out, and leave the file on a row boundary."""
        # Offsets in the batch where the file would end on a line boundary:
        # after the line break that closes a torn row, after the header,
        # after each row (and at 0 unless the file was torn already).
        header_end = len(head)
        keep = 0 if not self._torn else -1
        if self._torn and written >= 1:
            keep = 1
        kept = 0
        if written >= header_end:
            keep = header_end
            for row in rows:
                if keep + len(row) > written:
                    break
                keep += len(row)
                kept += 1
        self.rows += kept
        self._dropped += len(rows) - kept
        if keep >= header_end:
            self._need_header = False
        if keep >= 0:
            self._torn = False
        if keep == written:
            return
        if start is not None and keep >= 0:
            try:
                # ftruncate frees space, so this works on a full disk too.
                os.ftruncate(fd, start + keep)
                return
            except OSError:
                pass
        self._torn = True  # could not cut it off: the next write starts a fresh line
