"""fleet/topics.py: the topic layout, the ack, a record's identity (specs/fleet.md §2–§4)."""

from __future__ import annotations

import json
from typing import Any

import pytest

from jaiabot_sensors.fleet.topics import (
    Ack,
    ProtocolError,
    RecordId,
    TopicParts,
    ack_topic,
    bot_filter,
    merge_ranges,
    parse_topic,
    ranges_len,
    record_id,
    record_topic,
    status_topic,
)
from jaiabot_sensors.jsonform import JSON_VERSION

SESSION = "65f0a1b2c3d4e5f6"


# --------------------------------------------------------------------------- topics


def test_each_topic_is_spelled_as_the_layout_says() -> None:
    assert record_topic(7, "reading", "PH", 2) == "jaiabot-sensors/v1/bot/7/reading/PH/2"
    assert record_topic(0, "science") == "jaiabot-sensors/v1/bot/0/science"
    assert record_topic(12, "health") == "jaiabot-sensors/v1/bot/12/health"
    # A sensor and instance given to a kind that has none are not in its topic.
    assert record_topic(1, "science", "PH", 2) == "jaiabot-sensors/v1/bot/1/science"
    assert ack_topic(3) == "jaiabot-sensors/v1/bot/3/ack"
    assert status_topic(3) == "jaiabot-sensors/v1/bot/3/status"
    assert bot_filter() == "jaiabot-sensors/v1/bot/+/#"
    assert bot_filter(None) == "jaiabot-sensors/v1/bot/+/#"
    assert bot_filter(4) == "jaiabot-sensors/v1/bot/4/#"
    assert bot_filter(0) == "jaiabot-sensors/v1/bot/0/#"


@pytest.mark.parametrize("bot", [-1, True, False, 1.0, "1", None])
def test_a_bot_that_is_not_an_integer_from_zero_has_no_topic(bot: Any) -> None:
    with pytest.raises(ProtocolError, match=rf"^bot must be an integer >= 0: {bot!r}$"):
        ack_topic(bot)


def test_a_readings_topic_needs_its_sensor_and_its_instance() -> None:
    msg = "^a reading's topic needs its sensor and instance$"
    with pytest.raises(ProtocolError, match=msg):
        record_topic(1, "reading", None, 0)
    with pytest.raises(ProtocolError, match=msg):
        record_topic(1, "reading", "PH", None)
    with pytest.raises(ProtocolError, match=msg):
        record_topic(1, "reading")
    # Instance 0 and an empty-looking sensor are values, not "missing".
    assert record_topic(1, "reading", "EC", 0) == "jaiabot-sensors/v1/bot/1/reading/EC/0"


def test_every_topic_parses_back_to_its_parts() -> None:
    assert parse_topic(record_topic(7, "reading", "PH", 2)) == TopicParts(7, "reading", "PH", 2)
    assert parse_topic(record_topic(0, "science")) == TopicParts(0, "science")
    assert parse_topic(record_topic(5, "health")) == TopicParts(5, "health")
    assert parse_topic(ack_topic(9)) == TopicParts(9, "ack")
    assert parse_topic(status_topic(10)) == TopicParts(10, "status", None, None)
    assert parse_topic("jaiabot-sensors/v1/bot/123/reading/DO/10") == TopicParts(
        123, "reading", "DO", 10
    )


@pytest.mark.parametrize(
    ("topic", "reason"),
    [
        ("jaiabot-sensors/v2/bot/1/science", "not a jaiabot-sensors/v1 bot topic"),
        ("xjaiabot-sensors/v1/bot/1/science", "not a jaiabot-sensors/v1 bot topic"),
        ("jaiabot-sensors/v1/boat/1/science", "not a jaiabot-sensors/v1 bot topic"),
        ("jaiabot-sensors/v1/bot/x/science", "bot level is not a number"),
        ("jaiabot-sensors/v1/bot/-1/science", "bot level is not a number"),
        ("jaiabot-sensors/v1/bot//science", "bot level is not a number"),
        ("jaiabot-sensors/v1/bot/\u0663/science", "bot level is not a number"),  # Arabic 3
        ("jaiabot-sensors/v1/bot/1", "unknown topic"),
        ("jaiabot-sensors/v1/bot/1/", "unknown topic"),
        ("jaiabot-sensors/v1/bot/1/weather", "unknown topic"),
        ("jaiabot-sensors/v1/bot/1/science/x", "unknown topic"),
        ("jaiabot-sensors/v1/bot/1/ack/x", "unknown topic"),
        ("jaiabot-sensors/v1/bot/1/reading", "unknown topic"),
        ("jaiabot-sensors/v1/bot/1/reading/PH", "unknown topic"),
        ("jaiabot-sensors/v1/bot/1/reading/PH/x", "unknown topic"),
        ("jaiabot-sensors/v1/bot/1/reading/PH/2/3", "unknown topic"),
        ("jaiabot-sensors/v1/bot/1/science/PH/2", "unknown topic"),
    ],
)
def test_a_topic_outside_the_layout_is_refused_and_named(topic: str, reason: str) -> None:
    with pytest.raises(ProtocolError) as err:
        parse_topic(topic)
    text = str(err.value)
    assert text.startswith(reason)
    assert text.endswith(repr(topic))
    if reason == "unknown topic":
        assert text == f"unknown topic in the jaiabot-sensors/v1 layout: {topic!r}"
    elif reason.startswith("not a"):
        assert text == f"not a jaiabot-sensors/v1 bot topic: {topic!r}"
    else:
        assert text == f"bot level is not a number: {topic!r}"


# --------------------------------------------------------------------------- ranges


def test_seqs_merge_into_sorted_inclusive_ranges() -> None:
    assert merge_ranges([]) == []
    assert merge_ranges([4]) == [(4, 4)]
    assert merge_ranges([1, 2, 3, 7]) == [(1, 3), (7, 7)]
    assert merge_ranges([7, 3, 1, 2, 2, 8, 10]) == [(1, 3), (7, 8), (10, 10)]
    assert merge_ranges(iter([5, 6])) == [(5, 6)]
    assert ranges_len([]) == 0
    assert ranges_len([(1, 3), (7, 7)]) == 4
    assert ranges_len([(10, 19)]) == 10


# --------------------------------------------------------------------------- the ack


def test_an_ack_is_its_json_line_and_reads_back() -> None:
    ack = Ack(SESSION, "science", ((1, 3), (7, 7)))
    assert ack.to_json() == {
        "event": "ack",
        "v": 1,
        "session": SESSION,
        "kind": "science",
        "ranges": [[1, 3], [7, 7]],
    }
    assert ack.encode() == (
        b'{"event":"ack","v":1,"session":"65f0a1b2c3d4e5f6","kind":"science",'
        b'"ranges":[[1,3],[7,7]]}'
    )
    assert Ack.decode(ack.encode()) == ack
    assert Ack.decode(Ack(SESSION, "health", ()).encode()) == Ack(SESSION, "health", ())


def _ack(**change: Any) -> bytes:
    obj: dict[str, Any] = {
        "event": "ack",
        "v": 1,
        "session": SESSION,
        "kind": "reading",
        "ranges": [[1, 2]],
    }
    obj.update(change)
    return json.dumps({k: v for k, v in obj.items() if v is not ...}).encode()


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (b"{", "not JSON: "),
        (b"\xff", "not JSON: "),
        (b"[1]", "not a JSON object"),
        (_ack(v=...), "no version: None"),
        (_ack(v="1"), "no version: '1'"),
        (_ack(v=True), "no version: True"),
        (_ack(event="reading"), "not an ack: 'reading'"),
        (_ack(event=...), "not an ack: None"),
        (_ack(session=""), "bad session: ''"),
        (_ack(session=5), "bad session: 5"),
        (_ack(session=...), "bad session: None"),
        (_ack(kind="ack"), "bad kind: 'ack'"),
        (_ack(kind=...), "bad kind: None"),
        (_ack(ranges=...), "ranges must be a list: None"),
        (_ack(ranges=[1, 2]), "a range is [first, last] with 1 <= first <= last: 1"),
        (_ack(ranges=[[1]]), "a range is [first, last] with 1 <= first <= last: [1]"),
        (_ack(ranges=[[1, 2, 3]]), "a range is [first, last] with 1 <= first <= last: [1, 2, 3]"),
        (_ack(ranges=[[0, 2]]), "a range is [first, last] with 1 <= first <= last: [0, 2]"),
        (_ack(ranges=[[3, 2]]), "a range is [first, last] with 1 <= first <= last: [3, 2]"),
        (_ack(ranges=[[1, 1.5]]), "a range is [first, last] with 1 <= first <= last: [1, 1.5]"),
        (_ack(ranges=[[1.0, 2]]), "a range is [first, last] with 1 <= first <= last: [1.0, 2]"),
        (
            _ack(ranges=[[True, 2]]),
            "a range is [first, last] with 1 <= first <= last: [True, 2]",
        ),
        (
            _ack(ranges=[[1, 2], [1, True]]),
            "a range is [first, last] with 1 <= first <= last: [1, True]",
        ),
    ],
)
def test_anything_but_a_well_formed_ack_is_refused_and_named(payload: bytes, message: str) -> None:
    with pytest.raises(ProtocolError) as err:
        Ack.decode(payload)
    if message.endswith(": "):
        assert str(err.value).startswith(message)
        assert len(str(err.value)) > len(message)
        # The decoder's own error is in the text; its traceback is not the bot's business.
        assert err.value.__suppress_context__
    else:
        assert str(err.value) == message


def test_an_ack_range_may_be_a_single_seq_and_ranges_keep_their_order() -> None:
    ack = Ack.decode(_ack(ranges=[[5, 5], [1, 2]]))
    assert ack.ranges == ((5, 5), (1, 2))
    assert ack.kind == "reading"
    assert ack.session == SESSION
    assert Ack.decode(_ack(v=7)).ranges == ((1, 2),)  # the ack's v is read, not checked


# --------------------------------------------------------------------------- a record's identity


def _record(**change: Any) -> dict[str, Any]:
    obj: dict[str, Any] = {
        "event": "reading",
        "v": JSON_VERSION,
        "bot": 3,
        "session": SESSION,
        "seq": 1,
    }
    obj.update(change)
    return {k: v for k, v in obj.items() if v is not ...}


def test_a_records_identity_is_read_from_its_json() -> None:
    assert record_id(_record()) == RecordId(3, SESSION, "reading", 1)
    assert record_id(_record(event="science", bot=0, seq=9)) == RecordId(0, SESSION, "science", 9)
    assert record_id(_record(event="health", v=1)) == RecordId(3, SESSION, "health", 1)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"v": JSON_VERSION + 1}, f"version {JSON_VERSION + 1!r} is not one this reader knows"),
        ({"v": ...}, "version None is not one this reader knows"),
        ({"v": "2"}, "version '2' is not one this reader knows"),
        ({"v": True}, "version True is not one this reader knows"),
        ({"event": "ack"}, "not a record kind: 'ack'"),
        ({"event": ...}, "not a record kind: None"),
        ({"bot": -1}, "bad bot: -1"),
        ({"bot": True}, "bad bot: True"),
        ({"bot": "3"}, "bad bot: '3'"),
        ({"bot": None}, "bad bot: None"),
        ({"session": ""}, "bad session: ''"),
        ({"session": 1}, "bad session: 1"),
        ({"session": ...}, "bad session: None"),
        ({"seq": 0}, "bad seq: 0"),
        ({"seq": True}, "bad seq: True"),
        ({"seq": 1.0}, "bad seq: 1.0"),
        ({"seq": ...}, "bad seq: None"),
    ],
)
def test_a_record_without_a_whole_identity_is_refused_and_named(
    change: dict[str, Any], message: str
) -> None:
    with pytest.raises(ProtocolError) as err:
        record_id(_record(**change))
    if message.startswith("version"):
        assert str(err.value) == f"{message} (<= {JSON_VERSION})"
    else:
        assert str(err.value) == message
