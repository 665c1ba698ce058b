"""What a driver is, and the helpers every driver uses.

A driver is pure: it takes one :class:`~jaiabot_sensors.events.Sample`, the
host time, the latest readings of other sensors (by key; it reads only the
ones it depends on) and the settings, and returns a new frozen reading (a
new object every call: the pipeline completes its flags before anyone sees
it). It
keeps no state (the :class:`~jaiabot_sensors.processing.Processor` holds the
latest readings and the Hampel windows) and raises for no input value,
finite or not.

Adding a sensor type is adding one module that defines its reading class and
a ``DRIVER``, and listing that module in :mod:`.registry`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass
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

__all__ = ["Driver", "Inputs", "begin", "builder", "finish", "lookup", "meta", "raw"]

R = TypeVar("R", bound=Reading)

#: The latest reading of each sensor, by key.
Inputs = Mapping[SensorKey, Reading]


def _no_dependencies(settings: ProcessingSettings) -> tuple[SensorKey, ...]:
    return ()


@dataclass(frozen=True, slots=True)
class Driver(Generic[R]):
    """One sensor type's driver.

    Attributes:
        sensor: the ``Sensor`` enum value it handles.
        payload: the ``SensorData`` oneof field it reads (``"oem_ec"``, ...).
        reading_type: the reading class it returns.
        process: ``(sample, host_time, inputs, settings) -> reading``.
        depends_on: the keys of the sensors whose readings it reads, under
            the given settings.
    """

    sensor: int
    payload: str
    reading_type: type[R]
    process: Callable[[Sample, float, Inputs, ProcessingSettings], R]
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


def finish(reading: R, flags: list[str], settings: ProcessingSettings) -> R:
    """Add the non-finite and range flags of the checked quantities; seal the flags.

    The reading was just built by its driver and has not been seen by
    anyone, so its ``flags`` are set in place (a frozen dataclass's own
    ``__init__`` does the same) instead of building a second object.
    """
    for name, lo, hi in settings.checks(type(reading), reading.key.sensor):
        v = getattr(reading, name)
        if v is None or lo <= v <= hi:  # NaN and infinities fail the comparison
            continue
        flags.append(f"{NONFINITE if not math.isfinite(v) else OUT_OF_RANGE}:{name}")
    if flags:
        object.__setattr__(reading, "flags", tuple(flags))
    return reading


def builder(reading_type: type[R], payload: str) -> Callable[..., R]:
    """The function a driver builds its reading with: :func:`begin`, the class, :func:`finish`.

    ``build(sample, host_time, flags, settings, **values)`` takes the value
    fields as keywords and the flags the driver added (a new list, in the
    driver's order), and returns the reading ``finish(reading_type(**meta(
    sample, host_time), **values), begin_flags + flags, settings)`` would
    be: the metadata from ``sample``, :func:`begin`'s flags first (with
    ``payload`` as the sensor's payload field), then the driver's, then the
    non-finite and range flags of the checked quantities, sealed; of that
    type, as frozen.

    Why: a reading was the drivers' largest cost after gsw (a class call
    packs the keywords into a dict for ``__init__``, each slot is then set
    through its descriptor, and finish reads each checked value back). The
    generated function tests the values it was given, fills the slots of a
    twin class (the same base, the same slots, and plain attribute
    assignment, which the interpreter specialises), and then gives the
    object its real class: ``__class__`` assignment between two classes of
    identical layout, which CPython allows for exactly this kind of class.
    Generated once per reading type, at import, as dataclasses generates
    ``__init__``.
    """
    fields = dataclasses.fields(reading_type)
    names = [f.name for f in fields]
    checked: tuple[str, ...] = reading_type.CHECKED
    meta_names = ("key", "mcu_time_ms", "host_time", "firmware_version", "calibration_confirmation")
    if any(name not in names for name in (*meta_names, "flags", *checked)):
        raise TypeError(f"{reading_type.__name__}: not a Reading")
    twin = type(
        f"_{reading_type.__name__}Builder",
        reading_type.__bases__,
        {
            "__slots__": vars(reading_type)["__slots__"],
            "__setattr__": object.__setattr__,
            "__delattr__": object.__delattr__,
        },
    )
    ns: dict[str, Any] = {
        "_cls": reading_type,
        "_twin": twin,
        "_new": object.__new__,
        "_isfinite": math.isfinite,
        "_payload": payload,
        "_UNANNOUNCED": UNANNOUNCED,
        "_INIT_FAILED": INIT_FAILED,
        "_PAYLOAD_MISMATCH": PAYLOAD_MISMATCH,
    }
    params: list[str] = []
    for f in fields:
        if f.name in meta_names or f.name == "flags":
            continue
        if f.default_factory is not MISSING:
            raise TypeError(f"{reading_type.__name__}.{f.name}: no default factory allowed")
        if f.default is MISSING:
            params.append(f.name)
        else:
            ns[f"_d_{f.name}"] = f.default
            params.append(f"{f.name}=_d_{f.name}")
    body = [  # begin()
        "    _info_ = _sample_.info",
        "    if _info_ is None:",
        "        _head_ = [_UNANNOUNCED]",
        "        firmware_version = calibration_confirmation = None",
        "    else:",
        "        _head_ = [_INIT_FAILED] if _info_.init_failed else None",
        "        firmware_version = _info_.payload_board_version",
        "        calibration_confirmation = _info_.calibration_confirmation",
        "    if not _sample_.data.HasField(_payload):",
        "        _head_ = [*(_head_ or ()), _PAYLOAD_MISMATCH]",
        "    if _head_:",
        "        _flags_[:0] = _head_",
    ]
    if checked:
        limits = ", ".join(f"(_, _lo{i}, _hi{i})" for i in range(len(checked)))
        body.append(f"    {limits}, = _settings_.checks(_cls, _sample_.key.sensor)")
    for i, name in enumerate(checked):
        ns[f"_out{i}"] = f"{OUT_OF_RANGE}:{name}"
        ns[f"_nonfinite{i}"] = f"{NONFINITE}:{name}"
        body += [  # finish(): NaN and infinities fail the comparison
            f"    if {name} is not None and not _lo{i} <= {name} <= _hi{i}:",
            f"        _flags_.append(_out{i} if _isfinite({name}) else _nonfinite{i})",
        ]
    body.append("    _r_ = _new(_twin)")
    source = {
        "key": "_sample_.key",
        "mcu_time_ms": "_sample_.mcu_time_ms",
        "host_time": "_host_time_",
        "flags": "tuple(_flags_)",
    }
    body += [f"    _r_.{name} = {source.get(name, name)}" for name in names]
    body += ["    _r_.__class__ = _cls", "    return _r_"]
    signature = f"_sample_, _host_time_, _flags_, _settings_, /, *, {', '.join(params)}"
    src = f"def build({signature}):\n" + "\n".join(body) + "\n"
    exec(src, ns)
    build: Callable[..., R] = ns["build"]
    build.__qualname__ = f"builder({reading_type.__name__})"
    return build
