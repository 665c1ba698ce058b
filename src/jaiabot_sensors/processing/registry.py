"""Sensor type -> driver, from the catalog: each entry names its driver module."""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import Any

from jaiabot_sensors import catalog
from jaiabot_sensors.catalog import SensorType
from jaiabot_sensors.processing.driver import Driver
from jaiabot_sensors.processing.reading import META_COLUMNS, csv_column

__all__ = ["DRIVERS", "csv_header"]

_LOADED: dict[int, Driver[Any]] = {}


def _driver(entry: SensorType) -> Driver[Any]:
    driver = _LOADED.get(entry.sensor)
    if driver is None or driver.sensor_type is not entry:
        assert entry.driver is not None
        driver = importlib.import_module(entry.driver).DRIVER
        if driver.sensor_type is not entry:
            raise RuntimeError(f"{entry.driver}.DRIVER is not {entry.name}'s driver")
        _LOADED[entry.sensor] = driver
    return driver


class _Drivers(Mapping[int, Driver[Any]]):
    """The driver of every catalog entry that names one, by ``Sensor`` value (live)."""

    __slots__ = ()

    def __getitem__(self, sensor: int) -> Driver[Any]:
        entry = catalog.by_sensor(sensor)
        if entry is None or entry.driver is None:
            raise KeyError(sensor)
        return _driver(entry)

    def __iter__(self) -> Iterator[int]:
        return iter([t.sensor for t in catalog.types() if t.driver is not None])

    def __len__(self) -> int:
        return sum(1 for t in catalog.types() if t.driver is not None)


#: Every driver, by ``Sensor`` enum value, in the board's announcement order
#: (ascending Sensor enum, §2.5).
DRIVERS: Mapping[int, Driver[Any]] = _Drivers()

_HEADER: list[tuple[int, tuple[str, ...]]] = []


def csv_header() -> tuple[str, ...]:
    """The fixed CSV columns over every sensor type: metadata, values (with units), qc, flags.

    Use with ``csv.DictWriter(f, fieldnames=csv_header())`` and
    :meth:`Reading.csv_row`; a reading leaves the columns of other sensor
    types empty.
    """
    generation = catalog.generation()
    if not _HEADER or _HEADER[0][0] != generation:
        columns: dict[str, None] = dict.fromkeys(META_COLUMNS)
        for driver in DRIVERS.values():
            cls = driver.reading_type
            for name in cls.value_names():
                columns.setdefault(csv_column(name, cls.UNITS.get(name)))
        columns["qc"] = None
        columns["flags"] = None
        _HEADER[:] = [(generation, tuple(columns))]
    return _HEADER[0][1]
