"""Sensor type -> driver. Adding a sensor type is adding its module to ``_MODULES``."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType, ModuleType
from typing import Any

from jaiabot_sensors.processing import aml, bar30, c_fluor, do, ec, ph, tsys01
from jaiabot_sensors.processing.driver import Driver
from jaiabot_sensors.processing.reading import META_COLUMNS, csv_column

__all__ = ["DRIVERS", "csv_header"]

# In the board's announcement order (ascending Sensor enum, §2.5).
_MODULES: tuple[ModuleType, ...] = (ec, bar30, ph, do, c_fluor, aml, tsys01)


def _build() -> Mapping[int, Driver[Any]]:
    drivers: dict[int, Driver[Any]] = {}
    for module in _MODULES:
        driver: Driver[Any] = module.DRIVER
        if driver.sensor in drivers:
            raise RuntimeError(f"two drivers for sensor {driver.sensor}")
        drivers[driver.sensor] = driver
    return MappingProxyType(drivers)


#: Every driver, by ``Sensor`` enum value.
DRIVERS: Mapping[int, Driver[Any]] = _build()


def _header() -> tuple[str, ...]:
    columns: dict[str, None] = dict.fromkeys(META_COLUMNS)
    for driver in DRIVERS.values():
        cls = driver.reading_type
        for name in cls.value_names():
            columns.setdefault(csv_column(name, cls.UNITS.get(name)))
    columns["qc"] = None
    columns["flags"] = None
    return tuple(columns)


_HEADER = _header()


def csv_header() -> tuple[str, ...]:
    """The fixed CSV columns over every sensor type: metadata, values (with units), qc, flags.

    Use with ``csv.DictWriter(f, fieldnames=csv_header())`` and
    :meth:`Reading.csv_row`; a reading leaves the columns of other sensor
    types empty.
    """
    return _HEADER
