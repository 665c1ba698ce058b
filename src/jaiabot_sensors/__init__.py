"""jaiabot-sensors: the host side of the JaiaBot BIO payload sensor board link.

The public face, one import away::

    from jaiabot_sensors import Processor, SensorLink, load_config

    config = load_config(None)                      # or a TOML path
    with SensorLink("/dev/bio-payload", settings=config.engine,
                    processor=Processor(config.processing)) as link:
        for item in link.items():                   # events and readings
            ...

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

if TYPE_CHECKING:
    from jaiabot_sensors.binding import SettingsError
    from jaiabot_sensors.config import Config, ConfigError, load_config
    from jaiabot_sensors.engine import (
        BOOTLOADER_CONFIRMATION,
        CommandRefused,
        Engine,
        EngineHealth,
        SensorHealth,
    )
    from jaiabot_sensors.events import (
        BoardReset,
        CommandSent,
        Event,
        FrameRejected,
        HostState,
        HostStateChanged,
        ResetCause,
        Sample,
        SensorAnnounced,
        SensorInfo,
        SensorState,
        SensorStateChanged,
        UnknownSensor,
    )
    from jaiabot_sensors.machines import ProtocolStateError
    from jaiabot_sensors.processing import ProcessingSettings, Processor, Reading
    from jaiabot_sensors.runtime import LinkFailure, LinkHealth, SensorLink
    from jaiabot_sensors.settings import (
        EngineSettings,
        FluorometerCoefficients,
        SensorKey,
        SensorSettings,
    )

#: Public name -> the module that defines it.
_EXPORTS: dict[str, str] = {
    "SettingsError": "jaiabot_sensors.binding",
    "Config": "jaiabot_sensors.config",
    "ConfigError": "jaiabot_sensors.config",
    "load_config": "jaiabot_sensors.config",
    "BOOTLOADER_CONFIRMATION": "jaiabot_sensors.engine",
    "CommandRefused": "jaiabot_sensors.engine",
    "Engine": "jaiabot_sensors.engine",
    "EngineHealth": "jaiabot_sensors.engine",
    "SensorHealth": "jaiabot_sensors.engine",
    "BoardReset": "jaiabot_sensors.events",
    "CommandSent": "jaiabot_sensors.events",
    "Event": "jaiabot_sensors.events",
    "FrameRejected": "jaiabot_sensors.events",
    "HostState": "jaiabot_sensors.events",
    "HostStateChanged": "jaiabot_sensors.events",
    "ResetCause": "jaiabot_sensors.events",
    "Sample": "jaiabot_sensors.events",
    "SensorAnnounced": "jaiabot_sensors.events",
    "SensorInfo": "jaiabot_sensors.events",
    "SensorState": "jaiabot_sensors.events",
    "SensorStateChanged": "jaiabot_sensors.events",
    "UnknownSensor": "jaiabot_sensors.events",
    "ProtocolStateError": "jaiabot_sensors.machines",
    "ProcessingSettings": "jaiabot_sensors.processing",
    "Processor": "jaiabot_sensors.processing",
    "Reading": "jaiabot_sensors.processing",
    "LinkFailure": "jaiabot_sensors.runtime",
    "LinkHealth": "jaiabot_sensors.runtime",
    "SensorLink": "jaiabot_sensors.runtime",
    "EngineSettings": "jaiabot_sensors.settings",
    "FluorometerCoefficients": "jaiabot_sensors.settings",
    "SensorKey": "jaiabot_sensors.settings",
    "SensorSettings": "jaiabot_sensors.settings",
}

__all__ = [
    "BOOTLOADER_CONFIRMATION",
    "BoardReset",
    "CommandRefused",
    "CommandSent",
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
    "LinkFailure",
    "LinkHealth",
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
    "UnknownSensor",
    "__version__",
    "load_config",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'jaiabot_sensors' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
