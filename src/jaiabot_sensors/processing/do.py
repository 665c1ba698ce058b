"""Atlas Scientific OEM DO: dissolved oxygen, solubility, saturation.

Raw: ``do_raw`` (mg/L), ``temperature`` (°C, the probe's RTD, §4.1) and
``temperature_voltage`` (V). Derived as §3.6 (the original host's
``dissovled_oxygen_compensation.h``, PR #1181), from the probe's temperature
and the salinity of the latest EC reading:

* ``do_solubility``: O2 solubility at that temperature and salinity (mg/L),
  :func:`~jaiabot_sensors.processing.formulas.do_solubility` (Weiss 1970);
* ``do_saturation_percent``: ``do_raw / do_solubility * 100``;
* ``do_normalized_solubility``: ``solubility(T, S=0) * saturation / 100``,
  the concentration fresh water would hold at the same saturation (mg/L).

Pressure: the solubility is for water in equilibrium with air at the
configured ``barometric_pressure`` (default 1 atm). The Bar30 is not used:
it reads the water's pressure relative to the board's boot (§4.7), and the
hydrostatic pressure does not change the saturation concentration with
respect to the atmosphere the water last equilibrated with. Without a
salinity (no fresh EC reading, and no ``assumed_salinity``), nothing is
derived and ``missing_input:salinity`` or ``stale_input:salinity`` says why.
"""

from __future__ import annotations

from dataclasses import dataclass

from jaiabot_sensors import catalog
from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.processing import formulas
from jaiabot_sensors.processing.driver import Decoding, Driver
from jaiabot_sensors.processing.flags import ASSUMED_INPUT, OUT_OF_DOMAIN
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import STANDARD_ATMOSPHERE_HPA, ProcessingSettings

__all__ = ["DRIVER", "DOReading"]

#: Where the solubility formula is evaluated: Weiss fitted -2..40 °C, 0..40.
DO_T_DOMAIN = (-5.0, 50.0)
DO_S_DOMAIN = (0.0, 42.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class DOReading(Reading):
    do_raw: float | None = None
    do_solubility: float | None = None
    do_saturation_percent: float | None = None
    do_normalized_solubility: float | None = None
    temperature: float | None = None
    temperature_voltage: float | None = None
    input_salinity: float | None = None

    UNITS, CHECKED, RANGES, TICK_LATENCY = catalog.OEM_DO.reading_facts()


def _derive(d: Decoding) -> None:
    settings = d.settings
    do_raw = d.values["do_raw"]
    t = d.values["temperature"]
    s, s_why = d.lookup(settings.salinity_source, "salinity")
    if s is None and settings.assumed_salinity is not None:
        s, s_why = settings.assumed_salinity, ASSUMED_INPUT
    if s_why is not None:
        d.flags.append(f"{s_why}:salinity")

    solubility = saturation = normalized = None
    if t is not None and s is not None:
        t_lo, t_hi = DO_T_DOMAIN
        s_lo, s_hi = DO_S_DOMAIN
        if t_lo <= t <= t_hi and s_lo <= s <= s_hi:
            ratio = settings.barometric_pressure / STANDARD_ATMOSPHERE_HPA
            solubility = formulas.do_solubility(t, s, ratio)
            if do_raw is not None:
                saturation = do_raw / solubility * 100.0
                normalized = formulas.do_solubility(t, 0.0, ratio) * saturation / 100.0
        else:
            d.flags.append(f"{OUT_OF_DOMAIN}:do_solubility")
    d.values.update(
        do_solubility=solubility,
        do_saturation_percent=saturation,
        do_normalized_solubility=normalized,
        input_salinity=s,
    )


def _depends_on(settings: ProcessingSettings) -> tuple[SensorKey, ...]:
    return (settings.salinity_source,)


DRIVER = Driver(catalog.OEM_DO, DOReading, _derive, _depends_on)
process = DRIVER.process
