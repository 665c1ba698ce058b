"""The protobuf messages and enums of the BIO payload board link.

Generated from ``proto/jaiabot/messages/sensor/*.proto`` by ``scripts/gen_proto.py``
(package ``jaiabot.sensor.protobuf``, proto2, wire-compatible with firmware
``payload_board_version`` 4 and 5). Import them from here, never from ``_proto``.

Enum classes are protobuf enum wrappers: ``Sensor.Name(3)`` gives
``"BLUE_ROBOTICS__BAR30"`` and ``Sensor.Value("TURNER__C_FLUOR")`` gives 6.
"""

from __future__ import annotations

from jaiabot_sensors._proto.aml_pb2 import AML
from jaiabot_sensors._proto.atlas_scientific__oem_do_pb2 import AtlasScientificOEMDO
from jaiabot_sensors._proto.atlas_scientific__oem_ec_pb2 import AtlasScientificOEMEC
from jaiabot_sensors._proto.atlas_scientific__oem_ph_pb2 import AtlasScientificOEMpH
from jaiabot_sensors._proto.blue_robotics__bar30_pb2 import BlueRoboticsBar30
from jaiabot_sensors._proto.catalog_pb2 import Sensor, SensorInstance
from jaiabot_sensors._proto.configuration_pb2 import Configuration
from jaiabot_sensors._proto.metadata_pb2 import Metadata
from jaiabot_sensors._proto.sensor_core_pb2 import (
    CalibrationType,
    CompensationType,
    MCUCommand,
    SensorData,
    SensorRequest,
)
from jaiabot_sensors._proto.tsys01_pb2 import TSYS01
from jaiabot_sensors._proto.turner__c_fluor_pb2 import FluorCoefficients, TurnerCFluor

__all__ = [
    "AML",
    "TSYS01",
    "AtlasScientificOEMDO",
    "AtlasScientificOEMEC",
    "AtlasScientificOEMpH",
    "BlueRoboticsBar30",
    "CalibrationType",
    "CompensationType",
    "Configuration",
    "FluorCoefficients",
    "MCUCommand",
    "Metadata",
    "Sensor",
    "SensorData",
    "SensorInstance",
    "SensorRequest",
    "TurnerCFluor",
]
