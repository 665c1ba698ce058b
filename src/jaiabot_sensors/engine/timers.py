"""A timer: when it is due and what it does then.

The engine lists its timers in one generator (:meth:`Engine._timers`);
:meth:`Engine.next_deadline` is the earliest ``due`` of that list and a tick
at ``now`` runs the action of each timer whose ``due <= now``, so when a
timer is due and what it does cannot drift apart. The list is read lazily,
in order: each timer is made from the state that the actions before it left,
as the engine's rules expect (a silence is judged after the stale sensors).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import NamedTuple

__all__ = ["Timer", "earliest", "run_due"]


class Timer(NamedTuple):
    """``action(now)`` is to run once ``now >= due``."""

    due: float
    action: Callable[[float], None]


def earliest(timers: Iterable[Timer]) -> float | None:
    """The earliest due time of ``timers``, or None if there are none."""
    return min((t.due for t in timers), default=None)


def run_due(timers: Iterable[Timer], now: float) -> None:
    """Run, in order, each timer of ``timers`` that is due at ``now``."""
    for timer in timers:
        if now >= timer.due:
            timer.action(now)
