"""TE TSYS01 precision temperature sensor (P3 boards).

The board computes ``temperature`` (°C) from the sensor's factory PROM
coefficients (§3.6); passed through.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from jaiabot_sensors.events import Sample
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.processing.driver import Annotate, Driver, Inputs, build, raw
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import ProcessingSettings

__all__ = ["DRIVER", "TSYS01Reading"]


@dataclass(frozen=True, slots=True, kw_only=True)
class TSYS01Reading(Reading):
    temperature: float | None = None

    UNITS: ClassVar = {"temperature": "°C"}
    CHECKED: ClassVar = ("temperature",)
    RANGES: ClassVar = {"temperature": (-5.0, 45.0)}
    # The tick is taken before its one conversion, HAL_Delay(10), which waits
    # 11 ms (§4.3; from the P3 code, not measured on a board as the Bar30's was).
    TICK_LATENCY: ClassVar = 0.011


def process(
    sample: Sample,
    host_time: float,
    inputs: Inputs,
    settings: ProcessingSettings,
    qa: Annotate | None = None,
) -> TSYS01Reading:
    flags: list[str] = []
    msg = sample.data.tsys01
    return build(
        TSYS01Reading,
        "tsys01",
        sample,
        host_time,
        flags=flags,
        settings=settings,
        qa=qa,
        temperature=raw(msg, "temperature", flags),
    )


DRIVER = Driver(
    sensor=Sensor.Value("TSYS01__SENSOR"),
    payload="tsys01",
    reading_type=TSYS01Reading,
    process=process,
)
