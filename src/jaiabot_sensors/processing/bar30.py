"""Blue Robotics Bar30 (MS5837-30BA): pressure, depth, temperature.

The board sends ``pressure`` in mbar *relative to its first reading after
boot* (§1.5, §4.7), kept here as ``pressure_raw``. If the board booted at
the surface this is sea pressure (absolute minus atmospheric), what gsw and
PSS-78 take; ``pressure`` is it in dbar (1 dbar = 100 mbar), as the
original host published it (§3.3). ``depth`` (m, positive down) is
``-gsw.z_from_p(pressure, latitude)``, TEOS-10 (the original host's mission
manager used the UNESCO formula, §3.6); it does not include any mounting
offset of the sensor on the bot.
"""

from __future__ import annotations

from dataclasses import dataclass

from jaiabot_sensors import catalog
from jaiabot_sensors.processing import seawater
from jaiabot_sensors.processing.driver import Decoding, Driver
from jaiabot_sensors.processing.flags import OUT_OF_DOMAIN
from jaiabot_sensors.processing.reading import Reading

__all__ = ["DRIVER", "Bar30Reading"]

MBAR_PER_DBAR = 100.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Bar30Reading(Reading):
    pressure_raw: float | None = None
    temperature: float | None = None
    pressure: float | None = None
    depth: float | None = None

    UNITS, CHECKED, RANGES, TICK_LATENCY = catalog.BAR30.reading_facts()


def _derive(d: Decoding) -> None:
    p_raw = d.values["pressure_raw"]
    p = depth = None
    if p_raw is not None:
        p = p_raw / MBAR_PER_DBAR
        depth = seawater.depth(p, d.settings.latitude)
        if depth is None:
            d.flags.append(f"{OUT_OF_DOMAIN}:depth")
    d.values["pressure"] = p
    d.values["depth"] = depth


DRIVER = Driver(catalog.BAR30, Bar30Reading, _derive)
process = DRIVER.process
