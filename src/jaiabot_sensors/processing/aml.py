"""AML CT sensor, read by the board over its second UART.

Passed through as sent (§4.7): the board parses the first two numbers of
the instrument's latest ASCII line. ``conductivity`` is in the instrument's
output unit, mS/cm for AML's CT sensors by default ([I]: the proto's DCCL
unit says SI, the firmware does not convert, §1.5). ``aml_sensor`` is the
``AML.Sensor`` name the board reports.
"""

from __future__ import annotations

from dataclasses import dataclass

from jaiabot_sensors import catalog
from jaiabot_sensors.messages import AML
from jaiabot_sensors.processing.driver import Decoding, Driver
from jaiabot_sensors.processing.reading import Reading

__all__ = ["DRIVER", "AMLReading"]


@dataclass(frozen=True, slots=True, kw_only=True)
class AMLReading(Reading):
    aml_sensor: str | None = None
    conductivity: float | None = None
    temperature: float | None = None

    UNITS, CHECKED, RANGES, TICK_LATENCY = catalog.AML.reading_facts()


# AML.Sensor.Name() is a Python-level lookup (0.2 us a sample); the enum is
# closed, so a set field holds one of these values.
_SENSOR_NAMES: dict[int, str] = {v: AML.Sensor.Name(v) for v in AML.Sensor.values()}


def _derive(d: Decoding) -> None:
    msg = d.msg
    d.values["aml_sensor"] = _SENSOR_NAMES[msg.sensor] if msg.HasField("sensor") else None


DRIVER = Driver(catalog.AML, AMLReading, _derive)
process = DRIVER.process
