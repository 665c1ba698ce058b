"""Who made a record: the bot, the session, and the record's place in it (specs/json.md §9).

Every record a front end emits (a ``reading``, a merged ``science`` record, a
``health`` snapshot) carries three keys:

* ``bot``: the bot's number (``--bot-id``, TOML ``[fleet] bot_id``), or
  null when none was given;
* ``session``: a new id each time the program starts, 16 lowercase hex
  digits: the first 8 the start time (Unix s, hex), so that sessions sort
  by when they began, the last 8 random, so that two starts in one second
  differ;
* ``seq``: 1, 2, 3 … within the session, one series per kind, no gaps.

(bot, session, kind, seq) names one record wherever it goes (a file, the
outbox, the hub's archive): the hub de-duplicates on it and counts what is
missing from the gaps in ``seq``. A :class:`Session` is the value;
:class:`Sequencer` hands out the numbers (the feed owns one per run).
"""

from __future__ import annotations

import re
import secrets
import time
from dataclasses import dataclass
from typing import Any, Final, Literal, TypeAlias, get_args

__all__ = ["KINDS", "RecordKind", "Sequencer", "Session", "Stamp", "is_session_id"]

#: The kinds of record that carry an identity, each with its own ``seq`` series.
RecordKind: TypeAlias = Literal["reading", "science", "health"]
KINDS: Final[tuple[RecordKind, ...]] = get_args(RecordKind)

_SESSION_ID = re.compile(r"[0-9a-f]{16}")


def is_session_id(text: object) -> bool:
    """``text`` has the form of a session id: 16 lowercase hex digits."""
    return isinstance(text, str) and _SESSION_ID.fullmatch(text) is not None


@dataclass(frozen=True, slots=True)
class Session:
    """One run of the program on one bot.

    Attributes:
        bot: the bot's number (>= 0), or None when none was given.
        session_id: 16 lowercase hex digits (module docstring).

    Raises:
        ValueError: a negative or non-integer ``bot``, or a ``session_id``
            not of that form.
    """

    bot: int | None
    session_id: str

    def __post_init__(self) -> None:
        if self.bot is not None and (
            not isinstance(self.bot, int) or isinstance(self.bot, bool) or self.bot < 0
        ):
            raise ValueError(f"bot must be an integer >= 0 or None, got {self.bot!r}")
        if not is_session_id(self.session_id):
            raise ValueError(f"session must be 16 lowercase hex digits, got {self.session_id!r}")

    @classmethod
    def new(cls, bot: int | None = None, *, now: float | None = None) -> Session:
        """A new session of ``bot`` begun at ``now`` (Unix s; the wall clock by default)."""
        start = int(time.time() if now is None else now)
        # Eight hex digits hold the Unix time until 2106; the id's form holds
        # even a clock set far wrong.
        return cls(bot, f"{start & 0xFFFF_FFFF:08x}{secrets.token_hex(4)}")

    @property
    def started(self) -> int:
        """The start time the id carries (Unix s)."""
        return int(self.session_id[:8], 16)

    def stamp(self, kind: RecordKind, seq: int) -> Stamp:
        """The identity of record ``seq`` of ``kind`` in this session."""
        return Stamp(self, kind, seq)


@dataclass(frozen=True, slots=True)
class Stamp:
    """The identity of one record: its session, its kind and its ``seq``."""

    session: Session
    kind: RecordKind
    seq: int

    def to_json(self) -> dict[str, Any]:
        """The record's ``bot``, ``session`` and ``seq`` keys."""
        return {"bot": self.session.bot, "session": self.session.session_id, "seq": self.seq}


class Sequencer:
    """The ``seq`` series of one session: one counter per kind, from 1, no gaps.

    Args:
        session: the session the numbers belong to.
    """

    def __init__(self, session: Session) -> None:
        self.session = session
        self._last: dict[RecordKind, int] = dict.fromkeys(KINDS, 0)

    def next(self, kind: RecordKind) -> Stamp:
        """The identity of the next record of ``kind``."""
        seq = self._last[kind] + 1
        self._last[kind] = seq
        return Stamp(self.session, kind, seq)

    def last(self, kind: RecordKind) -> int:
        """The ``seq`` last handed out for ``kind`` (0: none yet)."""
        return self._last[kind]
