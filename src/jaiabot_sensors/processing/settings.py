"""The settings the processing pipeline runs with.

Plain frozen values whose defaults work with no configuration file
(:mod:`jaiabot_sensors.config` reads them from TOML).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from jaiabot_sensors import catalog
from jaiabot_sensors._text import check_text
from jaiabot_sensors.binding import setting
from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.processing.qa import DEFAULT_THRESHOLD, DEFAULT_WINDOW
from jaiabot_sensors.qc.config import QcSettings

__all__ = [
    "DEFAULT_TEMPERATURE_SOURCES",
    "MAX_ANALYTE_BYTES",
    "STANDARD_ATMOSPHERE_HPA",
    "TEMPERATURE_SENSORS",
    "ProcessingSettings",
    "check_analyte",
]

#: Sensors whose readings carry a water ``temperature`` (°C) usable as an input.
TEMPERATURE_SENSORS: frozenset[int] = frozenset(
    t.sensor for t in catalog.types() if "temperature" in t.carries
)

#: The water temperature for salinity and specific conductance, best first,
#: in the catalog's precedence: the TSYS01 is a precision sensor (±0.1 °C
#: class), the pH and DO RTDs are read through a 12-bit divider (§4.1), and
#: the Bar30's temperature sits in the pressure housing, so it lags the water most.
DEFAULT_TEMPERATURE_SOURCES: tuple[SensorKey, ...] = tuple(
    t.key()
    for t in sorted(
        (t for t in catalog.types() if t.temperature_rank is not None),
        key=lambda t: t.temperature_rank or 0,
    )
)


def _carrier(what: str) -> SensorKey:
    """The one type whose readings carry ``what`` (its first instance)."""
    (key,) = (t.key() for t in catalog.types() if what in t.carries)
    return key


_PRESSURE_SOURCE = _carrier("pressure")
_SALINITY_SOURCE = _carrier("salinity")


#: Samples; a bound on each outlier window's buffer, far above
#: any window that still flags what it should (the default is DEFAULT_WINDOW, 21).
MAX_HAMPEL_WINDOW = 1000

#: ``analyte_name`` is published in ``TurnerCFluor.analyte_name``, nanopb
#: max_size 32 including the terminating NUL (§1.4, §1.5).
MAX_ANALYTE_BYTES = 31


def check_analyte(name: str) -> str:
    """``name`` if it can be an ``analyte_name``: printable (a NUL would cut it
    short in the NetCDF ``long_name``, a C string) and at most
    :data:`MAX_ANALYTE_BYTES` UTF-8 bytes.

    Raises:
        TypeError: not a string.
        ValueError: too long or not printable (the message quotes it bounded).
    """
    check_text("analyte_name", name, max_chars=MAX_ANALYTE_BYTES)
    size = len(name.encode("utf-8"))
    if size > MAX_ANALYTE_BYTES:
        raise ValueError(
            f"analyte_name must be at most {MAX_ANALYTE_BYTES} UTF-8 bytes, got {size}"
        )
    return name


#: hPa (= mbar); the pressure Weiss (1970) solubilities refer to.
STANDARD_ATMOSPHERE_HPA = 1013.25


@dataclass(frozen=True, slots=True)
class ProcessingSettings:
    """How raw samples become readings.

    Attributes:
        temperature_sources: sensors whose ``temperature`` feeds the EC
            driver (salinity, specific conductance, sound speed), best first.
            The first with a fresh, finite temperature wins.
        pressure_source: the sensor whose ``pressure`` (dbar) is the sea
            pressure for salinity and sound speed.
        salinity_source: the sensor whose ``salinity`` feeds DO solubility.
        latitude: degrees north, for depth (gravity) and absolute salinity.
        longitude: degrees east, for absolute salinity (TEOS-10 SA anomaly).
            The default (45 N, 30 W, open North Atlantic) keeps the depth
            error below 0.3 % anywhere on Earth; configure the site.
        stale_age: seconds on the board's tick; an input reading older than
            this (or from a later tick: the board restarted since) is stale
            and not used (:mod:`jaiabot_sensors.processing.inputs`).
        analyte_names: C-FLUOR ``analyte_name`` per instance (1, 2).
        barometric_pressure: hPa; the DO solubility is scaled by
            ``barometric_pressure / 1013.25``. The board has no barometer
            and the Bar30 reads water pressure relative to the board's boot
            (§4.7), which is neither barometric nor absolute, so the pressure
            of the air the water equilibrates with must be configured.
        assumed_salinity: PSU used for DO solubility when no fresh EC
            salinity exists; None (the default) computes no solubility then.
            Readings that use it carry ``assumed_input:salinity``.
        hampel_window: samples in the outlier flagger's window (§3.6).
        hampel_threshold: outlier threshold, in scaled MADs (§3.6). The
            defaults (21, 4.0) flag about 0.3 % of Gaussian white noise;
            the original host's 7 and 3.0 flag about 4.8 % (see
            :mod:`jaiabot_sensors.processing.qa`).
        ranges: overrides of the physical range checks, by
            ``(Sensor value, field)``: ``(low, high)``, or None for no check.
        qc: the QARTOD tests of each reading (the ``[qc]`` tables,
            :mod:`jaiabot_sensors.qc.config`); None for none.
    """

    temperature_sources: tuple[SensorKey, ...] = setting(
        DEFAULT_TEMPERATURE_SOURCES, doc="water temperature for salinity, best first"
    )
    pressure_source: SensorKey = setting(
        _PRESSURE_SOURCE, doc="sea pressure for salinity, sound speed"
    )
    salinity_source: SensorKey = setting(_SALINITY_SOURCE, doc="salinity for DO solubility")
    latitude: float = setting(
        45.0, doc="for depth and absolute salinity", unit="°N", limits="-90..90"
    )
    longitude: float = setting(-30.0, doc="for absolute salinity", unit="°E", limits="-360..360")
    stale_age: float = setting(
        5.0, doc="an older input reading is not used", unit="s", limits="> 0"
    )
    # The file sets these in other tables: a C-FLUOR's analyte_name in its
    # [sensors] table, the ranges as [processing.ranges.<sensor>] tables of
    # their own shape, the QC as [qc]; the QC is not in a capture (replay
    # runs the QC of its --config or the defaults).
    analyte_names: Mapping[int, str] = setting(
        default_factory=dict, doc="C-FLUOR analyte_name per instance", table=False
    )
    barometric_pressure: float = setting(
        STANDARD_ATMOSPHERE_HPA, doc="for DO solubility", unit="hPa", limits="500..1100"
    )
    assumed_salinity: float | None = setting(
        None,
        doc="for DO with no EC salinity; unset: none",
        unit="PSU",
        limits="0..42",
        example=0.0,
    )
    hampel_window: int = setting(
        DEFAULT_WINDOW, doc="outlier window; 0.3 % of white noise flagged", limits="1..1000"
    )
    hampel_threshold: float = setting(
        DEFAULT_THRESHOLD, doc="outlier threshold", unit="scaled MADs", limits="> 0"
    )
    ranges: Mapping[tuple[int, str], tuple[float, float] | None] = setting(
        default_factory=dict, doc="[processing.ranges.<sensor>] tables", table=False
    )
    qc: QcSettings | None = setting(
        default_factory=QcSettings, doc="the [qc] tables", table=False, capture=False
    )
    # Memo of checks(); derived from the fields above, never compared or shown.
    _checks: dict[tuple[type, int], tuple[tuple[str, float, float], ...]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        for instance, name in self.analyte_names.items():
            if instance not in catalog.C_FLUOR.instances:
                raise ValueError(
                    f"analyte_names: instance must be one of {catalog.C_FLUOR.instances},"
                    f" got {instance!r}"
                )
            check_analyte(name)
        for key in self.temperature_sources:
            entry = catalog.by_sensor(key.sensor)
            if entry is None or "temperature" not in entry.carries:
                raise ValueError(f"{key} has no water temperature to use")
        for what, key in (("pressure", self.pressure_source), ("salinity", self.salinity_source)):
            # A type this library does not know (a capture of a later one) may
            # carry it; a known type that carries none is a mistake.
            entry = catalog.by_sensor(key.sensor)
            if entry is not None and what not in entry.carries:
                raise ValueError(f"{what}_source: {key} has no {what} to use")
        if not (math.isfinite(self.latitude) and -90.0 <= self.latitude <= 90.0):
            raise ValueError(f"latitude must be within -90..90, got {self.latitude}")
        if not (math.isfinite(self.longitude) and -360.0 <= self.longitude <= 360.0):
            raise ValueError(f"longitude must be within -360..360, got {self.longitude}")
        if not (math.isfinite(self.stale_age) and self.stale_age > 0):
            raise ValueError(f"stale_age must be > 0 s, got {self.stale_age}")
        baro = self.barometric_pressure
        if not (math.isfinite(baro) and 500.0 <= baro <= 1100.0):
            raise ValueError(f"barometric_pressure must be within 500..1100 hPa, got {baro}")
        s = self.assumed_salinity
        if s is not None and not (math.isfinite(s) and 0.0 <= s <= 42.0):
            raise ValueError(f"assumed_salinity must be within 0..42 PSU, got {s}")
        window = self.hampel_window
        if isinstance(window, bool) or not isinstance(window, int):
            raise TypeError(f"hampel_window must be an integer, got {window!r}")
        if not 1 <= window <= MAX_HAMPEL_WINDOW:
            raise ValueError(f"hampel_window must be >= 1 and <= {MAX_HAMPEL_WINDOW}, got {window}")
        if not (math.isfinite(self.hampel_threshold) and self.hampel_threshold > 0):
            raise ValueError(f"hampel_threshold must be > 0, got {self.hampel_threshold}")
        for (sensor, name), limits in self.ranges.items():
            if limits is not None:
                lo, hi = limits
                if not (lo <= hi):  # NaN fails it too
                    raise ValueError(f"range of {SensorKey(sensor).name}.{name}: low > high")

    def range_for(
        self, sensor: int, name: str, default: tuple[float, float] | None
    ) -> tuple[float, float] | None:
        """The range check of one field: the override if any, else ``default``."""
        ranges = self.ranges
        if ranges:
            return ranges.get((sensor, name), default)
        return default

    def checks(self, reading_type: Any, sensor: int) -> tuple[tuple[str, float, float], ...]:
        """``(field, low, high)`` for each checked quantity of a reading type.

        A field without a range gets (-max float, +max float), so that one
        comparison ``low <= v <= high`` passes exactly the finite values.
        Memoised: the settings are immutable.
        """
        memo_key = (reading_type, sensor)
        found = self._checks.get(memo_key)
        if found is None:
            big = sys.float_info.max
            rows = []
            for name in reading_type.CHECKED:
                limits = self.range_for(sensor, name, reading_type.RANGES.get(name))
                lo, hi = limits if limits is not None else (-big, big)
                rows.append((name, float(lo), float(hi)))
            found = self._checks[memo_key] = tuple(rows)
        return found
