"""What the protocol engine reports: small, frozen, nouns.

Every event carries ``now``, the engine time (seconds, from whatever monotonic
clock the caller feeds in) at which it happened.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from jaiabot_sensors.messages import SensorData
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.wire import FrameError, MessageError

__all__ = [
    "BoardReset",
    "CommandSent",
    "Event",
    "FrameRejected",
    "HostState",
    "HostStateChanged",
    "ResetCause",
    "Sample",
    "SensorAnnounced",
    "SensorInfo",
    "SensorState",
    "SensorStateChanged",
    "UnknownSensor",
    "restarts_ticks",
]


class HostState(enum.Enum):
    """The link as the host sees it. See ``specs/protocol.md`` for the table."""

    #: No port (never opened, or lost).
    IDLE = "idle"
    #: Asking for metadata; nothing announced yet, or re-discovering.
    DISCOVERY = "discovery"
    #: Sensors announced; cfgs being sent; not every enabled sensor streams yet.
    CONFIGURING = "configuring"
    #: Every enabled, non-failed sensor streams.
    STREAMING = "streaming"
    #: A calibration is running: the board streams only the sensor under calibration.
    CALIBRATING = "calibrating"
    #: The board was sent to its ROM bootloader: nothing more is sent, ever.
    BOOTLOADER = "bootloader"


class SensorState(enum.Enum):
    """One (sensor, instance) as the host sees it."""

    #: Announced by the board; its cfg not sent yet.
    ANNOUNCED = "announced"
    #: cfg sent, waiting for the first sample.
    CONFIGURING = "configuring"
    #: Samples arrive.
    STREAMING = "streaming"
    #: Was streaming, but no sample for several periods; cfg being re-sent.
    STALE = "stale"
    #: The board reported ``init_failed``, or cfgs went unanswered; retried slowly.
    FAILED = "failed"
    #: Optional (the AML, or first announced after a calibration) and its
    #: first cfg brought no sample: "announced, no data"; nothing waits for it.
    SILENT = "silent"
    #: Stopped by the board for another sensor's calibration.
    STOPPED = "stopped"
    #: Announced, but disabled in the settings (e.g. the second fluorometer).
    DISABLED = "disabled"
    #: Not heard of since the board reset or the link went down.
    LOST = "lost"


@dataclass(frozen=True, slots=True)
class SensorInfo:
    """What the board said about a sensor in its latest announcement."""

    key: SensorKey
    payload_board_version: int | None
    init_failed: bool
    #: ``calibration.confirmation`` (EC, DO, pH), or None when absent.
    calibration_confirmation: int | None


@dataclass(frozen=True, slots=True)
class HostStateChanged:
    now: float
    old: HostState
    new: HostState
    reason: str


@dataclass(frozen=True, slots=True)
class SensorStateChanged:
    """``old`` is None when the sensor was first announced."""

    now: float
    key: SensorKey
    old: SensorState | None
    new: SensorState
    reason: str


@dataclass(frozen=True, slots=True)
class SensorAnnounced:
    """A metadata message. ``repeated`` when this key was already known."""

    now: float
    info: SensorInfo
    repeated: bool
    mcu_time_ms: int


@dataclass(frozen=True, slots=True)
class UnknownSensor:
    """The board announced or streamed a sensor type this schema does not know."""

    now: float
    value: int | None
    detail: str


@dataclass(frozen=True, slots=True)
class Sample:
    """One data message of a known sensor.

    ``data`` is the parsed ``SensorData``; treat it as read-only.
    ``mcu_time_ms`` is the board's tick (ms since it booted, 32-bit).
    """

    now: float
    key: SensorKey
    mcu_time_ms: int
    data: SensorData
    info: SensorInfo | None

    @property
    def field(self) -> str:
        """The name of the payload in ``data`` (``"oem_ec"``, ``"bar30"``, ...)."""
        return self.data.WhichOneof("data") or ""


@dataclass(frozen=True, slots=True)
class FrameRejected:
    """A frame (or stretch of bytes) that was dropped, and why."""

    now: float
    error: FrameError | MessageError


class ResetCause(enum.Enum):
    #: The tick fell (by more than ``reset_tolerance``).
    TICK_BACKWARDS = "tick_backwards"
    #: The tick went on, but less than the host's clock: the board restarted
    #: while silent (its boot time, ``now - tick``, moved later).
    TICK_RESTARTED = "tick_restarted"
    UNSOLICITED_METADATA = "unsolicited_metadata"


@dataclass(frozen=True, slots=True)
class BoardReset:
    """The board restarted (its tick went back, or it announced unasked)."""

    now: float
    cause: ResetCause
    last_tick_ms: int | None
    new_tick_ms: int


@dataclass(frozen=True, slots=True)
class CommandSent:
    """A frame left for the board. ``what`` names it (``"request_metadata"``, ``"cfg ..."``)."""

    now: float
    what: str
    size: int


Event = (
    HostStateChanged
    | SensorStateChanged
    | SensorAnnounced
    | UnknownSensor
    | Sample
    | FrameRejected
    | BoardReset
    | CommandSent
)


def restarts_ticks(event: Event) -> bool:
    """Whether the board's tick may start afresh here: its series must be restarted.

    A detected reset (:class:`BoardReset`), or the port opening: the engine
    starts its tick history afresh then, and the board may have rebooted
    while the port was away, unseen. What keeps series over the ticks (the
    Processor's QA, the merged record) restarts on it.
    """
    if isinstance(event, BoardReset):
        return True
    return isinstance(event, HostStateChanged) and event.old is HostState.IDLE
