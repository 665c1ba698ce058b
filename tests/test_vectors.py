"""Every golden vector in specs/vectors/, in both directions.

worked_examples.json is copied by hand from specs/reference.md §2.5: it is
the independent check that our schema, CRC byte order and COBS match the board.
The other files were produced once by scripts/make_vectors.py and reviewed;
from then on they are data, and the code is checked against them.
"""

from __future__ import annotations

import zlib

import pytest
from cobs import cobs
from golden import VECTORS, Case, cases, ids, load, message_of, unhex
from google.protobuf import text_format

from jaiabot_sensors import wire
from jaiabot_sensors.messages import SensorData, SensorRequest

MESSAGE_CASES = cases("worked_examples.json") + cases("messages.json")
COBS_RAW = cases("cobs.json", "cobs")
COBS_FRAMES = cases("cobs.json", "frames")
NUDGE = cases("crc_lsb_nudge.json")
BAD_STREAMS = cases("bad_input.json", "streams")
BAD_MESSAGES = cases("bad_input.json", "messages")


def test_every_vector_file_is_tested() -> None:
    # A new file in specs/vectors/ must come with a test here.
    assert {p.name for p in VECTORS.glob("*.json")} == {
        "worked_examples.json",
        "messages.json",
        "cobs.json",
        "crc_lsb_nudge.json",
        "bad_input.json",
    }
    assert load("worked_examples.json")["source"] == "specs/reference.md §2.5"


def test_vectors_cover_both_directions_and_every_oneof_member() -> None:
    requests = [c for c in MESSAGE_CASES if c["direction"] == "host_to_board"]
    data = [c for c in MESSAGE_CASES if c["direction"] == "board_to_host"]
    assert all(c["message_type"] == "SensorRequest" for c in requests)
    assert all(c["message_type"] == "SensorData" for c in data)
    seen = {message_of(c).WhichOneof("data") for c in data}
    assert seen == {f.name for f in SensorData.DESCRIPTOR.oneofs_by_name["data"].fields}
    fields = set()
    for c in requests:
        fields |= {f.name for f, _ in message_of(c).ListFields()}
    assert fields == {f.name for f in SensorRequest.DESCRIPTOR.fields}


@pytest.mark.parametrize("case", MESSAGE_CASES, ids=ids(MESSAGE_CASES))
def test_message_encodes_to_the_vector_bytes(case: Case) -> None:
    msg = message_of(case)
    payload = unhex(case["payload_hex"])
    frame = unhex(case["frame_hex"])
    assert msg.SerializeToString() == payload
    if "crc" in case:
        assert f"0x{zlib.crc32(payload):08X}" == case["crc"]
    assert wire.encode_frame(payload) == frame
    if isinstance(msg, SensorRequest):
        assert wire.encode_request(msg) == frame
    else:
        assert wire.encode_sensor_data(msg) == frame


@pytest.mark.parametrize("case", MESSAGE_CASES, ids=ids(MESSAGE_CASES))
def test_vector_bytes_decode_to_the_message(case: Case) -> None:
    frame = unhex(case["frame_hex"])
    out = wire.FrameDecoder().feed(frame)
    assert out == [wire.Frame(unhex(case["payload_hex"]))]
    payload = out[0].payload  # type: ignore[union-attr]
    decoded = (
        wire.decode_request(payload)
        if case["message_type"] == "SensorRequest"
        else wire.decode_sensor_data(payload)
    )
    assert not isinstance(decoded, wire.MessageError), decoded
    assert decoded == message_of(case)
    # Presence of empty sub-messages (nanopb's "1a 00") survives the round trip.
    assert text_format.MessageToString(decoded, as_one_line=True) == case["message"]


@pytest.mark.parametrize("case", COBS_RAW, ids=ids(COBS_RAW))
def test_cobs_vector(case: Case) -> None:
    decoded = unhex(case["decoded_hex"])
    encoded = unhex(case["encoded_hex"])
    assert cobs.encode(decoded) == encoded
    assert cobs.decode(encoded) == decoded
    if "encoded_alt_hex" in case:
        alt = unhex(case["encoded_alt_hex"])
        assert alt == encoded + b"\x01"
        assert cobs.decode(alt) == decoded


def test_cobs_vectors_cover_the_run_boundaries() -> None:
    sizes = {len(unhex(c["decoded_hex"])) for c in COBS_RAW if c["name"].startswith("zero_free")}
    assert sizes == {0, 1, 253, 254, 255, 508}
    assert {c["name"] for c in COBS_RAW if "encoded_alt_hex" in c} == {
        "zero_free_254",
        "zero_free_508",
    }


@pytest.mark.parametrize("case", COBS_FRAMES, ids=ids(COBS_FRAMES))
def test_cobs_frame_vector(case: Case) -> None:
    payload = unhex(case["payload_hex"])
    frame = unhex(case["frame_hex"])
    assert 0 not in payload
    assert wire.encode_frame(payload) == frame
    assert wire.FrameDecoder().feed(frame) == [wire.Frame(payload)]
    if "frame_alt_hex" in case:
        alt = unhex(case["frame_alt_hex"])
        assert alt == frame[:-1] + b"\x01\x00"
        assert wire.FrameDecoder().feed(alt) == [wire.Frame(payload)]
        assert wire.decode_frame_body(alt[:-1]) == payload
        # One byte at a time, too: the 01 must not start a new frame.
        dec = wire.FrameDecoder()
        out = [item for b in alt for item in dec.feed(bytes([b]))]
        assert out == [wire.Frame(payload)]


def test_cobs_frame_vectors_include_both_forms_of_a_trailing_254_run() -> None:
    alt = [c for c in COBS_FRAMES if "frame_alt_hex" in c]
    assert {len(unhex(c["payload_hex"])) + wire.CRC_SIZE for c in alt} == {254, 508}


@pytest.mark.parametrize("case", NUDGE, ids=ids(NUDGE))
def test_crc_lsb_nudge_vector(case: Case) -> None:
    msg = message_of(case)
    assert isinstance(msg, SensorRequest)
    assert msg.time == case["original_time"]
    original = unhex(case["original_payload_hex"])
    assert msg.SerializeToString() == original
    assert zlib.crc32(original) & 0xFF == 0
    assert f"0x{zlib.crc32(original):08X}" == case["original_crc"]

    frame = wire.encode_request(msg)
    assert frame == unhex(case["frame_hex"])
    assert msg.time == case["original_time"]  # the caller's message is not touched
    sent = wire.decode_request(unhex(case["payload_hex"]))
    assert isinstance(sent, SensorRequest)
    assert sent.time == case["nudged_time"] > case["original_time"]
    assert f"0x{zlib.crc32(unhex(case['payload_hex'])):08X}" == case["nudged_crc"]
    assert zlib.crc32(unhex(case["payload_hex"])) & 0xFF != 0

    off = wire.encode_request(msg, avoid_zero_crc_lsb=False)
    assert off == unhex(case["original_frame_hex"])


def _verdicts(items: list[wire.Frame | wire.FrameError]) -> list[dict[str, object]]:
    out: list[dict[str, object]] = []
    for item in items:
        if isinstance(item, wire.FrameError):
            out.append({"error": item.kind.value, "dropped": item.dropped})
        else:
            out.append({"frame": item.payload.hex(" ")})
    return out


def _decoder(case: Case) -> wire.FrameDecoder:
    params = {k: case[k] for k in ("max_frame_size", "resync_window") if k in case}
    return wire.FrameDecoder(**params)


@pytest.mark.parametrize("case", BAD_STREAMS, ids=ids(BAD_STREAMS))
def test_bad_stream_vector(case: Case) -> None:
    stream = unhex(case["stream_hex"])
    dec = _decoder(case)
    got = dec.feed(stream)
    assert _verdicts(got) == case["expect"]
    dropped = sum(i.dropped for i in got if isinstance(i, wire.FrameError))
    assert dec.stats().bytes_dropped == dropped
    assert dec.stats().bytes_in == len(stream)

    dec = _decoder(case)
    bytewise = [item for b in stream for item in dec.feed(bytes([b]))]
    assert _verdicts(bytewise) == case["expect"]


@pytest.mark.parametrize("case", BAD_MESSAGES, ids=ids(BAD_MESSAGES))
def test_bad_message_vector(case: Case) -> None:
    payload = unhex(case["payload_hex"])
    assert wire.FrameDecoder().feed(unhex(case["frame_hex"])) == [wire.Frame(payload)]
    result = wire.decode_sensor_data(payload)
    assert isinstance(result, wire.MessageError)
    assert result.kind.value == case["message_error"]
    assert result.payload == payload
