"""What a driver is, and the helpers every driver uses.

A driver is pure: it takes one :class:`~jaiabot_sensors.events.Sample`, the
host time, the latest readings of other sensors (by key; it reads only the
ones it depends on), the settings and, from the
:class:`~jaiabot_sensors.processing.Processor`, the sensor's QA (an
:data:`Annotate`: its Hampel windows and QARTOD series), and returns a new
frozen reading, built once with all its flags and QC by :func:`build`. It
keeps no state of its own and raises for no input value, finite or not.

What a type's payload carries, its units and its range limits are the
catalog's (:mod:`jaiabot_sensors.catalog`): the :class:`Driver` reads every
value the entry says is sent as is, and a driver module adds only what it
derives. Adding a sensor type is its catalog entry plus one module that
defines its reading class and a ``DRIVER``; the entry names the module.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from google.protobuf.message import Message

from jaiabot_sensors.catalog import SensorKey, SensorType
from jaiabot_sensors.events import Sample
from jaiabot_sensors.processing.flags import (
    ABSENT,
    INIT_FAILED,
    NONFINITE,
    OUT_OF_RANGE,
    PAYLOAD_MISMATCH,
    UNANNOUNCED,
)
from jaiabot_sensors.processing.inputs import lookup
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.settings import ProcessingSettings

__all__ = [
    "Annotate",
    "Decoding",
    "Derive",
    "Driver",
    "Inputs",
    "begin",
    "build",
    "lookup",
    "meta",
    "raw",
]

R = TypeVar("R", bound=Reading)

#: The latest reading of each sensor, by key.
Inputs = Mapping[SensorKey, Reading]

#: A sensor's QA, applied once its values are known and before its reading is
#: built: ``(mcu_time_ms, values) -> (extra flags, qc)``, where ``values`` are
#: the value fields the driver gives :func:`build` (a field not given is None)
#: and ``qc`` is the reading's QARTOD flags or None (the Processor's Hampel
#: outlier flags and :class:`~jaiabot_sensors.qc.reading_qc.ReadingQc`).
Annotate = Callable[
    [int, Mapping[str, Any]], tuple[tuple[str, ...], Mapping[str, Mapping[str, int]] | None]
]


class Decoding:
    """One sample on its way to a reading, as a :data:`Derive` sees it.

    Attributes:
        values: the reading's value fields so far (those sent as is); a
            driver adds its derived ones (and any it reads by its own rule).
        msg: the sample's payload message.
        flags: the reading's flags so far; a driver appends its own.
        sample, host_time, inputs, settings: as :meth:`Driver.process` got them.
    """

    __slots__ = ("flags", "host_time", "inputs", "msg", "sample", "settings", "values")

    def __init__(  # noqa: PLR0917 (made once a sample: positional is cheaper)
        self,
        values: dict[str, Any],
        msg: Any,
        flags: list[str],
        sample: Sample,
        host_time: float,
        inputs: Inputs,
        settings: ProcessingSettings,
    ) -> None:
        self.values = values
        self.msg = msg
        self.flags = flags
        self.sample = sample
        self.host_time = host_time
        self.inputs = inputs
        self.settings = settings

    def lookup(self, key: SensorKey, name: str) -> tuple[float | None, str | None]:
        """:func:`~.inputs.lookup` of one input of this sample (fresh within ``stale_age``)."""
        return lookup(self.inputs, key, name, self.sample.mcu_time_ms, self.settings.stale_age)


#: What a driver adds to the values sent as is.
Derive = Callable[[Decoding], None]


def _no_dependencies(settings: ProcessingSettings) -> tuple[SensorKey, ...]:
    return ()


@dataclass(frozen=True, slots=True)
class Driver(Generic[R]):
    """One sensor type's driver.

    Attributes:
        sensor_type: its catalog entry (enum value, payload field, fields).
        reading_type: the reading class it returns.
        derive: what it computes beyond the values sent as is (a
            :data:`Derive`), or None for a type passed through.
        depends_on: the keys of the sensors whose readings it reads, under
            the given settings.
    """

    sensor_type: SensorType
    reading_type: type[R]
    derive: Derive | None = None
    depends_on: Callable[[ProcessingSettings], tuple[SensorKey, ...]] = _no_dependencies
    _payload: str = field(init=False, repr=False, compare=False)
    _wire: tuple[tuple[str, str], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.sensor_type.payload is None:
            raise ValueError(f"{self.sensor_type.name} has no payload to process")
        object.__setattr__(self, "_payload", self.sensor_type.payload)
        object.__setattr__(self, "_wire", self.sensor_type.wire_fields)

    @property
    def sensor(self) -> int:
        """The ``Sensor`` enum value it handles."""
        return self.sensor_type.sensor

    @property
    def payload(self) -> str:
        """The ``SensorData`` oneof field it reads."""
        return self._payload

    def process(
        self,
        sample: Sample,
        host_time: float,
        inputs: Inputs,
        settings: ProcessingSettings,
        qa: Annotate | None = None,
    ) -> R:
        """The reading of one sample; ``qa`` (an :data:`Annotate`) is passed on to :func:`build`."""
        flags: list[str] = []
        payload = self._payload
        msg = getattr(sample.data, payload)
        values: dict[str, Any] = {}
        for name, wire in self._wire:
            values[name] = raw(msg, wire, flags)
        if self.derive is not None:
            self.derive(Decoding(values, msg, flags, sample, host_time, inputs, settings))
        return build(
            self.reading_type,
            payload,
            sample,
            host_time,
            flags=flags,
            settings=settings,
            qa=qa,
            values=values,
        )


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
    values: dict[str, Any],
) -> R:
    """The reading a driver returns, built once with every flag it carries.

    ``values`` are the value fields by name (a field not given keeps its
    default, None); ``flags`` the driver's own, in its order. The reading's flags are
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
