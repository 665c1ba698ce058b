"""A small test bot for the hub's tests: publishes records as a bot would, collects the hub's acks.

Not the real publisher (``fleet/publisher.py``, its outbox behind it): this
one sends exactly what a test tells it to, duplicates and garbage included,
so that the tests can hold the hub to specs/fleet.md §2–§5 message by message.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable
from typing import Any

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion

from jaiabot_sensors.fleet.ledger import RangeSet
from jaiabot_sensors.fleet.topics import Ack, Kind, ack_topic, record_topic, status_topic
from jaiabot_sensors.jsonform import JSON_VERSION, dumps

__all__ = ["TestBot", "record"]

SESSION = "65f0a1b2c3d4e5f6"


def record(bot: int, kind: Kind, seq: int, session: str = SESSION, **extra: Any) -> dict[str, Any]:
    """A record's JSON object with its identity (specs/json.md) and a little body."""
    obj: dict[str, Any] = {"event": kind, "v": JSON_VERSION, "bot": bot, "session": session}
    obj["seq"] = seq
    if kind == "reading":
        obj.update(sensor="TSYS01__SENSOR", instance=1, values={"temperature": 10.0 + seq / 1000})
    obj.update(extra)
    return obj


class TestBot:
    """An MQTT 5 client as bot ``bot``: publishes QoS 1, subscribes to its ack topic."""

    __test__ = False  # not a test class, whatever its name

    def __init__(self, port: int, bot: int, *, client_id: str | None = None) -> None:
        self.bot = bot
        self.acks: list[Ack] = []
        self._cond = threading.Condition()
        self._subscribed = threading.Event()
        c = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            client_id=client_id or f"test-bot-{bot}",
            protocol=mqtt.MQTTv5,
        )
        c.on_connect = self._on_connect
        c.on_subscribe = lambda *a: self._subscribed.set()
        c.on_message = self._on_message
        c.connect("127.0.0.1", port)
        c.loop_start()
        self.client = c
        if not self._subscribed.wait(10):
            raise TimeoutError("the test bot's subscription was not confirmed")

    def _on_connect(self, client: mqtt.Client, u: object, f: object, rc: object, p: object) -> None:
        client.subscribe(ack_topic(self.bot), qos=1)

    def _on_message(self, client: mqtt.Client, u: object, msg: mqtt.MQTTMessage) -> None:
        ack = Ack.decode(bytes(msg.payload))
        with self._cond:
            self.acks.append(ack)
            self._cond.notify_all()

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()

    def __enter__(self) -> TestBot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ sending

    def publish_raw(self, topic: str, payload: bytes, *, retain: bool = False) -> None:
        self.client.publish(topic, payload, qos=1, retain=retain).wait_for_publish(10)

    def publish(self, obj: dict[str, Any], topic: str | None = None) -> None:
        if topic is None:
            kind = obj["event"]
            sensor, instance = (obj.get("sensor"), obj.get("instance"))
            topic = record_topic(obj["bot"], kind, sensor, instance)
        self.publish_raw(topic, dumps(obj).encode())

    def send(
        self, kind: Kind, seqs: Iterable[int], session: str = SESSION, **extra: Any
    ) -> list[dict[str, Any]]:
        objs = [record(self.bot, kind, s, session, **extra) for s in seqs]
        for obj in objs:
            self.publish(obj)
        return objs

    def status(self, sessions: dict[str, Any], session: str = SESSION, **extra: Any) -> None:
        """The retained ``bot_status`` (specs/fleet.md §3)."""
        obj = {
            "event": "bot_status",
            "v": 1,
            "bot": self.bot,
            "session": session,
            "time": time.time(),
            "sessions": sessions,
            "unjournaled": 0,
            "outbox_error": None,
            **extra,
        }
        self.publish_raw(status_topic(self.bot), dumps(obj).encode(), retain=True)

    # ------------------------------------------------------------------ acks

    def acked(self, kind: Kind, session: str = SESSION) -> RangeSet:
        with self._cond:
            return self.acked_locked(kind, session)

    def wait_acked(
        self, kind: Kind, seqs: Iterable[int], session: str = SESSION, timeout: float = 20.0
    ) -> bool:
        """Wait until every seq has been acked (at least once)."""
        want = set(seqs)
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                got = self.acked_locked(kind, session)
                if all(s in got for s in want):
                    return True
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)

    def acked_locked(self, kind: Kind, session: str) -> RangeSet:
        out = RangeSet()
        for a in self.acks:
            if a.kind == kind and a.session == session:
                for lo, hi in a.ranges:
                    for s in range(lo, hi + 1):
                        out.add(s)
        return out

    def send_until_acked(
        self,
        kind: Kind,
        seqs: Iterable[int],
        session: str = SESSION,
        timeout: float = 60.0,
        resend_after: float = 1.0,
        **extra: Any,
    ) -> None:
        """Publish, and publish again what has no ack after ``resend_after``
        s, as the real publisher does (specs/fleet.md §6), until all are acked."""
        want = list(seqs)
        end = time.monotonic() + timeout
        while True:
            got = self.acked(kind, session)
            todo = [s for s in want if s not in got]
            if not todo:
                return
            if time.monotonic() > end:
                raise TimeoutError(f"{len(todo)} {kind} records never acked: {todo[:10]}…")
            for s in todo:
                try:
                    self.publish(record(self.bot, kind, s, session, **extra))
                except (RuntimeError, ValueError):
                    break  # not connected: paho's wait_for_publish refuses; next round
            self.wait_acked(kind, todo, session, timeout=resend_after)

    def clear(self) -> None:
        with self._cond:
            self.acks.clear()

    def ack_count(self) -> int:
        with self._cond:
            return len(self.acks)
