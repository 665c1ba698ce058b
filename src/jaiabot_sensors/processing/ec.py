"""Atlas Scientific OEM EC: conductivity, specific conductance, salinity, sound speed.

Raw (as the board sends them, §1.5, §4.7): ``conductivity_raw`` (in-situ,
µS/cm), ``total_dissolved_solids`` (ppm), and the chip's own salinity, which
the firmware puts in field 5 (``salinity``) and which is published here as
``salinity_raw`` (§6.2 #12; field 4, should a board ever set it, wins).

Derived, each from the water temperature of the first fresh source of
``temperature_sources`` and the sea pressure of ``pressure_source`` (the
Bar30's ``pressure``, dbar relative to the board's boot, §4.7):

* ``conductivity``: specific conductance at 25 °C (µS/cm), §3.6 models;
* ``salinity``: PSS-78 practical salinity by ``gsw.SP_from_C``;
* ``sound_speed``: m/s, TEOS-10 (SA, CT, sound_speed) at the configured place.

A missing or stale input means no derived value and a flag naming the input;
never a guess. The inputs used are echoed (``input_temperature`` °C,
``input_pressure`` dbar, ``temperature_source``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from jaiabot_sensors import catalog
from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.processing import formulas, seawater
from jaiabot_sensors.processing.driver import Decoding, Driver
from jaiabot_sensors.processing.flags import OUT_OF_DOMAIN
from jaiabot_sensors.processing.inputs import first_fresh, held_temperature
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import ProcessingSettings

__all__ = ["DRIVER", "ECReading"]

#: Temperatures (°C) for which the specific-conductance models are evaluated;
#: far from the poles of both (T = -27.4 and T = -88.93).
CONDUCTANCE_T_DOMAIN = (-10.0, 60.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class ECReading(Reading):
    conductivity_raw: float | None = None
    total_dissolved_solids: float | None = None
    salinity_raw: float | None = None
    conductivity: float | None = None
    salinity: float | None = None
    sound_speed: float | None = None
    input_temperature: float | None = None
    input_pressure: float | None = None
    temperature_source: str | None = None

    UNITS, CHECKED, RANGES, TICK_LATENCY = catalog.OEM_EC.reading_facts()


_SOURCE_NAMES: dict[SensorKey, str] = {}


def _source_name(key: SensorKey) -> str:
    # str(SensorKey) goes through the protobuf enum's Name(): memoise it.
    name = _SOURCE_NAMES.get(key)
    if name is None:
        name = _SOURCE_NAMES[key] = str(key)
    return name


def _derive(d: Decoding) -> None:
    msg, flags, settings = d.msg, d.flags, d.settings
    if msg.HasField("salinity_raw"):
        s_raw: float | None = msg.salinity_raw
    elif msg.HasField("salinity"):
        s_raw = msg.salinity
    else:
        s_raw = None
    c_raw = d.values["conductivity_raw"]

    t, source, _, t_why = first_fresh(
        settings.temperature_sources,
        held_temperature(d.inputs),
        d.sample.mcu_time_ms,
        settings.stale_age,
    )
    if t_why is not None:
        flags.append(f"{t_why}:temperature")
    p, p_why = d.lookup(settings.pressure_source, "pressure")
    if p_why is not None:
        flags.append(f"{p_why}:pressure")

    conductance = salinity = speed = None
    if c_raw is not None and t is not None:
        lo, hi = CONDUCTANCE_T_DOMAIN
        if 0.0 <= c_raw <= 1e6 and lo <= t <= hi:
            conductance = formulas.specific_conductance(c_raw, t)
        else:
            flags.append(f"{OUT_OF_DOMAIN}:conductivity")
        if p is not None:
            salinity = seawater.practical_salinity(c_raw / 1000.0, t, p)
            if salinity is None:
                flags.append(f"{OUT_OF_DOMAIN}:salinity")
            elif not math.isnan(salinity):  # gsw's NaN: finish() flags it
                speed = seawater.sound_speed(salinity, t, p, settings.longitude, settings.latitude)
                if speed is None:
                    flags.append(f"{OUT_OF_DOMAIN}:sound_speed")
    d.values.update(
        salinity_raw=s_raw,
        conductivity=conductance,
        salinity=salinity,
        sound_speed=speed,
        input_temperature=t,
        input_pressure=p,
        temperature_source=None if source is None else _source_name(source),
    )


def _depends_on(settings: ProcessingSettings) -> tuple[SensorKey, ...]:
    return (*settings.temperature_sources, settings.pressure_source)


DRIVER = Driver(catalog.OEM_EC, ECReading, _derive, _depends_on)
process = DRIVER.process
