"""What a driver is, and the helpers every driver uses.

A driver is pure: it takes one :class:`~jaiabot_sensors.events.Sample`, the
host time, the latest readings of other sensors (by key; it reads only the
ones it depends on), the settings and, from the
:class:`~jaiabot_sensors.processing.Processor`, the sensor's QA (an
:data:`Annotate`: its Hampel windows and QARTOD series), and returns a new
frozen reading, built once with all its flags and QC by :func:`build`. It
keeps no state of its own and raises for no input value, finite or not.

Adding a sensor type is adding one module that defines its reading class and
a ``DRIVER``, and listing that module in :mod:`.registry`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from google.protobuf.message import Message

from jaiabot_sensors.events import Sample
from jaiabot_sensors.processing.flags import (
    ABSENT,
    INIT_FAILED,
    MISSING_INPUT,
    NONFINITE,
    OUT_OF_RANGE,
    OUTLIER,
    PAYLOAD_MISMATCH,
    STALE_INPUT,
    SUSPECT_INPUT,
    UNANNOUNCED,
)
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import ProcessingSettings
from jaiabot_sensors.settings import SensorKey

__all__ = ["Annotate", "Driver", "Inputs", "begin", "build", "lookup", "meta", "raw"]

R = TypeVar("R", bound=Reading)

#: The latest reading of each sensor, by key.
Inputs = Mapping[SensorKey, Reading]

#: A sensor's QA, applied once its values are known and before its reading is
#: built: ``(mcu_time_ms, values) -> (extra flags, qc)``, where ``values`` are
#: the value fields the driver gives :func:`build` (a field not given is None)
#: and ``qc`` is the reading's QARTOD flags or None (the Processor's Hampel
#: outlier flags and :class:`~jaiabot_sensors.science.reading_qc.ReadingQc`).
Annotate = Callable[
    [int, Mapping[str, Any]], tuple[tuple[str, ...], Mapping[str, Mapping[str, int]] | None]
]


def _no_dependencies(settings: ProcessingSettings) -> tuple[SensorKey, ...]:
    return ()


@dataclass(frozen=True, slots=True)
class Driver(Generic[R]):
    """One sensor type's driver.

    Attributes:
        sensor: the ``Sensor`` enum value it handles.
        payload: the ``SensorData`` oneof field it reads (``"oem_ec"``, ...).
        reading_type: the reading class it returns.
        process: ``(sample, host_time, inputs, settings, qa=None) -> reading``;
            ``qa`` (an :data:`Annotate`) is passed on to :func:`build`.
        depends_on: the keys of the sensors whose readings it reads, under
            the given settings.
    """

    sensor: int
    payload: str
    reading_type: type[R]
    process: Callable[[Sample, float, Inputs, ProcessingSettings, Annotate | None], R]
    depends_on: Callable[[ProcessingSettings], tuple[SensorKey, ...]] = _no_dependencies


def begin(sample: Sample, payload: str) -> tuple[list[str], int | None, int | None]:
    """The reading-wide flags of ``sample``, its firmware version and confirmation.

    Flags: ``unannounced`` or ``init_failed`` from the sensor's announcement;
    ``payload_mismatch`` when the payload is another sensor's (the driver
    then reads an empty message, so every raw field is absent).
    """
    flags: list[str] = []
    info = sample.info
    if info is None:
        flags.append(UNANNOUNCED)
        version = confirmation = None
    else:
        if info.init_failed:
            flags.append(INIT_FAILED)
        version = info.payload_board_version
        confirmation = info.calibration_confirmation
    # HasField of a oneof member is WhichOneof's answer for it, in a third of the time.
    if not sample.data.HasField(payload):
        flags.append(PAYLOAD_MISMATCH)
    return flags, version, confirmation


def meta(sample: Sample, host_time: float) -> dict[str, Any]:
    """The metadata keyword arguments of a reading."""
    info = sample.info
    return {
        "key": sample.key,
        "mcu_time_ms": sample.mcu_time_ms,
        "host_time": host_time,
        "firmware_version": None if info is None else info.payload_board_version,
        "calibration_confirmation": None if info is None else info.calibration_confirmation,
    }


def raw(msg: Message, name: str, flags: list[str]) -> float | None:
    """A raw field as the board sent it, or None (flagged ``absent``) if unset."""
    if msg.HasField(name):
        v: float = getattr(msg, name)
        return v
    flags.append(f"{ABSENT}:{name}")
    return None


def finite(v: float | None) -> bool:
    return v is not None and math.isfinite(v)


def lookup(
    inputs: Inputs,
    key: SensorKey,
    name: str,
    host_time: float,
    settings: ProcessingSettings,
) -> tuple[float | None, str | None]:
    """One input value from the latest reading of ``key``.

    Returns ``(value, None)`` for a fresh, finite value; ``(value,
    "suspect_input")`` if its own reading flagged it out of range or
    outlier (still used); ``(None, "missing_input")`` with no reading or no
    finite value; ``(None, "stale_input")`` when the reading's host time is
    more than ``settings.stale_age`` away from ``host_time``.
    """
    r = inputs.get(key)
    if r is None:
        return None, MISSING_INPUT
    v = getattr(r, name, None)
    if not isinstance(v, float) or not math.isfinite(v):
        return None, MISSING_INPUT
    # Either way: the host clock is wall time, which a Pi without an RTC
    # steps at boot when NTP syncs; a reading "from the future" is no fresher.
    if abs(host_time - r.host_time) > settings.stale_age:
        return None, STALE_INPUT
    f = r.flags
    if f and (f"{OUTLIER}:{name}" in f or f"{OUT_OF_RANGE}:{name}" in f):
        return v, SUSPECT_INPUT
    return v, None


def build(
    reading_type: type[R],
    payload: str,
    sample: Sample,
    host_time: float,
    /,
    *,
    flags: list[str],
    settings: ProcessingSettings,
    qa: Annotate | None = None,
    **values: Any,
) -> R:
    """The reading a driver returns, built once with every flag it carries.

    ``values`` are the value fields (a field not given keeps its default,
    None); ``flags`` the driver's own, in its order. The reading's flags are
    :func:`begin`'s (``payload`` is the sensor's payload field), then the
    driver's, then ``nonfinite`` or ``out_of_range`` for each checked
    quantity outside its range (``settings.checks``), then those of ``qa``,
    which also gives the reading its ``qc`` (None without ``qa``).
    """
    head, version, confirmation = begin(sample, payload)
    head += flags
    for name, lo, hi in settings.checks(reading_type, sample.key.sensor):
        v = values.get(name)
        if v is None or lo <= v <= hi:  # NaN and infinities fail the comparison
            continue
        head.append(f"{OUT_OF_RANGE if math.isfinite(v) else NONFINITE}:{name}")
    qc = None
    if qa is not None:
        extra, qc = qa(sample.mcu_time_ms, values)
        head += extra
    return reading_type(
        key=sample.key,
        mcu_time_ms=sample.mcu_time_ms,
        host_time=host_time,
        firmware_version=version,
        calibration_confirmation=confirmation,
        flags=tuple(head),
        qc=qc,
        **values,
    )
