"""Turner C-FLUOR fluorometer (one driver, one or two instances).

The board computes ``concentration`` = (V x 5/3.3 - offset) x coefficient
with the offset and coefficient the host sent in the cfg (§3.6, §4.6), so
the host passes ``concentration`` and ``concentration_voltage`` through as
sent; their unit is whatever the coefficients calibrate to (µg/L of
chlorophyll, ppb of rhodamine, ...), hence "probe units", and the
concentration has no range check by default (configure one). ``analyte_name``
comes from the configuration for this instance (P3 field 4 is never set by
the board, §1.5). The board always announces both channels, and an
unconnected one reads a valid 0 V (§6.2 #20); the engine's settings decide
which instance is real.
"""

from __future__ import annotations

from dataclasses import dataclass

from jaiabot_sensors import catalog
from jaiabot_sensors.processing.driver import Decoding, Driver
from jaiabot_sensors.processing.reading import Reading

__all__ = ["DRIVER", "CFluorReading"]


@dataclass(frozen=True, slots=True, kw_only=True)
class CFluorReading(Reading):
    concentration: float | None = None
    concentration_voltage: float | None = None
    analyte_name: str | None = None

    UNITS, CHECKED, RANGES, TICK_LATENCY = catalog.C_FLUOR.reading_facts()


def _derive(d: Decoding) -> None:
    d.values["analyte_name"] = d.settings.analyte_names.get(d.sample.key.instance)


DRIVER = Driver(catalog.C_FLUOR, CFluorReading, _derive)
process = DRIVER.process
