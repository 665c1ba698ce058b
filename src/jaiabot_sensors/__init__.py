"""jaiabot-sensors: the host side of the JaiaBot BIO payload sensor board link.

The public face, one import away::

    from jaiabot_sensors import Processor, SensorLink, load_config

    config = load_config(None)                      # or a TOML path
    with SensorLink("/dev/bio-payload", settings=config.engine,
                    processor=Processor(config.processing)) as link:
        for item in link.items():                   # an Item: an Event or a Reading
            print(item.to_json())                   # every one has its JSON form

Layers, each usable on its own: :mod:`~jaiabot_sensors.wire` (framing, sans-I/O),
:class:`Engine` (the protocol, sans-I/O), :class:`Processor` (drivers, QA/QC),
:class:`SensorLink` (pyserial runtime), :class:`AsyncSensorLink` (the same on an
asyncio loop), :mod:`~jaiabot_sensors.sim` (the simulated board).

The names below are imported on first use (PEP 562): ``import jaiabot_sensors``
costs nothing, so the ``jaiabot-sensors`` command can catch a Ctrl-C that
comes while the heavy modules (numpy, gsw, protobuf) are still loading.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from jaiabot_sensors._version import __version__

# The public API is __all__. The imports below are its static face, for type
# checkers (at run time each name is imported on first use, __getattr__).
if TYPE_CHECKING:
    from jaiabot_sensors.aio import (
        AsyncSensorLink,
    )
    from jaiabot_sensors.binding import SettingsError
    from jaiabot_sensors.calibration_session import (
        CalibrationPrompts,
        CalibrationSession,
    )
    from jaiabot_sensors.config import (
        Config,
        ConfigError,
        load_config,
    )
    from jaiabot_sensors.engine import (
        BOOTLOADER_CONFIRMATION,
        CommandRefused,
        Engine,
        EngineHealth,
        SensorHealth,
    )
    from jaiabot_sensors.events import (
        BoardReset,
        CalibrationCommand,
        CfgCommand,
        Command,
        CommandSent,
        CompensationCommand,
        Event,
        FrameRejected,
        HostState,
        HostStateChanged,
        McuCommandSent,
        MetadataRequest,
        ResetCause,
        Sample,
        SensorAnnounced,
        SensorInfo,
        SensorState,
        SensorStateChanged,
        StopCalibration,
        UnknownSensor,
    )
    from jaiabot_sensors.fleet.hub import Hub, HubFailure
    from jaiabot_sensors.fleet.identity import Session
    from jaiabot_sensors.fleet.ledger import archive_status
    from jaiabot_sensors.fleet.outbox import (
        Outbox,
        OutboxError,
        OutboxLocked,
    )
    from jaiabot_sensors.fleet.publisher import (
        Publisher,
        PublisherFailure,
        PublisherHealth,
    )
    from jaiabot_sensors.fleet.settings import FleetSettings
    from jaiabot_sensors.jsonform import (
        JSON_VERSION,
    )
    from jaiabot_sensors.machines import (
        ProtocolStateError,
    )
    from jaiabot_sensors.processing import (
        ProcessingSettings,
        Processor,
        Reading,
    )
    from jaiabot_sensors.replay import (
        CaptureReplay,
    )
    from jaiabot_sensors.runtime import (
        Item,
        LinkFailure,
        LinkHealth,
        SensorLink,
    )
    from jaiabot_sensors.settings import (
        EngineSettings,
        FluorometerCoefficients,
        SensorKey,
        SensorSettings,
    )

__all__ = [
    "BOOTLOADER_CONFIRMATION",
    "JSON_VERSION",
    "AsyncSensorLink",
    "BoardReset",
    "CalibrationCommand",
    "CalibrationPrompts",
    "CalibrationSession",
    "CaptureReplay",
    "CfgCommand",
    "Command",
    "CommandRefused",
    "CommandSent",
    "CompensationCommand",
    "Config",
    "ConfigError",
    "Engine",
    "EngineHealth",
    "EngineSettings",
    "Event",
    "FleetSettings",
    "FluorometerCoefficients",
    "FrameRejected",
    "HostState",
    "HostStateChanged",
    "Hub",
    "HubFailure",
    "Item",
    "LinkFailure",
    "LinkHealth",
    "McuCommandSent",
    "MetadataRequest",
    "Outbox",
    "OutboxError",
    "OutboxLocked",
    "ProcessingSettings",
    "Processor",
    "ProtocolStateError",
    "Publisher",
    "PublisherFailure",
    "PublisherHealth",
    "Reading",
    "ResetCause",
    "Sample",
    "SensorAnnounced",
    "SensorHealth",
    "SensorInfo",
    "SensorKey",
    "SensorLink",
    "SensorSettings",
    "SensorState",
    "SensorStateChanged",
    "Session",
    "SettingsError",
    "StopCalibration",
    "UnknownSensor",
    "__version__",
    "archive_status",
    "load_config",
]

#: Public name -> the module that defines it, looked up on first use: a
#: name costs only its own module's imports (SensorLink loads no drivers,
#: numpy or gsw). ``tests/test_api.py`` checks it against the imports above.
_EXPORTS: dict[str, str] = {
    "AsyncSensorLink": "jaiabot_sensors.aio",
    "BOOTLOADER_CONFIRMATION": "jaiabot_sensors.engine",
    "BoardReset": "jaiabot_sensors.events",
    "CalibrationCommand": "jaiabot_sensors.events",
    "CalibrationPrompts": "jaiabot_sensors.calibration_session",
    "CalibrationSession": "jaiabot_sensors.calibration_session",
    "CaptureReplay": "jaiabot_sensors.replay",
    "CfgCommand": "jaiabot_sensors.events",
    "Command": "jaiabot_sensors.events",
    "CommandRefused": "jaiabot_sensors.engine",
    "CommandSent": "jaiabot_sensors.events",
    "CompensationCommand": "jaiabot_sensors.events",
    "Config": "jaiabot_sensors.config",
    "ConfigError": "jaiabot_sensors.config",
    "Engine": "jaiabot_sensors.engine",
    "EngineHealth": "jaiabot_sensors.engine",
    "EngineSettings": "jaiabot_sensors.settings",
    "Event": "jaiabot_sensors.events",
    "FleetSettings": "jaiabot_sensors.fleet.settings",
    "FluorometerCoefficients": "jaiabot_sensors.settings",
    "FrameRejected": "jaiabot_sensors.events",
    "HostState": "jaiabot_sensors.events",
    "HostStateChanged": "jaiabot_sensors.events",
    "Hub": "jaiabot_sensors.fleet.hub",
    "HubFailure": "jaiabot_sensors.fleet.hub",
    "Item": "jaiabot_sensors.runtime",
    "JSON_VERSION": "jaiabot_sensors.jsonform",
    "LinkFailure": "jaiabot_sensors.runtime",
    "LinkHealth": "jaiabot_sensors.runtime",
    "McuCommandSent": "jaiabot_sensors.events",
    "MetadataRequest": "jaiabot_sensors.events",
    "Outbox": "jaiabot_sensors.fleet.outbox",
    "OutboxError": "jaiabot_sensors.fleet.outbox",
    "OutboxLocked": "jaiabot_sensors.fleet.outbox",
    "ProcessingSettings": "jaiabot_sensors.processing",
    "Processor": "jaiabot_sensors.processing",
    "ProtocolStateError": "jaiabot_sensors.machines",
    "Publisher": "jaiabot_sensors.fleet.publisher",
    "PublisherFailure": "jaiabot_sensors.fleet.publisher",
    "PublisherHealth": "jaiabot_sensors.fleet.publisher",
    "Reading": "jaiabot_sensors.processing",
    "ResetCause": "jaiabot_sensors.events",
    "Sample": "jaiabot_sensors.events",
    "SensorAnnounced": "jaiabot_sensors.events",
    "SensorHealth": "jaiabot_sensors.engine",
    "SensorInfo": "jaiabot_sensors.events",
    "SensorKey": "jaiabot_sensors.settings",
    "SensorLink": "jaiabot_sensors.runtime",
    "SensorSettings": "jaiabot_sensors.settings",
    "SensorState": "jaiabot_sensors.events",
    "SensorStateChanged": "jaiabot_sensors.events",
    "Session": "jaiabot_sensors.fleet.identity",
    "SettingsError": "jaiabot_sensors.binding",
    "StopCalibration": "jaiabot_sensors.events",
    "UnknownSensor": "jaiabot_sensors.events",
    "archive_status": "jaiabot_sensors.fleet.ledger",
    "load_config": "jaiabot_sensors.config",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is not None:
        found = getattr(importlib.import_module(module), name)
        globals()[name] = found
        return found
    raise AttributeError(f"module 'jaiabot_sensors' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
