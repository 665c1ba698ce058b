"""The protocol engine: discovery, configuration, streaming and recovery. Sans-I/O.

:class:`Engine` composes parts, each in its own module and named for what it owns:

- :mod:`.core`: :class:`Engine`, its inputs and commands, and the one list of timers;
- :mod:`.host`: the host machine (the link's state) and its events;
- :mod:`.intake`: what the board says, taken in; its version, its resets;
- :mod:`.sensors`: the announced sensors, their machine, their timers;
- :mod:`.sensor_record`: one sensor's record (cfgs, samples, rate and losses, fresh start);
- :mod:`.discovery`: asking what the board has, the refresh, the solicit window;
- :mod:`.scheduler`: what is sent next, the board's pacing, the bytes out;
- :mod:`.sent`: what each request changes once it has left;
- :mod:`.commands`: the caller's commands, and what is refused;
- :mod:`.clock`: the board's boot time, tick wraps and resets, the host's gaps;
- :mod:`.session`: one board session and the "left calibrating" diagnosis;
- :mod:`.health`: the counters and the health snapshot;
- :mod:`.timers`: a timer (due time, action), and running the due ones.

Every state changes only through the two tables of :mod:`jaiabot_sensors.machines`.
"""

from __future__ import annotations

from .clock import FULL_READ
from .commands import BOOTLOADER_CONFIRMATION, CommandRefused
from .core import Engine
from .health import EngineHealth, SensorHealth

__all__ = [
    "BOOTLOADER_CONFIRMATION",
    "FULL_READ",
    "CommandRefused",
    "Engine",
    "EngineHealth",
    "SensorHealth",
]
