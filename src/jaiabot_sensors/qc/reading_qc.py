"""QARTOD on the per-sensor readings: which field of which sensor is which variable.

Which is which is the catalog's (each entry's ``qc`` pairs,
:mod:`jaiabot_sensors.catalog`).

:class:`ReadingQc` keeps one :class:`~jaiabot_sensors.qc.qartod.VariableQartod`
per (sensor, instance, field) and gives a reading its ``qc``: field -> test
name -> flag, plus ``aggregate`` (the IOOS flags, :mod:`.qartod`). The time of
a sample is the board's tick (§4.7), unwrapped across its 32-bit wrap; a
board reset restarts every series (:meth:`ReadingQc.reset`).

The flat line test counts its thresholds (seconds) in samples. A series
starts with the sensor's configured interval (``QcSettings.interval_for``)
and then counts in the interval the board really delivers: the asked rate is
only an upper bound (§4.11: a P2 board asked for 10 Hz on five sensors sends
7.3 to 7.9 a second). From its ``SPACING_SAMPLES``-th tick step on, the
median of the last ``SPACING_SAMPLES`` becomes the interval whenever it
differs from the one in use by more than ``SPACING_TOLERANCE``. A rolling
median follows a change of rate within half its window, 8 samples: sooner
than the counts of a 10 s threshold are reached unless the old rate was
below 0.8 Hz. ``ioos_qc`` takes the median step of the whole series.

The AML's conductivity is mS/cm, not the EC's µS/cm, and has no QC here;
every sensor's water ``temperature`` is checked against ``[qc.temperature]``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any

from jaiabot_sensors import catalog
from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.qc.config import VARIABLES, QcSettings
from jaiabot_sensors.qc.qartod import VariableQartod
from jaiabot_sensors.ticks import TickUnwrap

__all__ = ["ReadingQc"]

#: Tick steps the median of a series' spacing takes (an even number).
SPACING_SAMPLES = 16
#: A relative change of the median step smaller than this keeps the interval.
SPACING_TOLERANCE = 0.02


class _KeySeries:
    __slots__ = ("interval", "steps", "tests", "unwrap")

    def __init__(self, tests: tuple[tuple[str, VariableQartod], ...], interval: float) -> None:
        self.tests = tests
        self.unwrap = TickUnwrap()
        self.interval = interval
        self.steps: deque[int] = deque(maxlen=SPACING_SAMPLES)

    def time(self, mcu_time_ms: int) -> float:
        """The sample's time (s, unwrapped); counts the flat line in its delivered spacing."""
        latest = self.unwrap.latest
        tick = self.unwrap(mcu_time_ms)
        if latest is not None and tick > latest:  # a late or repeated tick is no step
            steps = self.steps
            steps.append(tick - latest)
            if len(steps) == SPACING_SAMPLES:
                ordered = sorted(steps)
                middle = SPACING_SAMPLES // 2
                interval = (ordered[middle - 1] + ordered[middle]) / 2000.0  # median, s
                if abs(interval - self.interval) > SPACING_TOLERANCE * self.interval:
                    self.interval = interval
                    for _, qc in self.tests:
                        qc.set_interval(interval)
        return tick / 1000.0


class ReadingQc:
    """Streaming QARTOD over each sensor's readings.

    Args:
        settings: the thresholds and each sensor's sampling interval.
    """

    __slots__ = ("_keys", "_settings")

    def __init__(self, settings: QcSettings | None = None) -> None:
        self._settings = settings if settings is not None else QcSettings()
        self._keys: dict[SensorKey, _KeySeries] = {}
        # A catalog entry naming a variable the QC has no thresholds for would
        # get no QARTOD, silently: refused here, before any sample (annotate
        # runs inside Processor.process, which never raises on a sample).
        for entry in catalog.types():
            for name, variable in entry.qc:
                if variable not in VARIABLES:
                    raise ValueError(
                        f"{entry.name}: QC variable {variable!r} of {name!r} is none of {VARIABLES}"
                    )

    def reset(self) -> None:
        """Restart every series (a new mission, a board reset)."""
        self._keys.clear()

    def annotate(
        self, key: SensorKey, mcu_time_ms: int, values: Mapping[str, Any]
    ) -> dict[str, Any] | None:
        """The ``qc`` of one reading of ``key`` (None if none of its fields is checked).

        ``values`` are the reading's value fields by name (those its
        catalog entry's ``qc`` names); a field that is absent, None or not
        finite is MISSING.
        """
        series = self._keys.get(key)
        if series is None:
            series = self._keys[key] = self._series(key)
        if not series.tests:
            return None
        t = series.time(mcu_time_ms)
        return {name: qc.update(t, values.get(name)) for name, qc in series.tests}

    def _series(self, key: SensorKey) -> _KeySeries:
        s = self._settings
        interval = s.interval_for(key)
        tests = []
        entry = catalog.by_sensor(key.sensor)
        if entry is None:
            return _KeySeries((), interval)
        for name, variable in entry.qc:
            cfg = s.get(variable)
            if cfg is not None:
                tests.append((name, VariableQartod(cfg, interval)))
        return _KeySeries(tuple(tests), interval)
