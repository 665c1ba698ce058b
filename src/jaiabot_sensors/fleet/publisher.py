"""The bot's MQTT client: drains the outbox until the hub acknowledges (specs/outbox.md §7).

One thread owns one paho client and does everything with it: it connects
(and reconnects, with a back-off; a broker that is absent at start delays
nothing but delivery), watches the socket with ``select`` together with a
wake-up pipe that :meth:`Publisher.notify` writes to, publishes, reads the
hub's acknowledgements and deletes what they name from the outbox. paho's
callbacks run in that thread during ``loop_read``; they only note what
happened in small bounded structures, handled right after.

What is sent, at each wake (specs/outbox.md §7):

1. the *live* rows, those appended since the last wake (this run's, oldest
   first), first, so the live stream never waits behind a backlog;
2. records the outbox could not journal (a full disk), once, best effort;
3. a budgeted batch of the *backlog*: rows already due again, oldest first,
   using at most half of paho's bounded queue so live rows always find room.

The backlog window opens on each (re)connect over every row in the outbox
then (published ones are due again: the broker may have lost them; and what
piled up while the link was down), so that only rows appended after the
connect count as live; and again, once a pass is done, for the rows published at least
``resend_after`` seconds ago and still not acknowledged. The hub
de-duplicates. A row leaves the outbox only on the hub's ack, never on the
broker's PUBACK.
"""

from __future__ import annotations

import collections
import contextlib
import os
import select
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion, MQTTErrorCode, MQTTProtocolVersion
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.fleet.outbox import Outbox, Row
from jaiabot_sensors.fleet.settings import parse_mqtt_url
from jaiabot_sensors.fleet.topics import (
    FLEET_VERSION,
    Ack,
    ProtocolError,
    ack_topic,
    status_topic,
)
from jaiabot_sensors.jsonform import dumps

__all__ = [
    "Publisher",
    "PublisherFailure",
    "PublisherHealth",
    "bot_client_id",
]

_log = get_logger(__name__)

#: How long the broker keeps the bot's session (its ack subscription and
#: the acks queued for it) while the bot is away: a day.
SESSION_EXPIRY: Final = 86_400
#: Acks waiting to be applied, and records the outbox could not journal
#: waiting to be published once. Over either bound: counted.
_MAX_ACKS: Final = 10_000
_MAX_VOLATILE: Final = 10_000
#: Checkpoints (time, last id published), one per 0.25 s at most: where the
#: rows sent ``resend_after`` ago end.
_MAX_CHECKPOINTS: Final = 4096
_CHECKPOINT_EVERY: Final = 0.25
_RECONNECT_FIRST: Final = 0.5


class PublisherFailure(RuntimeError):
    """The publisher's thread died; the cause is chained."""


def bot_client_id(bot: int) -> str:
    return f"jaiabot-sensors-bot-{bot}"


@dataclass(frozen=True, slots=True)
class PublisherHealth:
    """The publisher in numbers (the ``publisher`` object of the health line, specs/json.md §6)."""

    url: str
    client_id: str
    connected: bool
    connects: int
    disconnects: int
    published: int
    resent: int
    puback_pending: int
    acks: int
    acked: int
    bad_acks: int
    acks_dropped: int
    unjournaled_published: int
    unjournaled_dropped: int
    status_published: int
    backlog: int
    last_error: str | None

    def to_json(self) -> dict[str, Any]:
        return {
            "url": self.url,
            "client_id": self.client_id,
            "connected": self.connected,
            "connects": self.connects,
            "disconnects": self.disconnects,
            "published": self.published,
            "resent": self.resent,
            "puback_pending": self.puback_pending,
            "acks": self.acks,
            "acked": self.acked,
            "bad_acks": self.bad_acks,
            "acks_dropped": self.acks_dropped,
            "unjournaled_published": self.unjournaled_published,
            "unjournaled_dropped": self.unjournaled_dropped,
            "status_published": self.status_published,
            "backlog": self.backlog,
            "last_error": self.last_error,
        }


class Publisher:
    """Publishes an :class:`~jaiabot_sensors.fleet.outbox.Outbox` to a broker, for one bot.

    Args:
        url: the broker, ``mqtt://HOST[:PORT]``.
        bot: this bot's number (topics, client id).
        outbox: the journal to drain; rows already in it when the publisher
            is made are the backlog, rows appended later are live.
        session: this run's session id (the status names it).
        resend_after: seconds after which a published row that the hub has
            not acknowledged is sent again.
        status_every: seconds between two retained status messages.
        keepalive: MQTT keepalive (s): a silent link is found dead after 1.5×.
        client_id: defaults to ``jaiabot-sensors-bot-<bot>``.
        max_inflight: QoS 1 messages on the wire awaiting PUBACK.
        max_queued: paho's own queue (in flight included); the outbox is the
            real queue, this only smooths the hand-off.
        live_budget / backlog_budget: rows read from the outbox per wake.
        backlog_window: backlog rows sent and not yet acknowledged by the hub,
            at most, in a pass: a backlog never queues ahead of the live
            stream at the broker or the hub by more than this.
        reconnect_max: the longest wait between two connection attempts (s;
            from 0.5 s, doubling): a radio that comes back is used within it.
        connack_timeout: a CONNECT unanswered this long (s) is given up and
            tried again (a black-holing link accepts the TCP connection).
        flush_timeout: what :meth:`stop` spends publishing what is left.

    Raises:
        ValueError: a bad URL or setting.
    """

    def __init__(
        self,
        url: str,
        bot: int,
        outbox: Outbox,
        *,
        session: str,
        resend_after: float = 30.0,
        status_every: float = 5.0,
        keepalive: float = 10.0,
        client_id: str | None = None,
        max_inflight: int = 32,
        max_queued: int = 256,
        live_budget: int = 1000,
        backlog_budget: int = 200,
        backlog_window: int = 1000,
        reconnect_max: float = 2.0,
        connack_timeout: float = 2.0,
        flush_timeout: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.host, self.port = parse_mqtt_url(url)
        for name, value in (
            ("resend_after", resend_after),
            ("status_every", status_every),
            ("keepalive", keepalive),
        ):
            if not value > 0:
                raise ValueError(f"{name} must be > 0: {value!r}")
        if not 1 <= max_inflight <= max_queued:
            raise ValueError("need 1 <= max_inflight <= max_queued")
        self.url = url
        self.bot = bot
        self.session = session
        self.client_id = client_id or bot_client_id(bot)
        self._outbox = outbox
        self._resend_after = resend_after
        self._status_every = status_every
        self._keepalive = max(1, round(keepalive))
        self._max_queued = max_queued
        self._max_inflight = max_inflight
        self._live_budget = live_budget
        self._backlog_budget = backlog_budget
        self._window = backlog_window
        self._reconnect_max = reconnect_max
        self._connack_timeout = connack_timeout
        self._attempt_at: float | None = None  # a CONNECT sent, no CONNACK yet
        self._flush_timeout = flush_timeout
        self._clock = clock
        self._wall = wall
        self._ack_topic = ack_topic(bot)
        self._status_topic = status_topic(bot)

        # Cursors over row ids (specs/outbox.md §7).
        start = outbox.last_id()
        self._live_pos = start  # last live row handed to paho
        self._back_pos = 0  # the backlog window is (back_pos, back_end]
        self._back_end = start
        self._pass_started = clock()
        self._pass_sent = 0  # backlog rows published in this pass
        self._pass_acked = 0  # rows of the window acked since it opened
        self._last_ack_at = clock()
        self._high = 0  # the highest id published this run (resent = at or below it)
        self._checkpoints: collections.deque[tuple[float, int]] = collections.deque(
            maxlen=_MAX_CHECKPOINTS
        )

        # Filled by paho's callbacks (this thread, during loop_read) and by notify().
        self._acks: collections.deque[bytes] = collections.deque()
        self._volatile: collections.deque[tuple[str, bytes]] = collections.deque()
        self._volatile_lock = threading.Lock()
        self._just_connected = False

        self._connected = False
        self._connects = 0
        self._disconnects = 0
        self._published = 0
        self._resent = 0
        self._puback_pending = 0
        self._ack_count = 0
        self._acked = 0
        self._bad_acks = 0
        self._acks_dropped = 0
        self._volatile_published = 0
        self._volatile_dropped = 0
        self._status_published = 0
        self._last_error: str | None = None
        self._next_status = 0.0
        self._next_attempt = 0.0
        self._reconnect_delay = _RECONNECT_FIRST
        self._configured = False  # connect() once, then reconnect()

        self._client = self._make_client()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._closed = False

    def _make_client(self) -> mqtt.Client:
        client = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            client_id=self.client_id,
            protocol=MQTTProtocolVersion.MQTTv5,
        )
        client.max_inflight_messages_set(self._max_inflight)
        client.max_queued_messages_set(self._max_queued)
        client.connect_timeout = 5.0
        client.on_connect = self._on_connect
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        client.on_publish = self._on_publish
        return client

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> Publisher:
        """Start the thread; it connects in the background (never blocks the caller).

        Raises:
            RuntimeError: started already, or stopped.
        """
        if self._stop.is_set() or self._closed:
            raise RuntimeError("a stopped Publisher cannot be restarted; create a new one")
        if self._thread is not None:
            raise RuntimeError("Publisher already started")
        self._thread = threading.Thread(
            target=self._main, name="jaiabot-sensors-publisher", daemon=True
        )
        self._thread.start()
        return self

    def notify(self, unjournaled: Sequence[tuple[str, bytes]] = ()) -> None:
        """Say new rows are in the outbox (wakes the thread).

        ``unjournaled``: (topic, payload) of records the outbox refused (a
        full disk), published once, best effort; over the bound, counted.
        """
        if unjournaled:
            with self._volatile_lock:
                room = _MAX_VOLATILE - len(self._volatile)
                self._volatile.extend(unjournaled[: max(room, 0)])
                self._volatile_dropped += max(len(unjournaled) - max(room, 0), 0)
        self._wake()

    def _wake(self) -> None:
        # A full pipe already holds a wake-up: nothing is lost.
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self._wake_w, b"\0")

    def stop(self, timeout: float | None = None) -> None:
        """Publish what it can within ``flush_timeout``, the last status, disconnect.

        Calling it again is harmless.

        Raises:
            PublisherFailure: the thread had died on an exception, or did not end.
        """
        self._stop.set()
        self._wake()
        thread = self._thread
        if thread is not None:
            thread.join(timeout if timeout is not None else self._flush_timeout + 10.0)
            if thread.is_alive() and self._error is None:
                self._error = TimeoutError("the publisher thread did not stop")
        if not self._closed and (thread is None or not thread.is_alive()):
            self._closed = True
            os.close(self._wake_r)
            os.close(self._wake_w)
        self.check()

    def check(self) -> None:
        """Raise :class:`PublisherFailure` if the thread died."""
        if self._error is not None:
            raise PublisherFailure(f"publisher thread failed: {self._error!r}") from self._error

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def health(self) -> PublisherHealth:
        return PublisherHealth(
            url=self.url,
            client_id=self.client_id,
            connected=self._connected,
            connects=self._connects,
            disconnects=self._disconnects,
            published=self._published,
            resent=self._resent,
            puback_pending=self._puback_pending,
            acks=self._ack_count,
            acked=self._acked,
            bad_acks=self._bad_acks,
            acks_dropped=self._acks_dropped,
            unjournaled_published=self._volatile_published,
            unjournaled_dropped=self._volatile_dropped,
            status_published=self._status_published,
            backlog=self._outbox.backlog,
            last_error=self._last_error,
        )

    def status_json(self) -> dict[str, Any]:
        """The retained ``bot_status`` message (specs/outbox.md §6)."""
        stats = self._outbox.stats()
        return {
            "event": "bot_status",
            "v": FLEET_VERSION,
            "bot": self.bot,
            "session": self.session,
            "time": self._wall(),
            "sessions": {
                name: report.to_json()
                for name, report in self._outbox.sessions(self.session).items()
            },
            "unjournaled": stats.unjournaled,
            "outbox_error": stats.error,
        }

    # ------------------------------------------------------------------ paho's callbacks
    # They run in this thread, inside loop_read/loop_write: note and return.

    def _on_connect(
        self,
        client: mqtt.Client,
        userdata: object,
        flags: mqtt.ConnectFlags,
        reason_code: Any,
        properties: Any,
    ) -> None:
        if reason_code.is_failure:
            self._last_error = f"broker refused the connection: {reason_code}"
            return
        self._connected = True
        self._just_connected = True

    def _on_disconnect(
        self,
        client: mqtt.Client,
        userdata: object,
        flags: mqtt.DisconnectFlags,
        reason_code: Any,
        properties: Any,
    ) -> None:
        if self._connected:
            self._disconnects += 1
        self._connected = False
        if not self._stop.is_set():
            self._last_error = f"disconnected: {reason_code}"

    def _on_message(self, client: mqtt.Client, userdata: object, message: mqtt.MQTTMessage) -> None:
        if message.topic != self._ack_topic:
            return
        if len(self._acks) >= _MAX_ACKS:
            self._acks_dropped += 1  # harmless: the rows are sent again, acked again
            return
        self._acks.append(bytes(message.payload))

    def _on_publish(
        self, client: mqtt.Client, userdata: object, mid: int, reason_code: Any, properties: Any
    ) -> None:
        self._puback_pending = max(0, self._puback_pending - 1)

    # ------------------------------------------------------------------ the thread

    def _main(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # reaches the caller through check()/stop()
            self._error = exc
            _log.exception("publisher_failed")
        finally:
            with contextlib.suppress(Exception):
                self._client.disconnect()
            with contextlib.suppress(Exception):
                self._client.loop_write()
            self._connected = False

    def _run(self) -> None:
        while not self._stop.is_set():
            self._turn(self._clock())
        self._flush()

    def _turn(self, now: float) -> None:
        """One wake: the network, the acks, what is due; then wait for the next."""
        if self._client.socket() is None:
            self._connected = False
            if now >= self._next_attempt:
                self._connect(now)
        elif (
            not self._connected
            and self._attempt_at is not None
            and now - self._attempt_at >= self._connack_timeout
        ):
            # A link that black-holes takes the CONNECT and never answers:
            # try again rather than wait for the keepalive, so that the bot
            # is back within seconds of the radio (reconnect() closes this one).
            self._last_error = f"no CONNACK from {self.url} within {self._connack_timeout:g} s"
            self._connect(now)
        self._after_network(now)
        if self._connected:
            self._send(now)
        self._wait(now)

    def _connect(self, now: float) -> None:
        props = Properties(PacketTypes.CONNECT)  # type: ignore[no-untyped-call]
        props.SessionExpiryInterval = SESSION_EXPIRY
        try:
            if not self._configured:
                self._configured = True
                self._client.connect(
                    self.host,
                    self.port,
                    keepalive=self._keepalive,
                    clean_start=False,
                    properties=props,
                )
            else:
                self._client.reconnect()
        except (OSError, ValueError) as exc:
            self._last_error = f"cannot connect to {self.url}: {exc}"
            self._next_attempt = now + self._reconnect_delay
            self._reconnect_delay = min(self._reconnect_delay * 2, self._reconnect_max)
            return
        # Until CONNACK (or connack_timeout, _turn).
        self._attempt_at = now
        self._next_attempt = now + self._reconnect_delay

    def _after_network(self, now: float) -> None:
        if self._just_connected:
            self._just_connected = False
            self._attempt_at = None
            self._connects += 1
            self._reconnect_delay = _RECONNECT_FIRST
            self._last_error = None
            self._client.subscribe(self._ack_topic, qos=1)
            # Everything in the outbox now is backlog, due again oldest first:
            # what was published (the broker may have lost it: kill -9; the
            # hub de-duplicates) and what piled up while the link was down.
            # Only rows appended from now on are live, and they go first: a
            # dropout's backlog never stands in front of the live stream.
            end = max(self._outbox.last_id(), self._live_pos)
            self._back_pos = 0
            self._back_end = end
            self._live_pos = end
            self._open_pass(now)
            self._next_status = now
            _log.info("publisher_connected", url=self.url, connects=self._connects)
        while self._acks:
            self._apply_ack(self._acks.popleft())

    def _apply_ack(self, payload: bytes) -> None:
        try:
            ack = Ack.decode(payload)
        except ProtocolError as exc:
            self._bad_acks += 1
            _log.warning("bad_ack", error=str(exc))
            return
        self._ack_count += 1
        ids = self._outbox.ack_rows(ack.session, ack.kind, ack.ranges)
        self._acked += len(ids)
        in_window = sum(1 for i in ids if i <= self._back_end)
        if in_window:
            # Only the window's own acks hold off its write-off: the live
            # stream's say nothing of backlog rows lost on the way.
            self._pass_acked += in_window
            self._last_ack_at = self._clock()

    def _room(self, share: float = 1.0) -> int:
        return max(0, int(self._max_queued * share) - self._puback_pending)

    def _publish(self, topic: str, payload: bytes, *, retain: bool = False) -> bool:
        info = self._client.publish(topic, payload, qos=1, retain=retain)
        if info.rc == MQTTErrorCode.MQTT_ERR_QUEUE_SIZE:
            return False
        if info.rc not in (MQTTErrorCode.MQTT_ERR_SUCCESS, MQTTErrorCode.MQTT_ERR_NO_CONN):
            self._last_error = f"publish failed: {mqtt.error_string(info.rc)}"
            return False
        self._puback_pending += 1  # queued in paho: it will get its PUBACK
        return True

    def _publish_row(self, row: Row) -> bool:
        if not self._publish(row.topic, row.payload):
            return False
        self._published += 1
        if row.id <= self._high:
            self._resent += 1
        else:
            self._high = row.id
        return True

    def _send(self, now: float) -> None:
        # 1. live rows first.
        room = min(self._room(), self._live_budget)
        if room:
            for row in self._outbox.rows(self._live_pos, room):
                if not self._publish_row(row):
                    break
                self._live_pos = row.id
        if not self._checkpoints or now - self._checkpoints[-1][0] >= _CHECKPOINT_EVERY:
            self._checkpoints.append((now, self._live_pos))
        # 2. what the outbox could not journal, once.
        while self._volatile and self._room():
            with self._volatile_lock:
                topic, payload = self._volatile.popleft()
            if self._publish(topic, payload):
                self._volatile_published += 1
        # 3. the backlog, within half the queue.
        if self._back_pos >= self._back_end:
            self._maybe_open_resend(now)
        room = min(self._room(0.5), self._backlog_budget, self._window_room(now))
        if room and self._back_pos < self._back_end:
            rows = self._outbox.rows(self._back_pos, room, upto=self._back_end)
            if not rows:
                self._back_pos = self._back_end
            for row in rows:
                if not self._publish_row(row):
                    break
                self._back_pos = row.id
                self._pass_sent += 1
        # 4. the status.
        if now >= self._next_status:
            self._publish_status()
            self._next_status = now + self._status_every

    def _maybe_open_resend(self, now: float) -> None:
        if now - self._pass_started < self._resend_after:
            return
        end = 0
        while self._checkpoints and self._checkpoints[0][0] <= now - self._resend_after:
            end = self._checkpoints.popleft()[1]
        if end == 0 and self._back_end == 0:
            return
        end = max(end, self._back_end)
        if self._outbox.rows(0, 1, upto=end):
            self._back_pos = 0
            self._back_end = end
            self._open_pass(now)

    def _open_pass(self, now: float) -> None:
        self._pass_started = now
        self._pass_sent = self._pass_acked = 0
        self._last_ack_at = now

    def _window_room(self, now: float) -> int:
        """Backlog rows the window lets out now. Acks that never come (the
        hub lost the rows) would close it for good: after ``resend_after``
        without one, the rows out are written off (the next pass sends them)."""
        out = self._pass_sent - self._pass_acked
        if out >= self._window and now - self._last_ack_at >= self._resend_after:
            self._pass_acked = self._pass_sent
            self._last_ack_at = now
            out = 0
        return max(0, self._window - out)

    def _publish_status(self) -> None:
        if self._publish(self._status_topic, dumps(self.status_json()).encode(), retain=True):
            self._status_published += 1

    def _more_due(self, now: float) -> bool:
        if not self._connected:
            return False
        if self._room() and self._outbox.rows(self._live_pos, 1):
            return True
        return (
            bool(self._room(0.5)) and self._back_pos < self._back_end and self._window_room(now) > 0
        )

    def _wait(self, now: float) -> None:
        if self._more_due(now):
            timeout = 0.0
        else:
            deadline = min(self._next_status if self._connected else self._next_attempt, now + 1.0)
            timeout = max(0.0, deadline - now)
        sock = self._client.socket()
        readers: list[Any] = [self._wake_r]
        writers: list[Any] = []
        if sock is not None:
            readers.append(sock)
            if self._client.want_write():
                writers.append(sock)
        readable, writable, _ = select.select(readers, writers, [], timeout)
        if self._wake_r in readable:
            with contextlib.suppress(BlockingIOError):
                while os.read(self._wake_r, 4096):
                    pass
        if sock is not None:
            if sock in readable:
                self._client.loop_read(max_packets=64)
            if sock in writable and self._client.socket() is not None:
                self._client.loop_write()
            if self._client.socket() is not None:
                self._client.loop_misc()

    def _flush(self) -> None:
        """At stop: the live rows left, the backlog's PUBACKs and acks, within the bound."""
        end = self._clock() + self._flush_timeout
        status_sent = False
        while True:
            now = self._clock()
            if self._client.socket() is None or now >= end:
                break
            self._after_network(now)
            if self._connected:
                self._send(now)
            live_left = bool(self._outbox.rows(self._live_pos, 1))
            if not live_left and not status_sent and self._connected:
                self._publish_status()
                status_sent = True
            if status_sent and self._puback_pending == 0 and self._outbox.backlog == 0:
                break
            if status_sent and self._puback_pending == 0 and not live_left:
                # Everything is with the broker; a little longer for the hub's acks.
                end = min(end, now + 0.5)
            self._wait(now)
