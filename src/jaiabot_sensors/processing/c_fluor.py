"""Turner C-FLUOR fluorometer (one driver, one or two instances).

The board computes ``concentration`` = (V x 5/3.3 - offset) x coefficient
with the offset and coefficient the host sent in the cfg (§3.6, §4.6), so
the host passes ``concentration`` and ``concentration_voltage`` through as
sent; their unit is whatever the coefficients calibrate to (µg/L of
chlorophyll, ppb of rhodamine, ...), hence "probe units". ``analyte_name``
comes from the configuration for this instance (P3 field 4 is never set by
the board, §1.5). The board always announces both channels, and an
unconnected one reads a valid 0 V (§6.2 #20); the engine's settings decide
which instance is real.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from jaiabot_sensors.events import Sample
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.processing.driver import Annotate, Driver, Inputs, build, raw
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import ProcessingSettings

__all__ = ["DRIVER", "CFluorReading"]


@dataclass(frozen=True, slots=True, kw_only=True)
class CFluorReading(Reading):
    concentration: float | None = None
    concentration_voltage: float | None = None
    analyte_name: str | None = None

    UNITS: ClassVar = {"concentration": "probe units", "concentration_voltage": "V"}
    CHECKED: ClassVar = ("concentration", "concentration_voltage")
    # The concentration's span depends on the coefficients: no range check by
    # default (configure one). The voltage is the 0-5 V output (§1.5).
    RANGES: ClassVar = {"concentration_voltage": (0.0, 5.0)}


def process(
    sample: Sample,
    host_time: float,
    inputs: Inputs,
    settings: ProcessingSettings,
    qa: Annotate | None = None,
) -> CFluorReading:
    flags: list[str] = []
    msg = sample.data.c_fluor
    return build(
        CFluorReading,
        "c_fluor",
        sample,
        host_time,
        flags=flags,
        settings=settings,
        qa=qa,
        concentration=raw(msg, "concentration", flags),
        concentration_voltage=raw(msg, "concentration_voltage", flags),
        analyte_name=settings.analyte_names.get(sample.key.instance),
    )


DRIVER = Driver(
    sensor=Sensor.Value("TURNER__C_FLUOR"),
    payload="c_fluor",
    reading_type=CFluorReading,
    process=process,
)
