"""The MQTT topic layout and the protocol's own messages (specs/fleet.md §2–§4).

Every topic starts with :data:`PREFIX` (``jaiabot-sensors/v1``); its version
rises only when the layout changes. A bot publishes under
``PREFIX/bot/<bot>/``; the hub answers it on ``PREFIX/bot/<bot>/ack``.
Payloads are the project's one JSON form (``specs/json.md``), one object a
message, UTF-8; the acknowledgement and the bot's status are defined here.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Final, TypeAlias

from jaiabot_sensors.fleet.identity import KINDS, RecordKind
from jaiabot_sensors.jsonform import JSON_VERSION, dumps

__all__ = [
    "ACK",
    "FLEET_VERSION",
    "KINDS",
    "PREFIX",
    "STATUS",
    "Ack",
    "Kind",
    "ProtocolError",
    "RecordId",
    "TopicParts",
    "ack_topic",
    "bot_filter",
    "merge_ranges",
    "parse_topic",
    "ranges_len",
    "record_id",
    "record_topic",
    "status_topic",
]

PREFIX: Final = "jaiabot-sensors/v1"
#: The kinds of record a bot journals and publishes (fleet.identity: each has
#: its own ``seq`` series within a session, specs/json.md §9).
Kind: TypeAlias = RecordKind
#: The last topic level of the hub's acknowledgements and the bot's status.
ACK: Final = "ack"
STATUS: Final = "status"

#: The protocol's own messages carry this version (their ``"v"``).
FLEET_VERSION: Final = 1


class ProtocolError(ValueError):
    """A topic or a protocol message that does not follow specs/fleet.md."""


def _bot_level(bot: int) -> str:
    if isinstance(bot, bool) or not isinstance(bot, int) or bot < 0:
        raise ProtocolError(f"bot must be an integer >= 0: {bot!r}")
    return str(bot)


def record_topic(
    bot: int, kind: Kind, sensor: str | None = None, instance: int | None = None
) -> str:
    """Where a record goes: ``PREFIX/bot/<bot>/reading/<SENSOR>/<instance>``,
    ``PREFIX/bot/<bot>/science``, ``PREFIX/bot/<bot>/health``."""
    base = f"{PREFIX}/bot/{_bot_level(bot)}/{kind}"
    if kind == "reading":
        if sensor is None or instance is None:
            raise ProtocolError("a reading's topic needs its sensor and instance")
        return f"{base}/{sensor}/{instance}"
    return base


def ack_topic(bot: int) -> str:
    return f"{PREFIX}/bot/{_bot_level(bot)}/{ACK}"


def status_topic(bot: int) -> str:
    return f"{PREFIX}/bot/{_bot_level(bot)}/{STATUS}"


def bot_filter(bot: int | None = None) -> str:
    """The subscription for one bot's topics, or every bot's (``+``)."""
    who = "+" if bot is None else _bot_level(bot)
    return f"{PREFIX}/bot/{who}/#"


@dataclass(frozen=True, slots=True)
class TopicParts:
    """A parsed topic: the bot and what follows it (``kind`` is a record
    kind, ``"ack"`` or ``"status"``)."""

    bot: int
    kind: str
    sensor: str | None = None
    instance: int | None = None


def parse_topic(topic: str) -> TopicParts:
    """Split a topic of this layout.

    Raises:
        ProtocolError: a topic outside the layout (another prefix, a bot
            that is not a number, an unknown last level).
    """
    prefix = f"{PREFIX}/bot/"
    if not topic.startswith(prefix):
        raise ProtocolError(f"not a {PREFIX} bot topic: {topic!r}")
    levels = topic[len(prefix) :].split("/")
    bot_text = levels[0]
    if not bot_text.isdigit() or not bot_text.isascii():
        raise ProtocolError(f"bot level is not a number: {topic!r}")
    bot = int(bot_text)
    rest = levels[1:]
    if rest[:1] == ["reading"] and len(rest) == 3 and rest[2].isdigit():
        return TopicParts(bot, "reading", rest[1], int(rest[2]))
    if len(rest) == 1 and rest[0] in ("science", "health", ACK, STATUS):
        return TopicParts(bot, rest[0])
    raise ProtocolError(f"unknown topic in the {PREFIX} layout: {topic!r}")


def merge_ranges(seqs: Iterable[int]) -> list[tuple[int, int]]:
    """Sorted, merged inclusive ranges of ``seqs``: ``[1, 2, 3, 7]`` → ``[(1, 3), (7, 7)]``."""
    out: list[tuple[int, int]] = []
    for s in sorted(set(seqs)):
        if out and s == out[-1][1] + 1:
            out[-1] = (out[-1][0], s)
        else:
            out.append((s, s))
    return out


def _check_ranges(raw: object) -> tuple[tuple[int, int], ...]:
    if not isinstance(raw, list):
        raise ProtocolError(f"ranges must be a list: {raw!r}")
    ranges = []
    for r in raw:
        if (
            not isinstance(r, list)
            or len(r) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in r)
            or not 1 <= r[0] <= r[1]
        ):
            raise ProtocolError(f"a range is [first, last] with 1 <= first <= last: {r!r}")
        ranges.append((r[0], r[1]))
    return tuple(ranges)


@dataclass(frozen=True, slots=True)
class Ack:
    """The hub's word that these records of one bot are durable in its archive.

    Sent on :func:`ack_topic` after the write is on disk (fsync), for records
    received now and for duplicates of records it already had: the bot may
    delete exactly these from its outbox, and only on this (specs/fleet.md §4).
    """

    session: str
    kind: Kind
    ranges: tuple[tuple[int, int], ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "event": "ack",
            "v": FLEET_VERSION,
            "session": self.session,
            "kind": self.kind,
            "ranges": [list(r) for r in self.ranges],
        }

    def encode(self) -> bytes:
        return dumps(self.to_json()).encode()

    @classmethod
    def decode(cls, payload: bytes) -> Ack:
        """Raises :class:`ProtocolError` for anything but a well-formed ack."""
        obj = _object(payload)
        if obj.get("event") != "ack":
            raise ProtocolError(f"not an ack: {obj.get('event')!r}")
        session, kind = obj.get("session"), obj.get("kind")
        if not isinstance(session, str) or not session:
            raise ProtocolError(f"bad session: {session!r}")
        if kind not in KINDS:
            raise ProtocolError(f"bad kind: {kind!r}")
        return cls(session, kind, _check_ranges(obj.get("ranges")))


def _object(payload: bytes) -> dict[str, Any]:
    try:
        obj = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise ProtocolError("not a JSON object")
    v = obj.get("v")
    if not isinstance(v, int) or isinstance(v, bool):
        raise ProtocolError(f"no version: {v!r}")
    return obj


@dataclass(frozen=True, slots=True)
class RecordId:
    """A record's identity (specs/json.md §9), read from its JSON."""

    bot: int
    session: str
    kind: Kind
    seq: int


def record_id(obj: dict[str, Any]) -> RecordId:
    """The identity of a record's JSON object.

    Raises:
        ProtocolError: a missing or ill-typed ``bot``, ``session``, ``seq``,
            or an ``event`` that is not a record kind; or a ``v`` newer than
            this code reads.
    """
    v = obj.get("v")
    if not isinstance(v, int) or isinstance(v, bool) or v > JSON_VERSION:
        raise ProtocolError(f"version {v!r} is not one this reader knows (<= {JSON_VERSION})")
    kind, bot, session, seq = obj.get("event"), obj.get("bot"), obj.get("session"), obj.get("seq")
    if kind not in KINDS:
        raise ProtocolError(f"not a record kind: {kind!r}")
    if isinstance(bot, bool) or not isinstance(bot, int) or bot < 0:
        raise ProtocolError(f"bad bot: {bot!r}")
    if not isinstance(session, str) or not session:
        raise ProtocolError(f"bad session: {session!r}")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 1:
        raise ProtocolError(f"bad seq: {seq!r}")
    return RecordId(bot, session, kind, seq)


def ranges_len(ranges: Sequence[tuple[int, int]]) -> int:
    return sum(b - a + 1 for a, b in ranges)
