"""QARTOD on the per-sensor readings: which field of which sensor is which variable.

:class:`ReadingQc` keeps one :class:`~jaiabot_sensors.science.qartod.VariableQartod`
per (sensor, instance, field) and gives a reading its ``qc``: field -> test
name -> flag, plus ``aggregate`` (the IOOS flags, :mod:`.qartod`). The time of
a sample is the board's tick (§4.7), unwrapped across its 32-bit wrap; a
board reset restarts every series (:meth:`ReadingQc.reset`).

The AML's conductivity is mS/cm, not the EC's µS/cm, and has no QC here;
every sensor's water ``temperature`` is checked against ``[qc.temperature]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.science.qartod import VariableQartod
from jaiabot_sensors.science.qc_config import QcSettings
from jaiabot_sensors.science.ticks import TickUnwrap
from jaiabot_sensors.settings import SensorKey

__all__ = ["FIELD_VARIABLES", "ReadingQc"]

#: ``Sensor`` value -> (reading field, QC variable) pairs.
FIELD_VARIABLES: Mapping[int, tuple[tuple[str, str], ...]] = MappingProxyType(
    {
        Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"): (
            ("conductivity_raw", "conductivity"),
            ("salinity", "salinity"),
        ),
        Sensor.Value("BLUE_ROBOTICS__BAR30"): (
            ("pressure", "pressure"),
            ("depth", "depth"),
            ("temperature", "temperature"),
        ),
        Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH"): (
            ("ph_raw", "ph"),
            ("temperature", "temperature"),
        ),
        Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO"): (
            ("do_raw", "dissolved_oxygen"),
            ("temperature", "temperature"),
        ),
        Sensor.Value("TURNER__C_FLUOR"): (("concentration", "fluorescence"),),
        Sensor.Value("TSYS01__SENSOR"): (("temperature", "temperature"),),
        Sensor.Value("AML__SENSOR"): (("temperature", "temperature"),),
    }
)


class _KeySeries:
    __slots__ = ("tests", "unwrap")

    def __init__(self, tests: tuple[tuple[str, VariableQartod], ...]) -> None:
        self.tests = tests
        self.unwrap = TickUnwrap()


class ReadingQc:
    """Streaming QARTOD over each sensor's readings.

    Args:
        settings: the thresholds and each sensor's sampling interval.
    """

    __slots__ = ("_keys", "_settings")

    def __init__(self, settings: QcSettings | None = None) -> None:
        self._settings = settings if settings is not None else QcSettings()
        self._keys: dict[SensorKey, _KeySeries] = {}

    def reset(self) -> None:
        """Restart every series (a new mission, a board reset)."""
        self._keys.clear()

    def annotate(
        self, key: SensorKey, mcu_time_ms: int, values: Mapping[str, Any]
    ) -> dict[str, Any] | None:
        """The ``qc`` of one reading of ``key`` (None if none of its fields is checked).

        ``values`` are the reading's value fields by name (those of
        :data:`FIELD_VARIABLES`); a field that is absent, None or not finite
        is MISSING.
        """
        series = self._keys.get(key)
        if series is None:
            series = self._keys[key] = self._series(key)
        if not series.tests:
            return None
        t = series.unwrap(mcu_time_ms) / 1000.0
        return {name: qc.update(t, values.get(name)) for name, qc in series.tests}

    def _series(self, key: SensorKey) -> _KeySeries:
        s = self._settings
        interval = s.interval_for(key)
        tests = []
        for name, variable in FIELD_VARIABLES.get(key.sensor, ()):
            cfg = s.get(variable)
            if cfg is not None:
                tests.append((name, VariableQartod(cfg, interval)))
        return _KeySeries(tuple(tests))
