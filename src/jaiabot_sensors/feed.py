"""What a front end emits, in order: the link's items, each reading labelled
with its identity and board epoch, and the merged records after the reading
that completes them.

The feed is the one place a record's identity is given (``specs/json.md``
§9): every reading and every merged record gets the session's ``bot`` and
``session`` and the next ``seq`` of its kind, and a front end asks it for
the ``seq`` of each health snapshot it emits (:meth:`ItemFeed.health`).
One feed lives as long as its session, across board resets, reconnections
and rotations of the output file, so no series has a gap.

A board epoch begins at each port opening and board reset (``restarts_ticks``):
the board's tick may start afresh there, so a reading's tick means something
only within its epoch. Every reading a front end writes out (the CLI's
``--json`` lines, ``--output FILE.jsonl``, a publisher) carries its
:class:`Epoch`, so that a reader of the file (export from JSON Lines) splits
the epochs where the live run did (``specs/time.md`` §3). The merged science
record (optional) restarts on the same boundaries; a board seen rebooting
tared its Bar30 again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeAlias

from jaiabot_sensors.events import BoardReset, restarts_ticks
from jaiabot_sensors.fleet.identity import Sequencer, Session, Stamp
from jaiabot_sensors.processing import Reading

if TYPE_CHECKING:
    from jaiabot_sensors.record import ScienceRecord, ScienceRecorder
    from jaiabot_sensors.runtime import Item

__all__ = ["Emitted", "Epoch", "ItemFeed", "Label"]

#: What a feed hands on: what the link handed over, and the merged records.
Emitted: TypeAlias = "Item | ScienceRecord"


@dataclass(frozen=True, slots=True)
class Epoch:
    """A reading's board epoch (``specs/json.md`` §4).

    Attributes:
        epoch: +1 at each port opening and board reset.
        reboots: board resets seen so far in the run: an epoch that a reset
            began (not a port opening) re-tared the Bar30 wherever it was.
    """

    epoch: int
    reboots: int

    def to_json(self) -> dict[str, Any]:
        return {"epoch": self.epoch, "reboots": self.reboots}


@dataclass(frozen=True, slots=True)
class Label:
    """What a record carries beside its own keys: its identity, and a reading's epoch."""

    stamp: Stamp
    epoch: Epoch | None = None

    def to_json(self) -> dict[str, Any]:
        data = self.stamp.to_json()
        if self.epoch is not None:
            data.update(self.epoch.to_json())
        return data


class ItemFeed:
    """Turns the link's items into what is emitted, with identities and epochs
    (module docstring).

    Args:
        science: makes the merged records; None for none.
        session: the session the records belong to; a new one (no bot) by default.
    """

    def __init__(
        self, science: ScienceRecorder | None = None, session: Session | None = None
    ) -> None:
        self.science = science
        self.session = session if session is not None else Session.new()
        self.seq = Sequencer(self.session)
        self.epoch = 0
        self.reboots = 0
        self._epoch = Epoch(0, 0)  # changes only at a restart

    def add(self, item: Item) -> list[tuple[Emitted, Label | None]]:
        """What ``item`` makes, in order; a record (reading, merged) with its label."""
        out: list[tuple[Emitted, Label | None]] = []
        restart = restarts_ticks(item)
        if restart:
            if self.science is not None:
                # The ending epoch's held records.
                rebooted = isinstance(item, BoardReset)
                out += self._records(self.science.reset(rebooted=rebooted))
            self.epoch += 1
            self.reboots += isinstance(item, BoardReset)
            self._epoch = Epoch(self.epoch, self.reboots)
        if isinstance(item, Reading):
            out.append((item, Label(self.seq.next("reading"), self._epoch)))
            if self.science is not None:
                out += self._records(self.science.add_reading(item))
        else:
            out.append((item, None))
        return out

    def finish(self) -> list[tuple[Emitted, Label | None]]:
        """The end of the input: the merged records still held (``specs/time.md``)."""
        if self.science is None:
            return []
        return self._records(self.science.finish())

    def health(self) -> Stamp:
        """The identity of the next health snapshot the front end emits."""
        return self.seq.next("health")

    def _records(self, records: list[ScienceRecord]) -> list[tuple[Emitted, Label | None]]:
        return [(record, Label(self.seq.next("science"))) for record in records]
