"""What the protocol engine reports: small, frozen, nouns.

Every event carries ``now``, the engine time (seconds, from whatever monotonic
clock the caller feeds in) at which it happened.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

from jaiabot_sensors.jsonform import JSON_VERSION
from jaiabot_sensors.messages import (
    CalibrationType,
    CompensationType,
    MCUCommand,
    SensorData,
    SensorRequest,
)
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.wire import FrameError, MessageError

__all__ = [
    "BoardReset",
    "CalibrationCommand",
    "CfgCommand",
    "Command",
    "CommandSent",
    "CompensationCommand",
    "Event",
    "FrameRejected",
    "HostState",
    "HostStateChanged",
    "McuCommandSent",
    "MetadataRequest",
    "ResetCause",
    "Sample",
    "SensorAnnounced",
    "SensorInfo",
    "SensorState",
    "SensorStateChanged",
    "StopCalibration",
    "UnknownSensor",
    "command_of",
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

    def to_json(self) -> dict[str, Any]:
        """``specs/json.md`` §3.1."""
        return {
            "event": "host_state",
            "v": JSON_VERSION,
            "t": self.now,
            "old": self.old.value,
            "new": self.new.value,
            "reason": self.reason,
        }


@dataclass(frozen=True, slots=True)
class SensorStateChanged:
    """``old`` is None when the sensor was first announced."""

    now: float
    key: SensorKey
    old: SensorState | None
    new: SensorState
    reason: str

    def to_json(self) -> dict[str, Any]:
        """``specs/json.md`` §3.2."""
        return {
            "event": "sensor_state",
            "v": JSON_VERSION,
            "t": self.now,
            "sensor": self.key.name,
            "instance": self.key.instance,
            "old": self.old.value if self.old else None,
            "new": self.new.value,
            "reason": self.reason,
        }


@dataclass(frozen=True, slots=True)
class SensorAnnounced:
    """A metadata message. ``repeated`` when this key was already known."""

    now: float
    info: SensorInfo
    repeated: bool
    mcu_time_ms: int

    def to_json(self) -> dict[str, Any]:
        """``specs/json.md`` §3.3."""
        return {
            "event": "metadata",
            "v": JSON_VERSION,
            "t": self.now,
            "sensor": self.info.key.name,
            "instance": self.info.key.instance,
            "repeated": self.repeated,
            "payload_board_version": self.info.payload_board_version,
            "init_failed": self.info.init_failed,
            "calibration_confirmation": self.info.calibration_confirmation,
            "mcu_time_ms": self.mcu_time_ms,
        }


@dataclass(frozen=True, slots=True)
class UnknownSensor:
    """The board announced or streamed a sensor type this schema does not know."""

    now: float
    value: int | None
    detail: str

    def to_json(self) -> dict[str, Any]:
        """``specs/json.md`` §3.4."""
        return {
            "event": "unknown_sensor",
            "v": JSON_VERSION,
            "t": self.now,
            "value": self.value,
            "detail": self.detail,
        }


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

    def to_json(self) -> dict[str, Any]:
        """``specs/json.md`` §3.5: which sample, not its values (its reading has them)."""
        return {
            "event": "sample",
            "v": JSON_VERSION,
            "t": self.now,
            "sensor": self.key.name,
            "instance": self.key.instance,
            "mcu_time_ms": self.mcu_time_ms,
            "field": self.field,
        }


@dataclass(frozen=True, slots=True)
class FrameRejected:
    """A frame (or stretch of bytes) that was dropped, and why."""

    now: float
    error: FrameError | MessageError

    def to_json(self) -> dict[str, Any]:
        """``specs/json.md`` §3.6."""
        err = self.error
        detail = err.detail if isinstance(err, MessageError) else None
        return {
            "event": "frame_rejected",
            "v": JSON_VERSION,
            "t": self.now,
            "kind": err.kind.value,
            "detail": detail or f"{getattr(err, 'dropped', 0)} bytes",
        }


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

    def to_json(self) -> dict[str, Any]:
        """``specs/json.md`` §3.7."""
        return {
            "event": "board_reset",
            "v": JSON_VERSION,
            "t": self.now,
            "cause": self.cause.value,
            "last_tick_ms": self.last_tick_ms,
            "new_tick_ms": self.new_tick_ms,
        }


# ------------------------------------------------------------------ commands
# What a request frame asks of the board, as a value to match on: a consumer
# waiting for "its" calibration step to leave compares types and enum
# numbers, never the text of ``CommandSent.what`` (which is for people).


@dataclass(frozen=True, slots=True)
class MetadataRequest:
    """``request_metadata``: the board answers with one announcement per sensor."""


@dataclass(frozen=True, slots=True)
class CfgCommand:
    """A sensor's cfg: its sample rate (and, for a C-FLUOR, its coefficients)."""

    key: SensorKey
    sample_freq: float


@dataclass(frozen=True, slots=True)
class CalibrationCommand:
    """A calibration step other than STOP (``CalibrationType`` numbering C, §1.1)."""

    calibration_type: int
    value: float | None

    @property
    def name(self) -> str:
        return CalibrationType.Name(self.calibration_type)


@dataclass(frozen=True, slots=True)
class StopCalibration:
    """STOP_CALIBRATION: every sensor of the board streams again (§4.8)."""


@dataclass(frozen=True, slots=True)
class CompensationCommand:
    """A compensation register of an Atlas chip (§4.8); the board sends no reply."""

    compensation_type: int
    value: float

    @property
    def name(self) -> str:
        return CompensationType.Name(self.compensation_type)


@dataclass(frozen=True, slots=True)
class McuCommandSent:
    """An ``mcu_command`` (ENTER_BOOTLOADER_MODE, §4.9)."""

    mcu_command: int

    @property
    def name(self) -> str:
        return MCUCommand.Name(self.mcu_command)


Command = (
    MetadataRequest
    | CfgCommand
    | CalibrationCommand
    | StopCalibration
    | CompensationCommand
    | McuCommandSent
)

_STOP_CALIBRATION = CalibrationType.Value("STOP_CALIBRATION")


def command_of(request: SensorRequest) -> Command:
    """What ``request`` asks (the engine sends one of these per frame).

    Raises:
        ValueError: a request that asks nothing (no field of a command set).
    """
    if request.request_metadata:
        return MetadataRequest()
    if request.HasField("cfg"):
        cfg = request.cfg
        instance = cfg.instance if cfg.HasField("instance") else 1
        return CfgCommand(SensorKey(cfg.sensor, instance), cfg.sample_freq)
    if request.HasField("calibration_type"):
        if request.calibration_type == _STOP_CALIBRATION:
            return StopCalibration()
        value = request.calibration_value if request.HasField("calibration_value") else None
        return CalibrationCommand(request.calibration_type, value)
    if request.HasField("compensation_type"):
        return CompensationCommand(request.compensation_type, request.compensation_value)
    if request.HasField("mcu_command"):
        return McuCommandSent(request.mcu_command)
    raise ValueError("a request that asks nothing")


@dataclass(frozen=True, slots=True)
class CommandSent:
    """A frame left for the board: ``command`` is what it asks; ``what`` says
    it for people and logs (``"request_metadata"``, ``"cfg ..."``)."""

    now: float
    what: str
    size: int
    command: Command

    def to_json(self) -> dict[str, Any]:
        """``specs/json.md`` §3.8."""
        return {
            "event": "request",
            "v": JSON_VERSION,
            "t": self.now,
            "what": self.what,
            "size": self.size,
        }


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


def restarts_ticks(event: object) -> bool:
    """Whether the board's tick may start afresh here: its series must be restarted.

    A detected reset (:class:`BoardReset`), or the port opening: the engine
    starts its tick history afresh then, and the board may have rebooted
    while the port was away, unseen. What keeps series over the ticks (the
    Processor's QA, the merged record) restarts on it.
    """
    if isinstance(event, BoardReset):
        return True
    return isinstance(event, HostStateChanged) and event.old is HostState.IDLE
