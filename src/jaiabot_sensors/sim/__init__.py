"""A simulated BIO payload board: the firmware of specs/reference.md §4, sans I/O.

:class:`SimulatedBoard` is the pure model (bytes and time in, bytes out);
:class:`PtyBoard` runs one on a real pseudo-terminal so that pyserial, or any
program, can open it like the real ``/dev/bio-payload``.
"""

from jaiabot_sensors.sim.board import (
    QUEUE_FULL_TEXT,
    FaultConfig,
    FaultKind,
    FluorometerCfg,
    Profile,
    RejectKind,
    SimConfig,
    SimStats,
    SimulatedBoard,
)
from jaiabot_sensors.sim.pty import PtyBoard
from jaiabot_sensors.sim.states import TRANSITIONS, McuState, Trigger
from jaiabot_sensors.sim.values import CONSTANT_VALUES, Scenario

__all__ = [
    "CONSTANT_VALUES",
    "QUEUE_FULL_TEXT",
    "TRANSITIONS",
    "FaultConfig",
    "FaultKind",
    "FluorometerCfg",
    "McuState",
    "Profile",
    "PtyBoard",
    "RejectKind",
    "Scenario",
    "SimConfig",
    "SimStats",
    "SimulatedBoard",
    "Trigger",
]
