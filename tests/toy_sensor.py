"""A toy sensor type's driver module, for tests/test_catalog.py: all a new type writes.

A thermometer that reports its water temperature as sent and derives the
same in kelvin. Its catalog entry (in the test) names this module as its
driver and :data:`TOY_MODEL` as its simulator value model.
"""

from __future__ import annotations

from dataclasses import dataclass

from jaiabot_sensors.catalog import Field, SensorKey, SensorType
from jaiabot_sensors.processing.driver import Decoding, Driver
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.sim.values import Environment, ReadAt, ValueModel

#: °C the toy reads with constant values; a sample's own value ramps with the tick.
TOY_CONSTANT = 21.5

#: The toy borrows the wire slot of the TSYS01 (tests/test_catalog.py says why).
TOY = SensorType(
    "TSYS01__SENSOR",
    "tsys01",
    profiles=frozenset({"p3"}),
    conversions_ms=(3,),
    fields=(
        Field("water_temperature", "temperature", wire="temperature"),
        Field("kelvin"),
    ),
    qc=(("water_temperature", "temperature"),),
    driver=__name__,
    sim_model=f"{__name__}:TOY_MODEL",
)


@dataclass(frozen=True, slots=True, kw_only=True)
class ToyReading(Reading):
    water_temperature: float | None = None
    kelvin: float | None = None

    UNITS, CHECKED, RANGES, TICK_LATENCY = TOY.reading_facts()


def _derive(d: Decoding) -> None:
    t = d.values["water_temperature"]
    d.values["kelvin"] = None if t is None else t + 273.15


DRIVER = Driver(TOY, ToyReading, _derive)


def _read(env: Environment, key: SensorKey, t: float, at: ReadAt) -> dict[str, float]:
    # Not the sea: a value a test can predict from the sample's own tick.
    return {"temperature": TOY_CONSTANT + (at.ms_since_boot % 1000) / 1000.0}


TOY_MODEL = ValueModel(_read, {"temperature": TOY_CONSTANT})
