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
"""

from jaiabot_sensors._version import __version__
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
    "UnknownSensor",
    "__version__",
    "load_config",
]
