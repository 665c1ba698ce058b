"""A whole series of merged records as columns: the input of export and plots.

:func:`build_series` takes the records in time order and

* puts each variable in a column (None for missing);
* moves each streamed ``spike_test`` flag back onto its own record (it
  lagged by one, :mod:`.qartod`) and recomputes every aggregate with it, so
  that each record's flags are the ones ``ioos_qc`` gives the series;
* detects the casts, labels each record, and averages each cast in depth
  bins (:mod:`.casts`).

Plain Python, no numpy: the export converts the columns. The columns are
compact arrays filled as the records come (:class:`SeriesBuilder`), so an
export streams its input instead of holding every record.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import overload

from jaiabot_sensors.products.casts import BinAverage, Cast, bin_average, detect_casts, label
from jaiabot_sensors.qc.qartod import AGGREGATE, MISSING, SUSPECT, aggregate, realign_spike
from jaiabot_sensors.record import (
    DATUM_TEST,
    DERIVED_INPUTS,
    RECORD_VARIABLES,
    ScienceRecord,
)
from jaiabot_sensors.science_settings import ScienceSettings

__all__ = ["OptionalColumn", "Series", "SeriesBuilder", "build_series"]


class OptionalColumn(Sequence[float | None]):
    """A column of optional floats in 8 bytes a value (NaN stands for None).

    A list of Python floats costs about 32 bytes a value: the 6 h capture of
    issue 15.12 made 1.2 GB of them. Reads give ``None`` for a missing value,
    as the list did; a NaN value reads as None too (every consumer treats
    both as missing).
    """

    __slots__ = ("_a",)

    def __init__(self, values: array[float] | None = None) -> None:
        self._a: array[float] = values if values is not None else array("d")

    @property
    def floats(self) -> array[float]:
        """The values as doubles, NaN for missing (no copy: do not change it)."""
        return self._a

    def append(self, v: float | None) -> None:
        """Add one value at the end."""
        self._a.append(math.nan if v is None else v)

    def __len__(self) -> int:
        return len(self._a)

    @overload
    def __getitem__(self, i: int) -> float | None: ...
    @overload
    def __getitem__(self, i: slice) -> list[float | None]: ...
    def __getitem__(self, i: int | slice) -> float | list[float | None] | None:
        if isinstance(i, slice):
            return [None if math.isnan(v) else v for v in self._a[i]]
        v = self._a[i]
        return None if math.isnan(v) else v

    def __iter__(self) -> Iterator[float | None]:
        for v in self._a:
            yield None if math.isnan(v) else v

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    __hash__ = None  # type: ignore[assignment]  # mutable, compared by value


@dataclass(frozen=True, slots=True)
class Series:
    """Columns of a record series.

    Attributes:
        time: UTC s since the epoch, per record.
        mcu_time_ms: the board's tick, per record.
        host_time: the host's clock, per record.
        values: variable -> column.
        age: measured variable -> its input age column (s).
        flags: variable -> test name -> flag column (``aggregate`` included).
        temperature_source: per record.
        cast: cast number per record (0: none).
        direction: ``"descent"``, ``"ascent"`` or ``""`` per record.
        casts: the casts.
        bins: depth-bin averages, per cast in depth order.
        bin_size: m.
    """

    time: Sequence[float]
    mcu_time_ms: Sequence[int]
    host_time: Sequence[float]
    values: dict[str, OptionalColumn]
    age: dict[str, OptionalColumn]
    flags: dict[str, dict[str, Sequence[int]]]
    temperature_source: list[str | None]
    cast: list[int]
    direction: list[str]
    casts: list[Cast]
    bins: list[BinAverage]
    bin_size: float

    def __len__(self) -> int:
        return len(self.time)


class SeriesBuilder:
    """Records in, one at a time, into compact columns; :meth:`build` makes the series.

    What an export keeps of a record is its columns, not the record: 8 bytes
    a float and 1 a flag, about 300 bytes a record, so a 6 h capture (some
    200,000 records) is streamed in well under 100 MB (issue 15.12). The
    records themselves are dropped as they come.
    """

    __slots__ = ("_age", "_flags", "_host", "_mcu", "_n", "_names", "_source", "_time", "_values")

    def __init__(self) -> None:
        self._n = 0
        self._time: array[float] = array("d")
        self._mcu: array[int] = array("q")
        self._host: array[float] = array("d")
        self._values = {v: OptionalColumn() for v in RECORD_VARIABLES}
        self._age: dict[str, OptionalColumn] = {}
        self._flags: dict[str, dict[str, array[int]]] = {}
        self._source: list[str | None] = []
        self._names: dict[str, str] = {}  # one string per temperature source, not per record

    def __len__(self) -> int:
        return self._n

    def append(self, r: ScienceRecord) -> None:
        """Add the next record (in time order)."""
        n = self._n
        self._time.append(r.time)
        self._mcu.append(r.mcu_time_ms)
        self._host.append(r.host_time)
        for name, col in self._values.items():
            col.append(r.values.get(name))
        for name, col in self._age.items():
            col.append(r.age.get(name))
        for name, a in r.age.items():
            if name not in self._age:
                self._age[name] = OptionalColumn(array("d", [math.nan]) * n)
                self._age[name].append(a)
        for name, cols in self._flags.items():
            q = r.qc.get(name, {})
            for test, flag_col in cols.items():
                flag_col.append(q.get(test, MISSING))
        for name, q in r.qc.items():
            cols = self._flags.setdefault(name, {})
            for test, f in q.items():
                if test not in cols:
                    cols[test] = array("b", [MISSING]) * n
                    cols[test].append(f)
        src = r.temperature_source
        self._source.append(None if src is None else self._names.setdefault(src, src))
        self._n = n + 1

    def extend(self, records: Iterable[ScienceRecord]) -> None:
        """Add each of ``records`` (in time order)."""
        for r in records:
            self.append(r)

    def build(self, settings: ScienceSettings | None = None) -> Series:
        """The :class:`Series` of the records added (module docstring)."""
        s = settings if settings is not None else ScienceSettings()
        n = self._n
        values = self._values
        flags: dict[str, dict[str, Sequence[int]]] = {}
        for name, got in self._flags.items():
            cols: dict[str, Sequence[int]] = {t: got[t] for t in sorted(got)}
            own = [t for t in cols if t != AGGREGATE]
            if own:
                if "spike_test" in cols:
                    cols["spike_test"] = array(
                        "b", realign_spike(cols["spike_test"], values[name][-1])
                    )
                cols[AGGREGATE] = array("b", (aggregate(cols[t][i] for t in own) for i in range(n)))
            flags[name] = cols
        for name, inputs in DERIVED_INPUTS.items():
            if name in flags and set(flags[name]) == {AGGREGATE}:
                col = values[name]
                flags[name][AGGREGATE] = array(
                    "b",
                    (
                        MISSING
                        if col[i] is None
                        else aggregate(flags[k][AGGREGATE][i] for k in inputs if k in flags)
                        for i in range(n)
                    ),
                )
        # A record on a moved Bar30 datum (record.DATUM_TEST) has a depth
        # that is not where it was: it is placed in no cast and no bin.
        pressure: Sequence[float | None] = values["pressure"]
        depth: Sequence[float | None] = values["depth"]
        moved = flags.get("depth", {}).get(DATUM_TEST)
        if moved is not None and SUSPECT in moved:
            pressure = [None if moved[i] == SUSPECT else pressure[i] for i in range(n)]
            depth = [None if moved[i] == SUSPECT else depth[i] for i in range(n)]
        casts = detect_casts(
            self._time,
            pressure,
            min_speed=s.cast_min_speed,
            min_span=s.cast_min_span,
            window=s.cast_window,
        )
        numbers, directions = label(n, casts)
        aggregates: Mapping[str, Sequence[int]] = {k: v[AGGREGATE] for k, v in flags.items()}
        bins = bin_average(depth, values, aggregates, casts, s.bin_size)
        return Series(
            time=self._time,
            mcu_time_ms=self._mcu,
            host_time=self._host,
            values=values,
            age=self._age,
            flags=flags,
            temperature_source=self._source,
            cast=numbers,
            direction=directions,
            casts=casts,
            bins=bins,
            bin_size=s.bin_size,
        )


def build_series(
    records: Iterable[ScienceRecord] | SeriesBuilder, settings: ScienceSettings | None = None
) -> Series:
    """The :class:`Series` of ``records`` (module docstring): a builder's, or of an iterable's."""
    if isinstance(records, SeriesBuilder):
        return records.build(settings)
    builder = SeriesBuilder()
    for r in records:
        builder.append(r)
    return builder.build(settings)
