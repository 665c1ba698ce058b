"""The bot's durable outbox: every record journaled before it goes anywhere (specs/outbox.md).

One SQLite database in WAL mode, ``DIR/outbox.sqlite3``, owned by one process
at a time (``fcntl.flock`` on ``DIR/outbox.lock``; a second owner gets
:class:`OutboxLocked`). The front end appends each batch of records it emits
in one transaction, and only then writes them to stdout, a file or MQTT; the
publisher reads them back in id order and deletes exactly the rows the hub
acknowledged (specs/outbox.md §2).

Two threads share it: the one that appends (the CLI's main thread) and the
publisher's. Each side has its own connection, so a long read never holds up
an append (WAL readers do not block the writer) and a busy timeout covers the
short moments when both write (an append and an ack).

Bounded (specs/outbox.md §4): over ``max_mb`` of payload the oldest rows go,
counted per session and kind with their seq ranges in a table of their own,
so a restart still reports them. A full disk (specs/outbox.md §5) never
raises into the caller: the batch is not journaled, counted, the error kept,
and journaling is tried again after a back-off; the caller still publishes
that batch live.
"""

from __future__ import annotations

import errno
import fcntl
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.fleet.topics import KINDS, Kind, merge_ranges, record_id, record_topic

__all__ = [
    "DB_NAME",
    "LOCK_NAME",
    "SCHEMA_VERSION",
    "Appended",
    "Outbox",
    "OutboxError",
    "OutboxLocked",
    "OutboxRecord",
    "OutboxStats",
    "Row",
    "SessionReport",
    "outbox_record",
]

_log = get_logger(__name__)

DB_NAME: Final = "outbox.sqlite3"
LOCK_NAME: Final = "outbox.lock"
#: ``PRAGMA user_version`` of the schema below; a newer file is refused.
SCHEMA_VERSION: Final = 1

# SQLite's primary result codes (sqlite3.h) for a full disk or a failing write.
_SQLITE_FULL: Final = 13
_SQLITE_IOERR: Final = 10

#: Back-off after a failed journal write: doubles from the first to the last.
_RETRY_FIRST: Final = 1.0
_RETRY_MAX: Final = 30.0
#: An eviction episode ends once the payload is back under this share of the bound.
_EPISODE_END: Final = 0.9

_SCHEMA: Final = """
CREATE TABLE rows (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session TEXT NOT NULL,
    kind TEXT NOT NULL,
    seq INTEGER NOT NULL,
    topic TEXT NOT NULL,
    payload BLOB NOT NULL,
    wall REAL NOT NULL
);
CREATE INDEX rows_by_record ON rows (session, kind, seq);
CREATE TABLE dropped (
    session TEXT NOT NULL,
    kind TEXT NOT NULL,
    lo INTEGER NOT NULL,
    hi INTEGER NOT NULL,
    PRIMARY KEY (session, kind, lo)
);
CREATE TABLE sessions (
    session TEXT NOT NULL,
    kind TEXT NOT NULL,
    last_seq INTEGER NOT NULL,
    PRIMARY KEY (session, kind)
);
"""

Sync = Literal["normal", "full"]


class OutboxError(Exception):
    """The outbox cannot be opened or used (not a full disk: that is counted)."""


class OutboxLocked(OutboxError):
    """Another process (or another :class:`Outbox` here) owns this directory."""


@dataclass(frozen=True, slots=True)
class OutboxRecord:
    """One record to journal: its identity, its topic and its payload (the JSON line)."""

    session: str
    kind: Kind
    seq: int
    topic: str
    payload: bytes


@dataclass(frozen=True, slots=True)
class Row:
    """A journaled record, as the publisher reads it back."""

    id: int
    session: str
    kind: Kind
    seq: int
    topic: str
    payload: bytes


@dataclass(frozen=True, slots=True)
class Appended:
    """What :meth:`Outbox.append` did with a batch.

    ``journaled`` False: the batch is not in the outbox (disk full, or in the
    back-off after it): the caller still writes and publishes it live, once.
    ``evicted``: old rows deleted to keep the bound.
    """

    journaled: bool
    last_id: int | None = None
    evicted: int = 0


@dataclass(frozen=True, slots=True)
class SessionReport:
    """One session's part of the bot's status (specs/outbox.md §6)."""

    last_seq: dict[str, int]
    backlog: dict[str, int]
    dropped: dict[str, int]
    dropped_ranges: dict[str, list[list[int]]]

    def to_json(self) -> dict[str, Any]:
        return {
            "last_seq": dict(self.last_seq),
            "backlog": dict(self.backlog),
            "dropped": dict(self.dropped),
            "dropped_ranges": {k: [list(r) for r in v] for k, v in self.dropped_ranges.items()},
        }


@dataclass(frozen=True, slots=True)
class OutboxStats:
    """The outbox in numbers (the ``outbox`` object of the health line, specs/json.md §6)."""

    backlog: int
    backlog_bytes: int
    backlog_by_kind: dict[str, int]
    oldest_age: float | None
    dropped: int
    dropped_by_kind: dict[str, int]
    unjournaled: int
    error: str | None
    max_bytes: int
    ack_failures: int
    sync: str
    evicting: bool = False
    directory: str = field(default="")

    def to_json(self) -> dict[str, Any]:
        return {
            "directory": self.directory,
            "backlog": self.backlog,
            "backlog_bytes": self.backlog_bytes,
            "backlog_by_kind": dict(self.backlog_by_kind),
            "oldest_age": self.oldest_age,
            "dropped": self.dropped,
            "dropped_by_kind": dict(self.dropped_by_kind),
            "unjournaled": self.unjournaled,
            "error": self.error,
            "max_bytes": self.max_bytes,
            "ack_failures": self.ack_failures,
            "sync": self.sync,
            "evicting": self.evicting,
        }


def outbox_record(obj: dict[str, Any], text: str) -> OutboxRecord:
    """The outbox row of a record: ``obj`` its JSON object (with its identity,
    specs/json.md §9), ``text`` that object's JSON line as printed (the payload).

    Raises:
        ProtocolError: ``obj`` has no identity (``bot`` null included), or is
            a reading without its sensor and instance.
    """
    rid = record_id(obj)
    if rid.kind == "reading":
        topic = record_topic(rid.bot, "reading", obj.get("sensor"), obj.get("instance"))
    else:
        topic = record_topic(rid.bot, rid.kind)
    return OutboxRecord(rid.session, rid.kind, rid.seq, topic, text.encode())


def _disk_full(exc: BaseException) -> bool:
    """A write the disk refused: SQLITE_FULL (SQLite's word for ENOSPC and for
    ``max_page_count``), an I/O error, or ENOSPC/EDQUOT from the OS itself."""
    if isinstance(exc, sqlite3.Error):
        code = getattr(exc, "sqlite_errorcode", None)
        if isinstance(code, int) and code & 0xFF in (_SQLITE_FULL, _SQLITE_IOERR):
            return True
        return "disk is full" in str(exc) or "disk I/O error" in str(exc)
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EIO)


class Outbox:
    """The durable journal of a bot's records, in ``directory``.

    Args:
        directory: made if missing; holds ``outbox.sqlite3`` and ``outbox.lock``.
        max_mb: the bound on the payload bytes kept (MiB); over it the oldest
            rows are deleted and counted (specs/outbox.md §4).
        sync: ``"normal"`` (a commit survives a kill -9 of the process; the
            last ones may roll back on power loss) or ``"full"`` (a commit
            survives power loss too), specs/outbox.md §3.
        max_page_count: a cap on the database's pages, for tests: SQLite then
            answers SQLITE_FULL exactly as on a full disk.
        wall: the wall clock (the age of the oldest row).
        clock: the monotonic clock (the back-off after a full disk).

    Raises:
        OutboxLocked: another owner holds the directory.
        OutboxError: the directory or the database cannot be opened, or was
            written by a newer version.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        *,
        max_mb: float = 512,
        sync: Sync = "normal",
        max_page_count: int | None = None,
        wall: Callable[[], float] = time.time,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if sync not in ("normal", "full"):
            raise ValueError(f"sync must be 'normal' or 'full': {sync!r}")
        if not max_mb > 0:
            raise ValueError(f"max_mb must be > 0: {max_mb!r}")
        self.directory = Path(directory)
        self.max_bytes = int(max_mb * 1024 * 1024)
        self.sync: Sync = sync
        self._wall = wall
        self._clock = clock
        self._lock_fd = self._take_lock()
        try:
            self._writer = self._connect(max_page_count)
            self._reader = self._connect(max_page_count)
            self._migrate()
        except sqlite3.Error as exc:
            self._release()
            raise OutboxError(f"cannot open the outbox in {self.directory}: {exc}") from exc
        except BaseException:
            self._release()
            raise
        self._write_lock = threading.Lock()
        self._read_lock = threading.Lock()
        self._counts_lock = threading.Lock()
        row = self._reader.execute("SELECT COUNT(*), COALESCE(SUM(length(payload)), 0) FROM rows")
        self._rows, self._bytes = row.fetchone()
        self._unjournaled = 0
        self._ack_failures = 0
        self._error: str | None = None
        self._retry_at: float | None = None
        self._retry_delay = _RETRY_FIRST
        self._evicting = False
        #: Last seq appended this run per (session, kind), journaled or not:
        #: the hub counts a lost tail against it.
        self._last_seq: dict[tuple[str, str], int] = {}
        self._closed = False

    # ------------------------------------------------------------------ opening

    def _take_lock(self) -> int:
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.directory / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutboxError(f"cannot open the outbox in {self.directory}: {exc}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutboxLocked(
                f"the outbox {self.directory} is in use by another process"
            ) from None
        except OSError as exc:
            os.close(fd)
            raise OutboxError(f"cannot lock the outbox {self.directory}: {exc}") from exc
        return fd

    def _connect(self, max_page_count: int | None) -> sqlite3.Connection:
        # isolation_level=None: transactions are ours (BEGIN IMMEDIATE ... COMMIT).
        db = sqlite3.connect(
            self.directory / DB_NAME, timeout=10.0, isolation_level=None, check_same_thread=False
        )
        mode = db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if mode != "wal":
            db.close()
            raise OutboxError(f"{self.directory}: WAL mode refused (journal_mode={mode})")
        db.execute(f"PRAGMA synchronous={self.sync.upper()}")
        if max_page_count is not None:
            db.execute(f"PRAGMA max_page_count={int(max_page_count)}")
        return db

    def _migrate(self) -> None:
        db = self._writer
        db.execute("BEGIN IMMEDIATE")
        try:
            version = db.execute("PRAGMA user_version").fetchone()[0]
            if version == 0:
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        db.execute(statement)
                db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            elif version != SCHEMA_VERSION:
                raise OutboxError(
                    f"{self.directory / DB_NAME} has schema {version}; this version reads "
                    f"{SCHEMA_VERSION}"
                )
            # A session's last seq matters while it still has rows or drops to report.
            db.execute(
                "DELETE FROM sessions WHERE session NOT IN (SELECT session FROM rows)"
                " AND session NOT IN (SELECT session FROM dropped)"
            )
            db.execute("COMMIT")
        except BaseException:
            db.execute("ROLLBACK")
            raise

    def _release(self) -> None:
        for name in ("_writer", "_reader"):
            db = getattr(self, name, None)
            if db is not None:
                db.close()
        os.close(self._lock_fd)

    def close(self) -> None:
        """Close the database and release the lock. Calling it again is harmless."""
        if self._closed:
            return
        self._closed = True
        with self._write_lock, self._read_lock:
            self._release()

    def __enter__(self) -> Outbox:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ appending

    def append(self, records: Sequence[OutboxRecord]) -> Appended:
        """Journal one batch in one transaction; committed when this returns.

        Never raises for a full disk: the batch is then not journaled
        (``Appended.journaled`` False), counted in ``unjournaled``, the error
        kept in :meth:`stats`, and the next batch after a back-off tries again.
        """
        if not records:
            return Appended(journaled=True)
        with self._counts_lock:
            for r in records:
                key = (r.session, r.kind)
                if r.seq > self._last_seq.get(key, 0):
                    self._last_seq[key] = r.seq
        now = self._clock()
        with self._write_lock:
            if self._retry_at is not None and now < self._retry_at:
                self._unjournaled += len(records)
                return Appended(journaled=False)
            try:
                result = self._append(records)
            except (sqlite3.Error, OSError) as exc:
                if not _disk_full(exc):
                    raise
                self._refused(exc, len(records), now)
                return Appended(journaled=False)
        if self._error is not None:
            _log.info("outbox_journaling_again", directory=str(self.directory))
        self._error = None
        self._retry_at = None
        self._retry_delay = _RETRY_FIRST
        return result

    def _refused(self, exc: BaseException, n: int, now: float) -> None:
        self._unjournaled += n
        first = self._error is None
        self._error = f"outbox not written (disk full?): {exc}"
        self._retry_at = now + self._retry_delay
        if first:
            _log.warning("outbox_write_failed", directory=str(self.directory), error=str(exc))
        self._retry_delay = min(self._retry_delay * 2, _RETRY_MAX)

    def _append(self, records: Sequence[OutboxRecord]) -> Appended:
        db = self._writer
        wall = self._wall()
        added = sum(len(r.payload) for r in records)
        db.execute("BEGIN IMMEDIATE")
        try:
            db.executemany(
                "INSERT INTO rows (session, kind, seq, topic, payload, wall)"
                " VALUES (?, ?, ?, ?, ?, ?)",
                [(r.session, r.kind, r.seq, r.topic, r.payload, wall) for r in records],
            )
            last_id = db.execute("SELECT last_insert_rowid()").fetchone()[0]
            top: dict[tuple[str, str], int] = {}
            for r in records:
                top[(r.session, r.kind)] = max(top.get((r.session, r.kind), 0), r.seq)
            db.executemany(
                "INSERT INTO sessions (session, kind, last_seq) VALUES (?, ?, ?)"
                " ON CONFLICT (session, kind) DO UPDATE SET last_seq ="
                " max(last_seq, excluded.last_seq)",
                [(s, k, q) for (s, k), q in top.items()],
            )
            with self._counts_lock:
                total = self._bytes + added
            evicted, freed = (
                self._evict(total - self.max_bytes) if total > self.max_bytes else (0, 0)
            )
            db.execute("COMMIT")
        except BaseException:
            if db.in_transaction:
                db.execute("ROLLBACK")
            raise
        with self._counts_lock:
            self._rows += len(records) - evicted
            self._bytes += added - freed
            total = self._bytes
        if evicted and not self._evicting:
            self._evicting = True
            _log.warning(
                "outbox_full_evicting_oldest",
                directory=str(self.directory),
                max_bytes=self.max_bytes,
                evicted=evicted,
            )
        elif self._evicting and total < _EPISODE_END * self.max_bytes:
            self._evicting = False
            _log.info("outbox_below_bound", directory=str(self.directory), backlog_bytes=total)
        return Appended(journaled=True, last_id=last_id, evicted=evicted)

    def _evict(self, excess: int) -> tuple[int, int]:
        """Delete the oldest rows until ``excess`` payload bytes are gone; inside
        the append's transaction. Returns (rows, bytes)."""
        db = self._writer
        freed = 0
        victims: list[tuple[int, str, str, int]] = []
        after = 0
        while freed < excess:
            chunk = db.execute(
                "SELECT id, session, kind, seq, length(payload) FROM rows"
                " WHERE id > ? ORDER BY id LIMIT 512",
                (after,),
            ).fetchall()
            if not chunk:
                break
            for rid, session, kind, seq, size in chunk:
                victims.append((rid, session, kind, seq))
                freed += size
                after = rid
                if freed >= excess:
                    break
        if not victims:
            return 0, 0
        db.execute("DELETE FROM rows WHERE id <= ?", (victims[-1][0],))
        by_key: dict[tuple[str, str], list[int]] = {}
        for _, session, kind, seq in victims:
            by_key.setdefault((session, kind), []).append(seq)
        for (session, kind), seqs in by_key.items():
            for lo, hi in merge_ranges(seqs):
                self._add_dropped(session, kind, lo, hi)
        return len(victims), freed

    def _add_dropped(self, session: str, kind: str, lo: int, hi: int) -> None:
        db = self._writer
        # Oldest first, so a new range nearly always extends the last one.
        joined = db.execute(
            "UPDATE dropped SET hi = ? WHERE session = ? AND kind = ? AND hi = ?",
            (hi, session, kind, lo - 1),
        ).rowcount
        if not joined:
            db.execute(
                "INSERT INTO dropped (session, kind, lo, hi) VALUES (?, ?, ?, ?)",
                (session, kind, lo, hi),
            )

    # ------------------------------------------------------------------ the publisher's side

    def last_id(self) -> int:
        """The id of the newest row (0 for an empty outbox): where this run's live rows begin."""
        with self._read_lock:
            row = self._reader.execute("SELECT COALESCE(MAX(id), 0) FROM rows").fetchone()
        return int(row[0])

    def rows(self, after: int, limit: int, *, upto: int | None = None) -> list[Row]:
        """Up to ``limit`` rows with ``after < id`` (``<= upto`` if given), in id order."""
        sql = "SELECT id, session, kind, seq, topic, payload FROM rows WHERE id > ?"
        args: tuple[int, ...] = (after,)
        if upto is not None:
            sql += " AND id <= ?"
            args = (after, upto)
        with self._read_lock:
            found = self._reader.execute(sql + " ORDER BY id LIMIT ?", (*args, limit)).fetchall()
        return [Row(i, s, k, q, t, bytes(p)) for i, s, k, q, t, p in found]

    def ack(self, session: str, kind: str, ranges: Iterable[tuple[int, int]]) -> int:
        """Delete exactly the rows of ``session``/``kind`` whose seq is in ``ranges``.

        Returns the number of rows deleted (0 for an ack of rows already gone).
        A delete needs room in the WAL too: on a full disk nothing is deleted,
        the failure is counted (``ack_failures``) and 0 returned; the rows are
        sent again and the hub acks them again.
        """
        return len(self.ack_rows(session, kind, ranges))

    def ack_rows(self, session: str, kind: str, ranges: Iterable[tuple[int, int]]) -> list[int]:
        """:meth:`ack`, returning the ids of the rows deleted (the publisher's window)."""
        spans = [(int(lo), int(hi)) for lo, hi in ranges]
        if not spans:
            return []
        db = self._reader
        ids: list[int] = []
        freed = 0
        with self._read_lock:
            try:
                db.execute("BEGIN IMMEDIATE")
                for lo, hi in spans:
                    for rid, size in db.execute(
                        "DELETE FROM rows WHERE session = ? AND kind = ? AND seq BETWEEN ? AND ?"
                        " RETURNING id, length(payload)",
                        (session, kind, lo, hi),
                    ).fetchall():
                        ids.append(rid)
                        freed += size
                db.execute("COMMIT")
            except (sqlite3.Error, OSError) as exc:
                if db.in_transaction:
                    db.execute("ROLLBACK")
                if not _disk_full(exc):
                    raise
                self._ack_failures += 1
                if self._ack_failures == 1:
                    _log.warning("outbox_ack_failed", directory=str(self.directory), error=str(exc))
                return []
            except BaseException:
                if db.in_transaction:
                    db.execute("ROLLBACK")
                raise
        with self._counts_lock:
            self._rows -= len(ids)
            self._bytes -= freed
        return ids

    # ------------------------------------------------------------------ reporting

    def stats(self) -> OutboxStats:
        """The backlog, the drops and the errors, now."""
        with self._read_lock:
            db = self._reader
            db.execute("BEGIN")
            try:
                by_kind = dict(db.execute("SELECT kind, COUNT(*) FROM rows GROUP BY kind"))
                rows, size = db.execute(
                    "SELECT COUNT(*), COALESCE(SUM(length(payload)), 0) FROM rows"
                ).fetchone()
                oldest = db.execute("SELECT wall FROM rows ORDER BY id LIMIT 1").fetchone()
                dropped_by_kind = dict(
                    db.execute("SELECT kind, SUM(hi - lo + 1) FROM dropped GROUP BY kind")
                )
            finally:
                db.execute("COMMIT")
        return OutboxStats(
            backlog=rows,
            backlog_bytes=size,
            backlog_by_kind={k: by_kind.get(k, 0) for k in KINDS},
            oldest_age=None if oldest is None else max(0.0, self._wall() - oldest[0]),
            dropped=sum(dropped_by_kind.values()),
            dropped_by_kind={k: dropped_by_kind.get(k, 0) for k in KINDS},
            unjournaled=self._unjournaled,
            error=self._error,
            max_bytes=self.max_bytes,
            ack_failures=self._ack_failures,
            sync=self.sync,
            evicting=self._evicting,
            directory=str(self.directory),
        )

    @property
    def unjournaled(self) -> int:
        return self._unjournaled

    @property
    def error(self) -> str | None:
        return self._error

    @property
    def backlog(self) -> int:
        """Rows in the outbox (kept in memory, no query)."""
        with self._counts_lock:
            return int(self._rows)

    def sessions(self, current: str | None = None) -> dict[str, SessionReport]:
        """Per session with rows or drops in the outbox (and ``current``): its
        last seq, backlog and drops by kind, for the bot's status (specs/outbox.md §6)."""
        with self._read_lock:
            db = self._reader
            db.execute("BEGIN")
            try:
                backlog = db.execute(
                    "SELECT session, kind, COUNT(*) FROM rows GROUP BY session, kind"
                ).fetchall()
                dropped = db.execute(
                    "SELECT session, kind, lo, hi FROM dropped ORDER BY session, kind, lo"
                ).fetchall()
                stored = db.execute("SELECT session, kind, last_seq FROM sessions").fetchall()
            finally:
                db.execute("COMMIT")
        names = {s for s, _, _ in backlog} | {s for s, _, _, _ in dropped}
        if current is not None:
            names.add(current)
        last: dict[tuple[str, str], int] = {(s, k): q for s, k, q in stored}
        with self._counts_lock:
            seen = list(self._last_seq.items())
        for key, q in seen:
            last[key] = max(last.get(key, 0), q)
        out: dict[str, SessionReport] = {}
        for name in sorted(names):
            ranges: dict[str, list[list[int]]] = {k: [] for k in KINDS}
            for s, k, lo, hi in dropped:
                if s == name:
                    ranges[k].append([lo, hi])
            out[name] = SessionReport(
                last_seq={k: last.get((name, k), 0) for k in KINDS},
                backlog={
                    k: next((n for s, kk, n in backlog if s == name and kk == k), 0) for k in KINDS
                },
                dropped={k: sum(hi - lo + 1 for lo, hi in ranges[k]) for k in KINDS},
                dropped_ranges=ranges,
            )
        return out
