"""The configuration file: one TOML file, every key optional.

:func:`load_config` reads it into a frozen :class:`Config` holding the
engine's :class:`~jaiabot_sensors.settings.EngineSettings` and the
pipeline's :class:`~jaiabot_sensors.processing.ProcessingSettings`. With no
file the defaults apply, and they work. A file that is not valid TOML, has an
unknown key, or a value of the wrong type or out of range raises
:class:`ConfigError`, which names the key and says what was expected.

Schema (``examples/jaiabot-sensors.toml`` shows every key with its default)::

    [link]                          # the link; EngineSettings
    min_send_interval = 1.1         # s between frames to the board (>= 1, §4.4)
    discovery_backoff = [1.0, 30.0] # s: first and longest metadata retry (0 < first <= max)
    discovery_quiet = 0.5           # s (> 0) after the last announcement: discovery over
    silence_timeout = 5.0           # s without a valid frame: back to discovery
                                    #   (>= 1.5 and >= min_send_interval + 0.4)
    solicit_window = 4.0            # s (>= 1) after a request: announcements answer it
    reset_tolerance = 2.0           # s (> 0) the board's estimated boot time may move
    metadata_refresh_interval = 60.0  # s between metadata requests once streaming;
                                    #   0 off, else >= solicit_window
    max_queued_requests = 30        # bound on the outgoing command queue (>= 1)
    avoid_zero_crc_lsb = true       # nudge `time` for old boards' decoder (§6.2 #1)
    discovery_retries = 2           # metadata asked again when a sensor is missed; 0..10

    [sensor_defaults]               # SensorSettings of every sensor not listed below
    enabled = true
    sample_rate = 10                # integer Hz, 1..100 (§4.3, §6.2 #9)
    first_sample_timeout = 3.0      # s (> 0) after a cfg before it is re-sent
    max_cfg_attempts = 4            # unanswered cfgs (>= 1) before the sensor is failed
    failed_retry_interval = 60.0    # s (> 0) between retries of a failed sensor
    stale_periods = 5.0             # missed periods (>= 1) before a sensor is stale
    min_stale_timeout = 1.0         # s (> 0), floor of the stale timeout
    required = true                 # never streaming is a failure (AML: false, §4.12)

    [sensors."TURNER__C_FLUOR/2"]   # one table per sensor: Sensor enum name[/instance]
    enabled = true                  # any [sensor_defaults] key, plus for C-FLUOR:
    analyte_name = "rhodamine"      #   the published analyte name (<= 31 bytes)
    [sensors."TURNER__C_FLUOR/2".fluorometer]   # and the coefficients sent in its cfg
    offset = 0.0
    coefficient = 1.0
    serial_number = 0
    [sensors.ATLAS_SCIENTIFIC__OEM_EC]
    probe_k = 1.0                   # the EC probe's cell constant K, 1.0 or 0.1: picks the
                                    #   `calibrate ec` standards (12 880/80 000 or 84/1 413)

    [processing]                    # ProcessingSettings
    temperature_sources = ["TSYS01__SENSOR", "ATLAS_SCIENTIFIC__OEM_PH",
                           "ATLAS_SCIENTIFIC__OEM_DO", "BLUE_ROBOTICS__BAR30"]
    pressure_source = "BLUE_ROBOTICS__BAR30"
    salinity_source = "ATLAS_SCIENTIFIC__OEM_EC"
    latitude = 45.0                 # °N, for depth and absolute salinity
    longitude = -30.0               # °E
    stale_age = 5.0                 # s (> 0): an older input reading is not used
    barometric_pressure = 1013.25   # hPa (500..1100), for DO solubility
    # assumed_salinity = 0.0        # PSU for DO when no EC salinity; unset: none
    hampel_window = 21              # samples, 1..1000; with 4 MADs ~0.3 % of white noise flagged
    hampel_threshold = 4.0          # scaled MADs, > 0
    [processing.ranges.TSYS01__SENSOR]   # range check overrides, per sensor type
    temperature = [-2.0, 35.0]      # [low, high], or false for no range check

    [qc.salinity.qartod]            # QARTOD per variable, in ioos_qc's vocabulary
    gross_range_test = {fail_span = [0.0, 42.0], suspect_span = [2.0, 40.0]}
    spike_test = {suspect_threshold = 0.3, fail_threshold = 1.0}
    rate_of_change_test = {threshold = 1.0}          # per second
    flat_line_test = {tolerance = 0.0001, suspect_threshold = 10, fail_threshold = 30}  # s
    # (jaiabot_sensors.science.qc_config: the variables and their datasheet defaults)

    [science]                       # merged record, casts, export (science.settings)
    record_rate = 0                 # Hz; 0: one merged record per EC sample
    max_input_age = 1.0             # s on the board's tick; older inputs are missing
    bin_size = 0.5                  # m
    [science.attributes]            # NetCDF global attributes (ACDD), strings
    platform = "JaiaBot"

The second fluorometer is off unless its own ``[sensors."TURNER__C_FLUOR/2"]``
table says ``enabled = true``: the board always announces both channels, and
an unconnected one reads a valid 0 V (§6.2 #20). ``[sensor_defaults]`` does not
switch it on. Likewise the AML is optional (``required = false``: a bot without
a probe passes its dry run, §4.12) unless its own ``[sensors.AML__SENSOR]``
table says ``required = true``.

Every number must be finite (TOML's ``nan`` and ``inf`` are refused) and within
the range noted above; the ranges are checked by the settings classes
themselves, so a library user building them in code gets the same errors.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jaiabot_sensors._text import MAX_SHOWN, shown
from jaiabot_sensors.calibration import CalibrationSettings
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.processing.settings import MAX_ANALYTE_BYTES, ProcessingSettings, check_analyte
from jaiabot_sensors.science.settings import ScienceSettings
from jaiabot_sensors.settings import (
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
    SensorSettings,
)

__all__ = ["Config", "ConfigError", "load_config", "parse_config"]

_C_FLUOR = Sensor.Value("TURNER__C_FLUOR")
_OEM_EC = Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC")

_UNSET = object()


class ConfigError(ValueError):
    """A configuration that cannot be used.

    Attributes:
        key: the dotted key (``"sensors.TSYS01__SENSOR.sample_rate"``), or
            ``""`` for the file as a whole.
        expected: what would have been accepted.
        got: the value found (absent for an unreadable file).
        path: the file, when there is one.
    """

    def __init__(
        self,
        key: str,
        expected: str,
        got: object = _UNSET,
        *,
        path: Path | None = None,
        reason: str | None = None,
    ) -> None:
        self.key = key
        self.expected = expected
        self.got = None if got is _UNSET else got
        self.path = path
        self.reason = reason
        where = f"{path}: " if path is not None else ""
        what = f"{key}: " if key else ""
        if reason is not None:
            # A check of the settings themselves refused the value; its
            # message already says what was expected and what was found.
            text = reason
        else:
            # The value is quoted bounded: a 100 KB string or an array nested
            # hundreds deep must not bury (or break) the message.
            text = f"expected {expected}" + ("" if got is _UNSET else f", got {shown(got)}")
        super().__init__(f"{where}{what}{text}")


@dataclass(frozen=True, slots=True)
class Config:
    """Everything the configuration file sets.

    Attributes:
        engine: the protocol engine's settings.
        processing: the processing pipeline's settings.
        science: the merged record, casts and export ([science]).
        calibration: what ``calibrate`` knows of the probes (the EC probe's
            K: ``[sensors.ATLAS_SCIENTIFIC__OEM_EC] probe_k``).
        source: the file it was read from, or None for the defaults.
    """

    engine: EngineSettings = field(default_factory=EngineSettings)
    processing: ProcessingSettings = field(default_factory=ProcessingSettings)
    science: ScienceSettings = field(default_factory=ScienceSettings)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    source: Path | None = None


def load_config(path: Path | None) -> Config:
    """Read the configuration file; the defaults if ``path`` is None.

    Raises:
        ConfigError: the file cannot be read, is not TOML, or a key is
            unknown or has a bad value (the error names the key).
    """
    if path is None:
        return Config()
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("", "a readable UTF-8 TOML file", str(exc), path=path) from None
    return parse_config(text, source=path)


def parse_config(text: str, *, source: Path | None = None) -> Config:
    """Parse configuration TOML text (see the module docstring for the schema).

    Raises:
        ConfigError: as :func:`load_config`.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("", "valid TOML", str(exc), path=source) from None
    except ValueError as exc:
        # tomllib's own, for an integer beyond int()'s digit limit (4300).
        raise ConfigError("", "valid TOML", reason=f"cannot be read: {exc}", path=source) from None
    except RecursionError:
        # tomllib parses nested arrays and inline tables recursively: a value
        # nested some hundreds deep exhausts the stack. No key of ours takes
        # more than two levels.
        raise ConfigError(
            "", "valid TOML", reason="cannot be read: a value nested too deeply", path=source
        ) from None
    try:
        return _config(data, source)
    except ConfigError as exc:
        if exc.path is None and source is not None:
            raise ConfigError(
                exc.key, exc.expected, _got(exc), path=source, reason=exc.reason
            ) from None
        raise


def _got(exc: ConfigError) -> object:
    return _UNSET if exc.got is None and exc.reason is None else exc.got


# --------------------------------------------------------------------------- building


def _config(data: Mapping[str, Any], source: Path | None) -> Config:
    _only(data, "", ("link", "sensor_defaults", "sensors", "processing", "qc", "science"))
    base = EngineSettings()

    defaults = base.default_sensor
    if "sensor_defaults" in data:
        table = _table(data, "sensor_defaults")
        defaults = _build(SensorSettings, "sensor_defaults", table, _sensor_fields(), defaults)

    # A sensor's table starts from what the engine would use without it:
    # [sensor_defaults], except that the second fluorometer stays off unless
    # its own table switches it on (EngineSettings.for_sensor, §6.2 #20).
    unlisted = dataclasses.replace(base, default_sensor=defaults)
    sensors: dict[SensorKey, SensorSettings] = {}
    analytes: dict[int, str] = {}
    calibration = CalibrationSettings()
    for name, raw_table in _table(data, "sensors").items():
        where = f"sensors.{_quote(name)}"
        key = _sensor_key(name, where, name)
        if not isinstance(raw_table, dict):
            raise ConfigError(where, "a table", raw_table)
        table = dict(raw_table)
        coefficients = None
        if key.sensor == _C_FLUOR:
            if "analyte_name" in table:
                name_key = f"{where}.analyte_name"
                analytes[key.instance] = _analyte(name_key, table.pop("analyte_name"))
            if "fluorometer" in table:
                coefficients = _coefficients(f"{where}.fluorometer", table.pop("fluorometer"))
        if key.sensor == _OEM_EC and "probe_k" in table:
            k_key = f"{where}.probe_k"
            k = _coerce(table.pop("probe_k"), float, k_key)
            try:
                calibration = CalibrationSettings(ec_probe_k=k)
            except ValueError as exc:
                raise ConfigError(k_key, str(exc), k, reason=str(exc)) from None
        start = unlisted.for_sensor(key)
        built = _build(SensorSettings, where, table, _sensor_fields(), start)
        if coefficients is not None:
            built = _replace(SensorSettings, where, built, fluorometer=coefficients)
        sensors[key] = built

    link_fields = _engine_fields()
    link = _table(data, "link") if "link" in data else {}
    engine = _build(EngineSettings, "link", link, link_fields, base)
    engine = _replace(EngineSettings, "link", engine, sensors=sensors, default_sensor=defaults)

    processing = _processing(_table(data, "processing"), analytes)
    processing = dataclasses.replace(processing, qc=_qc(_table(data, "qc"), engine))
    science = _science(_table(data, "science"))
    return Config(
        engine=engine,
        processing=processing,
        science=science,
        calibration=calibration,
        source=source,
    )


def _processing(table: Mapping[str, Any], analytes: dict[int, str]) -> ProcessingSettings:
    table = dict(table)
    ranges: dict[tuple[int, str], tuple[float, float] | None] = {}
    if "ranges" in table:
        raw = table.pop("ranges")
        if not isinstance(raw, dict):
            raise ConfigError("processing.ranges", "a table of sensor tables", raw)
        for name, limits in raw.items():
            where = f"processing.ranges.{_quote(name)}"
            sensor = _sensor_key(name, "processing.ranges", name).sensor
            if not isinstance(limits, dict):
                raise ConfigError(where, "a table of field = [low, high] or false", limits)
            ranges.update(_ranges(where, sensor, limits))
    fields = {
        f: t
        for f, t in _hints(ProcessingSettings).items()
        if f not in ("ranges", "analyte_names", "_checks", "qc")
    }
    base = ProcessingSettings(analyte_names=analytes, ranges=ranges)
    return _build(ProcessingSettings, "processing", table, fields, base)


def _qc(table: Mapping[str, Any], engine: EngineSettings) -> Any:
    """The [qc] tables (science.qc_config), with each sensor's sampling interval."""
    from jaiabot_sensors.science.qc_config import QcConfigError, parse_qc

    intervals = {key: 1.0 / s.sample_rate for key, s in engine.sensors.items()}
    try:
        return parse_qc(
            table, intervals=intervals, default_interval=1.0 / engine.default_sensor.sample_rate
        )
    except QcConfigError as exc:
        raise ConfigError(exc.key, exc.message, reason=exc.message) from None


def _science(table: Mapping[str, Any]) -> ScienceSettings:
    """The [science] table (science.settings): merged record, casts, export metadata."""
    from jaiabot_sensors.science.settings import ScienceConfigError, parse_science

    try:
        return parse_science(table)
    except ScienceConfigError as exc:
        raise ConfigError(exc.key, exc.message, reason=exc.message) from None


def _ranges(
    where: str, sensor: int, limits: Mapping[str, Any]
) -> dict[tuple[int, str], tuple[float, float] | None]:
    from jaiabot_sensors.processing import DRIVERS

    driver = DRIVERS.get(sensor)
    checked = driver.reading_type.CHECKED if driver is not None else ()
    out: dict[tuple[int, str], tuple[float, float] | None] = {}
    for name, value in limits.items():
        key = f"{where}.{name}"
        if name not in checked:
            raise ConfigError(key, f"one of the checked quantities {', '.join(checked)}", name)
        if value is False:
            out[sensor, name] = None
            continue
        lo, hi = _coerce(value, tuple[float, float], key)
        if lo > hi:
            raise ConfigError(key, "[low, high] with low <= high", value)
        out[sensor, name] = (lo, hi)
    return out


def _coefficients(where: str, table: object) -> FluorometerCoefficients:
    if not isinstance(table, dict):
        raise ConfigError(where, "a table with offset, coefficient, serial_number", table)
    fields = _hints(FluorometerCoefficients)
    return _build(FluorometerCoefficients, where, table, fields, FluorometerCoefficients())


def _analyte(where: str, value: object) -> str:
    if not isinstance(value, str):
        raise ConfigError(where, "a string", value)
    try:
        return check_analyte(value)
    except ValueError:
        raise ConfigError(
            where, f"printable text of at most {MAX_ANALYTE_BYTES} UTF-8 bytes", value
        ) from None


# --------------------------------------------------------------------------- helpers

_T = typing.TypeVar("_T")


def _build(
    cls: type[_T], where: str, table: Mapping[str, Any], fields: Mapping[str, Any], start: _T
) -> _T:
    """``start`` with the keys of ``table`` (each of ``fields``, coerced to its type)."""
    _only(table, where, tuple(fields))
    changes = {
        name: _coerce(value, fields[name], f"{where}.{name}") for name, value in table.items()
    }
    return _replace(cls, where, start, **changes)


def _replace(cls: type[_T], where: str, obj: _T, **changes: Any) -> _T:
    try:
        return dataclasses.replace(obj, **changes)  # type: ignore[type-var]
    except (TypeError, ValueError) as exc:
        error = exc
    # The settings' own checks failed (a range, a combination): name the key
    # whose value alone is refused, else the table.
    for name, value in changes.items():
        try:
            dataclasses.replace(obj, **{name: value})  # type: ignore[type-var]
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}.{name}", str(exc), value, reason=str(exc)) from None
    raise ConfigError(where, "a valid combination", reason=str(error)) from None


def _coerce(value: Any, hint: Any, key: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(key, "true or false", value)
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(key, "an integer", value)
    if hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
            return float(value)
        raise ConfigError(key, "a finite number", value)
    if hint is str:
        if isinstance(value, str):
            return value
        raise ConfigError(key, "a string", value)
    if hint is SensorKey:
        return _sensor_key(value, key, value)
    if origin in (typing.Union, types.UnionType):
        # TOML has no null: an optional key is simply left out.
        (inner,) = (a for a in args if a is not type(None))
        return _coerce(value, inner, key)
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(key, "an array", value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(key, f"an array of {len(args)} values", value)
        return tuple(
            _coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    raise TypeError(f"config: no rule for {hint!r} ({key})")  # pragma: no cover - our bug


def _sensor_key(text: object, key: str, shown: object) -> SensorKey:
    expected = 'a sensor name such as "TSYS01__SENSOR" or "TURNER__C_FLUOR/2"'
    if not isinstance(text, str):
        raise ConfigError(key, expected, shown)
    try:
        parsed = SensorKey.parse(text)
    except ValueError:
        raise ConfigError(key, expected, shown) from None
    if parsed.sensor == Sensor.Value("NONE"):
        raise ConfigError(key, expected, shown)
    if parsed.instance != 1 and parsed.sensor != _C_FLUOR:
        raise ConfigError(key, "instance 1 (only the C-FLUOR has two)", shown)
    return parsed


def _table(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise ConfigError(name, "a table", table)
    return table


def _only(table: Mapping[str, Any], where: str, allowed: tuple[str, ...]) -> None:
    for name in table:
        if name not in allowed:
            key = f"{where}.{_quote(name)}" if where else _quote(name)
            raise ConfigError(key, f"one of the keys {', '.join(allowed)} (unknown key)")


def _quote(name: str) -> str:
    bare = name.replace("_", "").replace("-", "").isalnum()
    if bare and name.isascii() and len(name) <= MAX_SHOWN:
        return name
    if name.isprintable() and len(name) <= MAX_SHOWN:
        return f'"{name}"'
    return shown(name)  # bounded, control characters escaped


def _hints(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}


def _sensor_fields() -> dict[str, Any]:
    return {k: v for k, v in _hints(SensorSettings).items() if k != "fluorometer"}


def _engine_fields() -> dict[str, Any]:
    return {
        k: v for k, v in _hints(EngineSettings).items() if k not in ("sensors", "default_sensor")
    }
