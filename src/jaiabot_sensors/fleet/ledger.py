"""The hub's completeness ledger: what it holds of each bot; its status (specs/fleet.md §8, §10).

``DIR/ledger.sqlite3`` (SQLite, WAL) keeps, per stream (bot, session,
kind): the ``seq`` ranges received, how many, first and last seen (the hub's
wall clock); per archive file the byte offset up to which its lines are
committed here; each bot's last ``bot_status`` and what it reported of every
session (last seq, backlog, drops); and the rejected messages per reason.

The archive files are the truth and the ledger their index: every line up to a
file's committed offset is in the ranges, and the lines past it are read back
into the ledger when the hub starts (:mod:`.archive`). That is why
``synchronous=NORMAL`` is enough here: a commit that a power loss rolls back
is rebuilt from the files, which were fsynced before it.

:func:`archive_status` opens the ledger read-only (a running hub may be
writing it) and returns the ``hub status`` JSON object; :func:`format_status`
is its text.
"""

from __future__ import annotations

import bisect
import contextlib
import json
import math
import sqlite3
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from jaiabot_sensors.fleet.topics import FLEET_VERSION, KINDS, Kind

__all__ = [
    "LEDGER_NAME",
    "Ledger",
    "LedgerError",
    "LedgerState",
    "RangeSet",
    "Reported",
    "StreamKey",
    "StreamState",
    "archive_status",
    "format_status",
    "status_json",
]

LEDGER_NAME: Final = "ledger.sqlite3"
_SCHEMA_VERSION: Final = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS streams (
    bot INTEGER NOT NULL, session TEXT NOT NULL, kind TEXT NOT NULL,
    received INTEGER NOT NULL, first_seen REAL NOT NULL, last_seen REAL NOT NULL,
    PRIMARY KEY (bot, session, kind));
CREATE TABLE IF NOT EXISTS ranges (
    bot INTEGER NOT NULL, session TEXT NOT NULL, kind TEXT NOT NULL,
    lo INTEGER NOT NULL, hi INTEGER NOT NULL,
    PRIMARY KEY (bot, session, kind, lo));
CREATE TABLE IF NOT EXISTS files (name TEXT PRIMARY KEY, committed INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS bot_status (
    bot INTEGER PRIMARY KEY, payload TEXT NOT NULL, received REAL NOT NULL);
CREATE TABLE IF NOT EXISTS reported (
    bot INTEGER NOT NULL, session TEXT NOT NULL, kind TEXT NOT NULL,
    last_seq INTEGER NOT NULL, backlog INTEGER NOT NULL, dropped INTEGER NOT NULL,
    dropped_ranges TEXT NOT NULL,
    PRIMARY KEY (bot, session, kind));
CREATE TABLE IF NOT EXISTS rejected (reason TEXT PRIMARY KEY, count INTEGER NOT NULL);
"""


class LedgerError(Exception):
    """The ledger cannot be opened or read (not a hub archive, another schema)."""


@dataclass(frozen=True, slots=True, order=True)
class StreamKey:
    """One ``seq`` series: a bot's records of one kind in one session."""

    bot: int
    session: str
    kind: Kind


class RangeSet:
    """Sorted, disjoint, inclusive ``seq`` ranges, with membership by bisection."""

    __slots__ = ("_his", "_los")

    def __init__(self, ranges: Iterable[tuple[int, int]] = ()) -> None:
        self._los: list[int] = []
        self._his: list[int] = []
        for lo, hi in _merged(ranges):
            self._los.append(lo)
            self._his.append(hi)

    def __contains__(self, seq: int) -> bool:
        i = bisect.bisect_right(self._los, seq) - 1
        return i >= 0 and seq <= self._his[i]

    def add(self, seq: int) -> None:
        i = bisect.bisect_right(self._los, seq) - 1
        if i >= 0 and seq <= self._his[i]:
            return
        joins_left = i >= 0 and self._his[i] == seq - 1
        joins_right = i + 1 < len(self._los) and self._los[i + 1] == seq + 1
        if joins_left and joins_right:
            self._his[i] = self._his[i + 1]
            del self._los[i + 1], self._his[i + 1]
        elif joins_left:
            self._his[i] = seq
        elif joins_right:
            self._los[i + 1] = seq
        else:
            self._los.insert(i + 1, seq)
            self._his.insert(i + 1, seq)

    def ranges(self) -> list[tuple[int, int]]:
        return list(zip(self._los, self._his, strict=True))

    def __len__(self) -> int:
        return sum(hi - lo + 1 for lo, hi in zip(self._los, self._his, strict=True))

    @property
    def first(self) -> int | None:
        return self._los[0] if self._los else None

    @property
    def last(self) -> int | None:
        return self._his[-1] if self._his else None

    def gaps(self, upto: int) -> list[tuple[int, int]]:
        """The ranges of 1..``upto`` not in the set."""
        out: list[tuple[int, int]] = []
        nxt = 1
        for lo, hi in zip(self._los, self._his, strict=True):
            if lo > upto:
                break
            if lo > nxt:
                out.append((nxt, lo - 1))
            nxt = max(nxt, hi + 1)
        if nxt <= upto:
            out.append((nxt, upto))
        return out


def _merged(ranges: Iterable[tuple[int, int]]) -> list[tuple[int, int]]:
    """Overlapping or touching ranges merged, sorted."""
    out: list[tuple[int, int]] = []
    for lo, hi in sorted(ranges):
        if out and lo <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


@dataclass(slots=True)
class StreamState:
    """What the ledger holds of one stream."""

    seqs: RangeSet = field(default_factory=RangeSet)
    first_seen: float = math.nan
    last_seen: float = math.nan


@dataclass(frozen=True, slots=True)
class Reported:
    """What a bot's status said of one of its streams (its last word)."""

    last_seq: int
    backlog: int
    dropped: int
    dropped_ranges: tuple[tuple[int, int], ...]


@dataclass(slots=True)
class LedgerState:
    """The whole ledger in memory, as the hub's writer keeps it."""

    streams: dict[StreamKey, StreamState] = field(default_factory=dict)
    files: dict[str, int] = field(default_factory=dict)
    status: dict[int, tuple[dict[str, Any], float]] = field(default_factory=dict)
    reported: dict[StreamKey, Reported] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    #: Per bot, its sessions in the order the hub took their statuses as the
    #: bot's current one: which of two sessions is the later, without the
    #: bot's clock (specs/fleet.md §3).
    order: dict[int, list[str]] = field(default_factory=dict)


def _connect(path: Path, *, readonly: bool) -> sqlite3.Connection:
    if readonly:
        # A file URI needs an absolute path: `hub status --archive ./archive`.
        uri = path.resolve().as_uri()
        db = sqlite3.connect(f"{uri}?mode=ro", uri=True, isolation_level=None)
    else:
        db = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=NORMAL")
    db.execute("PRAGMA busy_timeout=5000")
    return db


class Ledger:
    """The SQLite file of one archive. Open it with :meth:`open` (the hub,
    read-write, creates it) or :meth:`read` (``hub status``, read-only).

    Raises:
        LedgerError: a file that is not this ledger.
    """

    def __init__(self, db: sqlite3.Connection, path: Path) -> None:
        self._db = db
        self.path = path

    @classmethod
    def open(cls, path: Path) -> Ledger:
        try:
            db = _connect(path, readonly=False)
            db.executescript(_SCHEMA)
            db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(_SCHEMA_VERSION),))
        except sqlite3.DatabaseError as exc:
            raise LedgerError(f"{path}: {exc}") from None
        ledger = cls(db, path)
        ledger._check_schema()
        return ledger

    @classmethod
    def read(cls, path: Path) -> Ledger:
        if not path.is_file():
            raise LedgerError(f"{path}: no ledger (not a hub archive)")
        try:
            ledger = cls(_connect(path, readonly=True), path)
            ledger._check_schema()
        except sqlite3.DatabaseError as exc:
            raise LedgerError(f"{path}: {exc}") from None
        return ledger

    def _check_schema(self) -> None:
        try:
            row = self._db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
        except sqlite3.DatabaseError as exc:
            raise LedgerError(f"{self.path}: {exc}") from None
        if row is None or row[0] != str(_SCHEMA_VERSION):
            raise LedgerError(
                f"{self.path}: ledger schema {row and row[0]!r}, not {_SCHEMA_VERSION}"
            )

    def close(self) -> None:
        self._db.close()

    def load(self) -> LedgerState:
        """Everything, for the writer's memory."""
        state = LedgerState()
        db = self._db
        ranges: dict[StreamKey, list[tuple[int, int]]] = {}
        for bot, session, kind, lo, hi in db.execute(
            "SELECT bot, session, kind, lo, hi FROM ranges"
        ):
            ranges.setdefault(StreamKey(bot, session, kind), []).append((lo, hi))
        for bot, session, kind, _n, first, last in db.execute("SELECT * FROM streams"):
            key = StreamKey(bot, session, kind)
            state.streams[key] = StreamState(RangeSet(ranges.get(key, ())), first, last)
        state.files = dict(db.execute("SELECT name, committed FROM files"))
        for bot, payload, received in db.execute("SELECT bot, payload, received FROM bot_status"):
            state.status[bot] = (json.loads(payload), received)
        for bot, session, kind, last_seq, backlog, dropped, dr in db.execute(
            "SELECT * FROM reported"
        ):
            state.reported[StreamKey(bot, session, kind)] = Reported(
                last_seq, backlog, dropped, tuple(tuple(r) for r in json.loads(dr))
            )
        state.rejected = dict(db.execute("SELECT reason, count FROM rejected"))
        for key, value in db.execute("SELECT key, value FROM meta WHERE key LIKE 'order/%'"):
            state.order[int(key.removeprefix("order/"))] = list(json.loads(value))
        return state

    def commit(
        self,
        state: LedgerState,
        *,
        streams: Iterable[StreamKey] = (),
        files: Iterable[str] = (),
        bots: Iterable[int] = (),
        reasons: Iterable[str] = (),
    ) -> None:
        """Write what changed in ``state`` (these streams, files, bots' status,
        rejection reasons) in one transaction; nothing of it on an error.

        Raises:
            sqlite3.Error: the write failed (disk full, I/O); rolled back.
        """
        db = self._db
        db.execute("BEGIN IMMEDIATE")
        try:
            for key in streams:
                s = state.streams[key]
                k = (key.bot, key.session, key.kind)
                db.execute("DELETE FROM ranges WHERE bot = ? AND session = ? AND kind = ?", k)
                db.executemany(
                    "INSERT INTO ranges VALUES (?, ?, ?, ?, ?)",
                    ((*k, lo, hi) for lo, hi in s.seqs.ranges()),
                )
                db.execute(
                    "INSERT OR REPLACE INTO streams VALUES (?, ?, ?, ?, ?, ?)",
                    (*k, len(s.seqs), s.first_seen, s.last_seen),
                )
            db.executemany(
                "INSERT OR REPLACE INTO files VALUES (?, ?)",
                ((name, state.files[name]) for name in files),
            )
            for bot in bots:
                payload, received = state.status[bot]
                db.execute(
                    "INSERT OR REPLACE INTO bot_status VALUES (?, ?, ?)",
                    (bot, json.dumps(payload), received),
                )
                db.execute(
                    "INSERT OR REPLACE INTO meta VALUES (?, ?)",
                    (f"order/{bot}", json.dumps(state.order.get(bot, []))),
                )
                for key, rep in state.reported.items():
                    if key.bot == bot:
                        db.execute(
                            "INSERT OR REPLACE INTO reported VALUES (?, ?, ?, ?, ?, ?, ?)",
                            (
                                key.bot,
                                key.session,
                                key.kind,
                                rep.last_seq,
                                rep.backlog,
                                rep.dropped,
                                json.dumps([list(r) for r in rep.dropped_ranges]),
                            ),
                        )
            db.executemany(
                "INSERT OR REPLACE INTO rejected VALUES (?, ?)",
                ((r, state.rejected[r]) for r in reasons),
            )
            db.execute("COMMIT")
        except BaseException:
            # SQLite may have rolled back already (an I/O error does): the
            # error to raise is the first one, not the rollback's.
            if db.in_transaction:
                with contextlib.suppress(sqlite3.Error):
                    db.execute("ROLLBACK")
            raise


# --------------------------------------------------------------------------- status


def _stream_json(
    state: StreamState | None, rep: Reported | None, *, reporting: bool, listed: bool
) -> dict[str, Any]:
    seqs = state.seqs if state is not None else RangeSet()
    reported_last = rep.last_seq if rep is not None else None
    upto = max(seqs.last or 0, reported_last or 0)
    gaps = seqs.gaps(upto)
    if rep is not None and listed:
        backlog: int | None = rep.backlog
    else:
        # Not in the bot's last status: it holds nothing of the session (or
        # never said a word: null).
        backlog = 0 if reporting else None
    return {
        "received": len(seqs),
        "first_seq": seqs.first,
        "last_seq": seqs.last,
        "reported_last_seq": reported_last,
        "missing": sum(hi - lo + 1 for lo, hi in gaps),
        "gaps": [list(g) for g in gaps],
        "first_seen": _num(state.first_seen) if state is not None else None,
        "last_seen": _num(state.last_seen) if state is not None else None,
        "backlog": backlog,
        "dropped": rep.dropped if rep is not None else 0,
        "dropped_ranges": [list(r) for r in rep.dropped_ranges] if rep is not None else [],
    }


def _num(x: float) -> float | None:
    return None if math.isnan(x) else x


def _listed(status: Mapping[str, Any] | None, session: str) -> bool:
    sessions = status.get("sessions") if status is not None else None
    return isinstance(sessions, dict) and session in sessions


def status_json(state: LedgerState, archive: str, now: float | None = None) -> dict[str, Any]:
    """The ``hub status`` object of a ledger's state (specs/fleet.md §10)."""
    keys = set(state.streams) | set(state.reported)
    by_bot: dict[int, dict[str, set[Kind]]] = {}
    for key in keys:
        by_bot.setdefault(key.bot, {}).setdefault(key.session, set()).add(key.kind)
    for bot in state.status:
        by_bot.setdefault(bot, {})
    bots = []
    for bot in sorted(by_bot):
        status = state.status.get(bot)
        payload = status[0] if status is not None else None
        sessions = []
        for session in sorted(by_bot[bot]):
            listed = _listed(payload, session)
            kinds = {}
            for kind in KINDS:
                key = StreamKey(bot, session, kind)
                if key in state.streams or key in state.reported:
                    kinds[kind] = _stream_json(
                        state.streams.get(key),
                        state.reported.get(key),
                        reporting=payload is not None,
                        listed=listed,
                    )
            reading = kinds.get("reading") or _stream_json(
                None, None, reporting=payload is not None, listed=listed
            )
            sessions.append({"session": session, **reading, "kinds": kinds})
        seen = [s["last_seen"] for s in sessions if s["last_seen"] is not None]
        bots.append(
            {
                "bot": bot,
                "last_seen": max(seen) if seen else None,
                "status": _bot_status_json(status),
                "sessions": sessions,
            }
        )
    return {
        "event": "hub_status",
        "v": FLEET_VERSION,
        "archive": archive,
        "time": time.time() if now is None else now,
        "rejected": dict(sorted(state.rejected.items())),
        "bots": bots,
    }


def _bot_status_json(status: tuple[dict[str, Any], float] | None) -> dict[str, Any] | None:
    if status is None:
        return None
    payload, received = status
    return {
        "session": payload.get("session"),
        "time": payload.get("time"),
        "received": received,
        "unjournaled": payload.get("unjournaled"),
        "outbox_error": payload.get("outbox_error"),
    }


def archive_status(directory: Path, now: float | None = None) -> dict[str, Any]:
    """The ``hub status`` object of the archive at ``directory``, read-only.

    What the ledger has committed: records a crashed hub wrote past its
    committed offsets are counted when a hub starts on the archive again.

    Raises:
        LedgerError: no archive, or not one a hub made.
    """
    if not directory.is_dir():
        raise LedgerError(f"{directory}: no such archive directory")
    ledger = Ledger.read(directory / LEDGER_NAME)
    try:
        state = ledger.load()
    except sqlite3.DatabaseError as exc:
        raise LedgerError(f"{ledger.path}: {exc}") from None
    finally:
        ledger.close()
    return status_json(state, str(directory), now)


def _when(t: float | None) -> str:
    if t is None:
        return "never"
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def _ranges_text(ranges: list[list[int]], limit: int = 8) -> str:
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in ranges[:limit]]
    if len(ranges) > limit:
        parts.append(f"… ({len(ranges) - limit} more)")
    return ", ".join(parts) or "none"


def _lines(obj: dict[str, Any]) -> Iterator[str]:
    yield f"archive {obj['archive']}"
    if obj["rejected"]:
        yield "rejected messages: " + ", ".join(f"{k} {v}" for k, v in obj["rejected"].items())
    if not obj["bots"]:
        yield "no bot yet"
    for bot in obj["bots"]:
        st = bot["status"]
        said = (
            f"; status received {_when(st['received'])}"
            + (f", {st['unjournaled']} unjournaled" if st["unjournaled"] else "")
            + (f", outbox error: {st['outbox_error']}" if st["outbox_error"] else "")
            if st is not None
            else "; no status received"
        )
        yield f"bot {bot['bot']}: last seen {_when(bot['last_seen'])}{said}"
        for s in bot["sessions"]:
            yield f"  session {s['session']}"
            for kind, k in s["kinds"].items():
                seqs = (
                    f"seq {k['first_seq']}-{k['last_seq']}"
                    if k["first_seq"] is not None
                    else "none"
                )
                tail = (
                    f" (bot at {k['reported_last_seq']})"
                    if k["reported_last_seq"] is not None
                    else ""
                )
                backlog = "?" if k["backlog"] is None else k["backlog"]
                yield (
                    f"    {kind:<7} received {k['received']}, {seqs}{tail}, "
                    f"missing {k['missing']}, gaps {_ranges_text(k['gaps'])}, "
                    f"backlog {backlog}, dropped {k['dropped']}, "
                    f"last seen {_when(k['last_seen'])}"
                )


def format_status(obj: dict[str, Any]) -> str:
    """The text of a :func:`status_json` object, one line per bot, session and kind."""
    return "\n".join(_lines(obj))
