"""TE TSYS01 precision temperature sensor (P3 boards).

The board computes ``temperature`` (°C) from the sensor's factory PROM
coefficients (§3.6); passed through.
"""

from __future__ import annotations

from dataclasses import dataclass

from jaiabot_sensors import catalog
from jaiabot_sensors.processing.driver import Driver
from jaiabot_sensors.processing.reading import Reading

__all__ = ["DRIVER", "TSYS01Reading"]


@dataclass(frozen=True, slots=True, kw_only=True)
class TSYS01Reading(Reading):
    temperature: float | None = None

    UNITS, CHECKED, RANGES, TICK_LATENCY = catalog.TSYS01.reading_facts()


DRIVER = Driver(catalog.TSYS01, TSYS01Reading)
process = DRIVER.process
