"""The schema (jaiabot_sensors.messages) and the message layer of jaiabot_sensors.wire.

The field numbers and enum values are the wire contract with the board
(specs/reference.md §1): they are asserted here one by one, so that a
renumbering shows up as a failing line that names the field, not only as a
golden-vector diff.
"""

from __future__ import annotations

import zlib
from typing import cast

import pytest
from google.protobuf.message import DecodeError, Message
from hypothesis import given
from hypothesis import strategies as st

from jaiabot_sensors import messages, wire
from jaiabot_sensors.messages import (
    AML,
    CalibrationType,
    CompensationType,
    Configuration,
    MCUCommand,
    Metadata,
    Sensor,
    SensorData,
    SensorInstance,
    SensorRequest,
)
from jaiabot_sensors.wire import EncodeError, MessageError, MessageErrorKind

T_HOST = 1_767_225_600_000_000

# --------------------------------------------------------------------------- schema


def _numbers(msg: type[Message]) -> dict[str, int]:
    return {f.name: f.number for f in msg.DESCRIPTOR.fields}


def test_sensor_request_field_numbers() -> None:
    # §1.1, §9.1 #3
    assert _numbers(SensorRequest) == {
        "time": 1,
        "request_metadata": 11,
        "cfg": 12,
        "mcu_command": 20,
        "calibration_type": 21,
        "calibration_value": 22,
        "compensation_type": 23,
        "compensation_value": 24,
    }
    oneof = SensorRequest.DESCRIPTOR.oneofs_by_name["request_data"]
    assert [f.name for f in oneof.fields] == ["request_metadata", "cfg"]


def test_sensor_data_field_numbers() -> None:
    # §1.1; tsys01 = 18 is inferred (see the comment in sensor_core.proto).
    assert _numbers(SensorData) == {
        "time": 1,
        "metadata": 11,
        "oem_ec": 12,
        "bar30": 13,
        "oem_ph": 14,
        "oem_do": 15,
        "c_fluor": 16,
        "aml": 17,
        "tsys01": 18,
    }
    oneof = SensorData.DESCRIPTOR.oneofs_by_name["data"]
    assert len(oneof.fields) == 8


def test_metadata_and_configuration_field_numbers() -> None:
    # §1.3, §1.4
    assert _numbers(Metadata) == {
        "sensor": 1,
        "sensor_version": 2,
        "calibration": 3,
        "time_purchased": 4,
        "metadata": 5,
        "payload_board_version": 6,
        "init_failed": 7,
        "instance": 8,
    }
    assert _numbers(Metadata.Calibration) == {
        "time_performed": 1,
        "time_to_recalibrate": 2,
        "confirmation": 3,
    }
    assert _numbers(Configuration) == {"sensor": 1, "sample_freq": 2, "cfg": 3, "instance": 4}
    assert _numbers(Configuration.Cfg) == {"key": 1, "value": 2}


def test_payload_field_numbers() -> None:
    # §1.5
    assert _numbers(messages.AtlasScientificOEMEC) == {
        "conductivity_raw": 1,
        "conductivity": 2,
        "total_dissolved_solids": 3,
        "salinity_raw": 4,
        "salinity": 5,
    }
    assert _numbers(messages.AtlasScientificOEMDO) == {
        "do_raw": 1,
        "do_solubility": 2,
        "do_saturation_percent": 3,
        "do_normalized_solubility": 4,
        "temperature": 5,
        "temperature_voltage": 6,
    }
    assert _numbers(messages.AtlasScientificOEMpH) == {
        "ph_raw": 1,
        "ph": 2,
        "temperature": 3,
        "temperature_voltage": 4,
    }
    assert _numbers(messages.TurnerCFluor) == {
        "concentration": 1,
        "concentration_voltage": 2,
        "instance": 3,
        "analyte_name": 4,
    }
    assert _numbers(messages.BlueRoboticsBar30) == {"pressure": 1, "temperature": 2}
    assert _numbers(messages.TSYS01) == {"temperature": 1}
    assert _numbers(AML) == {"sensor": 1, "conductivity": 2, "temperature": 3}


def test_enum_values() -> None:
    # §1.1, §1.2: numbering with NONE = 1 and CalibrationType numbering C.
    assert dict(Sensor.items()) == {
        "NONE": 1,
        "ATLAS_SCIENTIFIC__OEM_EC": 2,
        "BLUE_ROBOTICS__BAR30": 3,
        "ATLAS_SCIENTIFIC__OEM_PH": 4,
        "ATLAS_SCIENTIFIC__OEM_DO": 5,
        "TURNER__C_FLUOR": 6,
        "AML__SENSOR": 7,
        "TSYS01__SENSOR": 8,
    }
    assert dict(SensorInstance.items()) == {"INSTANCE_1": 1, "INSTANCE_2": 2}
    assert dict(MCUCommand.items()) == {"ENTER_BOOTLOADER_MODE": 1}
    assert list(CalibrationType.values()) == list(range(1, 16))
    assert CalibrationType.Value("START_PH_CALIBRATION") == 10
    assert CalibrationType.Value("CLEAR_PH_CALIBRATION") == 14
    assert CalibrationType.Value("STOP_CALIBRATION") == 15
    assert dict(CompensationType.items()) == {
        "SET_EC_TEMPERATURE_COMPENSATION": 1,
        "SET_DO_SALINITY_COMPENSATION": 2,
        "SET_DO_PRESSURE_COMPENSATION": 3,
        "SET_DO_TEMPERATURE_COMPENSATION": 4,
        "SET_PH_TEMPERATURE_COMPENSATION": 5,
    }
    assert dict(AML.Sensor.items()) == {"DEFAULT": 1, "CONDUCTIVITY": 2}


def test_instance_defaults_to_1_when_absent() -> None:
    assert Metadata(sensor=Sensor.TURNER__C_FLUOR).instance == 1
    assert Configuration(sensor=Sensor.TURNER__C_FLUOR).instance == 1
    assert messages.TurnerCFluor().instance == 1


def test_messages_reexports_every_class() -> None:
    for name in messages.__all__:
        descriptor = getattr(messages, name).DESCRIPTOR
        assert descriptor.full_name == f"jaiabot.sensor.protobuf.{name}"


# --------------------------------------------------------------------------- strategies

doubles = st.floats(allow_nan=False, width=64)
uint64 = st.integers(0, 2**64 - 1)
ticks = st.integers(0, 2**32 - 1)
sensors = st.sampled_from(cast(list[Sensor], list(Sensor.values())))
instances = st.sampled_from(list(SensorInstance.values()))


def _optional(msg: Message, **values: object) -> Message:
    for name, value in values.items():
        if value is not None:
            setattr(msg, name, value)
    return msg


def _opt(strategy: st.SearchStrategy[object]) -> st.SearchStrategy[object]:
    return st.none() | strategy


@st.composite
def metadata(draw: st.DrawFn) -> Metadata:
    msg = Metadata(sensor=draw(sensors))
    if draw(st.booleans()):
        msg.calibration.SetInParent()  # nanopb always sends it, often empty
        _optional(msg.calibration, confirmation=draw(_opt(st.integers(-(2**31), 2**31 - 1))))
    _optional(
        msg,
        payload_board_version=draw(_opt(st.sampled_from((4, 5)))),
        init_failed=draw(_opt(st.booleans())),
        instance=draw(_opt(instances)),
    )
    return msg


def _doubles_of(cls: type[Message]) -> st.SearchStrategy[Message]:
    names = [f.name for f in cls.DESCRIPTOR.fields if f.type == f.TYPE_DOUBLE]
    return st.fixed_dictionaries({n: _opt(doubles) for n in names}).map(
        lambda d: _optional(cls(), **d)
    )


@st.composite
def sensor_data(draw: st.DrawFn) -> SensorData:
    msg = SensorData(time=draw(ticks))
    which = draw(st.sampled_from([f.name for f in SensorData.DESCRIPTOR.oneofs[0].fields]))
    sub = getattr(msg, which)
    sub.SetInParent()  # an empty sub-message is on the wire too (§4.7)
    if which == "metadata":
        sub.CopyFrom(draw(metadata()))
    else:
        sub.MergeFrom(draw(_doubles_of(type(sub))))
        if which == "c_fluor":
            _optional(sub, instance=draw(_opt(instances)))
        if which == "aml":
            _optional(sub, sensor=draw(_opt(st.sampled_from(list(AML.Sensor.values())))))
    return msg


short_text = st.text(st.characters(min_codepoint=1, max_codepoint=0xD7FF), max_size=15)


@st.composite
def sensor_requests(draw: st.DrawFn) -> SensorRequest:
    msg = SensorRequest(time=draw(uint64))
    which = draw(st.sampled_from(("request_metadata", "cfg", None)))
    if which == "request_metadata":
        msg.request_metadata = draw(st.booleans())
    elif which == "cfg":
        msg.cfg.sensor = draw(sensors)
        _optional(
            msg.cfg,
            sample_freq=draw(_opt(st.integers(1, 100).map(float))),
            instance=draw(_opt(instances)),
        )
        for key, value in draw(st.lists(st.tuples(short_text, short_text), max_size=3)):
            msg.cfg.cfg.add(key=key, value=value)
    _optional(
        msg,
        mcu_command=draw(_opt(st.sampled_from(list(MCUCommand.values())))),
        calibration_type=draw(_opt(st.sampled_from(list(CalibrationType.values())))),
        calibration_value=draw(_opt(doubles)),
        compensation_type=draw(_opt(st.sampled_from(list(CompensationType.values())))),
        compensation_value=draw(_opt(doubles)),
    )
    return msg


# --------------------------------------------------------------------------- SensorData


@given(sensor_data())
def test_sensor_data_round_trips_through_the_wire(msg: SensorData) -> None:
    (frame,) = wire.FrameDecoder().feed(wire.encode_sensor_data(msg))
    assert isinstance(frame, wire.Frame)
    decoded = wire.decode_sensor_data(frame.payload)
    assert decoded == msg
    assert decoded.SerializeToString() == msg.SerializeToString()  # type: ignore[union-attr]


def test_missing_time_is_missing_required() -> None:
    msg = SensorData()
    msg.bar30.pressure = 1.0
    result = wire.decode_sensor_data(msg.SerializePartialToString())
    assert isinstance(result, MessageError)
    assert result.kind is MessageErrorKind.MISSING_REQUIRED
    assert "time" in result.detail


def test_missing_nested_required_is_missing_required() -> None:
    msg = SensorData(time=5)
    msg.metadata.payload_board_version = 5  # metadata without its required sensor
    result = wire.decode_sensor_data(msg.SerializePartialToString())
    assert isinstance(result, MessageError)
    assert result.kind is MessageErrorKind.MISSING_REQUIRED
    assert "metadata.sensor" in result.detail


@pytest.mark.parametrize(
    "payload",
    [b"\x08", b"\x08\x80", b"\x6a\x12\x09", b"\xff\xff\xff\xff", b"\x0f", b"\x08\x05\x5a\x7f"],
)
def test_corrupt_protobuf_is_decode(payload: bytes) -> None:
    result = wire.decode_sensor_data(payload)
    assert isinstance(result, MessageError)
    assert result.kind is MessageErrorKind.DECODE
    assert result.payload == payload


@given(st.integers(0, 2**31 - 1).filter(lambda v: v not in Sensor.values()))
def test_unknown_sensor_in_metadata(value: int) -> None:
    # A newer board may announce a sensor this schema does not know (§2.6: proto2
    # keeps an unknown enum value out of the field, so the field reads as missing).
    sub = b"\x08" + _varint(value) + b"\x1a\x00\x30\x05"
    payload = b"\x08\x05\x5a" + bytes([len(sub)]) + sub
    result = wire.decode_sensor_data(payload)
    assert isinstance(result, MessageError)
    assert result.kind is MessageErrorKind.UNKNOWN_SENSOR
    assert result.value == value


def test_unknown_sensor_99() -> None:
    result = wire.decode_sensor_data(bytes.fromhex("08 05 5a 06 08 63 1a 00 30 05"))
    assert isinstance(result, MessageError)
    assert (result.kind, result.value) == (MessageErrorKind.UNKNOWN_SENSOR, 99)


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def test_unknown_oneof_member_is_passed_on_with_no_data() -> None:
    # A newer board's payload type (tag 19 here) parses; nothing in the oneof
    # is set, and the caller decides (the engine ignores it).
    result = wire.decode_sensor_data(b"\x08\x05\x9a\x01\x00")
    assert isinstance(result, SensorData)
    assert result.WhichOneof("data") is None


@pytest.mark.parametrize(
    ("payload", "field"),
    [
        (bytes.fromhex("08 05 82 01 03 22 01 ff"), "c_fluor.analyte_name"),
        (bytes.fromhex("08 05 5a 0a 08 03 2a 06 0a 01 41 12 01 c3"), "metadata.metadata.value"),
    ],
)
def test_non_utf8_string_is_decode(
    payload: bytes, field: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(wire, "_TEXT_FIELDS", {})  # worked out afresh (see below)
    result = wire.decode_sensor_data(payload)
    assert isinstance(result, MessageError)
    assert result.kind is MessageErrorKind.DECODE
    assert result.detail == f"{field} is not valid UTF-8"


@given(
    st.floats(allow_nan=True),
    st.sampled_from([None, 1, 2]),
    st.one_of(st.none(), st.binary(max_size=8)),
    st.binary(max_size=12),
    st.booleans(),
)
def test_any_c_fluor_payload_is_judged_by_the_checks(
    concentration: float, instance: int | None, name: bytes | None, extra: bytes, time: bool
) -> None:
    # Any C-FLUOR payload (a name of any bytes, trailing junk inside the
    # sub-message, no time): a message exactly when it parses, has its
    # required fields and only text in its strings (the reference checks below).
    sub = messages.TurnerCFluor(concentration=concentration)
    if instance is not None:
        sub.instance = instance  # type: ignore[assignment]
    body = sub.SerializeToString()
    if name is not None:
        body += b"\x22" + _varint(len(name)) + name
    body += extra
    payload = (b"\x08\x05" if time else b"") + b"\x82\x01" + _varint(len(body)) + body
    result = wire.decode_sensor_data(payload)
    reference = SensorData()
    try:
        reference.ParseFromString(payload)
    except DecodeError:
        assert isinstance(result, MessageError)
        return
    if reference.IsInitialized() and _all_text(reference):
        assert result == reference
    else:
        assert isinstance(result, MessageError)
        assert result.kind is (
            MessageErrorKind.DECODE if time else MessageErrorKind.MISSING_REQUIRED
        )


@given(st.binary(max_size=300))
def test_decode_sensor_data_never_raises(payload: bytes) -> None:
    result = wire.decode_sensor_data(payload)
    if isinstance(result, SensorData):
        assert result.IsInitialized()
    else:
        assert isinstance(result, MessageError)


def test_encode_sensor_data_refuses_an_incomplete_message() -> None:
    with pytest.raises(EncodeError):
        wire.encode_sensor_data(SensorData())


# --------------------------------------------------------------------------- SensorRequest


@given(sensor_requests())
def test_sensor_request_round_trips(msg: SensorRequest) -> None:
    before = msg.SerializeToString()
    try:
        frame = wire.encode_request(msg, max_frame=wire.BOARD_MAX_FRAME)
    except EncodeError:
        assert len(wire.encode_frame(before)) > wire.BOARD_MAX_FRAME - 2  # nudge may add a byte
        return
    assert msg.SerializeToString() == before  # not mutated
    (out,) = wire.FrameDecoder().feed(frame)
    assert isinstance(out, wire.Frame)
    decoded = wire.decode_request(out.payload)
    assert isinstance(decoded, SensorRequest)
    assert (decoded.time - msg.time) % 2**64 < 16  # nudged by a few µs at most, wrapping
    decoded.time = msg.time
    assert decoded == msg


def _request_metadata(time: int) -> SensorRequest:
    return SensorRequest(time=time, request_metadata=True)


def test_nudge_only_when_the_crc_ends_in_zero() -> None:
    # §2.3, §6.2 #1. Over 4096 consecutive times about 16 need the nudge.
    nudged = 0
    for t in range(T_HOST, T_HOST + 4096):
        msg = _request_metadata(t)
        payload = msg.SerializeToString()
        frame = wire.encode_request(msg)
        assert msg.time == t  # the caller's message is never touched
        if zlib.crc32(payload) & 0xFF:
            assert frame == wire.encode_frame(payload)
            continue
        nudged += 1
        (out,) = wire.FrameDecoder().feed(frame)
        assert isinstance(out, wire.Frame)
        sent = SensorRequest.FromString(out.payload)
        assert sent.time > t
        assert zlib.crc32(out.payload) & 0xFF != 0
        # The smallest nudge: every time in between also ends in zero.
        for skipped in range(t, sent.time):
            assert zlib.crc32(_request_metadata(skipped).SerializeToString()) & 0xFF == 0
        sent.time = t
        assert sent == msg
    assert 4 <= nudged <= 40


def test_nudge_can_be_turned_off() -> None:
    t = next(
        t
        for t in range(T_HOST, T_HOST + 10_000)
        if zlib.crc32(_request_metadata(t).SerializeToString()) & 0xFF == 0
    )
    msg = _request_metadata(t)
    assert wire.encode_request(msg, avoid_zero_crc_lsb=False) == wire.encode_frame(
        msg.SerializeToString()
    )
    assert wire.encode_request(msg) != wire.encode_frame(msg.SerializeToString())


def test_request_without_time_is_refused() -> None:
    with pytest.raises(EncodeError):
        wire.encode_request(SensorRequest(request_metadata=True))
    bad_cfg = SensorRequest(time=1)
    bad_cfg.cfg.sample_freq = 10.0  # cfg without its required sensor
    with pytest.raises(EncodeError):
        wire.encode_request(bad_cfg)


def _cfg_with_value(length: int) -> SensorRequest:
    msg = SensorRequest(time=T_HOST)
    msg.cfg.sensor = Sensor.TURNER__C_FLUOR
    msg.cfg.sample_freq = 10.0
    msg.cfg.cfg.add(key="offset", value="1" * length)
    return msg


def test_request_frames_stay_under_128_bytes() -> None:
    # §2.4, §6.2 #8: the board's RX DMA half-transfer event would split a frame
    # of 128 bytes or more. Find the value length where the frame is 127 bytes.
    sizes = {}
    for n in range(60, 110):
        msg = _cfg_with_value(n)
        sizes[n] = len(wire.encode_frame(msg.SerializeToString()))
    at_limit = next(n for n, size in sizes.items() if size == wire.MAX_REQUEST_FRAME)
    frame = wire.encode_request(_cfg_with_value(at_limit), avoid_zero_crc_lsb=False)
    assert len(frame) == 127
    with pytest.raises(EncodeError, match="128 bytes"):
        wire.encode_request(_cfg_with_value(at_limit + 1), avoid_zero_crc_lsb=False)
    # The bound can be raised up to the board's hard 255 when the caller knows better.
    assert len(wire.encode_request(_cfg_with_value(at_limit + 1), max_frame=255)) == 128


def test_decode_request_checks_required_fields() -> None:
    msg = SensorRequest(time=1)
    msg.cfg.sample_freq = 10.0
    result = wire.decode_request(msg.SerializePartialToString())
    assert isinstance(result, MessageError)
    assert result.kind is MessageErrorKind.MISSING_REQUIRED


# ------------------------------------------------------------- the checks beyond the parser


def _all_text(msg: Message) -> bool:
    """Reference: every string field, at any depth, holds a str (independent of wire.py)."""
    for field, value in msg.ListFields():
        values = list(value) if field.is_repeated else [value]
        for v in values:
            if field.message_type is not None:
                if not _all_text(v):
                    return False
            elif field.type == field.TYPE_STRING and not isinstance(v, str):
                return False
    return True


def _field(number: int, body: bytes) -> bytes:
    return _varint(number << 3 | 2) + _varint(len(body)) + body


def _without_time(msg: SensorData) -> bytes:
    msg.ClearField("time")
    return msg.SerializePartialToString()


# Pieces whose concatenation is a SensorData payload that may lack a required
# field, switch the oneof, or carry non-UTF-8 strings (concatenation merges).
_pieces = st.one_of(
    sensor_data().map(lambda m: m.SerializeToString()),
    sensor_data().map(_without_time),
    st.binary(max_size=8).map(lambda b: _field(16, _field(4, b))),  # c_fluor.analyte_name
    st.tuples(st.binary(max_size=4), st.binary(max_size=4)).map(
        lambda kv: _field(11, _field(5, _field(1, kv[0]) + _field(2, kv[1])))
    ),  # metadata.metadata {key, value}, without metadata.sensor unless merged
    st.binary(max_size=12),
)


@given(st.lists(_pieces, max_size=4))
def test_decode_sensor_data_agrees_with_the_full_checks(pieces: list[bytes]) -> None:
    # decode_sensor_data must agree with a reference written independently:
    # IsInitialized and a walk of every string.
    payload = b"".join(pieces)
    reference = SensorData()
    try:
        reference.ParseFromString(payload)
    except DecodeError:
        result = wire.decode_sensor_data(payload)
        assert isinstance(result, MessageError)
        assert result.kind is MessageErrorKind.DECODE
        return
    valid = reference.IsInitialized() and _all_text(reference)
    result = wire.decode_sensor_data(payload)
    if valid:
        assert result == reference
    else:
        assert isinstance(result, MessageError)
        assert result.kind in (MessageErrorKind.MISSING_REQUIRED, MessageErrorKind.DECODE)


@given(st.lists(st.one_of(sensor_requests().map(lambda m: m.SerializeToString()), _pieces)))
def test_decode_request_agrees_with_the_full_checks(pieces: list[bytes]) -> None:
    payload = b"".join(pieces)
    reference = SensorRequest()
    try:
        reference.ParseFromString(payload)
    except DecodeError:
        assert isinstance(wire.decode_request(payload), MessageError)
        return
    valid = reference.IsInitialized() and _all_text(reference)
    result = wire.decode_request(payload)
    assert (result == reference) if valid else isinstance(result, MessageError)


# --------------------------------------------------------------------------- what errors say


def test_every_missing_field_is_named() -> None:
    msg = SensorData()
    msg.metadata.payload_board_version = 5
    result = wire.decode_sensor_data(msg.SerializePartialToString())
    assert isinstance(result, MessageError)
    assert result.detail == "time, metadata.sensor"


def test_a_decode_error_says_what_the_parser_said() -> None:
    result = wire.decode_sensor_data(b"\x08")
    assert isinstance(result, MessageError)
    assert result.detail == (
        "Error parsing message with type 'jaiabot.sensor.protobuf.SensorData': "
        "Wire format was corrupt"
    )


def test_an_unknown_sensor_is_named_with_its_value() -> None:
    result = wire.decode_sensor_data(bytes.fromhex("08 05 5a 06 08 63 1a 00 30 05"))
    assert isinstance(result, MessageError)
    assert result.detail == "metadata.sensor = 99 is not a known Sensor"


def test_a_known_sensor_after_an_unknown_one_is_not_unknown() -> None:
    # metadata {sensor: 99, sensor: 2 (known, the last wins)} and no time: the
    # sensor is known; what is wrong is the missing time.
    sub = bytes.fromhex("08 63 08 02 1a 00 30 05")
    result = wire.decode_sensor_data(b"\x5a" + bytes([len(sub)]) + sub)
    assert isinstance(result, MessageError)
    assert (result.kind, result.detail) == (MessageErrorKind.MISSING_REQUIRED, "time")


def test_another_unknown_field_is_not_the_sensor() -> None:
    # metadata without sensor but with an unknown varint field 15 = 7.
    sub = bytes.fromhex("78 07 1a 00 30 05")
    result = wire.decode_sensor_data(b"\x08\x05\x5a" + bytes([len(sub)]) + sub)
    assert isinstance(result, MessageError)
    assert (result.kind, result.value) == (MessageErrorKind.MISSING_REQUIRED, None)


def test_encode_errors_name_the_missing_field() -> None:
    with pytest.raises(EncodeError, match="missing required fields: time"):
        wire.encode_sensor_data(SensorData())
    with pytest.raises(EncodeError, match="missing required fields: time"):
        wire.encode_request(SensorRequest(request_metadata=True))


def test_only_fields_that_can_hold_text_are_checked_for_utf8(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The UTF-8 check walks the fields that are strings or hold one at some
    # depth: metadata (its key/value pairs) and c_fluor (analyte_name) in
    # SensorData, cfg (its key/value pairs) in SensorRequest; no other payload.
    # An empty table, so that it is worked out here (a table filled before a
    # mutation run forks would hide the mutants of the code that fills it).
    monkeypatch.setattr(wire, "_TEXT_FIELDS", {})
    assert [f.name for f in wire._text_fields(SensorData.DESCRIPTOR)] == ["metadata", "c_fluor"]
    assert [f.name for f in wire._text_fields(SensorRequest.DESCRIPTOR)] == ["cfg"]
    assert wire._text_fields(SensorData.DESCRIPTOR) is wire._text_fields(SensorData.DESCRIPTOR)


def test_a_non_utf8_cfg_value_in_a_request_is_decode(monkeypatch: pytest.MonkeyPatch) -> None:
    # The host's own request, as the simulated board decodes it: cfg.value
    # (a string two messages down) holding a lone 0xC3.
    monkeypatch.setattr(wire, "_TEXT_FIELDS", {})
    msg = SensorRequest(time=1, cfg=Configuration(sensor="TSYS01__SENSOR"))
    msg.cfg.cfg.add(key="a", value="b")
    payload = msg.SerializeToString()
    bad = payload[:-1] + b"\xc3"
    assert payload.endswith(b"b")
    result = wire.decode_request(bad)
    assert isinstance(result, MessageError)
    assert result.kind is MessageErrorKind.DECODE
    assert result.detail == "cfg.cfg.value is not valid UTF-8"


def test_the_text_field_table_handles_a_recursive_message_type(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # No message of the board's schema contains itself, but a newer schema may:
    # the walk must look at each type once and end. Node { Node child; int32 x; }
    # holds no text; Tree { Tree child; string name; } does.
    from google.protobuf import descriptor_pb2, descriptor_pool

    monkeypatch.setattr(wire, "_TEXT_FIELDS", {})
    proto = descriptor_pb2.FileDescriptorProto(name="recursive_test.proto", package="rt")
    for name, kind in (
        ("Node", descriptor_pb2.FieldDescriptorProto.TYPE_INT32),
        ("Tree", descriptor_pb2.FieldDescriptorProto.TYPE_STRING),
    ):
        msg = proto.message_type.add(name=name)
        msg.field.add(
            name="child",
            number=1,
            label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
            type=descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE,
            type_name=f".rt.{name}",
        )
        msg.field.add(
            name="x", number=2, label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL, type=kind
        )
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    assert wire._text_fields(pool.FindMessageTypeByName("rt.Node")) == ()
    assert [f.name for f in wire._text_fields(pool.FindMessageTypeByName("rt.Tree"))] == [
        "child",
        "x",
    ]
