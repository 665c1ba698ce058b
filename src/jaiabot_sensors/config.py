"""The configuration file: one TOML file, every key optional.

:func:`load_config` reads it into a frozen :class:`Config` holding the
engine's :class:`~jaiabot_sensors.settings.EngineSettings` and the
pipeline's :class:`~jaiabot_sensors.processing.ProcessingSettings`. With no
file the defaults apply, and they work. A file that is not valid TOML, has an
unknown key, or a value of the wrong type or out of range raises
:class:`~jaiabot_sensors.binding.SettingsError` (also known here as
:data:`ConfigError`), which names the full dotted key and says what was
expected. Every value is bound by :mod:`jaiabot_sensors.binding`, the same
binder that writes and reads the settings a capture holds.

The settings classes' keys, with their defaults, units and limits, drawn
from their fields by :func:`schema` (``scripts/gen_config_schema.py`` writes
the block; a test fails when it differs; ``examples/jaiabot-sensors.toml``
shows every key with its default)::

    # BEGIN SCHEMA
    [link]                          # the link (EngineSettings)
    min_send_interval = 1.1         # between frames to the board (s; >= 1, §4.4)
    discovery_backoff = [1.0, 30.0] # first and longest metadata retry (s; 0 < first <= max)
    discovery_quiet = 0.5           # after the last announcement: discovery over (s; > 0)
    silence_timeout = 5.0           # without a valid frame: back to discovery (s; >= 1.5 and >=
                                    #   min_send_interval + 0.4)
    solicit_window = 4.0            # after a request, announcements answer it (s; >= 1)
    reset_tolerance = 2.0           # the board's estimated boot time may move (s; > 0)
    metadata_refresh_interval = 60.0  # between metadata requests once streaming (s; 0 off, else >=
                                    #   solicit_window)
    max_queued_requests = 30        # bound on the outgoing command queue (>= 1)
    avoid_zero_crc_lsb = true       # nudge `time` for old boards' decoder (§6.2 #1)
    discovery_retries = 2           # metadata asked again when a sensor is missed (0..10)

    [sensor_defaults]               # every sensor without a table of its own (SensorSettings)
    enabled = true                  # configure and watch it when announced
    sample_rate = 10                # integer rate (Hz; 1..100, §4.3, §6.2 #9)
    first_sample_timeout = 3.0      # after a cfg, before it is re-sent (s; > 0)
    max_cfg_attempts = 4            # unanswered cfgs before it is failed (>= 1)
    failed_retry_interval = 60.0    # between retries of a failed sensor (s; > 0)
    stale_periods = 5.0             # missed periods before it is stale (>= 1)
    min_stale_timeout = 1.0         # the shortest stale timeout (s; > 0)
    required = true                 # never streaming is a failure (AML: false, §4.12)

    [sensors.TURNER__C_FLUOR.fluorometer]  # sent in a C-FLUOR's cfg (FluorometerCoefficients)
    offset = 0.0                    # subtracted by the board (V; |x| < 1e30)
    coefficient = 1.0               # probe units per volt (|x| < 1e30)
    serial_number = 0               # the probe's serial number (an int32)

    [processing]                    # the processing pipeline (ProcessingSettings)
    temperature_sources = [         # water temperature for salinity, best first
      "TSYS01__SENSOR",
      "ATLAS_SCIENTIFIC__OEM_PH",
      "ATLAS_SCIENTIFIC__OEM_DO",
      "BLUE_ROBOTICS__BAR30",
    ]
    pressure_source = "BLUE_ROBOTICS__BAR30"  # sea pressure for salinity, sound speed
    salinity_source = "ATLAS_SCIENTIFIC__OEM_EC"  # salinity for DO solubility
    latitude = 45.0                 # for depth and absolute salinity (°N; -90..90)
    longitude = -30.0               # for absolute salinity (°E; -360..360)
    stale_age = 5.0                 # an older input reading is not used (s; > 0)
    barometric_pressure = 1013.25   # for DO solubility (hPa; 500..1100)
    # assumed_salinity = 0.0        # for DO with no EC salinity; unset: none (PSU; 0..42)
    hampel_window = 21              # outlier window; 0.3 % of white noise flagged (1..1000)
    hampel_threshold = 4.0          # outlier threshold (scaled MADs; > 0)

    [science]                       # merged record, casts, export (ScienceSettings)
    live_record = false             # print the merged record in a --port run
    record_rate = 0.0               # merged records; 0: one per EC sample (Hz; >= 0)
    max_input_age = 1.0             # on the board's tick: an older input is missing (s; > 0)
    bin_size = 0.5                  # depth bins of the profiles (m; > 0)
    cast_min_speed = 0.1            # slower is not part of a cast (dbar/s; > 0)
    cast_min_span = 1.0             # a shorter run is no cast (dbar; >= 0)
    cast_window = 2.0               # over which the vertical speed is taken (s; > 0)
    [science.attributes]            # NetCDF global attributes (ACDD-1.3), strings

    [fleet]                         # identity, publishing, outbox (FleetSettings)
    # bot_id = 0                    # the bot's number, in every record; unset: null (>= 0)
    # publish = "mqtt://127.0.0.1"  # the broker; unset: no publishing (mqtt://HOST[:PORT])
    # outbox = "/var/lib/jaiabot-sensors"  # the outbox directory; unset: in $XDG_STATE_HOME
    outbox_max_mb = 512             # payload the outbox holds; over it the oldest go (MiB; >= 1)
    outbox_sync = "normal"          # a commit survives kill -9; "full": power loss too (normal or
                                    #   full)
    health_every = 5.0              # between health snapshots (s; > 0)
    resend_after = 30.0             # an unacknowledged record is sent again after (s; > 0)
    status_every = 5.0              # between the bot's retained status messages (s; > 0)
    # END SCHEMA

The file's own layout adds a table per sensor, named by its ``Sensor`` enum
name (``/2`` for the second C-FLUOR), which takes any ``[sensor_defaults]``
key and a few of the sensor's own; range check overrides per sensor type; and
the QARTOD tests per variable, in ``ioos_qc``'s vocabulary
(:mod:`jaiabot_sensors.qc.config` lists the variables and their
datasheet defaults)::

    [sensors."TURNER__C_FLUOR/2"]   # one table per sensor
    enabled = true                  # not a default: the second channel is off unless fitted
    analyte_name = "rhodamine"      # not a default: C-FLUOR, the published name (<= 31 bytes)
    [sensors.ATLAS_SCIENTIFIC__OEM_EC]
    probe_k = 1.0                   # the EC probe's cell constant K, 1.0 or 0.1: picks the
                                    #   `calibrate ec` standards (12 880/80 000 or 84/1 413)

    [processing.ranges.TSYS01__SENSOR]   # range check overrides, per sensor type
    temperature = [-2.0, 35.0]      # not a default: [low, high], or false for no range check

    [qc.salinity.qartod]
    gross_range_test = {fail_span = [0.0, 42.0], suspect_span = [2.0, 40.0]}
    spike_test = {suspect_threshold = 0.3, fail_threshold = 1.0}
    rate_of_change_test = {threshold = 1.0}          # per second
    flat_line_test = {tolerance = 0.0001, suspect_threshold = 10, fail_threshold = 30}  # s

    [science.attributes]            # any ACDD attribute (science_settings.DEFAULT_ATTRIBUTES)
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
import json
import textwrap
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jaiabot_sensors import catalog
from jaiabot_sensors.binding import (
    SettingsError,
    bind,
    bind_value,
    expected,
    field_info,
    fields,
    quote_key,
    unbind,
)
from jaiabot_sensors.calibration import CalibrationSettings
from jaiabot_sensors.fleet.settings import FleetSettings
from jaiabot_sensors.processing.settings import MAX_ANALYTE_BYTES, ProcessingSettings, check_analyte
from jaiabot_sensors.qc.config import QcSettings, parse_qc
from jaiabot_sensors.science_settings import ScienceSettings
from jaiabot_sensors.settings import (
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
    SensorSettings,
)

__all__ = ["Config", "ConfigError", "config_from", "load_config", "parse_config", "schema"]

#: The error of a configuration that cannot be used: the settings' one error
#: type (:class:`jaiabot_sensors.binding.SettingsError`), by its older name.
ConfigError = SettingsError

_C_FLUOR = catalog.C_FLUOR.sensor
_OEM_EC = catalog.OEM_EC.sensor

#: The file's top-level tables.
TABLES = ("link", "sensor_defaults", "sensors", "processing", "qc", "science", "fleet")


@dataclass(frozen=True, slots=True)
class Config:
    """Everything the configuration file sets.

    Attributes:
        engine: the protocol engine's settings.
        processing: the processing pipeline's settings.
        science: the merged record, casts and export ([science]).
        fleet: the bot's identity, publishing and outbox ([fleet]).
        calibration: what ``calibrate`` knows of the probes (the EC probe's
            K: ``[sensors.ATLAS_SCIENTIFIC__OEM_EC] probe_k``).
        source: the file it was read from, or None for the defaults.
    """

    engine: EngineSettings = field(default_factory=EngineSettings)
    processing: ProcessingSettings = field(default_factory=ProcessingSettings)
    science: ScienceSettings = field(default_factory=ScienceSettings)
    fleet: FleetSettings = field(default_factory=FleetSettings)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    source: Path | None = None


def load_config(path: Path | None) -> Config:
    """Read the configuration file; the defaults if ``path`` is None.

    Raises:
        SettingsError: the file cannot be read, is not TOML, or a key is
            unknown or has a bad value (the error names the key and the file).
    """
    if path is None:
        return Config()
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise expected("", "a readable UTF-8 TOML file", str(exc)).in_file(path) from None
    return parse_config(text, source=path)


def parse_config(text: str, *, source: Path | None = None) -> Config:
    """Parse configuration TOML text (see the module docstring for the schema).

    Raises:
        SettingsError: as :func:`load_config`.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise expected("", "valid TOML", str(exc)).in_file(source) from None
    except ValueError as exc:
        # tomllib's own, for an integer beyond int()'s digit limit (4300).
        raise SettingsError("", f"cannot be read: {exc}", path=source) from None
    except RecursionError:
        # tomllib parses nested arrays and inline tables recursively: a value
        # nested some hundreds deep exhausts the stack. No key of ours takes
        # more than two levels.
        raise SettingsError("", "cannot be read: a value nested too deeply", path=source) from None
    try:
        return config_from(data, source)
    except SettingsError as exc:
        raise exc.in_file(source) from None


def config_from(data: Mapping[str, Any], source: Path | None = None) -> Config:
    """The configuration a parsed TOML document holds.

    The file's layout is the users' (a sensor's table holds its analyte
    name and its probe's K beside its sensor settings); this function maps
    it onto the settings classes and binds every value with
    :func:`~jaiabot_sensors.binding.bind`, so each key is checked by the
    one set of rules.

    Raises:
        SettingsError: a key is unknown or a value bad (the error names the key).
    """
    for name in data:
        if name not in TABLES:
            raise expected(quote_key(name), f"one of the keys {', '.join(TABLES)} (unknown key)")
    base = EngineSettings()

    defaults = base.default_sensor
    if "sensor_defaults" in data:
        defaults = bind(
            SensorSettings, _table(data, "sensor_defaults"), key="sensor_defaults", start=defaults
        )

    # A sensor's table starts from what the engine would use without it:
    # [sensor_defaults], except that the second fluorometer stays off unless
    # its own table switches it on (EngineSettings.for_sensor, §6.2 #20).
    unlisted = dataclasses.replace(base, default_sensor=defaults)
    sensors: dict[SensorKey, SensorSettings] = {}
    analytes: dict[int, str] = {}
    calibration = CalibrationSettings()
    for name, raw in _table(data, "sensors").items():
        where = f"sensors.{quote_key(name)}"
        try:
            key = SensorKey.from_setting(name, "toml")
        except ValueError as exc:
            raise SettingsError(where, str(exc)) from None
        if not isinstance(raw, dict):
            raise expected(where, "a table", raw)
        table = dict(raw)
        if key.sensor == _C_FLUOR and "analyte_name" in table:
            analytes[key.instance] = _analyte(f"{where}.analyte_name", table.pop("analyte_name"))
        if key.sensor == _OEM_EC and "probe_k" in table:
            k = {"ec_probe_k": table.pop("probe_k")}
            try:
                calibration = bind(CalibrationSettings, k)
            except SettingsError as exc:  # the file's name for it, in the EC's table
                raise SettingsError(f"{where}.probe_k", exc.message) from None
        start = unlisted.for_sensor(key)
        if key.sensor == _C_FLUOR and "fluorometer" in table:
            # Only a fluorometer has coefficients (for every other sensor the
            # key is unknown); a table given is the whole of them.
            coefficients = bind(
                FluorometerCoefficients, table.pop("fluorometer"), key=f"{where}.fluorometer"
            )
            start = dataclasses.replace(start, fluorometer=coefficients)
        sensors[key] = bind(SensorSettings, table, key=where, start=start)

    link = bind(EngineSettings, _table(data, "link"), key="link", start=base)
    engine = dataclasses.replace(link, sensors=sensors, default_sensor=defaults)

    processing = _processing(_table(data, "processing"), analytes)
    qc = _qc(_table(data, "qc"), engine)
    science = bind(ScienceSettings, _table(data, "science"), key="science")
    fleet = bind(FleetSettings, _table(data, "fleet"), key="fleet")
    return Config(
        engine=engine,
        processing=dataclasses.replace(processing, qc=qc),
        science=science,
        fleet=fleet,
        calibration=calibration,
        source=source,
    )


def _processing(table: Mapping[str, Any], analytes: dict[int, str]) -> ProcessingSettings:
    table = dict(table)
    ranges: dict[tuple[int, str], tuple[float, float] | None] = {}
    if "ranges" in table:
        raw = table.pop("ranges")
        if not isinstance(raw, dict):
            raise expected("processing.ranges", "a table of sensor tables", raw)
        for name, limits in raw.items():
            where = f"processing.ranges.{quote_key(name)}"
            try:
                sensor = SensorKey.from_setting(name, "toml").sensor
            except ValueError as exc:
                raise SettingsError(where, str(exc)) from None
            if not isinstance(limits, dict):
                raise expected(where, "a table of field = [low, high] or false", limits)
            ranges.update(_ranges(where, sensor, limits))
    start = ProcessingSettings(analyte_names=analytes, ranges=ranges)
    return bind(ProcessingSettings, table, key="processing", start=start)


def _ranges(
    where: str, sensor: int, limits: Mapping[str, Any]
) -> dict[tuple[int, str], tuple[float, float] | None]:
    from jaiabot_sensors.processing import DRIVERS

    driver = DRIVERS.get(sensor)
    checked = driver.reading_type.CHECKED if driver is not None else ()
    out: dict[tuple[int, str], tuple[float, float] | None] = {}
    for name, value in limits.items():
        key = f"{where}.{quote_key(name)}"
        if name not in checked:
            raise expected(key, f"one of the checked quantities {', '.join(checked)}", name)
        if value is False:
            out[sensor, name] = None
            continue
        lo, hi = bind_value(tuple[float, float], value, key=key)
        if lo > hi:
            raise expected(key, "[low, high] with low <= high", value)
        out[sensor, name] = (lo, hi)
    return out


def _qc(table: Mapping[str, Any], engine: EngineSettings) -> QcSettings:
    """The [qc] tables (qc.config), with each sensor's sampling interval."""
    intervals = {key: 1.0 / s.sample_rate for key, s in engine.sensors.items()}
    return parse_qc(
        table, intervals=intervals, default_interval=1.0 / engine.default_sensor.sample_rate
    )


def _analyte(where: str, value: object) -> str:
    if not isinstance(value, str):
        raise expected(where, "a string", value)
    try:
        return check_analyte(value)
    except ValueError:
        raise expected(
            where, f"printable text of at most {MAX_ANALYTE_BYTES} UTF-8 bytes", value
        ) from None


def _table(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise expected(name, "a table", table)
    return table


# --------------------------------------------------------------------------- the reference

#: The tables :func:`schema` draws, in the file's order: header, class, what it is.
_SCHEMA_TABLES: tuple[tuple[str, type, str], ...] = (
    ("link", EngineSettings, "the link"),
    ("sensor_defaults", SensorSettings, "every sensor without a table of its own"),
    ("sensors.TURNER__C_FLUOR.fluorometer", FluorometerCoefficients, "sent in a C-FLUOR's cfg"),
    ("processing", ProcessingSettings, "the processing pipeline"),
    ("science", ScienceSettings, "merged record, casts, export"),
    ("fleet", FleetSettings, "identity, publishing, outbox"),
)

_KEY_COLUMN = 32
_WIDTH = 96  # the docstring indents the block by 4


def schema() -> str:
    """The file's keys with their defaults, units, limits and meaning, as TOML.

    Drawn from the settings classes' fields (:func:`jaiabot_sensors.binding.setting`),
    the one place they are written: the module docstring holds this text
    (``scripts/gen_config_schema.py`` writes it there, a test checks it).
    """
    lines: list[str] = []
    for header, cls, what in _SCHEMA_TABLES:
        lines.append("")
        lines += _line(f"[{header}]", f"{what} ({cls.__name__})")
        default = cls()
        plain = unbind(default, form="toml")
        tables = []
        for name in fields(cls):
            info = field_info(cls, name)
            comment = info["doc"]
            detail = "; ".join(x for x in (info["unit"], info["limits"]) if x)
            comment += f" ({detail})" if detail else ""
            value = getattr(default, name)
            if isinstance(value, Mapping):
                tables.append((f"[{header}.{name}]", comment))
                continue
            if value is None:
                lines += _line(f"# {name} = {_toml(info['example'])}", comment)
                continue
            lines += _line(f"{name} = {_toml(plain[name])}", comment)
        for table, comment in tables:
            lines += _line(table, comment)
    return "\n".join(lines[1:]) + "\n"


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return json.dumps(value, ensure_ascii=False)


def _line(text: str, comment: str) -> list[str]:
    if len(text) > _KEY_COLUMN and text.endswith("]") and "[" in text and "=" in text:
        # A long array, one item a line.
        name, _, items = text.partition(" = [")
        body = [f"  {item}," for item in items[:-1].split(", ")]
        return [*_line(f"{name} = [", comment), *body, "]"]
    room = _WIDTH - _KEY_COLUMN - 2
    wrapped = textwrap.wrap(comment, room, subsequent_indent="  ") or [""]
    first = (
        f"{text:<{_KEY_COLUMN}}# {wrapped[0]}"
        if len(text) < _KEY_COLUMN
        else f"{text}  # {wrapped[0]}"
    )
    return [first] + [f"{'':<{_KEY_COLUMN}}# {more}" for more in wrapped[1:]]
