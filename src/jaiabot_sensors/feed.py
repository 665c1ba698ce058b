"""What a front end emits, in order: the link's items, each reading labelled
with its board epoch, and the merged records after the reading that completes them.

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

import secrets
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeAlias

from jaiabot_sensors.events import BoardReset, restarts_ticks
from jaiabot_sensors.processing import Reading

if TYPE_CHECKING:
    from jaiabot_sensors.record import ScienceRecord, ScienceRecorder
    from jaiabot_sensors.runtime import Item

__all__ = ["Emitted", "Epoch", "ItemFeed"]

#: What a feed hands on: what the link handed over, and the merged records.
Emitted: TypeAlias = "Item | ScienceRecord"


@dataclass(frozen=True, slots=True)
class Epoch:
    """A reading's board epoch (``specs/json.md`` §4).

    Attributes:
        run: a random tag of this run (8 hex digits).
        epoch: +1 at each port opening and board reset.
        reboots: board resets seen so far in the run: an epoch that a reset
            began (not a port opening) re-tared the Bar30 wherever it was.
    """

    run: str
    epoch: int
    reboots: int

    def to_json(self) -> dict[str, Any]:
        return {"run": self.run, "epoch": self.epoch, "reboots": self.reboots}


class ItemFeed:
    """Turns the link's items into what is emitted, with epochs (module docstring).

    Args:
        science: makes the merged records; None for none.
    """

    def __init__(self, science: ScienceRecorder | None = None) -> None:
        self.science = science
        self.run = secrets.token_hex(4)
        self.epoch = 0
        self.reboots = 0
        self._label = Epoch(self.run, 0, 0)  # changes only at a restart

    def add(self, item: Item) -> list[tuple[Emitted, Epoch | None]]:
        """What ``item`` makes, in order; a reading with its epoch."""
        out: list[tuple[Emitted, Epoch | None]] = []
        restart = restarts_ticks(item)
        if restart:
            if self.science is not None:
                # The ending epoch's held records.
                rebooted = isinstance(item, BoardReset)
                out += [(record, None) for record in self.science.reset(rebooted=rebooted)]
            self.epoch += 1
            self.reboots += isinstance(item, BoardReset)
            self._label = Epoch(self.run, self.epoch, self.reboots)
        if isinstance(item, Reading):
            out.append((item, self._label))
            if self.science is not None:
                out += [(record, None) for record in self.science.add_reading(item)]
        else:
            out.append((item, None))
        return out

    def finish(self) -> list[tuple[Emitted, Epoch | None]]:
        """The end of the input: the merged records still held (``specs/time.md``)."""
        if self.science is None:
            return []
        return [(record, None) for record in self.science.finish()]
