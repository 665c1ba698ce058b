"""Inputs from other sensors' readings: how old one may be, and which temperature wins.

One rule for every consumer, the drivers (an EC reading's salinity, a DO
reading's solubility) and the merged science record alike:

* **Age is measured on the board's tick.** Every sample's ``time`` is the one
  board clock, for every sensor (§4.7), so the age of an input is the tick of
  the reading that uses it minus the tick of the input, exact to the
  millisecond. The host's arrival times are not: the reader hands frames
  over in batches, and the wall clock of a Pi without an RTC steps when NTP
  syncs at boot. The tick is 32 bits and wraps (§6.2 #10): the difference is
  taken modulo 2³², signed, so an input from just before a wrap is as old as
  it is.
* **An input is fresh** when its age is within ``0 .. max_age``. A negative
  age is an input from a later tick than the reading: the board restarted
  since it was taken (its tick began again at 0), and a reading from another
  boot is no input (its Bar30 zero moved, §1.5).
* **Precedence:** the first source, in the configured order, with a fresh,
  finite value wins (:func:`first_fresh`): the water temperature has
  several sources (``temperature_sources``), every other input one.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, NamedTuple

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.processing.flags import (
    MISSING_INPUT,
    OUT_OF_RANGE,
    OUTLIER,
    STALE_INPUT,
    SUSPECT_INPUT,
)
from jaiabot_sensors.ticks import tick_step

if TYPE_CHECKING:
    from jaiabot_sensors.processing.reading import Reading

__all__ = ["InputChoice", "first_fresh", "fresh", "lookup"]


def fresh(age_ms: int, max_age: float) -> bool:
    """Whether an input ``age_ms`` old is fresh within ``max_age`` seconds (module docstring)."""
    return 0 <= age_ms <= max_age * 1000.0


#: What a consumer knows of one source: ``(value or None if not finite, its
#: tick, suspect)``, or None when it has no reading of that source.
Found = tuple[float | None, int, bool] | None


class InputChoice(NamedTuple):
    """The input chosen for one reading or record (the water temperature, ...).

    Attributes:
        value: the value, or None when no source is fresh.
        source: the key it came from, or None.
        age: s, of the source used; with none, of the first source that has
            a reading at all (even a stale one); None if none has.
        problem: None; ``"suspect_input"`` (used, but its own reading
            flagged it); ``"stale_input"`` (none fresh, one stale); or
            ``"missing_input"``.
    """

    value: float | None
    source: SensorKey | None
    age: float | None
    problem: str | None


def first_fresh(
    sources: Iterable[SensorKey],
    found: Callable[[SensorKey], Found],
    tick: int,
    max_age: float,
) -> InputChoice:
    """The first fresh, finite value of ``sources`` (best first) for board ``tick``.

    ``found`` gives what the caller holds of a source (:data:`Found`);
    ``max_age`` is in seconds.
    """
    problem = MISSING_INPUT
    first_age: float | None = None
    for key in sources:
        held = found(key)
        if held is None:
            continue
        value, then, suspect = held
        age_ms = tick_step(tick, then)
        if first_age is None:
            first_age = age_ms / 1000.0
        if value is None:
            continue
        if not fresh(age_ms, max_age):
            problem = STALE_INPUT
            continue
        return InputChoice(value, key, age_ms / 1000.0, SUSPECT_INPUT if suspect else None)
    return InputChoice(None, None, first_age, problem)


def _held(inputs: Mapping[SensorKey, Reading], key: SensorKey, name: str) -> Found:
    r = inputs.get(key)
    if r is None:
        return None
    v = getattr(r, name, None)
    if not isinstance(v, float) or not math.isfinite(v):
        return (None, r.mcu_time_ms, False)
    f = r.flags
    suspect = bool(f) and (f"{OUTLIER}:{name}" in f or f"{OUT_OF_RANGE}:{name}" in f)
    return (v, r.mcu_time_ms, suspect)


def lookup(
    inputs: Mapping[SensorKey, Reading],
    key: SensorKey,
    name: str,
    tick: int,
    max_age: float,
) -> tuple[float | None, str | None]:
    """One input value from the latest reading of ``key``, for a reading at board ``tick``.

    Returns ``(value, None)`` for a fresh, finite value; ``(value,
    "suspect_input")`` if its own reading flagged it out of range or
    outlier (still used); ``(None, "missing_input")`` with no reading or no
    finite value; ``(None, "stale_input")`` when it is not fresh (module
    docstring) within ``max_age`` seconds.
    """
    # first_fresh((key,), ...) written out: a driver calls it for every sample.
    r = inputs.get(key)
    if r is None:
        return None, MISSING_INPUT
    v = getattr(r, name, None)
    if not isinstance(v, float) or not math.isfinite(v):
        return None, MISSING_INPUT
    if not fresh(tick_step(tick, r.mcu_time_ms), max_age):
        return None, STALE_INPUT
    f = r.flags
    if f and (f"{OUTLIER}:{name}" in f or f"{OUT_OF_RANGE}:{name}" in f):
        return v, SUSPECT_INPUT
    return v, None


def held_temperature(inputs: Mapping[SensorKey, Reading]) -> Callable[[SensorKey], Found]:
    """``found`` for :func:`first_fresh` over a driver's inputs."""
    return lambda key: _held(inputs, key, "temperature")
