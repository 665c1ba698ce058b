"""The processing pipeline: samples in, readings out, with the state QA needs.

:class:`Processor` holds the only state of processing: the latest reading of
each sensor (the inputs of the drivers that depend on it) and one Hampel
window per (sensor, instance, quantity). It does no I/O and reads no clock:
the host time is an argument.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from operator import attrgetter
from typing import Any, ClassVar

from jaiabot_sensors.events import Sample
from jaiabot_sensors.processing.driver import Driver, meta
from jaiabot_sensors.processing.flags import NO_DRIVER, OUTLIER, UNANNOUNCED
from jaiabot_sensors.processing.qa import HampelBank
from jaiabot_sensors.processing.reading import Reading, fast_init
from jaiabot_sensors.processing.registry import DRIVERS
from jaiabot_sensors.processing.settings import ProcessingSettings
from jaiabot_sensors.science.reading_qc import ReadingQc
from jaiabot_sensors.settings import SensorKey

__all__ = ["Processor", "UnknownReading"]


@fast_init
@dataclass(frozen=True, slots=True, kw_only=True)
class UnknownReading(Reading):
    """A sample of a sensor type no driver handles: metadata only, ``no_driver``."""

    UNITS: ClassVar[Mapping[str, str]] = {}


class Processor:
    """Turns engine :class:`~jaiabot_sensors.events.Sample` events into readings.

    One per link. Not thread-safe: feed it from the thread that runs the
    engine.
    """

    __slots__ = ("_drivers", "_keys", "_latest", "_qc", "_settings")

    def __init__(
        self,
        settings: ProcessingSettings | None = None,
        *,
        drivers: Mapping[int, Driver[Any]] = DRIVERS,
    ) -> None:
        """Args:
        settings: the processing settings (defaults if None).
        drivers: sensor type -> driver (the registry by default).
        """
        self._settings = settings if settings is not None else ProcessingSettings()
        self._drivers = dict(drivers)
        self._latest: dict[SensorKey, Reading] = {}
        # Per key, made at its first sample: its driver's function, the bank
        # of Hampel flaggers over the reading type's CHECKED quantities, a
        # getter returning those quantities as a tuple in one call, and their
        # names. One dict lookup per sample.
        self._keys: dict[SensorKey, _KeyState] = {}
        qc = self._settings.qc
        self._qc = ReadingQc(qc) if qc is not None else None

    @property
    def settings(self) -> ProcessingSettings:
        return self._settings

    def latest(self, key: SensorKey) -> Reading | None:
        """The latest reading of ``key``, or None."""
        return self._latest.get(key)

    def reset(self) -> None:
        """Forget every latest reading and every Hampel window.

        Call it between missions, and when the board restarted (its Bar30
        re-zeroes at boot, §4.7, so old readings are not comparable).
        """
        self._latest.clear()
        self._keys.clear()
        if self._qc is not None:
            self._qc.reset()

    def process(self, sample: Sample, host_time: float) -> Reading:
        """Process one sample; return its reading, which also becomes ``latest``.

        Never raises for any value in the sample, finite or not: problems are
        flags. Derived values use the latest readings of the other sensors
        as inputs (they must be fresher than ``stale_age`` by ``host_time``).
        """
        key = sample.key
        state = self._keys.get(key)
        if state is None:
            state = self._keys[key] = self._key_state(key)
        process, bank, get, names = state
        if process is None:
            info = sample.info
            flags = (NO_DRIVER,) if info is not None else (UNANNOUNCED, NO_DRIVER)
            reading: Reading = UnknownReading(**meta(sample, host_time), flags=flags)
        else:
            reading = process(sample, host_time, self._latest, self._settings)
            hits = bank.update(get(reading))
            if hits is not None:
                # Noisy data makes this common (a few % of samples per
                # quantity with a 7-sample window); the reading is the
                # driver's new object, seen by no one yet, so its flags are
                # completed in place as the driver's own finish() does,
                # rather than copied by dataclasses.replace (6 µs).
                extra = tuple(f"{OUTLIER}:{names[i]}" for i in hits)
                object.__setattr__(reading, "flags", reading.flags + extra)
            if self._qc is not None:
                # QARTOD (IOOS flags) beside the flags above; one new object.
                qc = self._qc.annotate(key, reading.mcu_time_ms, reading)
                if qc is not None:
                    reading = dataclasses.replace(reading, qc=qc)
        self._latest[key] = reading
        return reading

    def _key_state(self, key: SensorKey) -> _KeyState:
        driver = self._drivers.get(key.sensor)
        if driver is None:
            return (None, HampelBank(0), _none, ())
        names: tuple[str, ...] = driver.reading_type.CHECKED
        s = self._settings
        bank = HampelBank(len(names), s.hampel_window, s.hampel_threshold)
        if len(names) == 1:
            one = attrgetter(names[0])
            return (driver.process, bank, lambda r: (one(r),), names)
        # attrgetter of several names returns them as a tuple, in one C call.
        return (driver.process, bank, attrgetter(*names) if names else _none, names)


def _none(reading: Reading) -> tuple[()]:
    return ()


_KeyState = tuple[
    Callable[[Sample, float, Any, ProcessingSettings], Reading] | None,
    HampelBank,
    Callable[[Reading], Any],
    tuple[str, ...],
]
