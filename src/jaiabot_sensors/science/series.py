"""A whole series of merged records as columns: the input of export and plots.

:func:`build_series` takes the records in time order and

* puts each variable in a column (None for missing);
* moves each streamed ``spike_test`` flag back onto its own record (it
  lagged by one, :mod:`.qartod`) and recomputes every aggregate with it, so
  that each record's flags are the ones ``ioos_qc`` gives the series;
* detects the casts, labels each record, and averages each cast in depth
  bins (:mod:`.casts`).

Plain Python, no numpy: the export converts the columns.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from jaiabot_sensors.science.casts import BinAverage, Cast, bin_average, detect_casts, label
from jaiabot_sensors.science.qartod import AGGREGATE, MISSING, aggregate, realign_spike
from jaiabot_sensors.science.record import DERIVED_INPUTS, RECORD_VARIABLES, ScienceRecord
from jaiabot_sensors.science.settings import ScienceSettings

__all__ = ["Series", "build_series"]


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

    time: list[float]
    mcu_time_ms: list[int]
    host_time: list[float]
    values: dict[str, list[float | None]]
    age: dict[str, list[float | None]]
    flags: dict[str, dict[str, list[int]]]
    temperature_source: list[str | None]
    cast: list[int]
    direction: list[str]
    casts: list[Cast]
    bins: list[BinAverage]
    bin_size: float

    def __len__(self) -> int:
        return len(self.time)


def build_series(
    records: Iterable[ScienceRecord], settings: ScienceSettings | None = None
) -> Series:
    """The :class:`Series` of ``records`` (module docstring)."""
    s = settings if settings is not None else ScienceSettings()
    recs: Sequence[ScienceRecord] = list(records)
    n = len(recs)
    values = {v: [r.values.get(v) for r in recs] for v in RECORD_VARIABLES}
    ages: dict[str, list[float | None]] = {}
    for r in recs:
        for name in r.age:
            ages.setdefault(name, [])
    for name in ages:
        ages[name] = [r.age.get(name) for r in recs]
    tests: dict[str, set[str]] = {}
    for r in recs:
        for name, q in r.qc.items():
            tests.setdefault(name, set()).update(q)
    flags: dict[str, dict[str, list[int]]] = {}
    for name, names in tests.items():
        cols = {t: [r.qc.get(name, {}).get(t, MISSING) for r in recs] for t in sorted(names)}
        own = [t for t in cols if t != AGGREGATE]
        if own:
            if "spike_test" in cols:
                cols["spike_test"] = realign_spike(cols["spike_test"], values[name][-1])
            cols[AGGREGATE] = [aggregate(cols[t][i] for t in own) for i in range(n)]
        flags[name] = cols
    for name, inputs in DERIVED_INPUTS.items():
        if name in flags and set(flags[name]) == {AGGREGATE}:
            col = values[name]
            flags[name][AGGREGATE] = [
                MISSING
                if col[i] is None
                else aggregate(flags[k][AGGREGATE][i] for k in inputs if k in flags)
                for i in range(n)
            ]
    times = [r.time for r in recs]
    casts = detect_casts(
        times,
        values["pressure"],
        min_speed=s.cast_min_speed,
        min_span=s.cast_min_span,
        window=s.cast_window,
    )
    numbers, directions = label(n, casts)
    aggregates: Mapping[str, Sequence[int]] = {k: v[AGGREGATE] for k, v in flags.items()}
    bins = bin_average(values["depth"], values, aggregates, casts, s.bin_size)
    return Series(
        time=times,
        mcu_time_ms=[r.mcu_time_ms for r in recs],
        host_time=[r.host_time for r in recs],
        values=values,
        age=ages,
        flags=flags,
        temperature_source=[r.temperature_source for r in recs],
        cast=numbers,
        direction=directions,
        casts=casts,
        bins=bins,
        bin_size=s.bin_size,
    )
