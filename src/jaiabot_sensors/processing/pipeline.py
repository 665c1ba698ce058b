"""The processing pipeline: samples in, readings out, with the state QA needs.

:class:`Processor` holds the only state of processing: the latest reading of
each sensor (the inputs of the drivers that depend on it) and one Hampel
window per (sensor, instance, quantity). It does no I/O and reads no clock:
the host time is an argument.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.events import Sample
from jaiabot_sensors.processing.driver import Driver, meta
from jaiabot_sensors.processing.flags import NO_DRIVER, OUTLIER, UNANNOUNCED
from jaiabot_sensors.processing.qa import Hampel
from jaiabot_sensors.processing.reading import Reading
from jaiabot_sensors.processing.registry import DRIVERS
from jaiabot_sensors.processing.settings import ProcessingSettings
from jaiabot_sensors.qc.reading_qc import ReadingQc

__all__ = ["Processor", "UnknownReading"]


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
        # Per key, made at its first sample: its driver's function (None: no
        # driver) and its QA (one Hampel flagger per CHECKED quantity, by
        # name, and its QARTOD series).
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
        as inputs (they must be fresher than ``stale_age`` on the board's tick).
        """
        key = sample.key
        state = self._keys.get(key)
        if state is None:
            state = self._keys[key] = self._key_state(key)
        process, qa = state
        if process is None:
            info = sample.info
            flags = (NO_DRIVER,) if info is not None else (UNANNOUNCED, NO_DRIVER)
            reading: Reading = UnknownReading(**meta(sample, host_time), flags=flags)
        else:
            # The driver builds the reading once, its QA flags and qc included.
            reading = process(sample, host_time, self._latest, self._settings, qa)
        self._latest[key] = reading
        return reading

    def _key_state(self, key: SensorKey) -> _KeyState:
        driver = self._drivers.get(key.sensor)
        if driver is None:
            return (None, _KeyQa(key, (), None))
        s = self._settings
        names: tuple[str, ...] = driver.reading_type.CHECKED
        hampels = tuple((name, Hampel(s.hampel_window, s.hampel_threshold)) for name in names)
        return (driver.process, _KeyQa(key, hampels, self._qc))


class _KeyQa:
    """One key's QA (an :data:`~jaiabot_sensors.processing.driver.Annotate`):
    a Hampel flagger per checked quantity, and its QARTOD series."""

    __slots__ = ("_hampels", "_key", "_qc")

    def __init__(
        self, key: SensorKey, hampels: tuple[tuple[str, Hampel], ...], qc: ReadingQc | None
    ) -> None:
        self._key = key
        self._hampels = hampels
        self._qc = qc

    def __call__(
        self, mcu_time_ms: int, values: Mapping[str, Any]
    ) -> tuple[tuple[str, ...], Mapping[str, Mapping[str, int]] | None]:
        # An outlier is rare (see qa.py); the QARTOD flags are IOOS's, beside ours.
        outliers: tuple[str, ...] = ()
        for name, hampel in self._hampels:
            if hampel.update(values.get(name)):
                outliers += (f"{OUTLIER}:{name}",)
        qc = None if self._qc is None else self._qc.annotate(self._key, mcu_time_ms, values)
        return outliers, qc


# A process of None: no driver for the sensor type (its _KeyQa is never used).
_KeyState = tuple[
    Callable[[Sample, float, Any, ProcessingSettings, _KeyQa], Reading] | None, _KeyQa
]
