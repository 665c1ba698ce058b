"""fleet/identity.py: a session's id, and its per-kind seq series (specs/json.md §9)."""

from __future__ import annotations

import pytest

from jaiabot_sensors.fleet.identity import KINDS, Sequencer, Session, is_session_id
from jaiabot_sensors.fleet.topics import record_id
from jaiabot_sensors.jsonform import JSON_VERSION


def test_a_new_session_is_its_start_time_then_random_digits() -> None:
    a = Session.new(3, now=1_800_000_000.7)
    b = Session.new(3, now=1_800_000_000.2)
    assert is_session_id(a.session_id)
    assert a.session_id[:8] == f"{1_800_000_000:08x}" == b.session_id[:8]
    assert a.started == 1_800_000_000
    assert a.session_id != b.session_id  # two starts in one second differ
    assert a.bot == 3
    # Sessions sort by their start, as text too.
    later = Session.new(None, now=1_800_000_001)
    assert sorted([later.session_id, a.session_id]) == [a.session_id, later.session_id]
    assert Session.new().bot is None


@pytest.mark.parametrize(
    ("bot", "session_id"),
    [
        (-1, "65f0a1b2c3d4e5f6"),
        (True, "65f0a1b2c3d4e5f6"),
        (1, "65F0A1B2C3D4E5F6"),  # lowercase only: one spelling per id
        (1, "65f0a1b2"),
        (1, "5f0c" * 8),  # a capture's old 32-digit session is no identity
    ],
)
def test_a_bad_bot_or_session_is_refused(bot: int, session_id: str) -> None:
    with pytest.raises(ValueError, match=r"bot|session"):
        Session(bot, session_id)


def test_each_kind_has_its_own_series_from_one() -> None:
    seq = Sequencer(Session(2, "65f0a1b2c3d4e5f6"))
    assert KINDS == ("reading", "science", "health")
    got = [seq.next(kind).seq for kind in ("reading", "reading", "health", "science", "reading")]
    assert got == [1, 2, 1, 1, 3]
    assert (seq.last("reading"), seq.last("science"), seq.last("health")) == (3, 1, 1)
    stamp = seq.next("science")
    assert stamp.to_json() == {"bot": 2, "session": "65f0a1b2c3d4e5f6", "seq": 2}


def test_a_stamped_record_is_what_record_id_reads() -> None:
    session = Session(5, "65f0a1b2c3d4e5f6")
    obj = {"event": "reading", "v": JSON_VERSION, **session.stamp("reading", 7).to_json()}
    rid = record_id(obj)
    assert (rid.bot, rid.session, rid.kind, rid.seq) == (5, "65f0a1b2c3d4e5f6", "reading", 7)


def test_a_refusal_names_what_was_wrong() -> None:
    with pytest.raises(ValueError, match=r"^bot must be an integer >= 0 or None, got -1$"):
        Session(-1, "65f0a1b2c3d4e5f6")
    with pytest.raises(ValueError, match=r"^bot must be an integer >= 0 or None, got '1'$"):
        Session("1", "65f0a1b2c3d4e5f6")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^session must be 16 lowercase hex digits, got '65f0'$"):
        Session(1, "65f0")
    # The edges that are allowed: bot 0, no bot.
    assert Session(0, "65f0a1b2c3d4e5f6").bot == 0
    assert Session(None, "65f0a1b2c3d4e5f6").bot is None
    assert not is_session_id(None)
    assert not is_session_id("65f0a1b2c3d4e5f6\n")
    assert is_session_id("0123456789abcdef")


def test_a_session_begins_now_and_holds_a_clock_set_far_wrong(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import time

    monkeypatch.setattr(time, "time", lambda: 1_900_000_000.9)
    now = Session.new(1)
    assert now.started == 1_900_000_000
    assert now.session_id[8:] != Session.new(1).session_id[8:]
    assert all(c in "0123456789abcdef" for c in now.session_id[8:])
    # Past 2106 the time wraps into eight digits; the id keeps its form.
    far = Session.new(None, now=2**32 + 5)
    assert far.session_id[:8] == "00000005"
    assert Session.new(None, now=0).session_id[:8] == "00000000"
    assert Session.new(None, now=2**32 - 1).started == 2**32 - 1
    stamp = now.stamp("health", 4)
    assert (stamp.session, stamp.kind, stamp.seq) == (now, "health", 4)
