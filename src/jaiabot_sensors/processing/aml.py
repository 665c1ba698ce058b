"""AML CT sensor, read by the board over its second UART.

Passed through as sent (§4.7): the board parses the first two numbers of
the instrument's latest ASCII line. ``conductivity`` is in the instrument's
output unit, mS/cm for AML's CT sensors by default ([I]: the proto's DCCL
unit says SI, the firmware does not convert, §1.5). ``aml_sensor`` is the
``AML.Sensor`` name the board reports.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from jaiabot_sensors.events import Sample
from jaiabot_sensors.messages import AML, Sensor
from jaiabot_sensors.processing.driver import Annotate, Driver, Inputs, build, raw
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import ProcessingSettings

__all__ = ["DRIVER", "AMLReading"]


@dataclass(frozen=True, slots=True, kw_only=True)
class AMLReading(Reading):
    aml_sensor: str | None = None
    conductivity: float | None = None
    temperature: float | None = None

    UNITS: ClassVar = {"conductivity": "mS/cm", "temperature": "°C"}
    CHECKED: ClassVar = ("conductivity", "temperature")
    RANGES: ClassVar = {"conductivity": (0.0, 200.0), "temperature": (-5.0, 45.0)}


# AML.Sensor.Name() is a Python-level lookup (0.2 us a sample); the enum is
# closed, so a set field holds one of these values.
_SENSOR_NAMES: dict[int, str] = {v: AML.Sensor.Name(v) for v in AML.Sensor.values()}


def process(
    sample: Sample,
    host_time: float,
    inputs: Inputs,
    settings: ProcessingSettings,
    qa: Annotate | None = None,
) -> AMLReading:
    flags: list[str] = []
    msg = sample.data.aml
    kind = _SENSOR_NAMES[msg.sensor] if msg.HasField("sensor") else None
    return build(
        AMLReading,
        "aml",
        sample,
        host_time,
        flags=flags,
        settings=settings,
        qa=qa,
        aml_sensor=kind,
        conductivity=raw(msg, "conductivity", flags),
        temperature=raw(msg, "temperature", flags),
    )


DRIVER = Driver(
    sensor=Sensor.Value("AML__SENSOR"),
    payload="aml",
    reading_type=AMLReading,
    process=process,
)
