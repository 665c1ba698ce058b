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
:class:`SensorLink` (pyserial runtime), :mod:`~jaiabot_sensors.sim` (the
simulated board).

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
    "FluorometerCoefficients",
    "FrameRejected",
    "HostState",
    "HostStateChanged",
    "Item",
    "LinkFailure",
    "LinkHealth",
    "McuCommandSent",
    "MetadataRequest",
    "ProcessingSettings",
    "Processor",
    "ProtocolStateError",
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
    "SettingsError",
    "StopCalibration",
    "UnknownSensor",
    "__version__",
    "load_config",
]

#: Where __getattr__ looks for a public name, in import order: each module
#: before those that import from it, so the first that has a name defines it
#: (a test checks each name against the imports above).
_MODULES = (
    "jaiabot_sensors.binding",
    "jaiabot_sensors.settings",
    "jaiabot_sensors.jsonform",
    "jaiabot_sensors.events",
    "jaiabot_sensors.machines",
    "jaiabot_sensors.engine",
    "jaiabot_sensors.processing",
    "jaiabot_sensors.runtime",
    "jaiabot_sensors.config",
    "jaiabot_sensors.calibration_session",
    "jaiabot_sensors.replay",
)


def __getattr__(name: str) -> Any:
    if name in __all__:
        for module in _MODULES:
            found = getattr(importlib.import_module(module), name, _MISSING)
            if found is not _MISSING:
                globals()[name] = found
                return found
    raise AttributeError(f"module 'jaiabot_sensors' has no attribute {name!r}")


_MISSING = object()


def __dir__() -> list[str]:
    return sorted(__all__)
