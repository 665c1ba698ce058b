"""The hub (fleet/hub.py, archive.py, ledger.py) against a real Mosquitto: each record archived
exactly once, acknowledged after the write, malformed input counted, the archive recovered."""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import pytest
from broker import Mosquitto
from fleet_bot import SESSION, TestBot, record
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaiabot_sensors.fleet.archive import ArchiveLocked, file_name
from jaiabot_sensors.fleet.hub import BatchResult, Hub, Message, Store
from jaiabot_sensors.fleet.ledger import (
    LEDGER_NAME,
    RangeSet,
    StreamKey,
    archive_status,
    format_status,
)
from jaiabot_sensors.fleet.settings import parse_mqtt_url
from jaiabot_sensors.fleet.topics import Ack, record_topic, status_topic
from jaiabot_sensors.jsonform import dumps


def archived(directory: Path) -> list[dict[str, Any]]:
    """Every line of every archive file, parsed, in file then line order."""
    out = []
    for path in sorted(directory.glob("*/*.jsonl")):
        data = path.read_bytes()
        assert data == b"" or data.endswith(b"\n"), path
        out += [json.loads(line) for line in data.splitlines()]
    return out


def seqs_of(objs: list[dict[str, Any]], kind: str = "reading") -> list[int]:
    return sorted(o["seq"] for o in objs if o["event"] == kind)


@pytest.fixture
def hub(mosquitto: Mosquitto, tmp_path: Path) -> Iterator[Hub]:
    h = Hub(mosquitto.url, tmp_path / "archive", client_id="test-hub")
    h.start()
    assert h.wait_subscribed(10)
    try:
        yield h
    finally:
        h.stop()


def _message(obj: dict[str, Any], topic: str | None = None) -> Message:
    if topic is None:
        topic = record_topic(obj["bot"], obj["event"], obj.get("sensor"), obj.get("instance"))
    return Message(topic, dumps(obj).encode())


# --------------------------------------------------------------------------- through the broker


def test_each_record_is_archived_once_and_every_copy_is_acked(
    hub: Hub, mosquitto: Mosquitto, tmp_path: Path
) -> None:
    with TestBot(mosquitto.port, 3) as bot:
        sent = bot.send("reading", range(1, 51))
        bot.send("science", range(1, 6))
        bot.send("health", range(1, 4))
        assert bot.wait_acked("reading", range(1, 51))
        assert bot.wait_acked("science", range(1, 6))
        assert bot.wait_acked("health", range(1, 4))
        # Re-sends of records the hub holds: acked again, never written again.
        bot.clear()
        bot.send("reading", range(10, 21))
        bot.send("reading", [50, 50, 1])
        assert bot.wait_acked("reading", [*range(10, 21), 50, 1])
    hub.stop()
    objs = archived(tmp_path / "archive")
    assert seqs_of(objs) == list(range(1, 51))
    assert seqs_of(objs, "science") == list(range(1, 6))
    assert seqs_of(objs, "health") == list(range(1, 4))
    # Verbatim: the line is the payload the bot published.
    lines = (tmp_path / "archive" / "3" / f"reading-{SESSION}-0001.jsonl").read_text().splitlines()
    assert lines == [dumps(o) for o in sent]
    assert hub.stats.duplicates == 14
    assert hub.stats.archived == 58


def test_an_ack_comes_only_for_what_the_archive_holds(hub: Hub, mosquitto: Mosquitto) -> None:
    archive = hub.store.directory
    with TestBot(mosquitto.port, 1) as bot:
        for seq in range(1, 31):
            bot.publish(record(1, "reading", seq))
        assert bot.wait_acked("reading", range(1, 31))
        # Every acked seq is in a file at the moment its ack is seen.
        on_disk = seqs_of(archived(archive))
        for a in list(bot.acks):
            for lo, hi in a.ranges:
                assert set(range(lo, hi + 1)) <= set(on_disk)


def test_malformed_messages_are_counted_per_reason_and_the_hub_goes_on(
    hub: Hub, mosquitto: Mosquitto, tmp_path: Path
) -> None:
    good = record(2, "reading", 1)
    bad: list[tuple[str, bytes, str]] = [
        ("jaiabot-sensors/v1/bot/x/reading/TSYS01__SENSOR/1", dumps(good).encode(), "topic"),
        ("jaiabot-sensors/v1/bot/2/weird", dumps(good).encode(), "topic"),
        (record_topic(2, "reading", "TSYS01__SENSOR", 1), b"not json{", "json"),
        (record_topic(2, "reading", "TSYS01__SENSOR", 1), b"[1, 2]", "json"),
        (record_topic(2, "reading", "TSYS01__SENSOR", 1), b"\xff\xfe", "json"),
        (
            record_topic(2, "reading", "TSYS01__SENSOR", 1),
            dumps({**good, "seq": 0}).encode(),
            "identity",
        ),
        (
            record_topic(2, "reading", "TSYS01__SENSOR", 1),
            dumps({**good, "v": 99}).encode(),
            "identity",
        ),
        (
            record_topic(2, "reading", "TSYS01__SENSOR", 1),
            dumps({**good, "bot": 7}).encode(),
            "bot_mismatch",
        ),
        (record_topic(2, "science"), dumps(good).encode(), "kind_mismatch"),
        (
            record_topic(2, "reading", "TSYS01__SENSOR", 1),
            dumps({**good, "session": "../../etc"}).encode(),
            "session",
        ),
        (
            record_topic(2, "reading", "TSYS01__SENSOR", 1),
            json.dumps(good, indent=1).encode(),
            "multiline",
        ),
        (status_topic(2), b'{"event": "bot_status", "v": 1, "bot": 3, "sessions": {}}', "status"),
        (status_topic(2), b"nonsense", "status"),
    ]
    expected: dict[str, int] = {}
    with TestBot(mosquitto.port, 2) as bot:
        for topic, payload, reason in bad:
            bot.publish_raw(topic, payload)
            expected[reason] = expected.get(reason, 0) + 1
        bot.publish(good)  # after the garbage: still archived, still acked
        assert bot.wait_acked("reading", [1])
        # Only the good one was acked.
        only = {(SESSION, "reading", ((1, 1),))}
        assert {(a.session, a.kind, a.ranges) for a in bot.acks} == only
        bot.client.publish(status_topic(2), b"", retain=True)  # clear the retained test status
    hub.check()
    assert hub.store.state.rejected == expected
    hub.stop()
    assert seqs_of(archived(tmp_path / "archive")) == [1]
    assert archive_status(tmp_path / "archive")["rejected"] == dict(sorted(expected.items()))


def test_the_hub_ignores_acks_and_keeps_the_bots_last_status(
    hub: Hub, mosquitto: Mosquitto, tmp_path: Path
) -> None:
    with TestBot(mosquitto.port, 4) as bot:
        bot.publish_raw("jaiabot-sensors/v1/bot/4/ack", Ack(SESSION, "reading", ((1, 5),)).encode())
        bot.send("reading", [1, 2, 3, 4, 5, 8, 9, 10])
        assert bot.wait_acked("reading", [1, 2, 3, 4, 5, 8, 9, 10])
        bot.status(
            {
                SESSION: {
                    "last_seq": {"reading": 14, "science": 0, "health": 2},
                    "backlog": {"reading": 4, "science": 0, "health": 2},
                    "dropped": {"reading": 2, "science": 0, "health": 0},
                    "dropped_ranges": {"reading": [[6, 7]], "science": [], "health": []},
                }
            }
        )
        # A record after the status (the broker keeps one client's order):
        # once its ack comes, the status before it is stored.
        bot.clear()
        bot.send("reading", [5])
        assert bot.wait_acked("reading", [5])
        bot.client.publish(status_topic(4), b"", retain=True)
    hub.stop()
    assert hub.stats.statuses == 1
    assert hub.stats.rejected == 0
    st = archive_status(tmp_path / "archive")
    (b,) = st["bots"]
    assert b["bot"] == 4
    assert b["status"]["session"] == SESSION
    (s,) = b["sessions"]
    assert s["session"] == SESSION
    assert s["received"] == 8
    assert (s["first_seq"], s["last_seq"], s["reported_last_seq"]) == (1, 10, 14)
    assert s["gaps"] == [[6, 7], [11, 14]]
    assert s["missing"] == 6
    assert s["backlog"] == 4
    assert s["dropped"] == 2
    assert s["dropped_ranges"] == [[6, 7]]
    assert s["kinds"]["reading"] == {k: v for k, v in s.items() if k not in ("session", "kinds")}
    # Health: nothing received, the bot says it made 2 and holds 2.
    assert s["kinds"]["health"]["received"] == 0
    assert s["kinds"]["health"]["missing"] == 2
    assert s["kinds"]["health"]["backlog"] == 2
    assert "bot 4" in format_status(st)


def test_a_bot_restarted_with_its_clock_behind_has_its_new_session_counted(
    hub: Hub, mosquitto: Mosquitto, tmp_path: Path
) -> None:
    # The second run's session id sorts before the first's (its clock at
    # start was behind): through the broker, its status is still the bot's
    # current one, and the tail the hub never got counts as missing.
    first, second = "6a00000011111111", "6900000022222222"
    with TestBot(mosquitto.port, 6) as bot:
        bot.send("reading", [1, 2], first)
        assert bot.wait_acked("reading", [1, 2], first)
        bot.status({first: {"last_seq": {"reading": 2}, "backlog": {"reading": 0}}}, first)
        bot.send("reading", [1, 2, 3], second)
        bot.status({second: {"last_seq": {"reading": 5}, "backlog": {"reading": 2}}}, second)
        # A record after the status (one client's order is kept): once it is
        # acked, the status is stored.
        bot.send("reading", [3], first)
        assert bot.wait_acked("reading", [3], first)
    hub.stop()
    st = archive_status(tmp_path / "archive")
    (b,) = st["bots"]
    assert b["status"]["session"] == second
    s = next(s for s in b["sessions"] if s["session"] == second)
    assert (s["received"], s["reported_last_seq"], s["missing"], s["backlog"]) == (3, 5, 2, 2)


def test_a_broker_killed_and_restarted_under_a_running_hub(
    hub: Hub, mosquitto: Mosquitto, tmp_path: Path
) -> None:
    with TestBot(mosquitto.port, 5) as bot:
        bot.send_until_acked("reading", range(1, 21))
        connects = hub.stats.connects
        mosquitto.kill()
        mosquitto.start()
        # The bot re-sends what has no ack; the hub reconnects, subscribes
        # again (the broker's snapshot may not have its session) and goes on.
        bot.send_until_acked("reading", range(21, 41))
        assert hub.stats.connects > connects
    hub.check()
    hub.stop()
    assert seqs_of(archived(tmp_path / "archive")) == list(range(1, 41))


def test_a_hub_restarted_on_its_archive_knows_what_it_holds(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    archive = tmp_path / "archive"
    with Hub(mosquitto.url, archive, client_id="h") as h, TestBot(mosquitto.port, 6) as bot:
        assert h.wait_subscribed(10)
        bot.send_until_acked("reading", range(1, 11))
    with Hub(mosquitto.url, archive, client_id="h") as h, TestBot(mosquitto.port, 6) as bot:
        assert h.wait_subscribed(10)
        bot.send_until_acked("reading", range(1, 16))
        assert h.stats.duplicates >= 10
    assert seqs_of(archived(archive)) == list(range(1, 16))


def test_one_hub_per_archive(mosquitto: Mosquitto, hub: Hub) -> None:
    second = Hub(mosquitto.url, hub.store.directory, client_id="other")
    with pytest.raises(ArchiveLocked):
        second.start()


def test_rotation_by_size(mosquitto: Mosquitto, tmp_path: Path) -> None:
    archive = tmp_path / "archive"
    with Hub(mosquitto.url, archive, client_id="r", rotate_bytes=1000) as h:
        assert h.wait_subscribed(10)
        with TestBot(mosquitto.port, 7) as bot:
            bot.send_until_acked("reading", range(1, 101))
    files = sorted((archive / "7").glob("reading-*.jsonl"))
    assert len(files) > 5
    assert [f.name for f in files] == [
        file_name(StreamKey(7, SESSION, "reading"), i + 1).split("/")[1] for i in range(len(files))
    ]
    assert all(f.stat().st_size <= 1000 for f in files)
    assert seqs_of(archived(archive)) == list(range(1, 101))


# --------------------------------------------------------------------------- the store alone


def test_a_crash_between_fsync_and_ledger_commit_writes_nothing_twice(tmp_path: Path) -> None:
    store = Store(tmp_path, rotate_bytes=1 << 20)
    store.open()
    store.accept([_message(record(1, "reading", s)) for s in range(1, 6)])
    store.close()
    name = file_name(StreamKey(1, SESSION, "reading"), 1)
    path = tmp_path / name
    committed = path.stat().st_size
    # Lines fsynced but never entered in the ledger (the hub died between
    # the two), then a torn one (it died inside a write).
    with path.open("ab") as f:
        for s in (6, 7):
            f.write(dumps(record(1, "reading", s)).encode() + b"\n")
        f.write(b'{"event": "reading", "v": 1, "bo')
    full = len(path.read_bytes()) - len(b'{"event": "reading", "v": 1, "bo')
    store = Store(tmp_path, rotate_bytes=1 << 20)
    store.open()
    assert path.stat().st_size == full > committed
    assert store.state.files[name] == full
    assert store.held(StreamKey(1, SESSION, "reading")) == [(1, 7)]
    result = store.accept([_message(record(1, "reading", s)) for s in range(5, 10)])
    assert (result.archived, result.duplicates) == (2, 3)
    assert result.acks == [(1, Ack(SESSION, "reading", ((5, 9),)))]
    store.close()
    assert seqs_of(archived(tmp_path)) == list(range(1, 10))


def test_the_ledger_is_rebuilt_from_the_archive(tmp_path: Path) -> None:
    store = Store(tmp_path)
    store.open()
    store.accept([_message(record(1, "reading", s)) for s in [1, 2, 3, 7]])
    store.accept([_message(record(2, "science", s)) for s in [1, 2]])
    store.close()
    for p in tmp_path.glob(LEDGER_NAME + "*"):
        p.unlink()
    store = Store(tmp_path)
    store.open()
    assert store.held(StreamKey(1, SESSION, "reading")) == [(1, 3), (7, 7)]
    assert store.held(StreamKey(2, SESSION, "science")) == [(1, 2)]
    store.close()


def test_a_batch_with_the_same_record_twice_writes_it_once(tmp_path: Path) -> None:
    store = Store(tmp_path)
    store.open()
    m = _message(record(1, "reading", 4))
    result = store.accept([m, m, m])
    assert (result.archived, result.duplicates) == (1, 2)
    assert result.acks == [(1, Ack(SESSION, "reading", ((4, 4),)))]
    store.close()
    assert seqs_of(archived(tmp_path)) == [4]


def test_a_write_that_fails_is_cut_back_and_not_acked(tmp_path: Path) -> None:
    store = Store(tmp_path)
    store.open()
    store.accept([_message(record(1, "reading", 1))])
    before = (tmp_path / file_name(StreamKey(1, SESSION, "reading"), 1)).read_bytes()
    # The file's descriptor swapped for a read-only one: its write fails (EBADF).
    (name,) = store.archive._fds
    os.close(store.archive._fds[name])
    store.archive._fds[name] = os.open(os.devnull, os.O_RDONLY)
    result = store.accept([_message(record(1, "reading", s)) for s in (1, 2, 3)])
    assert result.write_error is not None
    assert result.archived == 0
    assert result.acks == [(1, Ack(SESSION, "reading", ((1, 1),)))]  # the duplicate only
    assert (tmp_path / file_name(StreamKey(1, SESSION, "reading"), 1)).read_bytes() == before
    result = store.accept([_message(record(1, "reading", s)) for s in (2, 3)])
    assert result.write_error is None
    assert result.archived == 2
    store.close()
    assert seqs_of(archived(tmp_path)) == [1, 2, 3]


def test_a_record_twice_in_a_batch_whose_write_fails_is_not_acked(tmp_path: Path) -> None:
    # The bot's re-send and the broker's re-delivery of one record can meet in
    # one batch; if the write fails, the second copy must not be acked as a
    # "duplicate" of a first copy that never reached the file: the bot would
    # delete its only copy.
    store = Store(tmp_path)
    store.open()
    store.accept([_message(record(1, "reading", 1))])
    (name,) = store.archive._fds
    os.close(store.archive._fds[name])
    store.archive._fds[name] = os.open(os.devnull, os.O_RDONLY)
    m = _message(record(1, "reading", 2))
    result = store.accept([m, m])
    assert result.write_error is not None
    assert result.archived == 0
    assert result.acks == []
    store.close()
    assert seqs_of(archived(tmp_path)) == [1]


def test_an_older_status_does_not_replace_a_newer_one(tmp_path: Path) -> None:
    store = Store(tmp_path)
    store.open()

    def status(last: int, t: float) -> Message:
        obj = {
            "event": "bot_status",
            "v": 1,
            "bot": 1,
            "session": SESSION,
            "time": t,
            "sessions": {SESSION: {"last_seq": {"reading": last}, "backlog": {"reading": 1}}},
        }
        return Message(status_topic(1), dumps(obj).encode())

    store.accept([status(10, 100.0)])
    store.accept([status(5, 50.0)])
    assert store.state.status[1][0]["sessions"][SESSION]["last_seq"]["reading"] == 10
    store.accept([status(12, 40.0)])  # a bot clock stepped back: the seqs say newer
    assert store.state.status[1][0]["sessions"][SESSION]["last_seq"]["reading"] == 12
    store.close()


def test_a_new_session_from_a_bot_clock_set_back_is_not_taken_for_an_old_one(
    tmp_path: Path,
) -> None:
    # A Pi has no clock of its own: after a power cycle it may start a session
    # at a time before the previous session's start, so its id sorts first.
    # Its statuses are the newest all the same; a late copy of the earlier
    # session's status is not.
    earlier, later = "6a00000011111111", "6900000022222222"

    def status(session: str, last: int) -> Message:
        obj = {
            "event": "bot_status",
            "v": 1,
            "bot": 1,
            "session": session,
            "time": 100.0,
            "sessions": {session: {"last_seq": {"reading": last}, "backlog": {"reading": 0}}},
        }
        return Message(status_topic(1), dumps(obj).encode())

    store = Store(tmp_path)
    store.open()
    store.accept([status(earlier, 10)])
    store.accept([status(later, 40)])
    assert store.state.status[1][0]["session"] == later
    status_of = archive_status(tmp_path)["bots"][0]["sessions"]
    later_reading = next(s for s in status_of if s["session"] == later)
    assert later_reading["reported_last_seq"] == 40
    assert later_reading["missing"] == 40  # nothing of it came: a lost tail counts
    store.accept([status(earlier, 10)])  # a late copy (the broker's retained, restored)
    assert store.state.status[1][0]["session"] == later
    store.close()
    store = Store(tmp_path)  # the order survives a restart of the hub
    store.open()
    store.accept([status(earlier, 10)])
    assert store.state.status[1][0]["session"] == later
    store.accept([status(later, 41)])
    assert store.state.status[1][0]["sessions"][later]["last_seq"]["reading"] == 41
    store.close()


def test_a_late_status_of_a_session_the_newer_one_lists_is_older(tmp_path: Path) -> None:
    # The hub was away during the first run; the broker gives it the retained
    # status of the second run before the first run's queued ones. The second
    # lists the first (its rows are still in the outbox): so the first is older.
    first, second = "6900000011111111", "6a00000022222222"
    store = Store(tmp_path)
    store.open()
    of_first = {"last_seq": {"reading": 9}, "backlog": {"reading": 9}}
    newer: dict[str, Any] = {
        "event": "bot_status",
        "v": 1,
        "bot": 1,
        "session": second,
        "time": 100.0,
        "sessions": {
            first: of_first,
            second: {"last_seq": {"reading": 3}, "backlog": {"reading": 3}},
        },
    }
    older = newer | {"session": first, "sessions": {first: of_first}}
    store.accept([Message(status_topic(1), dumps(newer).encode())])
    store.accept([Message(status_topic(1), dumps(older).encode())])
    assert store.state.status[1][0]["session"] == second
    store.close()


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-3, 2**70) | st.floats() | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=10,
)
_KEYS = ["event", "v", "bot", "session", "seq", "sessions", "last_seq", "backlog", "dropped",
         "dropped_ranges", "time"]  # fmt: skip
_OBJECTS = st.fixed_dictionaries(
    {},
    optional={
        "event": st.sampled_from(["reading", "science", "health", "bot_status", "ack"]) | _JSON,
        "v": st.sampled_from([1, 0, 2, 99]) | _JSON,
        "bot": st.integers(0, 3) | st.just(2**63) | _JSON,
        "session": st.sampled_from([SESSION, "", "../x", "a b"]) | _JSON,
        "seq": st.integers(0, 5) | _JSON,
        "time": _JSON,
        "sessions": st.dictionaries(
            st.sampled_from([SESSION, "x"]) | st.text(max_size=4),
            st.dictionaries(
                st.sampled_from(_KEYS),
                _JSON
                | st.dictionaries(
                    st.sampled_from(["reading", "science", "health"]), _JSON, max_size=3
                ),
            ),
            max_size=2,
        )
        | _JSON,
    },
)
_TOPICS = st.sampled_from(
    [
        record_topic(1, "reading", "TSYS01__SENSOR", 1),
        record_topic(1, "science"),
        record_topic(1, "health"),
        status_topic(1),
        "jaiabot-sensors/v1/bot/1/ack",
        f"jaiabot-sensors/v1/bot/{2**64}/health",
        "jaiabot-sensors/v1/bot/1",
        "jaiabot-sensors/v1/bot//reading",
        "other/topic",
    ]
)


@settings(max_examples=300, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    batch=st.lists(
        st.tuples(_TOPICS, _OBJECTS.map(lambda o: dumps(o).encode()) | st.binary(max_size=40)),
        max_size=6,
    )
)
def test_any_message_is_stored_acked_or_counted_never_a_crash(
    tmp_path: Path, batch: list[tuple[str, bytes]]
) -> None:
    store = Store(tmp_path)
    store.open()
    try:
        before = sum(store.state.rejected.values())
        result = store.accept([Message(t, p) for t, p in batch])
        assert sum(store.state.rejected.values()) - before == sum(result.rejected.values())
        stored = result.archived + result.duplicates + result.statuses
        ignored = sum(
            1 for t, p in batch if t.endswith("/ack") or (t.endswith("/status") and not p)
        )
        # Every message is accounted for once; a late, older status is kept out silently.
        assert stored + sum(result.rejected.values()) + ignored <= len(batch)
        for _bot, ack in result.acks:
            assert ack.ranges
        assert store.ledger_error is None  # whatever came, the ledger can hold it
    finally:
        store.close()


def test_numbers_past_what_json_and_sqlite_hold_are_refused(tmp_path: Path) -> None:
    store = Store(tmp_path)
    store.open()
    huge = 2**64
    status = {"event": "bot_status", "v": 1, "bot": 1, "session": SESSION,
              "sessions": {SESSION: {"last_seq": {"reading": huge}, "dropped_ranges":
                                     {"reading": [[1, huge]]}}}}  # fmt: skip
    result = store.accept(
        [
            _message(record(1, "reading", 2**63)),
            Message(
                f"jaiabot-sensors/v1/bot/{huge}/health", dumps(record(huge, "health", 1)).encode()
            ),
            Message(status_topic(1), dumps(status).encode()),
            _message(record(1, "reading", 2**53 - 1)),
        ]
    )
    assert result.rejected == {"identity": 1, "topic": 1}
    assert (result.archived, result.statuses) == (1, 1)
    assert store.ledger_error is None
    store.close()


def test_a_status_with_odd_sessions_is_kept_without_a_crash(tmp_path: Path) -> None:
    store = Store(tmp_path)
    store.open()
    for sessions in (
        {SESSION: 5},
        {SESSION: {"last_seq": 3}},
        {SESSION: {"last_seq": {"reading": "x"}}},
    ):
        obj = {"event": "bot_status", "v": 1, "bot": 1, "session": SESSION, "sessions": sessions}
        result = store.accept([Message(status_topic(1), dumps(obj).encode())])
        assert result.statuses == 1
    store.close()


# --------------------------------------------------------------------------- small parts


def test_range_set() -> None:
    r = RangeSet()
    for s in [5, 1, 3, 2, 9, 4, 10]:
        r.add(s)
    assert r.ranges() == [(1, 5), (9, 10)]
    assert len(r) == 7
    assert 4 in r
    assert 6 not in r
    assert r.gaps(12) == [(6, 8), (11, 12)]
    assert r.gaps(3) == []
    assert RangeSet([(3, 4), (1, 2), (8, 8)]).ranges() == [(1, 4), (8, 8)]
    assert RangeSet().gaps(2) == [(1, 2)]


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.integers(1, 40), max_size=30),
    st.lists(st.tuples(st.integers(1, 40), st.integers(0, 5)), max_size=6),
    st.integers(0, 45),
)
def test_a_range_set_is_the_set_of_its_seqs(
    added: list[int], spans: list[tuple[int, int]], upto: int
) -> None:
    # Built from ranges (overlapping, touching, unsorted) then added to one seq
    # at a time: always the same as a plain set of ints.
    ranges = [(lo, lo + n) for lo, n in spans]
    model = {s for lo, hi in ranges for s in range(lo, hi + 1)}
    r = RangeSet(ranges)
    for s in added:
        r.add(s)
        model.add(s)
    want = _model_ranges(model)
    assert r.ranges() == want
    assert len(r) == len(model)
    assert all((s in r) == (s in model) for s in range(47))
    assert r.first == (min(model) if model else None)
    assert r.last == (max(model) if model else None)
    missing = set(range(1, upto + 1)) - model
    assert r.gaps(upto) == _model_ranges(missing)


def _model_ranges(seqs: set[int]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for s in sorted(seqs):
        if out and out[-1][1] == s - 1:
            out[-1] = (out[-1][0], s)
        else:
            out.append((s, s))
    return out


def test_the_hub_reads_its_broker_url_as_the_bot_does() -> None:
    # One parser for both ends (fleet.settings.parse_mqtt_url).
    assert parse_mqtt_url("mqtt://example.org") == ("example.org", 1883)
    assert parse_mqtt_url("mqtt://127.0.0.1:1884") == ("127.0.0.1", 1884)
    for bad in ("tcp://h:1", "mqtt://", "mqtt://h:port", "h:1883"):
        with pytest.raises(ValueError, match=r"expected mqtt://HOST\[:PORT\]"):
            parse_mqtt_url(bad)


def test_a_batch_over_more_files_than_stay_open(tmp_path: Path) -> None:
    from jaiabot_sensors.fleet.archive import MAX_OPEN_FILES

    store = Store(tmp_path)
    store.open()
    bots = range(MAX_OPEN_FILES + 10)
    result = store.accept([_message(record(b, "reading", 1)) for b in bots])
    assert result.write_error is None
    assert result.archived == len(bots)
    assert len(store.archive._fds) <= MAX_OPEN_FILES
    store.close()
    assert len(archived(tmp_path)) == len(bots)


def test_a_failed_write_that_cannot_be_cut_back_stops_the_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from jaiabot_sensors.fleet.archive import ArchiveInconsistent

    store = Store(tmp_path)
    store.open()
    store.accept([_message(record(1, "reading", 1))])

    def fsync_fails(fd: int) -> None:
        raise OSError(5, "Input/output error")

    def truncate_fails(path: object, length: int) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "fsync", fsync_fails)
    monkeypatch.setattr(os, "truncate", truncate_fails)
    with pytest.raises(ArchiveInconsistent) as caught:
        store.accept([_message(record(1, "reading", s)) for s in (2, 3)])
    assert isinstance(caught.value.__cause__, OSError)
    monkeypatch.undo()
    store.close()
    # The lines the failed batch left are read back at the next start: held once.
    store = Store(tmp_path)
    store.open()
    assert store.held(StreamKey(1, SESSION, "reading")) == [(1, 3)]
    result = store.accept([_message(record(1, "reading", s)) for s in (2, 3)])
    assert (result.archived, result.duplicates) == (0, 2)
    store.close()
    assert seqs_of(archived(tmp_path)) == [1, 2, 3]


def test_the_broker_delivers_again_what_the_hub_took_but_never_made_durable(
    mosquitto: Mosquitto, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # paho's manual_ack: the PUBACK waits for the write. A hub that took
    # messages and died before writing them gets them again from the broker,
    # though the bot sent each once (with automatic PUBACKs the broker would
    # have dropped them on receipt).
    first = Hub(mosquitto.url, tmp_path / "a1", client_id="hub-x").start()
    gate = threading.Event()
    real_accept = first.store.accept

    taken: list[Message] = []

    def stuck(messages: Iterable[Message], now: float | None = None) -> BatchResult:
        taken.extend(messages)
        gate.wait()
        return real_accept(taken, now)

    monkeypatch.setattr(first.store, "accept", stuck)
    try:
        assert first.wait_subscribed(10)
        with TestBot(mosquitto.port, 8) as bot:
            bot.send("reading", range(1, 11))
            end = time.monotonic() + 10
            while len(taken) + first._queue.qsize() < 10 and time.monotonic() < end:
                time.sleep(0.01)  # one batch in the stuck writer, the rest queued
            assert len(taken) + first._queue.qsize() == 10
            first._client.loop_stop()
            first._client._sock_close()  # the connection dies, nothing PUBACKed
            with Hub(mosquitto.url, tmp_path / "a2", client_id="hub-x") as second:
                assert bot.wait_acked("reading", range(1, 11))
            assert second.stats.archived == 10
    finally:
        gate.set()
        first.stop()
    assert seqs_of(archived(tmp_path / "a2")) == list(range(1, 11))
