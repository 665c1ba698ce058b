"""Which sensor a payload field of ``SensorData`` comes from: the one lookup (§1.1)."""

from __future__ import annotations

from typing import Final

from jaiabot_sensors.messages import Sensor, SensorData, SensorInstance
from jaiabot_sensors.settings import C_FLUOR, SensorKey

__all__ = ["FIELD_SENSORS", "sample_key"]

#: The payload field of ``SensorData`` for each sensor type (§1.1).
FIELD_SENSORS: Final[dict[str, int]] = {
    "oem_ec": Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"),
    "bar30": Sensor.Value("BLUE_ROBOTICS__BAR30"),
    "oem_ph": Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH"),
    "oem_do": Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO"),
    "c_fluor": Sensor.Value("TURNER__C_FLUOR"),
    "aml": Sensor.Value("AML__SENSOR"),
    "tsys01": Sensor.Value("TSYS01__SENSOR"),
}

# The key of each payload field's sensor, made once: a SensorKey per frame
# was a tenth of the engine's time per sample. C-FLUOR's depends on its instance.
_FIELD_KEYS: Final[dict[str, SensorKey]] = {
    field: SensorKey(sensor) for field, sensor in FIELD_SENSORS.items() if sensor != C_FLUOR
}
_C_FLUOR_KEYS: Final[dict[int, SensorKey]] = {
    i: SensorKey(C_FLUOR, i) for i in SensorInstance.values()
}


def sample_key(msg: SensorData, field: str) -> SensorKey:
    """The (sensor, instance) whose sample ``msg`` carries in its payload ``field``."""
    key = _FIELD_KEYS.get(field)
    if key is None:  # c_fluor: the key depends on its instance
        instance = msg.c_fluor.instance
        key = _C_FLUOR_KEYS.get(instance) or SensorKey(C_FLUOR, instance)
    return key
