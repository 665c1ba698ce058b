"""sim/absent.py: which absent sensor does what in the firmware (§4.2)."""

from __future__ import annotations

import pytest

from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.sim import SimConfig
from jaiabot_sensors.sim.absent import absent_hardware

BAR30 = SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30"))
EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
TSYS01 = SensorKey(Sensor.Value("TSYS01__SENSOR"))
AML = SensorKey(Sensor.Value("AML__SENSOR"))


def test_nothing_absent_is_the_full_board() -> None:
    fitting = absent_hardware("p3", [])
    assert fitting.sensors == SimConfig(profile="p3").fitted
    assert fitting.failed == fitting.missing_atlas == frozenset()


def test_each_absent_sensor_does_what_its_firmware_does() -> None:
    fitting = absent_hardware("p3", [BAR30, EC, TSYS01, AML])
    # The Bar30 stays behind the board: its init fails and the board says so.
    assert BAR30 in fitting.sensors
    assert fitting.failed == {BAR30.sensor}
    # An Atlas chip stops the board before its main loop.
    assert EC not in fitting.sensors
    assert fitting.missing_atlas == {EC.sensor}
    # The TSYS01 goes unannounced; the AML is announced and never sends.
    assert TSYS01 not in fitting.sensors
    assert AML not in fitting.sensors


def test_a_sensor_the_profile_lacks_is_refused() -> None:
    with pytest.raises(ValueError, match="not on a P2 board"):
        absent_hardware("p2", [TSYS01])
