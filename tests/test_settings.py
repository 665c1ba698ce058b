"""Settings: validation, and that every fluorometer cfg fits one frame to the board."""

from __future__ import annotations

import contextlib
import dataclasses
import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaiabot_sensors import binding, catalog
from jaiabot_sensors.binding import SettingsError, bind, unbind
from jaiabot_sensors.capture import decode_engine_config, encode_engine_config
from jaiabot_sensors.engine.scheduler import cfg_request
from jaiabot_sensors.engine.sensor_record import SensorRecord
from jaiabot_sensors.events import SensorInfo
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.processing.settings import TEMPERATURE_SENSORS, ProcessingSettings
from jaiabot_sensors.qc.config import DEFAULTS, VariableQc
from jaiabot_sensors.science_settings import ScienceSettings
from jaiabot_sensors.settings import (
    SECOND_FLUOROMETER,
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
    SensorSettings,
)
from jaiabot_sensors.wire import MAX_REQUEST_FRAME, encode_request

_FINITE = st.floats(min_value=-9.999e29, max_value=9.999e29)


@given(
    offset=_FINITE,
    coefficient=_FINITE,
    serial=st.integers(min_value=-(2**31), max_value=2**31 - 1),
    rate=st.integers(min_value=1, max_value=100),
)
def test_any_fluorometer_cfg_fits_a_frame_under_128_bytes(
    offset: float, coefficient: float, serial: int, rate: int
) -> None:
    coeffs = FluorometerCoefficients(offset, coefficient, serial)
    info = SensorInfo(SECOND_FLUOROMETER, None, False, None)
    sensor = SensorRecord(
        SECOND_FLUOROMETER, SensorSettings(sample_rate=rate, fluorometer=coeffs), info
    )
    req = cfg_request(sensor)
    req.time = 2**64 - 1  # the longest varint
    assert len(encode_request(req)) <= MAX_REQUEST_FRAME
    # ten significant digits survive the board's atof
    for (_, text), value in zip(coeffs.cfg_pairs()[:2], (offset, coefficient), strict=True):
        assert float(text) == pytest.approx(value, rel=1e-9, abs=0.0)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), 1e30, -1e31])
def test_absurd_fluorometer_coefficients_are_refused(value: float) -> None:
    with pytest.raises(ValueError, match="coefficient"):
        FluorometerCoefficients(coefficient=value)


@pytest.mark.parametrize("rate", [0, 101, 2.5, True])
def test_sample_rate_must_be_an_integer_hz_from_1_to_100(rate: object) -> None:
    with pytest.raises((ValueError, TypeError)):
        SensorSettings(sample_rate=rate)  # type: ignore[arg-type]


def test_pacing_below_one_second_is_refused() -> None:
    with pytest.raises(ValueError, match="1 s"):
        EngineSettings(min_send_interval=0.5)


def test_second_fluorometer_is_off_unless_listed() -> None:
    assert not EngineSettings().for_sensor(SECOND_FLUOROMETER).enabled
    other = EngineSettings(sensors={SensorKey(2): SensorSettings(sample_rate=5)})
    assert not other.for_sensor(SECOND_FLUOROMETER).enabled
    on = EngineSettings(sensors={SECOND_FLUOROMETER: SensorSettings()})
    assert on.for_sensor(SECOND_FLUOROMETER).enabled


def test_period_is_the_boards_integer_division() -> None:
    assert SensorSettings(sample_rate=3).period_ms == 333
    assert SensorSettings(sample_rate=7).period_ms == 142


def test_stale_timeout_follows_the_period_the_board_runs() -> None:
    ten_hz = SensorSettings(sample_rate=10)
    assert ten_hz.stale_timeout() == 1.0  # five 100 ms periods is below the 1 s floor
    assert ten_hz.stale_timeout(1000) == 5.0  # a calibration target at 1 Hz
    assert SensorSettings(sample_rate=1).stale_timeout() == 5.0


def test_a_key_names_its_sensor_and_an_unknown_one_by_value() -> None:
    assert SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC")).name == "ATLAS_SCIENTIFIC__OEM_EC"
    assert str(SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2)) == "TURNER__C_FLUOR/2"
    assert SensorKey(Sensor.Value("NONE")).name == "NONE"
    # A value this schema lacks (a newer board's sensor type).
    assert SensorKey(99, 1).name == "UNKNOWN_99"
    assert str(SensorKey(99, 3)) == "UNKNOWN_99/3"


# --------------------------------------------------------------------------- the binder

_POSITIVE = st.floats(min_value=1e-3, max_value=1e6)
_KEYS = st.builds(SensorKey, st.integers(0, 40), st.sampled_from([1, 2]))

sensor_settings = st.builds(
    SensorSettings,
    enabled=st.booleans(),
    sample_rate=st.integers(1, 100),
    first_sample_timeout=_POSITIVE,
    max_cfg_attempts=st.integers(1, 1000),
    failed_retry_interval=_POSITIVE,
    stale_periods=st.floats(1.0, 1e6),
    min_stale_timeout=_POSITIVE,
    fluorometer=st.none()
    | st.builds(FluorometerCoefficients, _FINITE, _FINITE, st.integers(-(2**31), 2**31 - 1)),
    required=st.booleans(),
)


@st.composite
def engine_settings(draw: st.DrawFn) -> EngineSettings:
    send = draw(st.floats(1.0, 3.0))
    solicit = draw(st.floats(1.0, 30.0))
    first = draw(st.floats(1e-3, 100.0))
    return EngineSettings(
        sensors=draw(st.dictionaries(_KEYS, sensor_settings, max_size=3)),
        default_sensor=draw(sensor_settings),
        min_send_interval=send,
        discovery_backoff=(first, first * draw(st.floats(1.0, 10.0))),
        discovery_quiet=draw(_POSITIVE),
        silence_timeout=max(1.5, send + 0.4) + draw(st.floats(0.0, 100.0)),
        solicit_window=solicit,
        reset_tolerance=draw(_POSITIVE),
        metadata_refresh_interval=draw(st.just(0.0) | st.floats(solicit, 1e5)),
        max_queued_requests=draw(st.integers(1, 10_000)),
        avoid_zero_crc_lsb=draw(st.booleans()),
        discovery_retries=draw(st.integers(0, 10)),
    )


_TEMPERATURE_KEYS = st.sampled_from(sorted(TEMPERATURE_SENSORS)).map(SensorKey)


def _source_keys(what: str) -> st.SearchStrategy[SensorKey]:
    """Keys a ``<what>_source`` may name: a type that carries it, or one this library lacks."""

    def usable(key: SensorKey) -> bool:
        entry = catalog.by_sensor(key.sensor)
        return entry is None or what in entry.carries

    return _KEYS.filter(usable)


_ANALYTE = st.text(st.characters(codec="ascii", categories=["L", "N", "Zs"]), max_size=31)
_LIMITS = st.tuples(_FINITE, _FINITE).map(sorted).map(tuple)

processing_settings = st.builds(
    ProcessingSettings,
    temperature_sources=st.lists(_TEMPERATURE_KEYS, max_size=5).map(tuple),
    pressure_source=_source_keys("pressure"),
    salinity_source=_source_keys("salinity"),
    latitude=st.floats(-90.0, 90.0),
    longitude=st.floats(-360.0, 360.0),
    stale_age=_POSITIVE,
    analyte_names=st.dictionaries(st.sampled_from([1, 2]), _ANALYTE),
    barometric_pressure=st.floats(500.0, 1100.0),
    assumed_salinity=st.none() | st.floats(0.0, 42.0),
    hampel_window=st.integers(1, 1000),
    hampel_threshold=_POSITIVE,
    ranges=st.dictionaries(
        st.tuples(st.integers(0, 40), st.text(max_size=12)), st.none() | _LIMITS, max_size=4
    ),
)

science_settings = st.builds(
    ScienceSettings,
    live_record=st.booleans(),
    record_rate=st.floats(0.0, 100.0),
    max_input_age=_POSITIVE,
    bin_size=_POSITIVE,
    cast_min_speed=_POSITIVE,
    cast_min_span=st.floats(0.0, 1e3),
    cast_window=_POSITIVE,
    attributes=st.dictionaries(st.from_regex(r"[a-z_]{1,20}", fullmatch=True), _ANALYTE),
)


def _json(doc: object) -> object:
    """What a capture file reads back: JSON text, floats as repr."""
    return json.loads(json.dumps(doc, sort_keys=True, separators=(",", ":")))


@settings(max_examples=200, deadline=None)
@given(settings_=st.one_of(engine_settings(), processing_settings, science_settings))
def test_json_settings_round_trip_through_the_binder(settings_: Any) -> None:
    doc = _json(unbind(settings_, form="json"))
    assert bind(type(settings_), doc, form="json") == settings_


# In the file, a fluorometer's coefficients are a table of their own (config.py).
_NO_FLUOROMETER = sensor_settings.map(lambda s: dataclasses.replace(s, fluorometer=None))


@settings(max_examples=200, deadline=None)
@given(settings_=st.one_of(_NO_FLUOROMETER, science_settings))
def test_toml_settings_round_trip_through_the_binder(settings_: Any) -> None:
    assert bind(type(settings_), unbind(settings_, form="toml")) == settings_


@settings(max_examples=100, deadline=None)
@given(settings_=engine_settings())
def test_the_capture_writes_engine_settings_the_binder_reads(settings_: EngineSettings) -> None:
    assert decode_engine_config(encode_engine_config(settings_)).settings == settings_


def test_the_qc_tables_round_trip_through_the_binder() -> None:
    for variable in DEFAULTS.values():
        assert bind(VariableQc, unbind(variable, form="toml")) == variable
        assert bind(VariableQc, _json(unbind(variable, form="json")), form="json") == variable


@pytest.mark.parametrize(
    ("doc", "key", "message"),
    [
        ({"sample_rate": "10"}, "t.sample_rate", "expected an integer, got '10'"),
        ({"fluorometer": {}}, "t.fluorometer", "unknown key"),
        ({"sample_rate": 0}, "t.sample_rate", "sample_rate must be 1..100 Hz, got 0"),
        ({"stale_periods": float("nan")}, "t.stale_periods", "a finite number, got nan"),
    ],
)
def test_a_binder_error_names_the_dotted_key(doc: dict[str, Any], key: str, message: str) -> None:
    with pytest.raises(SettingsError) as err:
        bind(SensorSettings, doc, key="t")
    assert err.value.key == key
    assert message in err.value.message
    assert str(err.value) == f"{key}: {err.value.message}"


def test_a_json_document_names_its_rows() -> None:
    with pytest.raises(SettingsError) as err:
        bind(
            EngineSettings,
            {"sensors": [{"sensor": 6, "instance": 2, "sample_rate": 0}]},
            form="json",
        )
    assert err.value.key == "sensors[0].sample_rate"
    with pytest.raises(SettingsError, match=r"sensors\[0\]: expected the key fields"):
        bind(EngineSettings, {"sensors": [{"sensor": 6}]}, form="json")
    with pytest.raises(SettingsError, match=r"ranges\[0\]: expected an array of 4 values"):
        bind(ProcessingSettings, {"ranges": [[4, "ph", 1.0]]}, form="json")
    with pytest.raises(SettingsError, match=r"pressure_source: expected \[sensor, instance\]"):
        bind(ProcessingSettings, {"pressure_source": "BLUE_ROBOTICS__BAR30"}, form="json")


def test_sensor_keys_are_spelled_by_name_in_the_file_and_by_number_in_a_capture() -> None:
    cf2 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2)
    assert cf2.to_setting("toml") == "TURNER__C_FLUOR/2"
    assert SensorKey(Sensor.Value("TSYS01__SENSOR")).to_setting("toml") == "TSYS01__SENSOR"
    assert cf2.to_setting("json") == [cf2.sensor, 2]
    for form in ("toml", "json"):
        assert SensorKey.from_setting(cf2.to_setting(form), form) == cf2
    with pytest.raises(ValueError, match="instance 1"):
        SensorKey.from_setting("ATLAS_SCIENTIFIC__OEM_EC/2", "toml")
    with pytest.raises(ValueError, match="a sensor name"):
        SensorKey.from_setting("NONE", "toml")
    with pytest.raises(ValueError, match=r"\[sensor, instance\]"):
        SensorKey.from_setting([1, True], "json")


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=6),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


@st.composite
def json_documents(draw: st.DrawFn, cls: type) -> dict[str, Any]:
    """Near misses of a capture's settings: real field names, any values, rows of any shape."""
    names = [*binding.fields(cls, "json"), "sensor", "instance", "x"]
    doc = draw(st.dictionaries(st.sampled_from(names), _JSON, max_size=5))
    if draw(st.booleans()):
        doc["sensors"] = draw(
            st.lists(
                st.dictionaries(
                    st.sampled_from(names + list(binding.fields(SensorSettings, "json"))),
                    _JSON,
                    max_size=5,
                ),
                max_size=2,
            )
        )
    if draw(st.booleans()):
        doc["ranges"] = draw(st.lists(st.lists(_JSON, max_size=5), max_size=2))
    return doc


@settings(max_examples=300, deadline=None)
@given(data=st.data(), cls=st.sampled_from([EngineSettings, ProcessingSettings, ScienceSettings]))
def test_any_json_document_binds_or_is_a_settings_error(data: st.DataObject, cls: type) -> None:
    doc = data.draw(json_documents(cls))
    with contextlib.suppress(SettingsError):  # anything else fails the test
        bind(cls, doc, form="json")
