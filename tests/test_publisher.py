"""The publisher (fleet/publisher.py, specs/outbox.md §7) against a real Mosquitto.

A tiny hub of the tests' own (:class:`TestHub`) subscribes to the bot's
topics and, unless told not to, acknowledges every record it receives, as the
real hub does once a record is durable (fleet.topics.Ack).
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt
import pytest
from broker import Mosquitto, free_port
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

from jaiabot_sensors.fleet.outbox import Outbox, OutboxRecord
from jaiabot_sensors.fleet.publisher import (
    Publisher,
    PublisherFailure,
    bot_client_id,
)
from jaiabot_sensors.fleet.settings import parse_mqtt_url
from jaiabot_sensors.fleet.topics import (
    Ack,
    Kind,
    ack_topic,
    bot_filter,
    parse_topic,
    record_topic,
)
from jaiabot_sensors.jsonform import JSON_VERSION, dumps

BOT = 3
SESSION = "0000000100000001"


def records(seqs: range, kind: Kind = "reading", session: str = SESSION) -> list[OutboxRecord]:
    topic = record_topic(BOT, kind, "PH", 0) if kind == "reading" else record_topic(BOT, kind)
    return [
        OutboxRecord(
            session,
            kind,
            seq,
            topic,
            dumps(
                {"event": kind, "v": JSON_VERSION, "bot": BOT, "session": session, "seq": seq}
            ).encode(),
        )
        for seq in seqs
    ]


def wait_for(what: Callable[[], bool], timeout: float = 30.0, why: str = "") -> None:
    """Wait for a condition (a deadlock guard, not a speed assertion)."""
    end = time.monotonic() + timeout
    while not what():
        if time.monotonic() > end:
            raise AssertionError(f"not reached within {timeout} s: {why}")
        time.sleep(0.01)


class TestHub:
    """Subscribes to one bot's topics; acks each record it receives when ``acking``."""

    __test__ = False

    def __init__(self, url: str, *, acking: bool = True) -> None:
        self.acking = acking
        self.lock = threading.Lock()
        self.received: list[tuple[str, str, int]] = []
        self.status: list[dict[str, Any]] = []
        host, port = parse_mqtt_url(url)
        self.client = mqtt.Client(
            CallbackAPIVersion.VERSION2, client_id="", protocol=MQTTProtocolVersion.MQTTv5
        )
        self.client.reconnect_delay_set(1, 1)
        self.client.on_connect = self._on_connect
        self.client.on_message = self._on_message
        self.subscribed = threading.Event()
        self.client.on_subscribe = lambda *a: self.subscribed.set()
        self.client.connect(host, port, keepalive=5)
        self.client.loop_start()
        assert self.subscribed.wait(10)

    def _on_connect(self, client: mqtt.Client, *args: Any) -> None:
        client.subscribe(bot_filter(BOT), qos=1)

    def _on_message(self, client: mqtt.Client, userdata: Any, msg: mqtt.MQTTMessage) -> None:
        parts = parse_topic(msg.topic)
        obj = json.loads(msg.payload)
        if parts.kind == "ack":
            return
        if parts.kind == "status":
            with self.lock:
                self.status.append(obj)
            return
        key = (obj["session"], obj["event"], obj["seq"])
        with self.lock:
            self.received.append(key)
        if self.acking:
            ack = Ack(obj["session"], obj["event"], ((obj["seq"], obj["seq"]),))
            client.publish(ack_topic(BOT), ack.encode(), qos=1)

    def keys(self) -> set[tuple[str, str, int]]:
        with self.lock:
            return set(self.received)

    def has_at_least(self, n: int) -> Callable[[], bool]:
        """A condition for :func:`wait_for`: ``n`` different records received."""
        return lambda: len(self.keys()) >= n

    def count(self, key: tuple[str, str, int]) -> int:
        with self.lock:
            return self.received.count(key)

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


@pytest.fixture
def hub(mosquitto: Mosquitto) -> Iterator[TestHub]:
    h = TestHub(mosquitto.url)
    try:
        yield h
    finally:
        h.close()


@pytest.fixture
def outbox(tmp_path: Path) -> Iterator[Outbox]:
    with Outbox(tmp_path / "outbox") as box:
        yield box


def started(url: str, box: Outbox, **kw: Any) -> Publisher:
    kw.setdefault("resend_after", 30.0)
    kw.setdefault("status_every", 0.5)
    return Publisher(url, BOT, box, session=SESSION, **kw).start()


def keys_of(recs: list[OutboxRecord]) -> set[tuple[str, str, int]]:
    return {(r.session, r.kind, r.seq) for r in recs}


def test_rows_reach_the_hub_and_its_acks_empty_the_outbox(
    mosquitto: Mosquitto, hub: TestHub, outbox: Outbox
) -> None:
    old = records(range(1, 51), session="0000000000000aaa")
    outbox.append(old)
    pub = started(mosquitto.url, outbox)
    try:
        live = records(range(1, 101)) + records(range(1, 4), "science")
        for i in range(0, len(live), 10):
            outbox.append(live[i : i + 10])
            pub.notify()
        wait_for(lambda: outbox.backlog == 0, why="every row acked")
        pub.check()
        assert keys_of(old + live) <= hub.keys()
        h = pub.health()
        assert h.connected
        assert h.acked == len(old) + len(live)
        assert h.connects == 1
        assert h.client_id == bot_client_id(BOT)
    finally:
        pub.stop()
    assert not pub.alive


def test_nothing_is_deleted_on_puback_alone_and_unacked_rows_are_sent_again(
    mosquitto: Mosquitto, outbox: Outbox
) -> None:
    hub = TestHub(mosquitto.url, acking=False)
    pub = started(mosquitto.url, outbox, resend_after=0.3)
    try:
        outbox.append(records(range(1, 21)))
        pub.notify()
        first = (SESSION, "reading", 1)
        wait_for(lambda: hub.count(first) >= 3, why="row 1 sent again, twice")
        wait_for(lambda: pub.health().puback_pending == 0, why="the broker PUBACKed")
        assert outbox.backlog == 20  # PUBACKed, re-sent, never deleted
        assert pub.health().resent >= 40
        assert pub.health().acked == 0
        hub.acking = True
        wait_for(lambda: outbox.backlog == 0, why="acked once the hub acks")
    finally:
        pub.stop()
        hub.close()


def test_a_broker_killed_and_restarted_loses_nothing(
    mosquitto: Mosquitto, hub: TestHub, outbox: Outbox
) -> None:
    pub = started(mosquitto.url, outbox, resend_after=1.0, keepalive=2.0)
    sent: list[OutboxRecord] = []
    try:
        # Connected before the kill: else (a loaded machine) the first connect
        # comes after the restart and there is no second one to count.
        wait_for(lambda: pub.health().connected, why="connected before the kill")
        for i in range(0, 300, 10):
            batch = records(range(i + 1, i + 11))
            outbox.append(batch)
            sent += batch
            pub.notify()
            if i == 150:
                mosquitto.kill()
        assert outbox.backlog > 0
        mosquitto.start()
        wait_for(lambda: outbox.backlog == 0, why="every row acked after the restart")
        assert keys_of(sent) <= hub.keys()
        assert pub.health().connects >= 2
    finally:
        pub.stop()


def test_a_broker_absent_at_start_blocks_nothing(tmp_path: Path, outbox: Outbox) -> None:
    broker = Mosquitto(tmp_path / "broker")  # its port, nothing listening yet
    pub = started(broker.url, outbox)
    try:
        for i in range(0, 100, 10):
            outbox.append(records(range(i + 1, i + 11)))
            pub.notify()
        wait_for(lambda: pub.health().last_error is not None, why="the refusal noted")
        h = pub.health()
        assert not h.connected
        assert "cannot connect" in (h.last_error or "")
        assert h.published == 0
        assert outbox.backlog == 100
        broker.start()
        hub = TestHub(broker.url)
        try:
            wait_for(lambda: outbox.backlog == 0, why="delivered once the broker is up")
            assert keys_of(records(range(1, 101))) <= hub.keys()
        finally:
            hub.close()
    finally:
        pub.stop()
        broker.kill()


def test_live_rows_overtake_a_backlog_being_drained(
    mosquitto: Mosquitto, hub: TestHub, outbox: Outbox
) -> None:
    backlog = records(range(1, 5001), session="0000000000000bbb")
    for i in range(0, len(backlog), 500):
        outbox.append(backlog[i : i + 500])
    max_queued = 64
    pub = Publisher(
        mosquitto.url,
        BOT,
        outbox,
        session=SESSION,
        max_inflight=16,
        max_queued=max_queued,
        backlog_budget=50,
    )
    pub.start()
    try:
        # Rows appended once the drain is under way are live: each batch
        # overtakes the backlog (rows in id order would put it behind all
        # 5000). How far behind the hub's count at the append it lands is
        # paho's queue and window plus what the broker and the hub's socket
        # still held, and budget rounds a loaded machine lets through before
        # the wake is seen (115 and 191 seen under -n auto): bounded by ten
        # budgets, a tenth of the backlog, not by a timing.
        batches: list[tuple[int, range]] = []
        for n, at_least in enumerate((100, 1500)):
            wait_for(hub.has_at_least(at_least), why="the drain under way")
            with hub.lock:
                ahead = len(hub.received)
            seqs = range(10 * n + 1, 10 * n + 11)
            outbox.append(records(seqs))
            pub.notify()
            batches.append((ahead, seqs))
        wait_for(lambda: outbox.backlog == 0, timeout=120, why="drained")
        with hub.lock:
            order = list(hub.received)
        last_backlog = max(i for i, k in enumerate(order) if k[0] == "0000000000000bbb")
        at = {k: i for i, k in reversed(list(enumerate(order)))}  # first arrival
        for ahead, seqs in batches:
            arrived = max(at[(SESSION, "reading", s)] for s in seqs)
            assert arrived < last_backlog
            assert arrived - ahead <= 10 * 50
    finally:
        pub.stop()


def test_rows_piled_up_while_the_link_was_down_do_not_delay_the_live_ones(
    tmp_path: Path, outbox: Outbox
) -> None:
    broker = Mosquitto(tmp_path / "broker")  # down: a dropout from the start
    max_queued = 64
    pub = started(broker.url, outbox, max_inflight=16, max_queued=max_queued, backlog_budget=50)
    try:
        down = records(range(1, 3001))
        for i in range(0, len(down), 100):
            outbox.append(down[i : i + 100])  # appended live, while nobody listens
            pub.notify()
        broker.start()
        hub = TestHub(broker.url)
        try:
            wait_for(lambda: len(hub.keys()) >= 100, why="the link back, the pile draining")
            with hub.lock:
                ahead = len(hub.received)
            live = records(range(3001, 3011))
            outbox.append(live)
            pub.notify()
            wait_for(lambda: outbox.backlog == 0, timeout=120, why="drained")
            with hub.lock:
                order = list(hub.received)
            at = {k: i for i, k in reversed(list(enumerate(order)))}
            arrived = max(at[k] for k in keys_of(live))
            assert arrived < at[(SESSION, "reading", 3000)]
            # As in the drain above: overtaken, and within ten budgets of the
            # hub's count at the append (the pile is 3000).
            assert arrived - ahead <= 10 * 50
        finally:
            hub.close()
    finally:
        pub.stop()
        broker.kill()


def test_the_backlog_waits_for_the_hubs_acks_beyond_its_window(
    mosquitto: Mosquitto, outbox: Outbox
) -> None:
    old = records(range(1, 2001), session="0000000000000eee")
    for i in range(0, len(old), 500):
        outbox.append(old[i : i + 500])
    hub = TestHub(mosquitto.url, acking=False)
    pub = started(mosquitto.url, outbox, backlog_window=300)
    try:
        wait_for(hub.has_at_least(300), why="one window out")
        wait_for(lambda: pub.health().puback_pending == 0, why="with the broker")
        assert pub.health().published == 300  # and no more until the hub acks
        hub.acking = True  # for what comes next; and now for what it has
        late = Ack("0000000000000eee", "reading", ((1, 300),))
        hub.client.publish(ack_topic(BOT), late.encode(), qos=1)
        wait_for(hub.has_at_least(2000), why="the window moved on with the acks")
        wait_for(lambda: outbox.backlog == 0, why="all acked")
    finally:
        pub.stop()
        hub.close()


class _LosingHub(TestHub):
    """A :class:`TestHub` that never gets the first copy of the records in
    ``lose`` (lost on the way: a broker's queue for an absent hub overflowed)."""

    __test__ = False

    def __init__(self, url: str, lose: set[tuple[str, str, int]]) -> None:
        self.lose = set(lose)
        super().__init__(url)

    def _on_message(self, client: mqtt.Client, userdata: Any, msg: mqtt.MQTTMessage) -> None:
        if parse_topic(msg.topic).kind not in ("ack", "status"):
            obj = json.loads(msg.payload)
            key = (obj["session"], obj["event"], obj["seq"])
            with self.lock:
                if key in self.lose:
                    self.lose.discard(key)
                    return
        super()._on_message(client, userdata, msg)


def test_a_window_of_lost_backlog_rows_is_sent_again_while_live_rows_are_acked(
    mosquitto: Mosquitto, outbox: Outbox
) -> None:
    # The live stream's acks are no sign that the backlog's rows arrived: a
    # window full of lost ones is written off after resend_after all the same.
    old = records(range(1, 101), session="0000000000000fff")
    outbox.append(old)
    hub = _LosingHub(mosquitto.url, keys_of(old[:20]))
    pub = started(mosquitto.url, outbox, backlog_window=20, resend_after=1.0)
    done = threading.Event()

    def live() -> None:
        seq = 0
        while not done.is_set():
            seq += 1
            outbox.append(records(range(seq, seq + 1)))
            pub.notify()
            time.sleep(0.02)

    feeder = threading.Thread(target=live)
    feeder.start()
    try:
        wait_for(lambda: keys_of(old) <= hub.keys(), timeout=20, why="the lost rows sent again")
        wait_for(lambda: not outbox.rows(0, 1, upto=len(old)), timeout=20, why="the backlog acked")
        pub.check()
    finally:
        done.set()
        feeder.join()
        pub.stop()
        hub.close()


def test_the_retained_status_names_sessions_seqs_backlog_and_drops(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    mb = 3000 / (1024 * 1024)
    with Outbox(tmp_path / "small", max_mb=mb) as box:
        old = records(range(1, 41), session="0000000000000ccc")
        box.append(old)  # ~90 bytes each: the oldest are evicted
        quiet = TestHub(mosquitto.url, acking=False)
        pub = started(mosquitto.url, box, status_every=60.0)
        box.append(records(range(1, 6)) + records(range(1, 3), "health"))
        pub.notify()
        wait_for(lambda: bool(quiet.status), why="a status on connect")
        pub.stop()
        quiet.close()
    late = TestHub(mosquitto.url, acking=False)  # a newcomer gets the retained one
    try:
        wait_for(lambda: bool(late.status), why="the retained status")
        status = late.status[-1]
        assert status["event"] == "bot_status"
        assert status["v"] == 1
        assert status["bot"] == BOT
        assert status["session"] == SESSION
        assert status["unjournaled"] == 0
        assert status["outbox_error"] is None
        now = status["sessions"][SESSION]
        assert now["last_seq"] == {"reading": 5, "science": 0, "health": 2}
        assert now["backlog"]["reading"] + now["dropped"]["reading"] == 5
        before = status["sessions"]["0000000000000ccc"]
        assert before["last_seq"]["reading"] == 40
        dropped = before["dropped"]["reading"]
        assert dropped > 0
        assert before["dropped_ranges"]["reading"] == [[1, dropped]]
        assert before["backlog"]["reading"] == 40 - dropped
    finally:
        late.close()


def test_a_failing_thread_is_reraised_from_check_and_stop(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    box = Outbox(tmp_path / "o")
    pub = started(mosquitto.url, box)
    box.close()  # the thread's next read fails
    pub.notify()
    wait_for(lambda: not pub.alive, why="the thread ended")
    with pytest.raises(PublisherFailure):
        pub.check()
    with pytest.raises(PublisherFailure):
        pub.stop()


def test_the_url_and_settings_are_checked(outbox: Outbox) -> None:
    with pytest.raises(ValueError, match="mqtt://HOST"):
        Publisher("tcp://127.0.0.1:1", BOT, outbox, session=SESSION)
    with pytest.raises(ValueError, match="resend_after"):
        Publisher(f"mqtt://127.0.0.1:{free_port()}", BOT, outbox, session=SESSION, resend_after=0)
    p = Publisher(f"mqtt://127.0.0.1:{free_port()}", BOT, outbox, session=SESSION)
    p.stop()
    with pytest.raises(RuntimeError, match="stopped"):
        p.start()


def test_records_the_outbox_could_not_journal_are_published_once(
    mosquitto: Mosquitto, hub: TestHub, outbox: Outbox
) -> None:
    pub = started(mosquitto.url, outbox, resend_after=0.2)
    try:
        volatile = records(range(1, 6), session="0000000000000ddd")
        pub.notify(unjournaled=[(r.topic, r.payload) for r in volatile])
        outbox.append(records(range(1, 3)))
        pub.notify()
        wait_for(lambda: keys_of(volatile) <= hub.keys(), why="published live")
        wait_for(lambda: outbox.backlog == 0, why="the journaled ones acked")
        assert pub.health().unjournaled_published == 5
        time.sleep(0.5)  # past resend_after: nothing of them is sent again
        assert all(hub.count(k) == 1 for k in keys_of(volatile))
    finally:
        pub.stop()
