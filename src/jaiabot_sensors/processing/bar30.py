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
from typing import ClassVar

from jaiabot_sensors.events import Sample
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.processing import seawater
from jaiabot_sensors.processing.driver import Annotate, Driver, Inputs, build, raw
from jaiabot_sensors.processing.flags import OUT_OF_DOMAIN
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import ProcessingSettings

__all__ = ["DRIVER", "Bar30Reading"]

MBAR_PER_DBAR = 100.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Bar30Reading(Reading):
    pressure_raw: float | None = None
    temperature: float | None = None
    pressure: float | None = None
    depth: float | None = None

    UNITS: ClassVar = {
        "pressure_raw": "mbar",  # relative to the board's boot
        "temperature": "°C",
        "pressure": "dbar",  # sea pressure, relative to the board's boot
        "depth": "m",  # positive down
    }
    CHECKED: ClassVar = ("pressure_raw", "temperature", "pressure", "depth")
    # The sensor's span is 0-30 bar absolute (300 m). The relative reading
    # goes slightly negative when the air pressure rises after boot, or the
    # board booted below the surface; -5 dbar allows for both.
    RANGES: ClassVar = {
        "pressure_raw": (-500.0, 30000.0),
        "temperature": (-5.0, 45.0),
        "pressure": (-5.0, 300.0),
        "depth": (-5.0, 300.0),
    }
    # The tick is taken before the two conversions (pressure, then
    # temperature), HAL_Delay(20) each, which waits 21 ms: §4.11 measured the
    # tick ≈ 44 ms older than the frame, the frame's own transmission included.
    TICK_LATENCY: ClassVar = 0.042


def process(
    sample: Sample,
    host_time: float,
    inputs: Inputs,
    settings: ProcessingSettings,
    qa: Annotate | None = None,
) -> Bar30Reading:
    flags: list[str] = []
    msg = sample.data.bar30
    p_raw = raw(msg, "pressure", flags)
    t = raw(msg, "temperature", flags)
    p = depth = None
    if p_raw is not None:
        p = p_raw / MBAR_PER_DBAR
        depth = seawater.depth(p, settings.latitude)
        if depth is None:
            flags.append(f"{OUT_OF_DOMAIN}:depth")
    return build(
        Bar30Reading,
        "bar30",
        sample,
        host_time,
        flags=flags,
        settings=settings,
        qa=qa,
        pressure_raw=p_raw,
        temperature=t,
        pressure=p,
        depth=depth,
    )


DRIVER = Driver(
    sensor=Sensor.Value("BLUE_ROBOTICS__BAR30"),
    payload="bar30",
    reading_type=Bar30Reading,
    process=process,
)
