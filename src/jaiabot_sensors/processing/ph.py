"""Atlas Scientific OEM pH: pH referenced to 25 °C.

Raw: ``ph_raw`` (pH), ``temperature`` (°C, the probe's RTD read by the board,
§4.1) and ``temperature_voltage`` (V). Derived: ``ph``, the Nernst-slope
scaling of §3.6 with the probe's own temperature.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from jaiabot_sensors.events import Sample
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.processing import formulas
from jaiabot_sensors.processing.driver import Annotate, Driver, Inputs, build, raw
from jaiabot_sensors.processing.flags import OUT_OF_DOMAIN
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import ProcessingSettings

__all__ = ["DRIVER", "PHReading"]

#: °C; the scaling has a pole at -273.15 °C; beyond this span it means nothing.
PH_T_DOMAIN = (-10.0, 100.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class PHReading(Reading):
    ph_raw: float | None = None
    ph: float | None = None
    temperature: float | None = None
    temperature_voltage: float | None = None

    UNITS: ClassVar = {
        "ph_raw": "pH",
        "ph": "pH",  # referenced to 25 °C
        "temperature": "°C",
        "temperature_voltage": "V",
    }
    CHECKED: ClassVar = ("ph_raw", "ph", "temperature", "temperature_voltage")
    # The ADC reads 0-3.3 V (§4.1).
    RANGES: ClassVar = {
        "ph_raw": (0.0, 14.0),
        "ph": (0.0, 14.0),
        "temperature": (-5.0, 45.0),
        "temperature_voltage": (0.0, 3.3),
    }


def process(
    sample: Sample,
    host_time: float,
    inputs: Inputs,
    settings: ProcessingSettings,
    qa: Annotate | None = None,
) -> PHReading:
    flags: list[str] = []
    msg = sample.data.oem_ph
    ph_raw = raw(msg, "ph_raw", flags)
    t = raw(msg, "temperature", flags)
    tv = raw(msg, "temperature_voltage", flags)
    ph = None
    if ph_raw is not None and t is not None:
        lo, hi = PH_T_DOMAIN
        if lo <= t <= hi and -1e6 <= ph_raw <= 1e6:
            ph = formulas.ph_at_25(ph_raw, t)
        else:
            flags.append(f"{OUT_OF_DOMAIN}:ph")
    return build(
        PHReading,
        "oem_ph",
        sample,
        host_time,
        flags=flags,
        settings=settings,
        qa=qa,
        ph_raw=ph_raw,
        ph=ph,
        temperature=t,
        temperature_voltage=tv,
    )


DRIVER = Driver(
    sensor=Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH"),
    payload="oem_ph",
    reading_type=PHReading,
    process=process,
)
