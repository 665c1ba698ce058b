"""The merged, time-aligned science record: one CTD row from many sensors.

The board streams each sensor on its own (§4.7); a scientist wants one row
per instant with every variable in it. :class:`ScienceRecorder` takes the
per-sensor readings as they come and, at each EC sample (or at
``record_rate`` Hz), makes a :class:`ScienceRecord` of the latest value of
each input:

==================  ================================  =========  ========================
variable            from                              unit       QC
==================  ================================  =========  ========================
temperature         ``temperature_sources``, first    °C         [qc.temperature]
conductivity        EC ``conductivity_raw``           µS/cm      [qc.conductivity]
pressure            Bar30 ``pressure`` (sea, §4.7)    dbar       [qc.pressure]
depth               ``-gsw.z_from_p(p, lat)``         m          [qc.depth]
salinity            ``gsw.SP_from_C`` (PSS-78)        PSU        [qc.salinity]
absolute_salinity   ``gsw.SA_from_SP``                g/kg       worst of its inputs
conservative_temp.  ``gsw.CT_from_t``                 °C         worst of its inputs
sigma0              ``gsw.sigma0(SA, CT)``            kg/m³      worst of its inputs
sound_speed         ``gsw.sound_speed(SA, CT, p)``    m/s        worst of its inputs
dissolved_oxygen    DO ``do_raw``                     mg/L       [qc.dissolved_oxygen]
oxygen_saturation   DO ``do_saturation_percent``      %          as dissolved_oxygen
ph                  pH ``ph_raw``                     pH         [qc.ph]
fluorescence        C-FLUOR/1 ``concentration``       probe u.   [qc.fluorescence]
==================  ================================  =========  ========================

The inputs are aligned on the **board's tick** (``mcu_time_ms``, one clock
for every sensor, §4.7), not on the host's arrival times: each input's age
is the record's tick minus the tick of the reading it came from, and an
input older than ``max_input_age`` is **missing** (None, every flag 9),
never reused silently. The record keeps both clocks: ``mcu_time_ms`` and
``host_time`` of the triggering reading, and ``time`` (UTC seconds) from
the tick by the one rule of :mod:`jaiabot_sensors.timebase`
(``specs/time.md``): anchored on the freshest frame of the board epoch,
monotone within it, never after the host received the reading, so record
spacing is the board's. The first records of an epoch are held until it
settles: :meth:`ScienceRecorder.add` returns the records stamped so far (a
list, empty while they are held); :meth:`ScienceRecorder.reset` and
:meth:`ScienceRecorder.finish` return the ones they release.

QC on the record is streaming QARTOD (:mod:`.qartod`) on the record's own
series, with its interval; derived variables get ``aggregate`` only, the
worst of their inputs'.

A board reset below the surface moves the pressure datum: the Bar30 reads
relative to its first reading after boot (§1.5), so after a reset at 20 m
the sea reads 20 dbar less. Every record's pressure and depth (and what is
derived from pressure) is then at least suspect (3) until a reset at the
surface gives a fresh tare (specs/science.md §2, "Pressure datum").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any

from jaiabot_sensors import catalog
from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.jsonform import JSON_VERSION
from jaiabot_sensors.processing import seawater
from jaiabot_sensors.processing.inputs import Found, first_fresh
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import ProcessingSettings
from jaiabot_sensors.qc.config import QcSettings
from jaiabot_sensors.qc.qartod import (
    AGGREGATE,
    MISSING,
    SUSPECT,
    VariableQartod,
    aggregate,
)
from jaiabot_sensors.science_settings import ScienceSettings
from jaiabot_sensors.ticks import TICK_WRAP_MS
from jaiabot_sensors.timebase import SETTLE_S, Timebase, TimebaseStats

__all__ = [
    "DATUM_TEST",
    "DERIVED_INPUTS",
    "RECORD_UNITS",
    "RECORD_VARIABLES",
    "ScienceRecord",
    "ScienceRecorder",
    "recorder_for",
]

#: The sensor whose samples make a record when ``record_rate`` is 0.
EC = catalog.OEM_EC.key()
#: The sensor whose datum the record's pressure and depth rest on.
BAR30 = catalog.BAR30.key()

#: The record's variables, in order, with their units (the catalog's quantities').
RECORD_UNITS: Mapping[str, str] = {
    name: catalog.QUANTITIES[quantity].unit
    for name, quantity in (
        ("temperature", "temperature"),
        ("conductivity", "conductivity"),
        ("pressure", "pressure"),
        ("depth", "depth"),
        ("salinity", "salinity"),
        ("absolute_salinity", "absolute_salinity"),
        ("conservative_temperature", "temperature"),
        ("sigma0", "density_anomaly"),
        ("sound_speed", "sound_speed"),
        ("dissolved_oxygen", "dissolved_oxygen"),
        ("oxygen_saturation", "oxygen_saturation"),
        ("ph", "ph"),
        ("fluorescence", "fluorescence"),
    )
}
RECORD_VARIABLES: tuple[str, ...] = tuple(RECORD_UNITS)

_INPUTS_MEMO: list[tuple[int, Mapping[str, tuple[SensorKey, str]]]] = []


def _inputs() -> Mapping[str, tuple[SensorKey, str]]:
    """Measured inputs: variable -> (sensor, reading field), from each catalog entry's
    ``record`` pairs (its first instance); temperature is chosen apart."""
    generation = catalog.generation()
    if not _INPUTS_MEMO or _INPUTS_MEMO[0][0] != generation:
        found = {
            variable: (t.key(t.instances[0]), field_name)
            for t in catalog.types()
            for variable, field_name in t.record
        }
        _INPUTS_MEMO[:] = [(generation, found)]
    return _INPUTS_MEMO[0][1]


#: Derived variable -> the measured variables it is computed from.
DERIVED_INPUTS: Mapping[str, tuple[str, ...]] = {
    "depth": ("pressure",),
    "salinity": ("conductivity", "temperature", "pressure"),
    "absolute_salinity": ("conductivity", "temperature", "pressure"),
    "conservative_temperature": ("conductivity", "temperature", "pressure"),
    "sigma0": ("conductivity", "temperature", "pressure"),
    "sound_speed": ("conductivity", "temperature", "pressure"),
    "oxygen_saturation": ("dissolved_oxygen",),
}

#: Sea pressure (dbar) at or below which a reset re-tares the Bar30 at the
#: surface: about its own noise and the swell at the surface, under the
#: suspect span's -1 dbar (specs/science.md §2, "Pressure datum").
SURFACE_DBAR = 1.0
#: The record variables whose values rest on the Bar30's datum.
_ON_THE_DATUM = ("pressure", "depth")
#: The flag a record on a moved datum carries beside its QARTOD tests (3, suspect;
#: absent otherwise). A record whose depth has it is placed in no cast and no bin.
DATUM_TEST = "datum_test"

#: Variables with their own QARTOD tests (the rest: aggregate of their inputs).
_QC_OWN = (
    "temperature",
    "conductivity",
    "pressure",
    "depth",
    "salinity",
    "dissolved_oxygen",
    "ph",
    "fluorescence",
)


@dataclass(frozen=True, slots=True)
class ScienceRecord:
    """One merged record (module docstring).

    Attributes:
        mcu_time_ms: the board's tick of the record.
        host_time: the host's clock (s) of the reading that triggered it.
        time: UTC seconds since the epoch, on the board's tick.
        values: variable -> value (None: missing or not computable).
        age: measured variable -> its input's age in seconds at
            ``mcu_time_ms`` (None: no input at all).
        qc: variable -> test name -> IOOS flag, plus ``aggregate``.
        temperature_source: the sensor the temperature came from, or None.
    """

    mcu_time_ms: int
    host_time: float
    time: float
    values: Mapping[str, float | None]
    age: Mapping[str, float | None]
    qc: Mapping[str, Mapping[str, int]]
    temperature_source: str | None

    def to_json(self) -> dict[str, Any]:
        """``{"event": "science", "v", "mcu_time_ms", "host_time", "time", "values",
        "units", "age", "qc", "temperature_source"}``; non-finite numbers null."""
        return {
            "event": "science",
            "v": JSON_VERSION,
            "mcu_time_ms": self.mcu_time_ms,
            "host_time": self.host_time if math.isfinite(self.host_time) else None,
            "time": self.time,
            "values": dict(self.values),
            "units": dict(RECORD_UNITS),
            "age": dict(self.age),
            "qc": {k: dict(v) for k, v in self.qc.items()},
            "temperature_source": self.temperature_source,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> ScienceRecord:
        """The record of :meth:`to_json`'s dict (raises KeyError/TypeError if it is none)."""
        return cls(
            mcu_time_ms=int(data["mcu_time_ms"]),
            host_time=float(data["host_time"]),
            time=float(data["time"]),
            values=dict(data["values"]),
            age=dict(data["age"]),
            qc={k: dict(v) for k, v in data["qc"].items()},
            temperature_source=data.get("temperature_source"),
        )


@dataclass(frozen=True, slots=True)
class _Latest:
    tick: int  # unwrapped
    values: Mapping[str, Any]


def _finite(v: object) -> float | None:
    if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
        return float(v)
    return None


class ScienceRecorder:
    """Readings in, merged records out. Pure: no clock, no I/O.

    Args:
        processing: temperature sources, latitude and longitude.
        science: record rate and the input age limit.
        qc: QARTOD thresholds.
        ec_interval: seconds between EC samples (1 / its sample rate), the
            record interval when ``science.record_rate`` is 0.
        settle: host seconds the first records of an epoch are held
            (:data:`~jaiabot_sensors.timebase.SETTLE_S`; 0: none).
    """

    __slots__ = (
        "_datum_dbar",
        "_interval",
        "_latest",
        "_max_age",
        "_next_slot",
        "_processing",
        "_qc",
        "_qc_settings",
        "_rate_ms",
        "_time",
    )

    def __init__(
        self,
        processing: ProcessingSettings | None = None,
        science: ScienceSettings | None = None,
        qc: QcSettings | None = None,
        *,
        ec_interval: float = 0.1,
        settle: float = SETTLE_S,
    ) -> None:
        self._processing = processing if processing is not None else ProcessingSettings()
        sci = science if science is not None else ScienceSettings()
        self._qc_settings = qc if qc is not None else QcSettings()
        self._max_age = sci.max_input_age
        self._rate_ms = 1000.0 / sci.record_rate if sci.record_rate > 0 else None
        self._interval = 1.0 / sci.record_rate if sci.record_rate > 0 else ec_interval
        # The sea pressure (dbar) at which the Bar30 was last tared, as far as
        # known, if that was below the surface; None: at the surface, or unknown.
        self._datum_dbar: float | None = None
        self._time: Timebase[ScienceRecord] = Timebase(settle=settle)
        self._clear()

    @property
    def interval(self) -> float:
        """Seconds between records."""
        return self._interval

    @property
    def epoch(self) -> int:
        """The board epoch the next reading belongs to (1 = first; +1 at each :meth:`reset`)."""
        return self._time.epoch

    def time_stats(self) -> TimebaseStats:
        """The time base's counters (epochs, records stamped, late ones)."""
        return self._time.stats()

    @property
    def datum_dbar(self) -> float | None:
        """The sea pressure the Bar30 was tared at if below the surface (its
        records flagged suspect), else None."""
        return self._datum_dbar

    def reset(self, *, rebooted: bool = False) -> list[ScienceRecord]:
        """Forget everything: call it when the tick may restart (port opened, board reset).

        ``rebooted``: the board was seen to reset (a ``BoardReset``): its
        Bar30 tared again where it was then, known from the last pressure.
        Returns the records of the ending epoch that were still held.
        """
        if rebooted:
            self._retare()
        self._time.restart()
        self._clear()
        return self._released()

    def finish(self) -> list[ScienceRecord]:
        """End of the input: the records still held, stamped."""
        self._time.finish()
        return self._released()

    def _released(self) -> list[ScienceRecord]:
        return [dataclasses.replace(s.item, time=s.utc) for s in self._time.take()]

    def _clear(self) -> None:
        self._latest: dict[SensorKey, _Latest] = {}
        self._next_slot: float | None = None
        # The record's QC, in its order: a variable with its own tests gets
        # its stream; a derived one without, the inputs whose worst it takes
        # (measured variables, all before it in RECORD_VARIABLES).
        plan: list[tuple[str, VariableQartod | None, tuple[str, ...]]] = []
        for name in RECORD_VARIABLES:
            cfg = self._qc_settings.get(name) if name in _QC_OWN else None
            if cfg is not None:
                plan.append((name, VariableQartod(cfg, self._interval), ()))
            elif name in DERIVED_INPUTS:
                plan.append((name, None, DERIVED_INPUTS[name]))
        self._qc = tuple(plan)

    def _retare(self) -> None:
        latest = self._latest.get(BAR30)
        p = _finite(latest.values.get("pressure")) if latest is not None else None
        if p is None:
            return  # where it was is unknown: the datum stays as it was
        sea = p + (self._datum_dbar or 0.0)  # on the datum the readings had
        self._datum_dbar = sea if sea > SURFACE_DBAR else None

    def add_reading(self, reading: Reading) -> list[ScienceRecord]:
        """Add a :class:`~jaiabot_sensors.processing.Reading`; the records stamped now."""
        return self.add(reading.key, reading.mcu_time_ms, reading.host_time, reading.values())

    def add(
        self, key: SensorKey, mcu_time_ms: int, host_time: float, values: Mapping[str, Any]
    ) -> list[ScienceRecord]:
        """Add one reading's values (field -> value) of ``key`` at its tick.

        A record is made at an EC reading (record rate 0), or at the first
        reading at or past the next slot of the record clock, of the inputs
        before it. Returns the records stamped now, in order: this one, or
        none while the epoch settles, or every held one when it settles.
        """
        tick = self._time.sample(mcu_time_ms, host_time)
        record = None
        at = (tick, host_time)
        if self._rate_ms is None:
            self._latest[key] = _Latest(tick, values)
            if key == EC:
                record = self._record(tick, host_time)
        else:
            if self._next_slot is None:
                self._next_slot = float(tick)
            if tick >= self._next_slot:
                slot = self._next_slot
                # A slot skipped while nothing arrived makes no record.
                while self._next_slot <= tick:
                    self._next_slot += self._rate_ms
                at = (round(slot), host_time - (tick - slot) / 1000.0)
                record = self._record(*at)
            self._latest[key] = _Latest(tick, values)
        if record is not None:
            self._time.place(record, *at)
        return self._released()

    def _found(self, key: SensorKey, name: str) -> Found:
        latest = self._latest.get(key)
        if latest is None:
            return None
        return (_finite(latest.values.get(name)), latest.tick, False)

    def _record(self, tick: int, host_time: float) -> ScienceRecord:
        values: dict[str, float | None] = {}
        age: dict[str, float | None] = {}
        # The drivers' rule (processing.inputs): age on the board's tick, the
        # first fresh source of the precedence wins; an input too old is
        # missing, and the age reported is the best source's even then.
        max_age = self._max_age
        temperature = first_fresh(
            self._processing.temperature_sources,
            partial(self._found, name="temperature"),
            tick,
            max_age,
        )
        for name, (key, field_name) in _inputs().items():
            one = first_fresh((key,), partial(self._found, name=field_name), tick, max_age)
            values[name], age[name] = one.value, one.age
        values["temperature"] = temperature.value
        age["temperature"] = temperature.age
        source = None if temperature.source is None else str(temperature.source)
        self._derive(values)
        mcu_ms = tick % TICK_WRAP_MS
        t = tick / 1000.0
        qc: dict[str, dict[str, int]] = {}
        for name, stream, inputs in self._qc:
            if stream is not None:
                qc[name] = stream.update(t, values[name])
            elif values[name] is None:
                qc[name] = {AGGREGATE: MISSING}
            else:
                qc[name] = {AGGREGATE: aggregate([qc[i][AGGREGATE] for i in inputs if i in qc])}
            if self._datum_dbar is not None and name in _ON_THE_DATUM and values[name] is not None:
                # A tare below the surface (module docstring): suspect at best, as
                # a test of its own, so that an aggregate recomputed from the
                # tests (build_series) keeps it.
                flags = qc[name]
                qc[name] = {
                    **flags,
                    DATUM_TEST: SUSPECT,
                    AGGREGATE: aggregate([flags[AGGREGATE], SUSPECT]),
                }
        return ScienceRecord(
            mcu_time_ms=mcu_ms,
            host_time=host_time,
            time=math.nan,  # stamped by the time base when released
            values={name: values[name] for name in RECORD_VARIABLES},
            age={name: age[name] for name in RECORD_VARIABLES if name in age},
            qc=qc,
            temperature_source=source,
        )

    def _derive(self, values: dict[str, float | None]) -> None:
        p = self._processing
        c = values["conductivity"]
        (
            values["depth"],
            values["salinity"],
            values["absolute_salinity"],
            values["conservative_temperature"],
            values["sigma0"],
            values["sound_speed"],
        ) = seawater.teos10(
            None if c is None else c / 1000.0,
            values["temperature"],
            values["pressure"],
            p.longitude,
            p.latitude,
        )


def recorder_for(config: Any) -> ScienceRecorder:
    """The recorder a :class:`~jaiabot_sensors.config.Config` describes."""
    rate = config.engine.for_sensor(EC).sample_rate
    qc = config.processing.qc if config.processing.qc is not None else QcSettings()
    return ScienceRecorder(config.processing, config.science, qc, ec_interval=1.0 / rate)
