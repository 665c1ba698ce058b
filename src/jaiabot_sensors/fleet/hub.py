"""The hub: every bot's records into a durable archive, then acknowledged (specs/fleet.md §7-§9).

Two parts, two threads:

* :class:`Store` (no I/O but files): validates a batch of messages, drops
  the records it already holds (by bot, session, kind, seq), appends the new
  ones to the archive (:mod:`.archive`), fsyncs, commits the ledger
  (:mod:`.ledger`) and says which records to acknowledge.
* :class:`Hub`: a paho-mqtt client (MQTT 5, persistent session, QoS 1) whose
  callbacks only put messages on a bounded queue, and a writer thread that
  hands them to the store in batches, then publishes the :class:`~.topics.Ack`
  of every record of the batch (duplicates too) and only then gives the
  broker its PUBACKs (paho's ``manual_ack``): a message the hub never made
  durable is re-delivered by the broker when the hub reconnects, and re-sent
  by the bot in any case (specs/fleet.md §6).

A failing writer keeps its exception; :meth:`Hub.check` and :meth:`Hub.stop`
raise it as :class:`HubFailure`.
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.fleet.archive import Archive, safe_session
from jaiabot_sensors.fleet.ledger import (
    LEDGER_NAME,
    Ledger,
    LedgerState,
    Reported,
    StreamKey,
    StreamState,
)
from jaiabot_sensors.fleet.settings import parse_mqtt_url
from jaiabot_sensors.fleet.topics import (
    ACK,
    KINDS,
    STATUS,
    Ack,
    ProtocolError,
    ack_topic,
    bot_filter,
    merge_ranges,
    parse_topic,
    record_id,
)

__all__ = [
    "DEFAULT_CLIENT_ID",
    "MAX_NUMBER",
    "MAX_PAYLOAD",
    "BatchResult",
    "Hub",
    "HubFailure",
    "HubStats",
    "Message",
    "Store",
]

log = get_logger(__name__)

DEFAULT_CLIENT_ID: Final = "jaiabot-sensors-hub"
#: A payload larger than this is refused (``too_large``): no record of the
#: project comes near it, and the archive must not take a stray file.
MAX_PAYLOAD: Final = 1 << 20
#: Seconds the broker keeps the hub's session (its subscription and the
#: messages queued for it) while the hub is away: a week.
SESSION_EXPIRY: Final = 7 * 86400
#: How many unacknowledged messages the broker may have in flight to the hub
#: (MQTT 5 Receive Maximum); the queue below holds two connections' worth.
RECEIVE_MAXIMUM: Final = 1000
#: Messages per batch at most: one fsync per file per batch.
MAX_BATCH: Final = 2000


class HubFailure(RuntimeError):
    """The hub's writer thread ended on an unexpected exception (its ``__cause__``)."""


@dataclass(frozen=True, slots=True)
class Message:
    """One MQTT message as the client received it. ``generation`` counts the
    connections: a PUBACK goes only on the connection the message came by."""

    topic: str
    payload: bytes
    qos: int = 1
    retain: bool = False
    mid: int = 0
    generation: int = 0


@dataclass(slots=True)
class BatchResult:
    """What :meth:`Store.accept` did with one batch."""

    acks: list[tuple[int, Ack]] = field(default_factory=list)
    archived: int = 0
    duplicates: int = 0
    statuses: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    #: The archive write failed: the new records were not stored (nor acked).
    write_error: OSError | None = None


@dataclass(frozen=True, slots=True)
class _Record:
    key: StreamKey
    seq: int
    line: bytes


def _status_key(payload: dict[str, Any]) -> tuple[str, int, float]:
    """The order of a bot's status messages: session ids sort by start, and
    within one session the ``last_seq`` only grow; the bot's ``time`` last
    (a bot clock stepped back does not freeze the status)."""
    session = payload.get("session")
    session = session if isinstance(session, str) else ""
    sessions = payload.get("sessions")
    mine = sessions.get(session) if isinstance(sessions, dict) else None
    last = mine.get("last_seq") if isinstance(mine, dict) else None
    total = sum(_count(v) for v in last.values()) if isinstance(last, dict) else 0
    t = payload.get("time")
    return session, total, float(t) if isinstance(t, int | float) else -math.inf


def _older(new: dict[str, Any], held: dict[str, Any], order: list[str]) -> bool:
    """Whether status ``new`` is older than ``held``, the bot's current one.

    Within a session by :func:`_status_key`. Between two sessions by the order
    the hub first took each as current (``order``), never by their ids: an id
    starts with the bot's clock at start, and a Pi without a clock of its own
    may start a session before the previous one's time. A session the held
    status lists besides its own is older (a bot lists its earlier sessions
    that still have rows or drops). Any other session the hub has never taken
    is a new one.
    """
    ns, hs = _status_key(new)[0], _status_key(held)[0]
    if ns == hs:
        return _status_key(new) < _status_key(held)
    listed = held.get("sessions")
    if isinstance(listed, dict) and ns in listed:
        return True
    if hs not in order:
        order.append(hs)  # a ledger from before the order was kept
    return ns in order and order.index(ns) < order.index(hs)


#: The largest bot id, seq or count the hub takes: the largest integer a
#: JSON reader keeps exactly (a double's 53 bits), far inside SQLite's 64.
MAX_NUMBER: Final = 2**53 - 1


def _count(raw: object) -> int:
    ok = isinstance(raw, int) and not isinstance(raw, bool) and 0 <= raw <= MAX_NUMBER
    return raw if ok else 0  # type: ignore[return-value]  # an int, checked above


def _reported(sessions: dict[str, Any], bot: int) -> dict[StreamKey, Reported]:
    out: dict[StreamKey, Reported] = {}
    for session, info in sessions.items():
        if not isinstance(info, dict) or not isinstance(session, str) or not safe_session(session):
            continue
        parts: dict[str, dict[str, Any]] = {}
        for k in ("last_seq", "backlog", "dropped", "dropped_ranges"):
            v = info.get(k)
            parts[k] = v if isinstance(v, dict) else {}
        for kind in KINDS:
            if not any(kind in parts[k] for k in parts):
                continue
            ranges = parts["dropped_ranges"].get(kind)
            clean = tuple(
                (r[0], r[1])
                for r in (ranges if isinstance(ranges, list) else [])
                if isinstance(r, list) and len(r) == 2 and all(_count(x) for x in r)
            )
            out[StreamKey(bot, session, kind)] = Reported(
                _count(parts["last_seq"].get(kind)),
                _count(parts["backlog"].get(kind)),
                _count(parts["dropped"].get(kind)),
                clean,
            )
    return out


class Store:
    """The archive and its ledger behind the hub's writer: one thread uses it.

    Args:
        directory: the archive directory (created if missing).
        rotate_bytes: the size a file rotates at.
    """

    def __init__(self, directory: Path, rotate_bytes: int = 64 << 20) -> None:
        self.directory = directory
        self.archive = Archive(directory, rotate_bytes)
        self._ledger: Ledger | None = None
        self.state = LedgerState()
        #: What changed in memory but is not committed yet (a failed commit
        #: is tried again with the next batch).
        self._dirty_streams: set[StreamKey] = set()
        self._dirty_files: set[str] = set()
        self._dirty_bots: set[int] = set()
        self._dirty_reasons: set[str] = set()
        self.ledger_error: Exception | None = None
        self._logged_reasons: set[str] = set()

    def open(self) -> None:
        """Lock the archive, load the ledger, read back what the files hold
        past its committed offsets, cut a torn line, and commit that.

        Raises:
            ArchiveLocked: another hub has the archive.
            LedgerError: ``ledger.sqlite3`` is not a ledger.
            OSError: the archive cannot be read or made consistent.
        """
        self.archive.lock()
        try:
            self._ledger = Ledger.open(self.directory / LEDGER_NAME)
            self.state = self._ledger.load()
            found = self.archive.recover(self.state.files)
        except BaseException:
            self.close()
            raise
        for key, seq, _name, mtime in found.records:
            self._add(key, seq, mtime)
        for name, offset in found.offsets.items():
            self.state.files[name] = offset
            self._dirty_files.add(name)
        if found.records or found.torn or found.short:
            log.info(
                "archive_recovered",
                records=len(found.records),
                torn_lines_cut=len(found.torn),
                unreadable_lines=found.unreadable,
            )
        self._commit()

    def close(self) -> None:
        if self._ledger is not None:
            self._commit()
            self._ledger.close()
            self._ledger = None
        self.archive.close()

    def _add(self, key: StreamKey, seq: int, when: float) -> None:
        s = self.state.streams.get(key)
        if s is None:
            s = self.state.streams[key] = StreamState(first_seen=when, last_seen=when)
        s.seqs.add(seq)
        s.first_seen = when if math.isnan(s.first_seen) else min(s.first_seen, when)
        s.last_seen = when if math.isnan(s.last_seen) else max(s.last_seen, when)
        self._dirty_streams.add(key)

    def _reject(self, result: BatchResult, reason: str, msg: Message, detail: str) -> None:
        result.rejected[reason] = result.rejected.get(reason, 0) + 1
        self.state.rejected[reason] = self.state.rejected.get(reason, 0) + 1
        self._dirty_reasons.add(reason)
        if reason not in self._logged_reasons:
            # Once per reason and run: a bot gone wrong sends the same fault
            # at full rate; the count is in the ledger and in `hub status`.
            self._logged_reasons.add(reason)
            log.warning(
                "message_rejected", reason=reason, topic=msg.topic[:200], detail=detail[:200]
            )

    def _status(self, result: BatchResult, msg: Message, bot: int, now: float) -> None:
        if len(msg.payload) > MAX_PAYLOAD:
            self._reject(result, "status", msg, f"{len(msg.payload)} bytes")
            return
        try:
            obj = json.loads(msg.payload.decode("utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            self._reject(result, "status", msg, f"not JSON: {exc}")
            return
        if (
            not isinstance(obj, dict)
            or obj.get("event") != "bot_status"
            or obj.get("bot") != bot
            or isinstance(obj.get("bot"), bool)
            or not isinstance(obj.get("sessions"), dict)
        ):
            self._reject(result, "status", msg, "not a bot_status of this topic's bot")
            return
        old = self.state.status.get(bot)
        order = self.state.order.setdefault(bot, [])
        if old is not None and _older(obj, old[0], order):
            return  # an older one, delivered late (a queued copy after the retained one)
        session = _status_key(obj)[0]
        if session not in order:
            order.append(session)
        self.state.status[bot] = (obj, now)
        reported = _reported(obj["sessions"], bot)
        for key, rep in list(self.state.reported.items()):
            if key.bot == bot and key not in reported:
                # The bot no longer lists the session: it holds nothing of it.
                self.state.reported[key] = Reported(
                    rep.last_seq, 0, rep.dropped, rep.dropped_ranges
                )
        for key, rep in reported.items():
            old_rep = self.state.reported.get(key)
            last = max(rep.last_seq, old_rep.last_seq) if old_rep is not None else rep.last_seq
            self.state.reported[key] = Reported(last, rep.backlog, rep.dropped, rep.dropped_ranges)
        self._dirty_bots.add(bot)
        result.statuses += 1

    def _record(self, result: BatchResult, msg: Message, bot: int, kind: str) -> _Record | None:
        payload = msg.payload
        if len(payload) > MAX_PAYLOAD:
            self._reject(result, "too_large", msg, f"{len(payload)} bytes")
            return None
        if b"\n" in payload or b"\r" in payload:
            # The archive is one record a line: a payload is stored verbatim.
            self._reject(result, "multiline", msg, "a payload is one line")
            return None
        try:
            obj = json.loads(payload.decode("utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            self._reject(result, "json", msg, str(exc))
            return None
        if not isinstance(obj, dict):
            self._reject(result, "json", msg, "not a JSON object")
            return None
        try:
            rid = record_id(obj)
        except ProtocolError as exc:
            self._reject(result, "identity", msg, str(exc))
            return None
        if rid.bot > MAX_NUMBER or rid.seq > MAX_NUMBER:
            self._reject(result, "identity", msg, f"bot or seq over {MAX_NUMBER}")
            return None
        if rid.bot != bot:
            self._reject(result, "bot_mismatch", msg, f"payload bot {rid.bot}")
            return None
        if rid.kind != kind:
            self._reject(result, "kind_mismatch", msg, f"payload event {rid.kind}")
            return None
        if not safe_session(rid.session):
            self._reject(result, "session", msg, f"session {rid.session!r}")
            return None
        return _Record(StreamKey(rid.bot, rid.session, rid.kind), rid.seq, payload + b"\n")

    def accept(self, messages: Iterable[Message], now: float | None = None) -> BatchResult:
        """Store a batch: validate, de-duplicate, append, fsync, commit.

        Returns the acks to publish (bot, Ack) for every valid record of the
        batch, new ones only when their write succeeded.

        Raises:
            ArchiveInconsistent: a failed write could not be cut back; the
                store must not take another batch (a restart recovers).
        """
        now = time.time() if now is None else now
        result = BatchResult()
        records: list[_Record] = []
        for msg in messages:
            try:
                parts = parse_topic(msg.topic)
            except ProtocolError as exc:
                self._reject(result, "topic", msg, str(exc))
                continue
            if parts.kind == ACK:
                continue
            if parts.bot > MAX_NUMBER:
                self._reject(result, "topic", msg, f"bot over {MAX_NUMBER}")
                continue
            if parts.kind == STATUS:
                if msg.payload:  # empty: a retained status being cleared
                    self._status(result, msg, parts.bot, now)
                continue
            rec = self._record(result, msg, parts.bot, parts.kind)
            if rec is not None:
                records.append(rec)
        fresh: list[_Record] = []
        seen: set[tuple[StreamKey, int]] = set()
        valid: dict[StreamKey, set[int]] = {}
        for rec in records:
            held = self.state.streams.get(rec.key)
            if held is not None and rec.seq in held.seqs:
                result.duplicates += 1
                valid.setdefault(rec.key, set()).add(rec.seq)
            elif (rec.key, rec.seq) in seen:
                # A second copy in this batch: acked with the first one, once
                # that is written (a failed write must ack neither).
                result.duplicates += 1
            else:
                seen.add((rec.key, rec.seq))
                fresh.append(rec)
        if fresh:
            try:
                offsets = self.archive.append((r.key, r.line) for r in fresh)
            except OSError as exc:
                result.write_error = exc
            else:
                for rec in fresh:
                    self._add(rec.key, rec.seq, now)
                    valid.setdefault(rec.key, set()).add(rec.seq)
                for name, offset in offsets.items():
                    self.state.files[name] = offset
                    self._dirty_files.add(name)
                result.archived = len(fresh)
        for key in valid:
            if key not in self._dirty_streams:
                # A duplicate is a sign of life too.
                stream = self.state.streams[key]
                stream.last_seen = max(stream.last_seen, now)
                self._dirty_streams.add(key)
        self._commit()
        for key in sorted(valid):
            result.acks.append(
                (key.bot, Ack(key.session, key.kind, tuple(merge_ranges(valid[key]))))
            )
        return result

    def _commit(self) -> None:
        """Commit what changed. A failure is kept (:attr:`ledger_error`) and
        the commit retried with the next batch: the records are in the
        fsynced files, which a restart reads back, so the acks may go."""
        if self._ledger is None or not (
            self._dirty_streams or self._dirty_files or self._dirty_bots or self._dirty_reasons
        ):
            return
        try:
            self._ledger.commit(
                self.state,
                streams=self._dirty_streams,
                files=self._dirty_files,
                bots=self._dirty_bots,
                reasons=self._dirty_reasons,
            )
        except Exception as exc:  # sqlite3.Error, OSError: disk full, I/O
            if self.ledger_error is None:
                log.error("ledger_commit_failed", error=repr(exc))
            self.ledger_error = exc
            return
        if self.ledger_error is not None:
            log.info("ledger_commit_resumed")
            self.ledger_error = None
        self._dirty_streams.clear()
        self._dirty_files.clear()
        self._dirty_bots.clear()
        self._dirty_reasons.clear()

    def held(self, key: StreamKey) -> list[tuple[int, int]]:
        """The seq ranges the archive holds of a stream."""
        s = self.state.streams.get(key)
        return s.seqs.ranges() if s is not None else []


@dataclass(slots=True)
class HubStats:
    """Counters of one hub run (the ledger has the archive's totals)."""

    connected: bool = False
    connects: int = 0
    received: int = 0
    archived: int = 0
    duplicates: int = 0
    statuses: int = 0
    rejected: int = 0
    batches: int = 0
    acks_sent: int = 0
    acks_not_queued: int = 0
    write_errors: int = 0
    last_write_error: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "connected": self.connected,
            "connects": self.connects,
            "received": self.received,
            "archived": self.archived,
            "duplicates": self.duplicates,
            "statuses": self.statuses,
            "rejected": self.rejected,
            "batches": self.batches,
            "acks_sent": self.acks_sent,
            "acks_not_queued": self.acks_not_queued,
            "write_errors": self.write_errors,
            "last_write_error": self.last_write_error,
        }


class Hub:
    """The hub: subscribes to every bot, archives, acknowledges.

    Args:
        broker: ``mqtt://HOST[:PORT]``.
        archive: the archive directory.
        client_id: the MQTT client id of its persistent session.
        rotate_bytes: archive files rotate at this size.
        session_expiry: seconds the broker keeps the session while away.
        receive_maximum: unacknowledged messages in flight to the hub.
        keepalive: MQTT keepalive, seconds.

    Use as a context manager, or :meth:`start` / :meth:`stop`; call
    :meth:`check` now and then (the CLI does, twice a second).
    """

    def __init__(
        self,
        broker: str,
        archive: Path,
        *,
        client_id: str = DEFAULT_CLIENT_ID,
        rotate_bytes: int = 64 << 20,
        session_expiry: int = SESSION_EXPIRY,
        receive_maximum: int = RECEIVE_MAXIMUM,
        keepalive: int = 30,
    ) -> None:
        self.host, self.port = parse_mqtt_url(broker)
        self.client_id = client_id
        self.store = Store(archive, rotate_bytes)
        self.session_expiry = session_expiry
        self.receive_maximum = receive_maximum
        self.keepalive = keepalive
        self.stats = HubStats()
        self._queue: queue.Queue[Message] = queue.Queue(maxsize=2 * receive_maximum + 100)
        self._closing = threading.Event()
        self._subscribed = threading.Event()
        self._generation = 0
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._client: Any = None
        self._write_failing = False

    # ------------------------------------------------------------------ life

    def start(self) -> Hub:
        """Open the archive (recovering it), connect, start the writer.

        Raises:
            ArchiveLocked: another hub has the archive.
            LedgerError, OSError: the archive cannot be opened.
        """
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion
        from paho.mqtt.packettypes import PacketTypes
        from paho.mqtt.properties import Properties

        self.store.open()
        client = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            client_id=self.client_id,
            protocol=mqtt.MQTTv5,
            manual_ack=True,
        )
        client.on_connect = self._on_connect
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        client.on_subscribe = self._on_subscribe
        client.reconnect_delay_set(min_delay=1, max_delay=10)
        # The acks waiting for a connection: bounded; one that does not fit
        # is counted, and the bot's re-send brings a new one (specs/fleet.md §4).
        client.max_queued_messages_set(10_000)
        client.max_inflight_messages_set(100)
        props = Properties(PacketTypes.CONNECT)  # type: ignore[no-untyped-call]
        props.SessionExpiryInterval = self.session_expiry
        props.ReceiveMaximum = self.receive_maximum
        client.connect_async(
            self.host, self.port, keepalive=self.keepalive, clean_start=False, properties=props
        )
        self._client = client
        self._thread = threading.Thread(
            target=self._writer, name="jaiabot-sensors-hub", daemon=True
        )
        self._thread.start()
        client.loop_start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Archive and acknowledge what is queued, disconnect, close the archive;
        raise :class:`HubFailure` if the writer had failed."""
        self._closing.set()
        if self._thread is not None:
            self._thread.join(timeout)
        client = self._client
        if client is not None:
            client.disconnect()
            client.loop_stop()
            self._client = None
        if self._thread is not None and not self._thread.is_alive():
            self.store.close()
        self._thread = None
        self.check()

    def check(self) -> None:
        """Raise :class:`HubFailure` if the writer thread died."""
        if self._error is not None:
            raise HubFailure(f"hub writer failed: {self._error!r}") from self._error

    def wait_subscribed(self, timeout: float | None = None) -> bool:
        """Wait until the hub is connected and its subscription confirmed."""
        return self._subscribed.wait(timeout)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> Hub:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ paho's thread

    def _on_connect(
        self, client: Any, userdata: object, flags: Any, reason: Any, properties: Any
    ) -> None:
        from paho.mqtt.subscribeoptions import SubscribeOptions

        if reason.is_failure:
            log.warning("broker_refused", reason=str(reason))
            return
        self._generation += 1
        self.stats.connected = True
        self.stats.connects += 1
        log.info(
            "broker_connected",
            host=self.host,
            port=self.port,
            session_present=bool(flags.session_present),
        )
        # noLocal: the hub's own acks (under the same filter) are not sent back to it.
        client.subscribe(bot_filter(), options=SubscribeOptions(qos=1, noLocal=True))

    def _on_subscribe(
        self, client: Any, userdata: object, mid: int, reasons: Any, properties: Any
    ) -> None:
        if all(not r.is_failure for r in reasons):
            log.info("hub_subscribed", filter=bot_filter())
            self._subscribed.set()
        else:
            log.error("subscription_refused", reasons=[str(r) for r in reasons])

    def _on_disconnect(
        self, client: Any, userdata: object, flags: Any, reason: Any, properties: Any
    ) -> None:
        self._subscribed.clear()
        self.stats.connected = False
        if not self._closing.is_set():
            log.warning("broker_disconnected", reason=str(reason))

    def _on_message(self, client: Any, userdata: object, msg: Any) -> None:
        try:
            topic = msg.topic
        except UnicodeDecodeError:
            topic = "<topic not UTF-8>"
        m = Message(topic, bytes(msg.payload), msg.qos, bool(msg.retain), msg.mid, self._generation)
        # Blocking here is the back-pressure: the broker waits for PUBACKs,
        # which the writer sends after the batch is durable.
        while not self._closing.is_set() and self._error is None:
            try:
                self._queue.put(m, timeout=0.1)
                return
            except queue.Full:
                continue

    # ------------------------------------------------------------------ the writer

    def _writer(self) -> None:
        try:
            while True:
                try:
                    first = self._queue.get(timeout=0.1)
                except queue.Empty:
                    if self._closing.is_set():
                        return
                    continue
                batch = [first]
                while len(batch) < MAX_BATCH:
                    try:
                        batch.append(self._queue.get_nowait())
                    except queue.Empty:
                        break
                self._handle(batch)
        except BaseException as exc:
            self._error = exc
            log.error("hub_writer_failed", error=repr(exc))

    def _handle(self, batch: list[Message]) -> None:
        from paho.mqtt.enums import MQTTErrorCode

        result = self.store.accept(batch)
        s = self.stats
        s.batches += 1
        s.received += len(batch)
        s.archived += result.archived
        s.duplicates += result.duplicates
        s.statuses += result.statuses
        s.rejected += sum(result.rejected.values())
        if result.write_error is not None:
            s.write_errors += 1
            s.last_write_error = str(result.write_error)
            if not self._write_failing:
                log.error("archive_write_failed", error=str(result.write_error))
            self._write_failing = True
        elif self._write_failing and result.archived:
            log.info("archive_write_resumed")
            self._write_failing = False
        client = self._client
        for bot, ack in result.acks:
            info = client.publish(ack_topic(bot), ack.encode(), qos=1)
            if info.rc in (MQTTErrorCode.MQTT_ERR_SUCCESS, MQTTErrorCode.MQTT_ERR_NO_CONN):
                # NO_CONN: kept by paho and sent once connected again.
                s.acks_sent += 1
            else:
                s.acks_not_queued += 1
        # The broker's PUBACKs last, after the acks: what is not PUBACKed is
        # sent again by the broker on the next connection. After a failed
        # write too: the bot re-sends what it has no ack for, and a message
        # left un-PUBACKed would hold one of the broker's in-flight slots.
        generation = self._generation
        for m in batch:
            if m.qos > 0 and m.generation == generation:
                client.ack(m.mid, m.qos)
