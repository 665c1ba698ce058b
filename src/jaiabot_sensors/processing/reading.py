"""The reading: what a driver makes of one sample. Frozen, typed, JSON-safe.

Every sensor type has its own :class:`Reading` subclass whose value fields
are named as the payload messages of §1.5 name them (they are what the
original host publishes, §3.3); new quantities get plain names
(``sound_speed``, ``depth``), and the inputs a derived value was computed
from are echoed as ``input_<name>`` so that any reading can be recomputed
from its own JSON.

A value field holds a ``float`` (``None`` when the board did not send it or
it could not be derived; NaN and infinities are kept as they came and
flagged ``nonfinite``), or a ``str`` for names (``analyte_name``,
``temperature_source``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.jsonform import JSON_VERSION
from jaiabot_sensors.processing.flags import NONFINITE

__all__ = ["META_COLUMNS", "Reading", "Value", "csv_column", "qc_cell"]

#: What a value field may hold.
Value = float | str | None

_META_FIELDS = frozenset(
    (
        "key",
        "mcu_time_ms",
        "host_time",
        "firmware_version",
        "calibration_confirmation",
        "flags",
        "qc",
    )
)

#: The first CSV columns, common to every reading; ``flags`` comes last.
META_COLUMNS: tuple[str, ...] = (
    "host_time",
    "sensor",
    "instance",
    "mcu_time_ms",
    "firmware_version",
    "calibration_confirmation",
)


def csv_column(name: str, unit: str | None) -> str:
    """A value's CSV column: ``"salinity [PSU]"``; a name without unit as is.

    The unit is part of the column so that one fixed column set serves every
    sensor without mixing units (the AML's ``conductivity`` is mS/cm, the
    EC's is µS/cm at 25 °C).
    """
    return f"{name} [{unit}]" if unit else name


@dataclass(frozen=True, slots=True, kw_only=True)
class Reading:
    """One processed sample of one sensor.

    Attributes:
        key: the (sensor, instance).
        mcu_time_ms: the board's tick (ms since it booted, 32-bit, §6.2 #10).
        host_time: the host's clock (s, as the caller gave it) at processing.
        firmware_version: ``payload_board_version`` from the sensor's latest
            announcement, or None if unknown.
        calibration_confirmation: the Atlas confirmation register from that
            announcement (EC, DO, pH; :mod:`jaiabot_sensors.calibration`
            decodes it), or None.
        flags: QA/QC annotations, see :mod:`jaiabot_sensors.processing.flags`.
        qc: QARTOD flags, field -> test name -> IOOS flag, plus
            ``aggregate`` (:mod:`jaiabot_sensors.qc.reading_qc`); None
            when the reading has no checked field.
    """

    key: SensorKey
    mcu_time_ms: int
    host_time: float
    firmware_version: int | None = None
    calibration_confirmation: int | None = None
    flags: tuple[str, ...] = ()
    qc: Mapping[str, Mapping[str, int]] | None = None

    #: Unit of every numeric value field.
    UNITS: ClassVar[Mapping[str, str]] = {}
    #: Quantities that are range checked and Hampel flagged (not the input echoes).
    CHECKED: ClassVar[tuple[str, ...]] = ()
    #: Physical range of each checked quantity; one not listed is not range checked.
    RANGES: ClassVar[Mapping[str, tuple[float, float]]] = {}
    #: Seconds the firmware spends reading the sensor after taking the tick
    #: (``mcu_time_ms``), before the frame goes out (§4.11): the tick is that
    #: much older than the frame, besides the transmission every frame has.
    #: Tagged, never subtracted; 0 where the read takes no known time.
    TICK_LATENCY: ClassVar[float] = 0.0

    @classmethod
    def value_names(cls) -> tuple[str, ...]:
        """The value fields, in declaration order."""
        names = _NAMES.get(cls)
        if names is None:
            names = tuple(f.name for f in dataclasses.fields(cls) if f.name not in _META_FIELDS)
            _NAMES[cls] = names
        return names

    @property
    def sensor(self) -> str:
        """The ``Sensor`` enum name."""
        return self.key.name

    @property
    def instance(self) -> int:
        return self.key.instance

    def values(self) -> dict[str, Value]:
        """The value fields as they are held (NaN stays NaN)."""
        return {name: getattr(self, name) for name in self.value_names()}

    def to_json(self) -> dict[str, Any]:
        """A JSON-safe dict: non-finite numbers become null (and are flagged).

        ``{"event": "reading", "v", "sensor", "instance", "mcu_time_ms",
        "tick_latency_s", "host_time", "firmware_version",
        "calibration_confirmation", "values": {field: number | string |
        null}, "units": {field: unit}, "flags": [...], "qc"}``;
        ``tick_latency_s`` is :attr:`TICK_LATENCY`.
        """
        flags = list(self.flags)
        values: dict[str, Value] = {}
        for name in self.value_names():
            v = getattr(self, name)
            if isinstance(v, float) and not math.isfinite(v):
                values[name] = None
                f = f"{NONFINITE}:{name}"
                if f not in flags:
                    flags.append(f)
            else:
                values[name] = v
        host_time = self.host_time
        return {
            "event": "reading",
            "v": JSON_VERSION,
            "sensor": self.key.name,
            "instance": self.key.instance,
            "mcu_time_ms": self.mcu_time_ms,
            "tick_latency_s": self.TICK_LATENCY,
            "host_time": host_time if math.isfinite(host_time) else None,
            "firmware_version": self.firmware_version,
            "calibration_confirmation": self.calibration_confirmation,
            "values": values,
            "units": dict(self.UNITS),
            "flags": flags,
            "qc": None if self.qc is None else {k: dict(v) for k, v in self.qc.items()},
        }

    def csv_row(self) -> dict[str, str]:
        """One CSV row keyed by column (see ``csv_header()``); absent cells omitted.

        Numbers are written with ``repr`` (shortest round-trip form), a
        non-finite number as an empty cell; flags are joined with ``;``.
        """
        row = {
            "host_time": _cell(self.host_time),
            "sensor": self.key.name,
            "instance": str(self.key.instance),
            "mcu_time_ms": str(self.mcu_time_ms),
            "firmware_version": _cell(self.firmware_version),
            "calibration_confirmation": _cell(self.calibration_confirmation),
        }
        units = self.UNITS
        for name in self.value_names():
            row[csv_column(name, units.get(name))] = _cell(getattr(self, name))
        row["flags"] = ";".join(self.to_json()["flags"])
        row["qc"] = qc_cell(self.qc)
        return row


_NAMES: dict[type[Reading], tuple[str, ...]] = {}


def qc_cell(qc: Mapping[str, Mapping[str, int]] | None) -> str:
    """The CSV cell of a ``qc``: ``"salinity.gross_range_test=1;salinity.aggregate=1;..."``."""
    if not qc:
        return ""
    return ";".join(
        f"{name}.{test}={flag}" for name, tests in qc.items() for test, flag in tests.items()
    )


def _cell(v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(float(v)) if math.isfinite(v) else ""
    return str(v)
