"""Atlas Scientific OEM pH: pH referenced to 25 °C.

Raw: ``ph_raw`` (pH), ``temperature`` (°C, the probe's RTD read by the board,
§4.1) and ``temperature_voltage`` (V). Derived: ``ph``, the Nernst-slope
scaling of §3.6 with the probe's own temperature.
"""

from __future__ import annotations

from dataclasses import dataclass

from jaiabot_sensors import catalog
from jaiabot_sensors.processing import formulas
from jaiabot_sensors.processing.driver import Decoding, Driver
from jaiabot_sensors.processing.flags import OUT_OF_DOMAIN
from jaiabot_sensors.processing.reading import Reading

__all__ = ["DRIVER", "PHReading"]

#: °C; the scaling has a pole at -273.15 °C; beyond this span it means nothing.
PH_T_DOMAIN = (-10.0, 100.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class PHReading(Reading):
    ph_raw: float | None = None
    ph: float | None = None
    temperature: float | None = None
    temperature_voltage: float | None = None

    UNITS, CHECKED, RANGES, TICK_LATENCY = catalog.OEM_PH.reading_facts()


def _derive(d: Decoding) -> None:
    ph_raw = d.values["ph_raw"]
    t = d.values["temperature"]
    ph = None
    if ph_raw is not None and t is not None:
        lo, hi = PH_T_DOMAIN
        if lo <= t <= hi and -1e6 <= ph_raw <= 1e6:
            ph = formulas.ph_at_25(ph_raw, t)
        else:
            d.flags.append(f"{OUT_OF_DOMAIN}:ph")
    d.values["ph"] = ph


DRIVER = Driver(catalog.OEM_PH, PHReading, _derive)
process = DRIVER.process
