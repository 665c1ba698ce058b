"""End to end in memory: simulated board -> engine -> Processor, constant values.

Every sensor of a P3 board yields readings, and the derived numbers equal the
reference computation on the values the simulated board sends (to 1e-9).
"""

from __future__ import annotations

import json

import gsw
import pytest
from test_processing_formulas import reference_do_solubility, reference_specific_conductance

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.config import parse_config
from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import HostState, Sample
from jaiabot_sensors.processing import Processor, Reading
from jaiabot_sensors.sim import CONSTANT_VALUES, SimConfig, SimulatedBoard
from jaiabot_sensors.sim.pair import LinkPair

CONFIG = """
[sensors."TURNER__C_FLUOR/1"]
analyte_name = "chlorophyll"
[sensors."TURNER__C_FLUOR/2"]
enabled = true
analyte_name = "rhodamine"
[processing]
latitude = 41.5
longitude = -70.7
"""


@pytest.fixture(scope="module")
def readings() -> dict[str, Reading]:
    config = parse_config(CONFIG)
    board = SimulatedBoard(SimConfig(profile="p3", constant_values=True))
    pair = LinkPair(Engine(config.engine), board)
    pair.connect()
    pair.run_until(lambda p: p.engine.host_state is HostState.STREAMING, timeout=60)
    start = len(pair.events)
    pair.run_until(lambda p: len(p.events) > start + 400, timeout=30)
    processor = Processor(config.processing)
    latest: dict[str, Reading] = {}
    for event in pair.events:
        if isinstance(event, Sample):
            r = processor.process(event, 1.7e9 + event.now)
            json.dumps(r.to_json(), allow_nan=False)
            latest[str(r.key)] = r
    return latest


def test_every_sensor_yields_readings(readings: dict[str, Reading]) -> None:
    assert set(readings) == {
        "ATLAS_SCIENTIFIC__OEM_EC/1",
        "BLUE_ROBOTICS__BAR30/1",
        "ATLAS_SCIENTIFIC__OEM_PH/1",
        "ATLAS_SCIENTIFIC__OEM_DO/1",
        "TURNER__C_FLUOR/1",
        "TURNER__C_FLUOR/2",
        "AML__SENSOR/1",
        "TSYS01__SENSOR/1",
    }
    for r in readings.values():
        assert r.firmware_version == 5
        assert r.flags == (), (r.key, r.flags)


def test_derived_values_equal_the_reference(readings: dict[str, Reading]) -> None:
    ec, do, ph, bar30 = (
        readings[k].to_json()["values"]
        for k in (
            "ATLAS_SCIENTIFIC__OEM_EC/1",
            "ATLAS_SCIENTIFIC__OEM_DO/1",
            "ATLAS_SCIENTIFIC__OEM_PH/1",
            "BLUE_ROBOTICS__BAR30/1",
        )
    )
    sent = CONSTANT_VALUES
    c = sent["oem_ec"]["conductivity_raw"]
    t = sent["tsys01"]["temperature"]  # first in the temperature precedence
    p = sent["bar30"]["pressure"] / 100.0
    assert (ec["input_temperature"], ec["input_pressure"]) == (t, p)
    assert ec["salinity_raw"] == sent["oem_ec"]["salinity"]
    sp = float(gsw.SP_from_C(c / 1000.0, t, p))
    assert ec["salinity"] == pytest.approx(sp, rel=1e-9)
    assert ec["conductivity"] == pytest.approx(reference_specific_conductance(c, t), rel=1e-9)
    sa = gsw.SA_from_SP(sp, p, -70.7, 41.5)
    speed = float(gsw.sound_speed(sa, gsw.CT_from_t(sa, t, p), p))
    assert ec["sound_speed"] == pytest.approx(speed, rel=1e-9)

    t_do = sent["oem_do"]["temperature"]
    sol = reference_do_solubility(t_do, sp)
    assert do["do_solubility"] == pytest.approx(sol, rel=1e-9)
    saturation = sent["oem_do"]["do_raw"] / sol * 100.0
    assert do["do_saturation_percent"] == pytest.approx(saturation, rel=1e-9)
    normalized = reference_do_solubility(t_do, 0.0) * saturation / 100.0
    assert do["do_normalized_solubility"] == pytest.approx(normalized, rel=1e-9)

    t_ph = sent["oem_ph"]["temperature"]
    expected_ph = 7 + (sent["oem_ph"]["ph_raw"] - 7) * 59.16 / (0.1984 * (t_ph + 273.15))
    assert ph["ph"] == pytest.approx(expected_ph, rel=1e-9)
    assert bar30["depth"] == pytest.approx(-float(gsw.z_from_p(p, 41.5)), abs=1e-12)


def test_fluorometers_carry_instance_and_analyte(readings: dict[str, Reading]) -> None:
    for key, name in (("TURNER__C_FLUOR/1", "chlorophyll"), ("TURNER__C_FLUOR/2", "rhodamine")):
        j = readings[key].to_json()
        assert (j["instance"], j["values"]["analyte_name"]) == (SensorKey.parse(key).instance, name)
        voltage = CONSTANT_VALUES["c_fluor"]["concentration_voltage"]
        assert j["values"]["concentration_voltage"] == voltage
