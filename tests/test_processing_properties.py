"""Property tests: any value the board can send gives a reading and no exception.

pytest turns warnings into errors for this project, so these also prove
that no input makes gsw or NumPy emit a RuntimeWarning.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from typing import Any

import gsw
import pytest
from google.protobuf.descriptor import FieldDescriptor
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.events import Sample, SensorInfo
from jaiabot_sensors.messages import Sensor, SensorData
from jaiabot_sensors.processing import DRIVERS, ProcessingSettings, Processor, Reading, seawater
from jaiabot_sensors.processing.driver import Driver, build, meta

#: Every double the wire can carry, NaN and infinities included, plus the
#: values near the edges of each formula's domain.
any_double = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
    st.sampled_from([0.0, -0.0, 5e-324, -1.0, 7999.999, 8000.0, -88.93, -27.4, -273.15, 1e308]),
    st.floats(-10.0, 60.0),
    st.floats(0.0, 200000.0),
)

KEYS = [SensorKey(s, 1) for s in DRIVERS] + [SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2)]


@st.composite
def samples(draw: st.DrawFn) -> Sample:
    key = draw(st.sampled_from(KEYS))
    driver = DRIVERS[key.sensor]
    msg = SensorData(time=draw(st.integers(0, 2**32 - 1)))
    payload = getattr(msg, driver.payload)
    payload.SetInParent()
    for field in payload.DESCRIPTOR.fields:
        if not draw(st.booleans()):
            continue  # absent, as after a failed read on the board (§4.7)
        if field.type == FieldDescriptor.TYPE_DOUBLE:
            setattr(payload, field.name, draw(any_double))
        elif field.type == FieldDescriptor.TYPE_ENUM:
            setattr(
                payload,
                field.name,
                draw(st.sampled_from([v.number for v in field.enum_type.values])),
            )
    if driver.payload == "c_fluor":
        payload.instance = key.instance
    info = draw(
        st.one_of(
            st.none(),
            st.builds(
                SensorInfo,
                st.just(key),
                st.sampled_from([None, 4, 5]),
                st.booleans(),
                st.one_of(st.none(), st.integers(0, 255)),
            ),
        )
    )
    parsed = SensorData()
    parsed.ParseFromString(msg.SerializeToString())
    return Sample(0.0, key, msg.time, parsed, info)


def _bits(v: float) -> bytes:
    return struct.pack("<d", v)


@settings(deadline=None)
@given(
    stream=st.lists(st.tuples(samples(), st.floats(0.0, 20.0)), min_size=1, max_size=20),
    latitude=st.floats(-90.0, 90.0),
    longitude=st.floats(-360.0, 360.0),
)
def test_any_input_gives_a_flagged_reading(
    stream: list[tuple[Sample, float]], latitude: float, longitude: float
) -> None:
    processor = Processor(ProcessingSettings(latitude=latitude, longitude=longitude))
    host_time = 1000.0
    for sample, dt in stream:
        host_time += dt
        reading = processor.process(sample, host_time)
        assert isinstance(reading, DRIVERS[sample.key.sensor].reading_type)
        assert reading.key == sample.key
        assert reading.mcu_time_ms == sample.mcu_time_ms
        _check_raw_values_kept(sample, reading)
        j = reading.to_json()
        text = json.dumps(j, allow_nan=False)  # JSON-safe
        assert json.loads(text)["sensor"] == sample.key.name
        for name, v in reading.values().items():
            if isinstance(v, float) and not math.isfinite(v):
                assert j["values"][name] is None
                assert f"nonfinite:{name}" in reading.flags
        assert all(isinstance(f, str) and f for f in reading.flags)


#: Payload fields published under another name (§4.7, §6.2 #12), or not at all
#: (None: fields the host computes, which a board does not send).
RENAMED = {
    ("bar30", "pressure"): "pressure_raw",
    ("oem_ec", "salinity"): "salinity_raw",
    ("oem_ec", "conductivity"): None,
    ("oem_ph", "ph"): None,
    ("oem_do", "do_solubility"): None,
    ("oem_do", "do_saturation_percent"): None,
    ("oem_do", "do_normalized_solubility"): None,
}


def _check_raw_values_kept(sample: Sample, reading: Reading) -> None:
    payload_name = DRIVERS[sample.key.sensor].payload
    payload = getattr(sample.data, payload_name)
    values = reading.values()
    for field in payload.DESCRIPTOR.fields:
        if field.type != FieldDescriptor.TYPE_DOUBLE:
            continue
        name = RENAMED.get((payload_name, field.name), field.name)
        if name is None or (field.name == "salinity" and payload.HasField("salinity_raw")):
            continue
        kept = values[name]
        if not payload.HasField(field.name):
            assert kept is None or name == "salinity_raw"
            continue
        sent = getattr(payload, field.name)
        assert isinstance(kept, float)
        assert _bits(kept) == _bits(sent), name  # never altered, not even a NaN's payload


@settings(deadline=None)
@given(
    c1=st.floats(0.1, 100.0),
    factor=st.floats(1.0001, 3.0),
    t=st.floats(-2.0, 35.0),
    p=st.floats(0.0, 5000.0),
)
def test_salinity_rises_with_conductivity(c1: float, factor: float, t: float, p: float) -> None:
    c2 = c1 * factor
    assume(c2 <= 150.0)
    s1 = seawater.practical_salinity(c1, t, p)
    s2 = seawater.practical_salinity(c2, t, p)
    assert s1 is not None
    assert s2 is not None
    assert s2 > s1


@settings(deadline=None)
@given(
    c=st.floats(0.0, 150.0),
    t=st.floats(-5.0, 50.0),
    p=st.floats(-20.0, 12000.0),
    lon=st.floats(-360.0, 360.0),
    lat=st.floats(-90.0, 90.0),
)
def test_gsw_is_quiet_inside_the_domains(
    c: float, t: float, p: float, lon: float, lat: float
) -> None:
    # seawater.py's reason to skip np.errstate: no RuntimeWarning in its domains
    # (warnings are errors under pytest here).
    sp = seawater.practical_salinity(c, t, p)
    assert sp is not None
    if not math.isnan(sp):
        seawater.sound_speed(min(sp, 120.0), t, p, lon, lat)
    seawater.depth(max(-100.0, p), lat)
    assert gsw.SP_from_C(c, t, p) == sp or math.isnan(sp)


_value = st.one_of(st.none(), any_double, st.text(max_size=3))


@settings(deadline=None)
@given(
    driver=st.sampled_from(list(DRIVERS.values())),
    data=st.data(),
    flags=st.lists(st.sampled_from(["absent:x", "stale_input:temperature"]), max_size=2),
    ranges=st.dictionaries(
        st.sampled_from(["temperature", "pressure", "salinity", "concentration"]),
        st.one_of(st.none(), st.tuples(st.floats(-10, 0), st.floats(0, 10))),
    ),
)
def test_build_gives_the_reading_with_its_flags_in_order(
    driver: Driver[Reading],
    data: st.DataObject,
    flags: list[str],
    ranges: dict[str, tuple[float, float] | None],
) -> None:
    # The drivers build every reading with driver.build: the metadata from
    # the sample, then flags in a fixed order: the announcement's, a payload
    # mismatch, the driver's own, then one per checked quantity outside its
    # range (an override in the settings, else the class's RANGES; non-finite
    # values are "nonfinite", the rest "out_of_range"). Written out here from
    # that definition, not from build's code.
    reading_type = driver.reading_type
    key = SensorKey(driver.sensor)
    settings_ = ProcessingSettings(ranges={(key.sensor, n): r for n, r in ranges.items()})
    values: dict[str, Any] = {
        name: data.draw(_value if name not in reading_type.CHECKED else st.none() | any_double)
        for name in reading_type.value_names()
    }
    payload = data.draw(st.sampled_from([driver.payload, "bar30", "tsys01"]))
    msg = SensorData(time=7)
    getattr(msg, payload).SetInParent()
    info = data.draw(
        st.one_of(
            st.none(),
            st.builds(
                SensorInfo,
                st.just(key),
                st.sampled_from([None, 5]),
                st.booleans(),
                st.sampled_from([None, 3]),
            ),
        )
    )
    sample = Sample(0.0, key, 7, msg, info)
    built = build(
        reading_type,
        driver.payload,
        sample,
        1.5,
        flags=list(flags),
        settings=settings_,
        values=values,
    )
    expected_flags = []
    if info is None:
        expected_flags.append("unannounced")
    elif info.init_failed:
        expected_flags.append("init_failed")
    if payload != driver.payload:
        expected_flags.append("payload_mismatch")
    expected_flags += flags
    for name in reading_type.CHECKED:
        v = values[name]
        limits = ranges.get(name, reading_type.RANGES.get(name))
        if v is None:
            continue
        if not math.isfinite(v):
            expected_flags.append(f"nonfinite:{name}")
        elif limits is not None and not limits[0] <= v <= limits[1]:
            expected_flags.append(f"out_of_range:{name}")
    expected = reading_type(**meta(sample, 1.5), **values, flags=tuple(expected_flags))
    assert type(built) is reading_type
    assert repr(built) == repr(expected)  # NaN != NaN, so compare the text
    assert built.flags == expected.flags
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.flags = ()  # type: ignore[misc]
    assert dataclasses.replace(built, host_time=2.0).host_time == 2.0
    assert hash(built) == hash(expected)  # the same value objects, NaN included
