"""The TOML configuration: defaults, every key, and errors that name the key."""

from __future__ import annotations

import re
import textwrap
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaiabot_sensors import binding
from jaiabot_sensors import config as config_module
from jaiabot_sensors.config import Config, ConfigError, load_config, parse_config
from jaiabot_sensors.fleet.settings import FleetSettings
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.processing import ProcessingSettings
from jaiabot_sensors.science_settings import ScienceSettings
from jaiabot_sensors.settings import (
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
    SensorSettings,
)

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "jaiabot-sensors.toml"
CF2 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2)
CF1 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 1)
TSYS = SensorKey(Sensor.Value("TSYS01__SENSOR"))


def _error(text: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    return info.value


def test_no_file_gives_working_defaults() -> None:
    c = load_config(None)
    assert c == Config()
    assert c.engine == EngineSettings()
    assert c.processing == ProcessingSettings()
    assert not c.engine.for_sensor(CF2).enabled  # §6.2 #20
    assert c.engine.for_sensor(CF1).enabled


def test_empty_file_equals_the_defaults(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text("")
    c = load_config(f)
    assert (c.engine, c.processing, c.source) == (EngineSettings(), ProcessingSettings(), f)


def test_example_file_loads_and_shows_every_key() -> None:
    c = load_config(EXAMPLE)
    assert c.processing.latitude == 41.52
    assert c.processing.analyte_names == {1: "chlorophyll", 2: "rhodamine"}
    assert not c.engine.for_sensor(CF2).enabled
    assert c.engine.for_sensor(CF1).fluorometer == FluorometerCoefficients()
    text = EXAMPLE.read_text()
    doc = config_module.__doc__ or ""
    for table, cls, _ in config_module._SCHEMA_TABLES:
        for name in binding.fields(cls):
            # A key, or a table of its own ([science.attributes]).
            shown = (rf"^#? ?{name} = ", rf"^\[{re.escape(table)}\.{name}\]")
            assert any(re.search(p, text, re.M) for p in shown), (
                f"{table}.{name} not in the example"
            )
            assert any(
                re.search(p, doc, re.M) for p in (rf"\b{name} = ", rf"\[{table}\.{name}\]")
            ), f"{table}.{name} not in the schema docstring"


# --------------------------------------------------------------------------- the schema, once

EXAMPLES = sorted(EXAMPLE.parent.glob("*.toml"))
NO_DEFAULT = object()


def _schema_default(path: tuple[str, ...], key: str) -> object:
    """The default of one key of the file, from the settings classes.

    Raises:
        KeyError: the schema has no such key.
    """
    from jaiabot_sensors.calibration import CalibrationSettings
    from jaiabot_sensors.processing import DRIVERS
    from jaiabot_sensors.qc.config import DEFAULTS
    from jaiabot_sensors.science_settings import DEFAULT_ATTRIBUTES

    def of(obj: object) -> object:
        if key in binding.fields(type(obj)) and getattr(obj, key) is None:
            return NO_DEFAULT  # unset unless set (shown commented out)
        return binding.unbind(obj, form="toml")[key]

    match path:
        case ("link",):
            return of(EngineSettings())
        case ("sensor_defaults",):
            return of(SensorSettings())
        case ("sensors", name):
            if key == "probe_k" and name == "ATLAS_SCIENTIFIC__OEM_EC":
                return CalibrationSettings().ec_probe_k
            if key == "analyte_name" and SensorKey.parse(name).sensor == CF1.sensor:
                return NO_DEFAULT  # none unless set: any value says "not a default"
            return of(EngineSettings().for_sensor(SensorKey.from_setting(name, "toml")))
        case ("sensors", name, "fluorometer") if SensorKey.parse(name).sensor == CF1.sensor:
            return of(FluorometerCoefficients())
        case ("processing",):
            return of(ProcessingSettings())
        case ("processing", "ranges", name):
            ranges = DRIVERS[SensorKey.parse(name).sensor].reading_type.RANGES
            limits = ranges[key]
            return list(limits) if limits is not None else False
        case ("science",):
            return of(ScienceSettings())
        case ("science", "attributes"):
            return DEFAULT_ATTRIBUTES[key]
        case ("qc", variable, "qartod"):
            return DEFAULTS[variable].to_ioos()[key]
        case ("fleet",):
            return of(FleetSettings())
    raise KeyError(".".join(path))


_LINE = re.compile(r"^(#\s?)?([A-Za-z_]\w*) = ([^#]*)(#.*)?$")


def _schema_problems(text: str) -> list[str]:
    """What a TOML text shows that the schema does not say.

    Every key must be one of the schema's (a commented-out one too), and its
    value the default unless its comment says "not a default".
    """
    doc = tomllib.loads(text)
    problems = []
    path: tuple[str, ...] = ()
    for line in text.splitlines():
        if line.startswith("["):
            header = line.partition("#")[0].strip()
            table = tomllib.loads(header)
            path = ()
            while isinstance(table, dict) and len(table) == 1:
                ((name, table),) = table.items()
                path = (*path, name)
            continue
        found = _LINE.match(line)
        if found is None:
            continue
        commented, key, _, comment = found.groups()
        where = ".".join((*path, key))
        try:
            default = _schema_default(path, key)
        except KeyError:
            problems.append(f"{where}: not a key of the schema")
            continue
        if commented or "not a default" in (comment or ""):
            continue
        value: Any = doc
        for part in (*path, key):
            value = value[part]
        if value != default:
            problems.append(f"{where} = {value!r}, but its default is {default!r}")
    return problems


def _docstring_blocks() -> list[str]:
    doc = config_module.__doc__ or ""
    blocks = re.findall(r"::\n\n((?:    .*\n|\n)+)", doc)
    return [textwrap.dedent(block).strip("\n") + "\n" for block in blocks]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_an_example_names_only_schema_keys_at_their_defaults(path: Path) -> None:
    load_config(path)
    assert _schema_problems(path.read_text()) == []


def test_the_docstring_names_only_schema_keys_at_their_defaults() -> None:
    blocks = _docstring_blocks()
    assert len(blocks) == 2
    for block in blocks:
        parse_config(block)
        assert _schema_problems(block) == []


def test_the_docstring_schema_is_drawn_from_the_settings() -> None:
    block = _docstring_blocks()[0]
    assert block == f"# BEGIN SCHEMA\n{config_module.schema()}# END SCHEMA\n", (
        "the schema in config.py's docstring is stale: run scripts/gen_config_schema.py"
    )


def test_the_schema_check_finds_an_unknown_key_and_a_changed_default() -> None:
    assert _schema_problems("[link]\nmin_send_interval = 1.1\n") == []
    assert _schema_problems("[link]\nmin_send_interval = 2.0\n") == [
        "link.min_send_interval = 2.0, but its default is 1.1"
    ]
    assert _schema_problems("[link]\nmin_send_interval = 2.0  # not a default\n") == []
    assert _schema_problems("[link]\n# speed = 1\n") == ["link.speed: not a key of the schema"]
    assert _schema_problems('[sensors."TURNER__C_FLUOR/2"]\nenabled = true\n') == [
        "sensors.TURNER__C_FLUOR/2.enabled = True, but its default is False"
    ]
    assert _schema_problems("[qc.ph.qartod]\nspike_test = {}\n") != []


def test_every_field_has_its_line_of_the_schema() -> None:
    for _, cls, _ in config_module._SCHEMA_TABLES:
        for name in binding.fields(cls):
            info = binding.field_info(cls, name)
            assert info.get("doc"), f"{cls.__name__}.{name} has no doc"


def test_every_key_is_applied() -> None:
    c = parse_config(
        """
        [link]
        min_send_interval = 2
        discovery_backoff = [2.0, 60]
        max_queued_requests = 10
        avoid_zero_crc_lsb = false

        [sensor_defaults]
        sample_rate = 5
        stale_periods = 3.0

        [sensors.TSYS01__SENSOR]
        sample_rate = 2

        [sensors."TURNER__C_FLUOR/2"]
        enabled = true
        analyte_name = "rhodamine"
        [sensors."TURNER__C_FLUOR/2".fluorometer]
        offset = 0.125
        coefficient = 12.5
        serial_number = 1234

        [processing]
        temperature_sources = ["ATLAS_SCIENTIFIC__OEM_DO", "AML__SENSOR"]
        latitude = -33.9
        longitude = 151.2
        stale_age = 2.5
        barometric_pressure = 990
        assumed_salinity = 0
        hampel_window = 9
        hampel_threshold = 4

        [processing.ranges.ATLAS_SCIENTIFIC__OEM_PH]
        temperature = [0, 30]
        ph = false
        """
    )
    e, p = c.engine, c.processing
    assert (e.min_send_interval, e.discovery_backoff, e.max_queued_requests) == (
        2.0,
        (2.0, 60.0),
        10,
    )
    assert e.avoid_zero_crc_lsb is False
    assert (e.default_sensor.sample_rate, e.default_sensor.stale_periods) == (5, 3.0)
    assert e.for_sensor(TSYS).sample_rate == 2
    assert e.for_sensor(TSYS).stale_periods == 3.0  # from [sensor_defaults]
    cf2 = e.for_sensor(CF2)
    assert (cf2.enabled, cf2.sample_rate) == (True, 5)
    assert cf2.fluorometer == FluorometerCoefficients(0.125, 12.5, 1234)
    assert p.analyte_names == {2: "rhodamine"}
    assert p.temperature_sources == (
        SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO")),
        SensorKey(Sensor.Value("AML__SENSOR")),
    )
    assert (p.latitude, p.longitude, p.stale_age) == (-33.9, 151.2, 2.5)
    assert (p.barometric_pressure, p.assumed_salinity) == (990.0, 0.0)
    assert (p.hampel_window, p.hampel_threshold) == (9, 4.0)
    ph = Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH")
    assert p.ranges == {(ph, "temperature"): (0.0, 30.0), (ph, "ph"): None}


def test_sensor_defaults_do_not_switch_the_second_fluorometer_on() -> None:
    c = parse_config("[sensor_defaults]\nenabled = true\nsample_rate = 4\n")
    assert not c.engine.for_sensor(CF2).enabled
    c = parse_config('[sensors."TURNER__C_FLUOR/2"]\nanalyte_name = "x"\n')
    assert not c.engine.for_sensor(CF2).enabled
    assert c.engine.for_sensor(CF2).sample_rate == 10


@pytest.mark.parametrize(
    ("text", "key", "expected"),
    [
        ("colour = 1", "colour", "unknown key"),
        ("[link]\nspeed = 1", "link.speed", "unknown key"),
        ("[link]\nmin_send_interval = 0.5", "link.min_send_interval", "overruns"),
        ("[link]\nmin_send_interval = 'fast'", "link.min_send_interval", "a finite number"),
        ("[link]\ndiscovery_backoff = [1]", "link.discovery_backoff", "an array of 2"),
        ("[link]\ndiscovery_backoff = [1, 'x']", "link.discovery_backoff[1]", "a finite number"),
        ("[link]\navoid_zero_crc_lsb = 1", "link.avoid_zero_crc_lsb", "true or false"),
        ("[science]\nlive_record = 1", "science.live_record", "true or false"),
        ("[sensor_defaults]\nsample_rate = 0", "sensor_defaults.sample_rate", "1..100"),
        ("[sensor_defaults]\nsample_rate = 2.5", "sensor_defaults.sample_rate", "an integer"),
        ("[sensor_defaults]\nsample_rate = true", "sensor_defaults.sample_rate", "an integer"),
        ("[sensors.NOPE]", "sensors.NOPE", "a sensor name"),
        ("[sensors.NONE]", "sensors.NONE", "a sensor name"),
        (
            '[sensors."ATLAS_SCIENTIFIC__OEM_EC/2"]',
            'sensors."ATLAS_SCIENTIFIC__OEM_EC/2"',
            "instance 1",
        ),
        ('[sensors."TURNER__C_FLUOR/3"]', 'sensors."TURNER__C_FLUOR/3"', "a sensor name"),
        ("sensors = 3", "sensors", "a table"),
        (
            "[sensors.TSYS01__SENSOR]\nanalyte_name = 'x'",
            "sensors.TSYS01__SENSOR.analyte_name",
            "unknown key",
        ),
        (
            "[sensors.TSYS01__SENSOR.fluorometer]\noffset = 1",
            "sensors.TSYS01__SENSOR.fluorometer",
            "unknown key",
        ),
        (
            "[sensors.TURNER__C_FLUOR]\nanalyte_name = 5",
            "sensors.TURNER__C_FLUOR.analyte_name",
            "a string",
        ),
        (
            f"[sensors.TURNER__C_FLUOR]\nanalyte_name = '{'x' * 32}'",
            "sensors.TURNER__C_FLUOR.analyte_name",
            "31 UTF-8 bytes",
        ),
        (
            "[sensors.TURNER__C_FLUOR.fluorometer]\ngain = 1",
            "sensors.TURNER__C_FLUOR.fluorometer.gain",
            "unknown key",
        ),
        (
            "[sensors.TURNER__C_FLUOR.fluorometer]\noffset = nan",
            "sensors.TURNER__C_FLUOR.fluorometer.offset",
            "a finite number",
        ),
        (
            "[sensors.TURNER__C_FLUOR.fluorometer]\nserial_number = 1.5",
            "sensors.TURNER__C_FLUOR.fluorometer.serial_number",
            "an integer",
        ),
        ("[processing]\nlatitude = 91", "processing.latitude", "-90..90"),
        ("[processing]\nlatitude = inf", "processing.latitude", "a finite number"),
        (
            "[processing]\ntemperature_sources = 'TSYS01__SENSOR'",
            "processing.temperature_sources",
            "an array",
        ),
        (
            "[processing]\ntemperature_sources = ['X']",
            "processing.temperature_sources[0]",
            "a sensor name",
        ),
        (
            "[processing]\ntemperature_sources = ['ATLAS_SCIENTIFIC__OEM_EC']",
            "processing.temperature_sources",
            "no water temperature",
        ),
        ("[processing]\nassumed_salinity = 50", "processing.assumed_salinity", "0..42"),
        ("[processing]\nhampel_window = 0", "processing.hampel_window", ">= 1"),
        ("[processing]\nanalyte_names = {}", "processing.analyte_names", "unknown key"),
        (
            "[processing.ranges.TSYS01__SENSOR]\nph = [0, 14]",
            "processing.ranges.TSYS01__SENSOR.ph",
            "checked quantities",
        ),
        (
            "[processing.ranges.TSYS01__SENSOR]\ntemperature = [5, 1]",
            "processing.ranges.TSYS01__SENSOR.temperature",
            "low <= high",
        ),
        (
            "[processing.ranges.TSYS01__SENSOR]\ntemperature = true",
            "processing.ranges.TSYS01__SENSOR.temperature",
            "an array",
        ),
        ("[processing.ranges]\nTSYS01__SENSOR = 1", "processing.ranges.TSYS01__SENSOR", "a table"),
    ],
)
def test_errors_name_the_key(text: str, key: str, expected: str) -> None:
    err = _error(text)
    assert err.key == key
    assert expected in str(err)
    assert str(err).startswith(f"{key}: ")


def test_not_toml() -> None:
    err = _error("[link\nx = ")
    assert err.key == ""
    assert "valid TOML" in str(err)
    assert "line 1" in str(err)  # tomllib says where


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text("[processing]\nlatitude = 'north'\n")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert info.value.path == f
    assert str(info.value).startswith(f"{f}: processing.latitude: expected a finite number")
    with pytest.raises(ConfigError, match="readable"):
        load_config(tmp_path / "missing.toml")


toml_values = st.recursive(
    st.one_of(
        st.booleans(),
        st.integers(-(2**63), 2**63 - 1),
        st.floats(),
        st.text(max_size=40),
        st.sampled_from(["TSYS01__SENSOR", "TURNER__C_FLUOR/2", "BLUE_ROBOTICS__BAR30"]),
    ),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=8,
)

known = {
    "link": list(binding.fields(EngineSettings)),
    "sensor_defaults": list(binding.fields(SensorSettings)),
    "processing": [*ProcessingSettings.__dataclass_fields__, "ranges"],
}


@st.composite
def documents(draw: st.DrawFn) -> dict[str, Any]:
    doc: dict[str, Any] = {}
    for table, keys in known.items():
        if draw(st.booleans()):
            doc[table] = draw(st.dictionaries(st.sampled_from(keys), toml_values, max_size=4))
    if draw(st.booleans()):
        sensor_names = st.sampled_from(["TSYS01__SENSOR", "TURNER__C_FLUOR/2", "X", "AML__SENSOR"])
        sensor_keys = st.sampled_from([*known["sensor_defaults"], "fluorometer", "analyte_name"])
        tables = st.dictionaries(sensor_keys, toml_values, max_size=3)
        doc["sensors"] = draw(st.dictionaries(sensor_names, tables, max_size=3))
    return doc


@settings(deadline=None)
@given(doc=documents())
def test_any_document_gives_a_config_or_a_config_error(doc: dict[str, Any]) -> None:
    try:
        c = config_module.config_from(doc, None)
    except ConfigError:
        return  # any other exception fails the test
    assert isinstance(c.engine, EngineSettings)
    assert isinstance(c.processing, ProcessingSettings)


# Every numeric setting has a range, checked by the settings themselves (so a
# library user gets it too) and named by its TOML key here (issue 9.5).
INVALID_SETTINGS: list[tuple[str, str, str]] = [
    ("link", "min_send_interval = 0.9", "overruns"),
    ("link", "min_send_interval = nan", "a finite number"),
    ("link", "discovery_backoff = [0.0, 30.0]", "0 < first <= max"),
    ("link", "discovery_backoff = [5.0, 1.0]", "0 < first <= max"),
    ("link", "discovery_backoff = [1.0, inf]", "a finite number"),
    ("link", "discovery_quiet = -0.5", "> 0"),
    ("link", "discovery_quiet = 0", "> 0"),
    ("link", "silence_timeout = 0", ">= 1.5 s"),
    ("link", "silence_timeout = 1.2", ">= 1.5 s"),
    ("link", "silence_timeout = -inf", "a finite number"),
    ("link", "solicit_window = -1", ">= 1 s"),
    ("link", "solicit_window = 0.5", ">= 1 s"),
    ("link", "reset_tolerance = -1", "> 0"),
    ("link", "reset_tolerance = 0", "> 0"),
    ("link", "metadata_refresh_interval = -1", "0 (off) or >= solicit_window"),
    ("link", "metadata_refresh_interval = 2", "0 (off) or >= solicit_window"),
    ("link", "metadata_refresh_interval = nan", "a finite number"),
    ("link", "max_queued_requests = 0", ">= 1"),
    ("link", "discovery_retries = -1", "0..10"),
    ("link", "discovery_retries = 11", "0..10"),
    ("sensor_defaults", "first_sample_timeout = 0", "> 0"),
    ("sensor_defaults", "first_sample_timeout = inf", "a finite number"),
    ("sensor_defaults", "max_cfg_attempts = 0", ">= 1"),
    ("sensor_defaults", "failed_retry_interval = -60", "> 0"),
    ("sensor_defaults", "stale_periods = 0.5", ">= 1"),
    ("sensor_defaults", "min_stale_timeout = -1", "> 0"),
    ("sensor_defaults", "min_stale_timeout = 0", "> 0"),
    ("sensor_defaults", "sample_rate = 101", "1..100"),
    ("sensor_defaults", 'required = "no"', "true or false"),
    ("sensors.TSYS01__SENSOR", "min_stale_timeout = -0.1", "> 0"),
    ("sensors.TSYS01__SENSOR", "stale_periods = nan", "a finite number"),
    ("processing", "stale_age = 0", "> 0"),
    ("processing", "latitude = -91", "-90..90"),
    ("processing", "longitude = 400", "-360..360"),
    ("processing", "barometric_pressure = 200", "500..1100"),
    ("processing", "assumed_salinity = -1", "0..42"),
    ("processing", "hampel_window = 100000", "<= 1000"),
    ("processing", "hampel_threshold = 0", "> 0"),
    ("processing", "hampel_threshold = nan", "a finite number"),
]


@pytest.mark.parametrize(("table", "line", "expected"), INVALID_SETTINGS)
def test_every_invalid_setting_is_refused_naming_its_key(
    table: str, line: str, expected: str
) -> None:
    name = line.partition(" = ")[0]
    err = _error(f"[{table}]\n{line}\n")
    assert err.key.partition("[")[0] == f"{table}.{name}"
    assert expected in str(err)


def test_every_numeric_setting_has_an_invalid_case() -> None:
    covered = {(t.split(".")[0], line.partition(" = ")[0]) for t, line, _ in INVALID_SETTINGS}
    numeric = (int, float, tuple[float, float], float | None)
    tables = {
        "link": binding.fields(EngineSettings),
        "sensor_defaults": binding.fields(SensorSettings),
        "processing": binding.fields(ProcessingSettings),
    }
    for table, fields in tables.items():
        for name, hint in fields.items():
            if hint in numeric:
                assert (table, name) in covered, f"{table}.{name} has no invalid case"


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("silence_timeout", 0.0),
        ("silence_timeout", float("nan")),
        ("reset_tolerance", -1.0),
        ("discovery_quiet", -0.5),
        ("solicit_window", -4.0),
        ("metadata_refresh_interval", float("inf")),
        ("min_send_interval", float("nan")),
        ("max_queued_requests", True),
    ],
)
def test_library_users_get_the_same_checks(field: str, value: object) -> None:
    with pytest.raises((ValueError, TypeError), match=field):
        EngineSettings(**{field: value})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("min_stale_timeout", -1.0),
        ("first_sample_timeout", float("nan")),
        ("failed_retry_interval", float("inf")),
        ("stale_periods", float("nan")),
        ("max_cfg_attempts", 1.5),
        ("enabled", 1),
    ],
)
def test_sensor_settings_checks_name_the_field(field: str, value: object) -> None:
    with pytest.raises((ValueError, TypeError), match=field):
        SensorSettings(**{field: value})  # type: ignore[arg-type]


def test_the_live_record_is_off_unless_asked_for() -> None:
    assert load_config(None).science.live_record is False
    assert binding.bind(ScienceSettings, {"live_record": True}).live_record is True


def test_the_ec_probe_k_is_read_from_the_ec_table() -> None:
    c = parse_config("[sensors.ATLAS_SCIENTIFIC__OEM_EC]\nprobe_k = 0.1\nsample_rate = 5\n")
    assert c.calibration.ec_probe_k == 0.1
    ec = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
    assert c.engine.for_sensor(ec).sample_rate == 5
    assert parse_config("").calibration.ec_probe_k == 1.0
    assert load_config(EXAMPLE).calibration.ec_probe_k == 1.0
    for bad in ("10.0", '"0.1"', "true"):
        with pytest.raises(ConfigError) as err:
            parse_config(f"[sensors.ATLAS_SCIENTIFIC__OEM_EC]\nprobe_k = {bad}\n")
        assert err.value.key == "sensors.ATLAS_SCIENTIFIC__OEM_EC.probe_k"
    with pytest.raises(ConfigError) as err:  # only the EC has a probe K
        parse_config("[sensors.ATLAS_SCIENTIFIC__OEM_PH]\nprobe_k = 1.0\n")
    assert "probe_k" in err.value.key


# Issue 15.4 and 15.10: values that used to raise RecursionError or ValueError
# out of the loader, QC thresholds that were accepted although they flag every
# sample or nothing, and strings echoed whole.
REFUSED_15: list[tuple[str, str, str]] = [
    ("x = " + "[" * 5000 + "]" * 5000, "", "nested too deeply"),
    ("x = " + "{a = " * 3000 + "1" + "}" * 3000, "", "nested too deeply"),
    ("x = " + "9" * 5000, "", "cannot be read"),
    (
        "[qc.salinity.qartod.rate_of_change_test]\nthreshold = -1",
        "qc.salinity.qartod.rate_of_change_test.threshold",
        "> 0",
    ),
    (
        "[qc.salinity.qartod.rate_of_change_test]\nthreshold = 2\nfail_threshold = 1",
        "qc.salinity.qartod.rate_of_change_test.threshold",
        "must not exceed fail_threshold",
    ),
    (
        "[qc.salinity.qartod.gross_range_test]\nfail_span = [40, 0]",
        "qc.salinity.qartod.gross_range_test.fail_span",
        "low <= high",
    ),
    (
        "[qc.salinity.qartod.gross_range_test]\nfail_span = [0, 40]\nsuspect_span = [-1, 50]",
        "qc.salinity.qartod.gross_range_test.suspect_span",
        "within fail_span",
    ),
    (
        "[qc.salinity.qartod.spike_test]\nsuspect_threshold = 5\nfail_threshold = 1",
        "qc.salinity.qartod.spike_test.suspect_threshold",
        "must not exceed fail_threshold",
    ),
    (
        "[qc.salinity.qartod.spike_test]\nfail_threshold = -3",
        "qc.salinity.qartod.spike_test.fail_threshold",
        "> 0",
    ),
    (
        "[qc.salinity.qartod.flat_line_test]\nsuspect_threshold = 10\nfail_threshold = 5",
        "qc.salinity.qartod.flat_line_test.suspect_threshold",
        "must not exceed fail_threshold",
    ),
    (
        "[qc.salinity.qartod.flat_line_test]\n"
        "suspect_threshold = 5\nfail_threshold = 10\ntolerance = -0.1",
        "qc.salinity.qartod.flat_line_test.tolerance",
        ">= 0",
    ),
    (
        '[sensors."TURNER__C_FLUOR/1"]\nanalyte_name = "chl\\u0000a"',
        'sensors."TURNER__C_FLUOR/1".analyte_name',
        "printable",
    ),
    (
        '[sensors."TURNER__C_FLUOR/1"]\nanalyte_name = "chl\\u001b[2Ja"',
        'sensors."TURNER__C_FLUOR/1".analyte_name',
        "printable",
    ),
    ('[science.attributes]\ntitle = "a\\u0000b"', "science.attributes.title", "printable"),
]


@pytest.mark.parametrize(("text", "key", "expected"), REFUSED_15)
def test_unusable_values_are_config_errors_naming_the_key(
    text: str, key: str, expected: str
) -> None:
    err = _error(text)
    assert err.key == key
    assert expected in str(err)
    assert "expected expected" not in str(err)
    assert len(str(err)) < 400  # whatever the value, the message stays short


def test_a_qc_value_of_the_wrong_kind_is_said_once() -> None:
    # Was "expected expected a finite number, got nan".
    err = _error("[qc.salinity.qartod.spike_test]\nsuspect_threshold = nan")
    assert str(err) == (
        "qc.salinity.qartod.spike_test.suspect_threshold: expected a finite number, got nan"
    )


def test_a_long_value_is_quoted_bounded() -> None:
    # Was the whole 100 KB string in the message.
    err = _error(f'[sensors."TURNER__C_FLUOR/1"]\nanalyte_name = "{"a" * 100_000}"')
    assert err.key == 'sensors."TURNER__C_FLUOR/1".analyte_name'
    assert "31 UTF-8 bytes" in str(err)
    assert len(str(err)) < 200
    err = _error(f"[qc.{'x' * 10_000}]")
    assert len(str(err)) < 300


def test_library_users_get_the_qc_and_analyte_checks() -> None:
    from jaiabot_sensors.qc.config import FlatLine, GrossRange, RateOfChange, Spike

    for build in (
        lambda: RateOfChange(threshold=-1.0),
        lambda: RateOfChange(threshold=float("nan")),
        lambda: GrossRange(fail_span=(10.0, 0.0)),
        lambda: GrossRange(fail_span=(0.0, 10.0), suspect_span=(-1.0, 5.0)),
        lambda: Spike(suspect_threshold=2.0, fail_threshold=1.0),
        lambda: FlatLine(suspect_threshold=-1.0, fail_threshold=5.0),
        lambda: ProcessingSettings(analyte_names={1: "a\x00b"}),
        lambda: ProcessingSettings(analyte_names={1: "x" * 32}),
        lambda: ProcessingSettings(analyte_names={3: "x"}),
    ):
        with pytest.raises(ValueError, match="must"):
            build()


def test_a_pressure_or_salinity_source_that_carries_none_is_refused_naming_the_key(
    tmp_path: Path,
) -> None:
    for key, sensor in (
        ("pressure_source", "TSYS01__SENSOR"),
        ("salinity_source", "BLUE_ROBOTICS__BAR30"),
    ):
        path = tmp_path / f"{key}.toml"
        path.write_text(f'[processing]\n{key} = "{sensor}"\n')
        with pytest.raises(ConfigError, match=key):
            load_config(path)
