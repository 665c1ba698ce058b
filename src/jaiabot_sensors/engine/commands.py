"""Commands a caller asks for: what the engine refuses, and the requests it builds."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from jaiabot_sensors import catalog
from jaiabot_sensors.messages import CalibrationType, SensorRequest

__all__ = [
    "BOOTLOADER_CONFIRMATION",
    "START_TARGETS",
    "STOP",
    "Command",
    "CommandRefused",
    "bootloader_request",
    "calibration_request",
    "check_version",
    "compensation_request",
    "enum_name",
]

#: What :meth:`Engine.enter_bootloader` must be given: the command erases the
#: board's application (§4.9), so it is never sent by accident.
BOOTLOADER_CONFIRMATION: Final = "erase-application"

#: Firmware versions that use CalibrationType numbering C and know CompensationType.
_MIN_COMMAND_VERSION = 4

_CT = CalibrationType
#: The sensor type each START_x calibrates (the board stops every other, §4.8).
START_TARGETS: Final[dict[int, int]] = {
    _CT.Value("START_EC_CALIBRATION"): catalog.OEM_EC.sensor,
    _CT.Value("START_DO_CALIBRATION"): catalog.OEM_DO.sensor,
    _CT.Value("START_PH_CALIBRATION"): catalog.OEM_PH.sensor,
}
STOP: Final = _CT.Value("STOP_CALIBRATION")


class CommandRefused(RuntimeError):
    """A command the engine will not send, and why (local misuse, not corruption)."""


@dataclass(slots=True)
class Command:
    """A request a caller asked for, and how the engine names it."""

    request: SensorRequest
    what: str


def calibration_request(name: str, calibration_type: int, value: float | None) -> Command:
    """The calibration command ``name`` (numbering C, §1.1, §4.8; see :func:`enum_name`).

    Raises:
        CommandRefused: a non-finite value.
    """
    req = SensorRequest(calibration_type=calibration_type)  # type: ignore[arg-type]
    if value is not None:
        if not math.isfinite(value):
            raise CommandRefused(f"{name}: calibration_value must be finite, got {value}")
        req.calibration_value = value
    return Command(req, f"calibration {name}" + (f" {value}" if value is not None else ""))


def compensation_request(name: str, compensation_type: int, value: float) -> Command:
    """The compensation command ``name`` (§4.8; see :func:`enum_name`).

    Raises:
        CommandRefused: a value that is not finite and >= 0 (the board casts
            value x 100 to an unsigned register, §4.8).
    """
    if not math.isfinite(value) or value < 0:
        raise CommandRefused(f"{name}: value must be finite and >= 0, got {value}")
    req = SensorRequest(compensation_type=compensation_type)  # type: ignore[arg-type]
    req.compensation_value = value
    return Command(req, f"compensation {name} {value}")


def bootloader_request(confirm: str) -> Command:
    """ENTER_BOOTLOADER_MODE, given the confirmation that it erases the application (§4.9).

    Raises:
        CommandRefused: without :data:`BOOTLOADER_CONFIRMATION`.
    """
    if confirm != BOOTLOADER_CONFIRMATION:
        raise CommandRefused(
            f"enter_bootloader erases the board's application; pass "
            f"confirm={BOOTLOADER_CONFIRMATION!r} to mean it"
        )
    return Command(
        SensorRequest(mcu_command="ENTER_BOOTLOADER_MODE"), "mcu_command ENTER_BOOTLOADER_MODE"
    )


def check_version(version: int | None, what: str) -> None:
    """Refuse a command the board's firmware ``version`` would misread.

    Raises:
        CommandRefused: the version is unknown, or older than 4 (other
            numberings run the wrong calibration, §6.2 #11).
    """
    if version is None:
        raise CommandRefused(
            f"{what}: the board's firmware version is unknown (no announcement yet); "
            "calibration numbering differs between versions, so nothing is sent"
        )
    if version < _MIN_COMMAND_VERSION:
        raise CommandRefused(
            f"{what}: board firmware version {version} uses another CalibrationType "
            f"numbering; commands need version >= {_MIN_COMMAND_VERSION}"
        )


def enum_name(enum_type: object, value: int, what: str) -> str:
    """The name of ``value`` in the protobuf enum ``enum_type``.

    Raises:
        CommandRefused: not a value of the enum.
    """
    try:
        name: str = enum_type.Name(value)  # type: ignore[attr-defined]
    except ValueError:
        raise CommandRefused(f"{what} {value} is not a known value") from None
    return name
