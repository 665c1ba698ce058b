"""Each driver alone, the pipeline, and the reading's JSON and CSV forms.

Derived values are compared with a reference computation on the same inputs
(gsw's public functions and the §3.6 formulas, written out here) to 1e-9.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from typing import Any

import gsw
import pytest

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.events import Sample, SensorInfo
from jaiabot_sensors.messages import AML, Sensor, SensorData
from jaiabot_sensors.processing import (
    DRIVERS,
    AMLReading,
    Bar30Reading,
    CFluorReading,
    DOReading,
    ECReading,
    PHReading,
    ProcessingSettings,
    Processor,
    Reading,
    TSYS01Reading,
    UnknownReading,
    bar30,
    c_fluor,
    csv_header,
    do,
    ec,
    ph,
    tsys01,
)
from jaiabot_sensors.processing import aml as aml_driver
from jaiabot_sensors.processing.driver import Inputs

EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
BAR30 = SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30"))
PH = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH"))
DO = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO"))
CF1 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 1)
CF2 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2)
AMLK = SensorKey(Sensor.Value("AML__SENSOR"))
TSYS = SensorKey(Sensor.Value("TSYS01__SENSOR"))

FIELDS = {
    EC.sensor: "oem_ec",
    BAR30.sensor: "bar30",
    PH.sensor: "oem_ph",
    DO.sensor: "oem_do",
    CF1.sensor: "c_fluor",
    AMLK.sensor: "aml",
    TSYS.sensor: "tsys01",
}

SETTINGS = ProcessingSettings(latitude=41.5, longitude=-70.7)


def sample(
    key: SensorKey,
    *,
    tick: int = 1000,
    info: SensorInfo | None = None,
    announced: bool = True,
    field: str | None = None,
    **values: Any,
) -> Sample:
    """A sample as the engine makes it, parsed from the bytes the board sends."""
    field = field or FIELDS[key.sensor]
    msg = SensorData(time=tick)
    payload = getattr(msg, field)
    payload.SetInParent()
    for name, v in values.items():
        setattr(payload, name, v)
    parsed = SensorData()
    parsed.ParseFromString(msg.SerializeToString())
    if info is None and announced:
        info = SensorInfo(key, 5, False, 7)
    return Sample(0.0, key, tick, parsed, info)


def inputs(*readings: Reading) -> Inputs:
    return {r.key: r for r in readings}


def tsys01_at(t: float, host_time: float = 100.0, tick: int = 1000) -> Reading:
    return tsys01.process(sample(TSYS, tick=tick, temperature=t), host_time, {}, SETTINGS)


def bar30_at(
    mbar: float, host_time: float = 100.0, temperature: float | None = None, tick: int = 1000
) -> Reading:
    """A Bar30 reading; without a temperature unless asked (it is a temperature source)."""
    values: dict[str, Any] = {"pressure": mbar}
    if temperature is not None:
        values["temperature"] = temperature
    return bar30.process(sample(BAR30, tick=tick, **values), host_time, {}, SETTINGS)


# --------------------------------------------------------------------------- EC


def test_ec_derived_values_equal_reference() -> None:
    t, mbar, c = 18.0, 1000.0, 45000.0
    deps = inputs(tsys01_at(t), bar30_at(mbar))
    r = ec.process(
        sample(EC, conductivity_raw=c, total_dissolved_solids=24300.0, salinity=34.1),
        100.5,
        deps,
        SETTINGS,
    )
    assert isinstance(r, ECReading)
    p = mbar / 100.0
    sp = float(gsw.SP_from_C(c / 1000.0, t, p))
    sa = gsw.SA_from_SP(sp, p, -70.7, 41.5)
    ss = float(gsw.sound_speed(sa, gsw.CT_from_t(sa, t, p), p))
    assert r.salinity == pytest.approx(sp, rel=1e-9)
    assert r.sound_speed == pytest.approx(ss, rel=1e-9)
    from test_processing_formulas import reference_specific_conductance

    assert r.conductivity == pytest.approx(reference_specific_conductance(c, t), rel=1e-9)
    # Raw values as sent; the chip's salinity (field 5) is kept as salinity_raw.
    assert (r.conductivity_raw, r.total_dissolved_solids, r.salinity_raw) == (c, 24300.0, 34.1)
    assert (r.input_temperature, r.input_pressure) == (t, p)
    assert r.temperature_source == "TSYS01__SENSOR/1"
    assert r.flags == ()


def test_ec_reference_conductivity_gives_35() -> None:
    # PSS-78: C(35, 15 °C IPTS-68 = 14.9964 °C ITS-90, 0) = 42.914 mS/cm.
    deps = inputs(tsys01_at(14.9964), bar30_at(0.0))
    r = ec.process(sample(EC, conductivity_raw=42914.0), 100.0, deps, SETTINGS)
    assert isinstance(r, ECReading)
    assert r.salinity == pytest.approx(35.0, abs=1e-4)


def test_ec_salinity_raw_prefers_field_4() -> None:
    r = ec.process(sample(EC, salinity_raw=30.0, salinity=31.0), 0.0, {}, SETTINGS)
    assert isinstance(r, ECReading)
    assert r.salinity_raw == 30.0


def test_ec_without_temperature_derives_nothing_and_says_so() -> None:
    r = ec.process(sample(EC, conductivity_raw=45000.0), 100.0, inputs(bar30_at(0.0)), SETTINGS)
    assert isinstance(r, ECReading)
    assert (r.conductivity, r.salinity, r.sound_speed) == (None, None, None)
    assert "missing_input:temperature" in r.flags
    assert r.temperature_source is None


def test_ec_without_pressure_has_conductance_but_no_salinity() -> None:
    r = ec.process(sample(EC, conductivity_raw=45000.0), 100.0, inputs(tsys01_at(15.0)), SETTINGS)
    assert isinstance(r, ECReading)
    assert r.conductivity is not None
    assert (r.salinity, r.sound_speed) == (None, None)
    assert "missing_input:pressure" in r.flags


def test_ec_temperature_precedence_skips_stale_sources() -> None:
    # Ages are on the board's tick (processing.inputs): 10 s of ticks before the EC.
    ph_reading = ph.process(
        sample(PH, tick=20_000, ph_raw=8.0, temperature=12.0), 100.0, {}, SETTINGS
    )
    stale_tsys = tsys01_at(15.0, host_time=90.0, tick=10_000)
    deps = inputs(stale_tsys, ph_reading, bar30_at(0.0, tick=20_000))
    r = ec.process(sample(EC, tick=20_000, conductivity_raw=40000.0), 100.0, deps, SETTINGS)
    assert isinstance(r, ECReading)
    assert (r.input_temperature, r.temperature_source) == (12.0, "ATLAS_SCIENTIFIC__OEM_PH/1")
    assert not any("temperature" in f for f in r.flags)


def test_ec_all_temperatures_stale_is_flagged_stale() -> None:
    deps = inputs(tsys01_at(15.0, host_time=10.0, tick=1000), bar30_at(0.0, tick=91_000))
    r = ec.process(sample(EC, tick=91_000, conductivity_raw=40000.0), 100.0, deps, SETTINGS)
    assert isinstance(r, ECReading)
    assert r.salinity is None
    assert "stale_input:temperature" in r.flags


def test_an_input_from_a_later_tick_is_stale_too() -> None:
    # The board restarted since the input was taken (its tick began again):
    # a reading from another boot is no input.
    deps = inputs(tsys01_at(15.0, tick=500_000), bar30_at(0.0, tick=1000))
    r = ec.process(sample(EC, tick=1000, conductivity_raw=40000.0), 100.0, deps, SETTINGS)
    assert "stale_input:temperature" in r.flags


def test_a_host_clock_step_does_not_make_an_input_stale() -> None:
    # The host clock stepped (NTP at boot on a Pi without an RTC); the board's
    # tick did not: the input is 0.1 s old and used.
    deps = inputs(tsys01_at(15.0, host_time=500.0, tick=900), bar30_at(0.0, tick=900))
    r = ec.process(sample(EC, tick=1000, conductivity_raw=40000.0), 100.0, deps, SETTINGS)
    assert r.input_temperature == 15.0
    assert not any("temperature" in f for f in r.flags)


def test_an_input_before_the_tick_wrap_is_as_old_as_it_is() -> None:
    # The 32-bit ms tick wraps after 49.7 days (§6.2 #10): 0.3 s before it.
    deps = inputs(tsys01_at(15.0, tick=2**32 - 200), bar30_at(0.0, tick=2**32 - 200))
    r = ec.process(sample(EC, tick=100, conductivity_raw=40000.0), 100.0, deps, SETTINGS)
    assert r.input_temperature == 15.0
    assert not any("stale" in f for f in r.flags)


def test_ec_configured_precedence() -> None:
    settings = dataclasses.replace(SETTINGS, temperature_sources=(BAR30,))
    deps = inputs(tsys01_at(15.0), bar30_at(0.0, temperature=20.0))
    r = ec.process(sample(EC, conductivity_raw=40000.0), 100.0, deps, settings)
    assert isinstance(r, ECReading)
    assert (r.input_temperature, r.temperature_source) == (20.0, "BLUE_ROBOTICS__BAR30/1")


def test_ec_flags_a_suspect_input() -> None:
    hot = tsys01_at(60.0)  # out of range in its own reading
    assert "out_of_range:temperature" in hot.flags
    r = ec.process(
        sample(EC, conductivity_raw=40000.0), 100.0, inputs(hot, bar30_at(0.0)), SETTINGS
    )
    assert "suspect_input:temperature" in r.flags
    assert "out_of_domain:salinity" in r.flags  # 60 °C is beyond the gsw domain used


def test_ec_negative_conductivity_is_out_of_domain_not_an_error() -> None:
    deps = inputs(tsys01_at(15.0), bar30_at(0.0))
    r = ec.process(sample(EC, conductivity_raw=-5.0), 100.0, deps, SETTINGS)
    assert isinstance(r, ECReading)
    assert r.conductivity_raw == -5.0
    assert {"out_of_range:conductivity_raw", "out_of_domain:conductivity"} <= set(r.flags)
    assert r.salinity is None


# --------------------------------------------------------------------------- Bar30


def test_bar30_pressure_in_dbar_and_depth() -> None:
    r = bar30.process(sample(BAR30, pressure=1000.0, temperature=19.5), 1.0, {}, SETTINGS)
    assert isinstance(r, Bar30Reading)
    assert (r.pressure_raw, r.pressure, r.temperature) == (1000.0, 10.0, 19.5)
    assert r.depth == pytest.approx(-float(gsw.z_from_p(10.0, 41.5)), rel=1e-9)
    assert r.depth == pytest.approx(9.9218, abs=1e-4)  # specs/libraries.md §8


def test_bar30_depth_uses_the_configured_latitude() -> None:
    settings = dataclasses.replace(SETTINGS, latitude=0.0)
    r = bar30.process(sample(BAR30, pressure=100000.0), 1.0, {}, settings)
    assert isinstance(r, Bar30Reading)
    assert r.depth == pytest.approx(-float(gsw.z_from_p(1000.0, 0.0)), rel=1e-9)
    assert "absent:temperature" in r.flags


# --------------------------------------------------------------------------- pH


def test_ph_referenced_to_25c() -> None:
    r = ph.process(
        sample(PH, ph_raw=8.1, temperature=10.0, temperature_voltage=1.2), 1.0, {}, SETTINGS
    )
    assert isinstance(r, PHReading)
    assert r.ph == pytest.approx(7 + (8.1 - 7) * 59.16 / (0.1984 * (10.0 + 273.15)), rel=1e-9)
    assert (r.ph_raw, r.temperature, r.temperature_voltage) == (8.1, 10.0, 1.2)
    assert r.flags == ()


def test_ph_without_temperature() -> None:
    r = ph.process(sample(PH, ph_raw=8.1), 1.0, {}, SETTINGS)
    assert isinstance(r, PHReading)
    assert r.ph is None
    assert "absent:temperature" in r.flags


# --------------------------------------------------------------------------- DO


def _ec_with_salinity(host_time: float = 100.0, tick: int = 1000) -> ECReading:
    deps = inputs(tsys01_at(15.0, tick=tick), bar30_at(0.0, tick=tick))
    r = ec.process(sample(EC, tick=tick, conductivity_raw=42914.0 * 0.9), host_time, deps, SETTINGS)
    assert isinstance(r, ECReading)
    assert r.salinity is not None
    return r


def test_do_with_salinity_from_ec() -> None:
    from test_processing_formulas import reference_do_solubility

    ec_reading = _ec_with_salinity()
    settings = dataclasses.replace(SETTINGS, barometric_pressure=1000.0)
    r = do.process(
        sample(DO, do_raw=7.5, temperature=15.0, temperature_voltage=1.1),
        100.2,
        inputs(ec_reading),
        settings,
    )
    assert isinstance(r, DOReading)
    s = ec_reading.salinity
    assert s is not None
    ratio = 1000.0 / 1013.25
    sol = reference_do_solubility(15.0, s, ratio)
    assert r.do_solubility == pytest.approx(sol, rel=1e-9)
    assert r.do_saturation_percent == pytest.approx(7.5 / sol * 100.0, rel=1e-9)
    fresh = reference_do_solubility(15.0, 0.0, ratio)
    assert r.do_normalized_solubility == pytest.approx(fresh * 7.5 / sol, rel=1e-9)
    assert r.input_salinity == s
    assert r.flags == ()


def test_do_without_salinity_derives_nothing() -> None:
    r = do.process(sample(DO, do_raw=7.5, temperature=15.0), 1.0, {}, SETTINGS)
    assert isinstance(r, DOReading)
    assert (r.do_solubility, r.do_saturation_percent, r.do_normalized_solubility) == (None,) * 3
    assert "missing_input:salinity" in r.flags


def test_do_with_stale_salinity() -> None:
    r = do.process(
        sample(DO, tick=101_000, do_raw=7.5, temperature=15.0),
        200.0,
        inputs(_ec_with_salinity()),
        SETTINGS,
    )
    assert "stale_input:salinity" in r.flags


def test_do_assumed_salinity_is_flagged() -> None:
    settings = dataclasses.replace(SETTINGS, assumed_salinity=0.0)
    r = do.process(sample(DO, do_raw=9.0, temperature=20.0), 1.0, {}, settings)
    assert isinstance(r, DOReading)
    assert r.do_solubility is not None
    assert r.input_salinity == 0.0
    assert "assumed_input:salinity" in r.flags


# --------------------------------------------------------------------------- C-FLUOR, AML, TSYS01


def test_c_fluor_passes_through_with_analyte_and_instance() -> None:
    settings = dataclasses.replace(SETTINGS, analyte_names={1: "chlorophyll", 2: "rhodamine"})
    for key, name in ((CF1, "chlorophyll"), (CF2, "rhodamine")):
        s = sample(key, concentration=2.5, concentration_voltage=0.8, instance=key.instance)
        r = c_fluor.process(s, 1.0, {}, settings)
        assert isinstance(r, CFluorReading)
        assert (r.concentration, r.concentration_voltage, r.analyte_name) == (2.5, 0.8, name)
        j = r.to_json()
        assert (j["instance"], j["values"]["analyte_name"]) == (key.instance, name)


def test_aml_passes_through() -> None:
    s = sample(AMLK, sensor=AML.CONDUCTIVITY, conductivity=42.1, temperature=14.2)
    r = aml_driver.process(s, 1.0, {}, SETTINGS)
    assert isinstance(r, AMLReading)
    assert (r.aml_sensor, r.conductivity, r.temperature) == ("CONDUCTIVITY", 42.1, 14.2)


def test_tsys01_passes_through() -> None:
    r = tsys01.process(sample(TSYS, temperature=12.345), 1.0, {}, SETTINGS)
    assert isinstance(r, TSYS01Reading)
    assert r.temperature == 12.345


# --------------------------------------------------------------------------- flags and metadata


def test_metadata_tags() -> None:
    s = sample(TSYS, tick=4242, info=SensorInfo(TSYS, 5, False, None), temperature=10.0)
    j = tsys01.process(s, 1700000000.25, {}, SETTINGS).to_json()
    assert {k: j[k] for k in ("sensor", "instance", "mcu_time_ms", "host_time")} == {
        "sensor": "TSYS01__SENSOR",
        "instance": 1,
        "mcu_time_ms": 4242,
        "host_time": 1700000000.25,
    }
    assert (j["firmware_version"], j["calibration_confirmation"]) == (5, None)


def test_unannounced_and_init_failed() -> None:
    r = tsys01.process(sample(TSYS, announced=False, temperature=10.0), 1.0, {}, SETTINGS)
    assert r.flags == ("unannounced",)
    assert r.firmware_version is None
    failed = SensorInfo(BAR30, 4, True, None)
    r2 = bar30.process(sample(BAR30, info=failed, pressure=1.0, temperature=2.0), 1.0, {}, SETTINGS)
    assert r2.flags == ("init_failed",)


def test_absent_nonfinite_and_out_of_range() -> None:
    r = ph.process(sample(PH, ph_raw=math.nan, temperature=99.0), 1.0, {}, SETTINGS)
    assert isinstance(r, PHReading)
    assert math.isnan(r.ph_raw or 0.0)  # the raw value is kept as sent
    assert set(r.flags) >= {
        "absent:temperature_voltage",
        "nonfinite:ph_raw",
        "out_of_range:temperature",
    }
    j = r.to_json()
    assert j["values"]["ph_raw"] is None
    json.dumps(j, allow_nan=False)


def test_payload_mismatch() -> None:
    s = sample(EC, field="bar30", pressure=1.0)
    r = ec.process(s, 1.0, {}, SETTINGS)
    assert "payload_mismatch" in r.flags
    assert "absent:conductivity_raw" in r.flags


def test_range_override_and_removal() -> None:
    settings = dataclasses.replace(
        SETTINGS,
        ranges={(TSYS.sensor, "temperature"): (0.0, 5.0), (PH.sensor, "temperature"): None},
    )
    assert (
        "out_of_range:temperature"
        in tsys01.process(sample(TSYS, temperature=10.0), 1.0, {}, settings).flags
    )
    r = ph.process(sample(PH, ph_raw=7.0, temperature=99.0), 1.0, {}, settings)
    assert "out_of_range:temperature" not in r.flags


# --------------------------------------------------------------------------- pipeline


def test_processor_feeds_dependencies() -> None:
    p = Processor(SETTINGS)
    p.process(sample(TSYS, temperature=18.0), 100.0)
    p.process(sample(BAR30, pressure=1000.0, temperature=18.5), 100.0)
    r = p.process(sample(EC, conductivity_raw=45000.0), 100.1)
    assert isinstance(r, ECReading)
    assert r.salinity == pytest.approx(34.2297, abs=1e-4)
    d = p.process(sample(DO, do_raw=7.0, temperature=18.0), 100.2)
    assert isinstance(d, DOReading)
    assert d.input_salinity == r.salinity
    assert p.latest(EC) is r


# The original host's window (7) and threshold (3), which these series are sized for.
HAMPEL_7 = dataclasses.replace(SETTINGS, hampel_window=7, hampel_threshold=3.0)


def test_processor_flags_an_outlier_without_touching_the_value() -> None:
    p = Processor(HAMPEL_7)
    series = [10.0, 10.1, 9.9, 10.05, 9.95, 10.02, 9.98]
    for v in series:
        assert not any(
            f.startswith("outlier") for f in p.process(sample(TSYS, temperature=v), 1.0).flags
        )
    r = p.process(sample(TSYS, temperature=30.0), 1.0)
    assert isinstance(r, TSYS01Reading)
    assert r.temperature == 30.0
    assert "outlier:temperature" in r.flags
    p.reset()
    assert p.latest(TSYS) is None
    assert "outlier:temperature" not in p.process(sample(TSYS, temperature=30.0), 1.0).flags


def test_processor_hampel_is_per_instance() -> None:
    p = Processor(HAMPEL_7)
    for v in (1.0, 1.1, 0.9, 1.0, 1.05, 0.95, 1.02):
        p.process(sample(CF1, concentration=v, instance=1), 1.0)
    r = p.process(sample(CF2, concentration=50.0, instance=2), 1.0)
    assert not any(f.startswith("outlier") for f in r.flags)
    r = p.process(sample(CF1, concentration=50.0, instance=1), 1.0)
    assert "outlier:concentration" in r.flags


def test_processor_unknown_sensor() -> None:
    key = SensorKey(Sensor.Value("NONE"))
    s = Sample(0.0, key, 5, SensorData(time=5), SensorInfo(key, 5, False, None))
    r = Processor().process(s, 1.0)
    assert isinstance(r, UnknownReading)
    assert r.flags == ("no_driver",)
    assert r.to_json()["values"] == {}


def test_readings_are_frozen() -> None:
    r = tsys01.process(sample(TSYS, temperature=1.0), 1.0, {}, SETTINGS)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.temperature = 2.0  # type: ignore[misc]
    r2 = dataclasses.replace(r, flags=("x",))
    assert (r2.temperature, r2.flags, r.flags) == (1.0, ("x",), ())
    assert r == dataclasses.replace(r)


# --------------------------------------------------------------------------- registry, JSON, CSV


def test_registry_covers_every_sensor_type() -> None:
    assert set(DRIVERS) == {v for v in Sensor.values() if v != Sensor.Value("NONE")}
    oneof = {f.name for f in SensorData.DESCRIPTOR.oneofs_by_name["data"].fields}
    for driver in DRIVERS.values():
        assert driver.payload in oneof
        cls = driver.reading_type
        names = cls.value_names()
        assert set(cls.CHECKED) <= set(names)
        assert set(cls.RANGES) <= set(cls.CHECKED)
        assert set(cls.UNITS) <= set(names)
        # every numeric field has a unit; string fields have none
        for f in dataclasses.fields(cls):
            if f.name in names:
                assert (f.name in cls.UNITS) == ("float" in str(f.type)), f.name


def test_field_names_follow_the_payload_messages() -> None:
    # §1.5: raw and host-computed fields keep the payload messages' names.
    expected: dict[type[Reading], str] = {
        ECReading: "conductivity_raw conductivity total_dissolved_solids salinity_raw salinity",
        DOReading: "do_raw do_solubility do_saturation_percent do_normalized_solubility"
        " temperature temperature_voltage",
        PHReading: "ph_raw ph temperature temperature_voltage",
        CFluorReading: "concentration concentration_voltage analyte_name",
        Bar30Reading: "pressure temperature depth",
        AMLReading: "conductivity temperature",
        TSYS01Reading: "temperature",
    }
    for cls, names in expected.items():
        assert set(names.split()) <= set(cls.value_names()), cls


def test_to_json_shape() -> None:
    deps = inputs(tsys01_at(15.0), bar30_at(100.0))
    j = ec.process(sample(EC, conductivity_raw=40000.0), 100.0, deps, SETTINGS).to_json()
    assert list(j) == [
        "event",
        "v",  # the version of the JSON forms (specs/json.md §1)
        "sensor",
        "instance",
        "mcu_time_ms",
        "tick_latency_s",
        "host_time",
        "firmware_version",
        "calibration_confirmation",
        "values",
        "units",
        "flags",
        "qc",
    ]
    assert (j["event"], j["sensor"], j["firmware_version"], j["calibration_confirmation"]) == (
        "reading",
        "ATLAS_SCIENTIFIC__OEM_EC",
        5,
        7,
    )
    assert j["units"]["sound_speed"] == "m/s"
    assert json.loads(json.dumps(j, allow_nan=False)) == j
    # The time the board's read takes after its tick (§4.11), per sensor type.
    assert j["tick_latency_s"] == 0.0
    assert bar30.process(sample(BAR30, pressure=1.0, temperature=2.0), 1.0, {}, SETTINGS).to_json()[
        "tick_latency_s"
    ] == pytest.approx(0.042)
    assert tsys01.process(sample(TSYS, temperature=2.0), 1.0, {}, SETTINGS).to_json()[
        "tick_latency_s"
    ] == pytest.approx(0.011)


def test_to_json_flags_a_nonfinite_value_it_nulls() -> None:
    r = TSYS01Reading(key=TSYS, mcu_time_ms=1, host_time=1.0, temperature=math.inf)
    j = r.to_json()
    assert (j["values"]["temperature"], j["flags"]) == (None, ["nonfinite:temperature"])


def test_csv_rows_fit_the_fixed_header() -> None:
    header = csv_header()
    assert header[0] == "host_time"
    assert header[-1] == "flags"
    assert "conductivity [µS/cm]" in header
    assert "conductivity [mS/cm]" in header  # the AML's: another column, not mixed
    p = Processor(SETTINGS)
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=header)
    writer.writeheader()
    for s in (
        sample(TSYS, temperature=15.0),
        sample(BAR30, pressure=100.0, temperature=15.2),
        sample(EC, conductivity_raw=40000.0),
        sample(PH, ph_raw=math.nan),
    ):
        writer.writerow(p.process(s, 100.0).csv_row())
    rows = list(csv.DictReader(io.StringIO(out.getvalue())))
    assert [r["sensor"] for r in rows][:3] == [
        "TSYS01__SENSOR",
        "BLUE_ROBOTICS__BAR30",
        "ATLAS_SCIENTIFIC__OEM_EC",
    ]
    assert float(rows[2]["salinity [PSU]"]) == pytest.approx(
        float(gsw.SP_from_C(40.0, 15.0, 1.0)), rel=1e-12
    )
    assert rows[3]["ph_raw [pH]"] == ""
    assert "nonfinite:ph_raw" in rows[3]["flags"].split(";")


@pytest.mark.parametrize("limits", [(5.0, 1.0), (math.nan, 1.0), (0.0, math.nan)])
def test_a_range_whose_low_is_not_below_its_high_is_refused(limits: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match=r"range of TSYS01__SENSOR\.temperature: low > high"):
        ProcessingSettings(ranges={(TSYS.sensor, "temperature"): limits})


def test_ec_in_air_is_outside_the_probes_span_for_the_driver_and_the_qc() -> None:
    """0 µS/cm (a probe in air, on the bench) is below the Atlas K 1.0 span.

    Before the catalog the driver's range began at 0 while the QC's fail span
    began at 5 µS/cm, so the same reading was clean by its flags and a QARTOD
    FAIL. One range per quantity (catalog.QUANTITIES) now says the same both
    ways: outside the span the probe measures (specs/science.md §1).
    """
    p = Processor()
    r = p.process(sample(EC, conductivity_raw=0.0, total_dissolved_solids=0.0, salinity=0.0), 1.0)
    assert "out_of_range:conductivity_raw" in r.flags
    assert r.qc is not None
    assert r.qc["conductivity_raw"]["gross_range_test"] == 4
    inside = p.process(sample(EC, tick=1100, conductivity_raw=5.0), 1.1)
    assert "out_of_range:conductivity_raw" not in inside.flags
