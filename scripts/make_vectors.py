"""Write the generated golden vectors in specs/vectors/.

    python scripts/make_vectors.py          # rewrite them
    python scripts/make_vectors.py --check  # exit 1 if a committed file differs

The committed JSON is the golden data, not this script: the tests load the JSON
and check the code against it in both directions, so a change here that alters
bytes shows up as a diff to review, and a change in the code that alters bytes
fails the tests. Every case is written here as protobuf text (the same text the
JSON carries), never as bytes built by hand.

specs/vectors/worked_examples.json is *not* written here: it is copied by hand
from specs/reference.md §2.5, so that it stays independent of this code.
"""

from __future__ import annotations

import argparse
import json
import sys
import zlib
from pathlib import Path
from typing import Any

from cobs import cobs
from google.protobuf import text_format
from google.protobuf.message import Message

from jaiabot_sensors.messages import SensorData, SensorRequest
from jaiabot_sensors.wire import FrameDecoder, FrameError, encode_frame, encode_request

ROOT = Path(__file__).resolve().parent.parent
VECTORS = ROOT / "specs" / "vectors"

Case = dict[str, Any]

#: 2026-01-01T00:00:00Z in µs: a plausible host clock for every request below.
T_HOST = 1_767_225_600_000_000


def hexs(data: bytes) -> str:
    """Space-separated lowercase hex pairs, as specs/reference.md §2.5 writes them."""
    return data.hex(" ")


def _text(msg: Message) -> str:
    return text_format.MessageToString(msg, as_one_line=True)


def request(name: str, text: str, note: str = "") -> Case:
    msg = text_format.Parse(text, SensorRequest())
    payload = msg.SerializeToString()
    # Request vectors must not need the old-board nudge, so that encode_request
    # and encode_frame give the same bytes; the nudge has its own file.
    if zlib.crc32(payload) & 0xFF == 0:
        raise SystemExit(f"{name}: CRC low byte is 0x00, pick another time")
    frame = encode_frame(payload)
    if encode_request(msg) != frame:
        raise SystemExit(f"{name}: encode_request disagrees with encode_frame")
    case: Case = {
        "name": name,
        "direction": "host_to_board",
        "message_type": "SensorRequest",
        "message": _text(msg),
        "payload_hex": hexs(payload),
        "frame_hex": hexs(frame),
    }
    if note:
        case["note"] = note
    return case


def data(name: str, text: str, note: str = "") -> Case:
    msg = text_format.Parse(text, SensorData())
    payload = msg.SerializeToString()
    case: Case = {
        "name": name,
        "direction": "board_to_host",
        "message_type": "SensorData",
        "message": _text(msg),
        "payload_hex": hexs(payload),
        "frame_hex": hexs(encode_frame(payload)),
    }
    if note:
        case["note"] = note
    return case


# --------------------------------------------------------------------------- messages


def _cfg(sensor: str, extra: str = "", hz: str = "10") -> str:
    return f"time: {T_HOST} cfg {{ sensor: {sensor} sample_freq: {hz} {extra} }}"


_FLUOR_COEFFS = (
    'cfg { key: "offset" value: "0.0215" } '
    'cfg { key: "coefficient" value: "1.2345" } '
    'cfg { key: "serial_number" value: "2301" }'
)


def message_cases() -> list[Case]:
    t = T_HOST
    return [
        # host -> board -----------------------------------------------------------
        request("request_metadata", f"time: {t} request_metadata: true"),
        request("cfg_oem_ec", _cfg("ATLAS_SCIENTIFIC__OEM_EC")),
        request("cfg_bar30", _cfg("BLUE_ROBOTICS__BAR30")),
        request("cfg_oem_ph", _cfg("ATLAS_SCIENTIFIC__OEM_PH", hz="5")),
        request("cfg_oem_do", _cfg("ATLAS_SCIENTIFIC__OEM_DO", hz="1")),
        request(
            "cfg_c_fluor_coefficients",
            _cfg("TURNER__C_FLUOR", _FLUOR_COEFFS),
            "offset, coefficient, serial_number always all three, in this order (§4.6, §6.2 #14)",
        ),
        request(
            "cfg_c_fluor_instance_2",
            _cfg("TURNER__C_FLUOR", _FLUOR_COEFFS + " instance: INSTANCE_2"),
            "P3 only; a P2 board ignores field 4 and configures its only fluorometer",
        ),
        request(
            "cfg_c_fluor_instance_1_explicit",
            _cfg("TURNER__C_FLUOR", "instance: INSTANCE_1"),
            "instance 1 written out (22 01); the same on the board as leaving it out",
        ),
        request("cfg_aml", _cfg("AML__SENSOR")),
        request("cfg_tsys01", _cfg("TSYS01__SENSOR")),
        request("calibration_start_ec", f"time: {t} calibration_type: START_EC_CALIBRATION"),
        request("calibration_ec_dry", f"time: {t} calibration_type: CALIBRATE_EC_DRY"),
        request(
            "calibration_ec_low_value",
            f"time: {t} calibration_type: CALIBRATE_EC_LOW calibration_value: 12880",
            "value in µS/cm; the board writes value x 100 to the chip (§4.8)",
        ),
        request(
            "calibration_ph_mid_value",
            f"time: {t} calibration_type: CALIBRATE_PH_MID calibration_value: 7",
        ),
        request("calibration_clear_do", f"time: {t} calibration_type: CLEAR_DO_CALIBRATION"),
        request(
            "calibration_stop",
            f"time: {t} calibration_type: STOP_CALIBRATION",
            "numbering C: STOP_CALIBRATION = 15 (§1.1)",
        ),
        request(
            "compensation_ec_temperature",
            f"time: {t} compensation_type: SET_EC_TEMPERATURE_COMPENSATION "
            "compensation_value: 21.5",
        ),
        request(
            "compensation_do_salinity",
            f"time: {t} compensation_type: SET_DO_SALINITY_COMPENSATION compensation_value: 52000",
        ),
        request(
            "bootloader",
            f"time: {t} mcu_command: ENTER_BOOTLOADER_MODE",
            "erases the application (§4.9); only from an explicit flashing workflow",
        ),
        # board -> host: metadata (the announcement burst, §4.5) ------------------
        data(
            "metadata_oem_ec_confirmation",
            "time: 1000 metadata { sensor: ATLAS_SCIENTIFIC__OEM_EC "
            "calibration { confirmation: 2 } payload_board_version: 5 }",
            "confirmation: raw Atlas calibration register",
        ),
        data(
            "metadata_bar30_p2",
            "time: 1001 metadata { sensor: BLUE_ROBOTICS__BAR30 calibration { } "
            "payload_board_version: 4 }",
            "empty calibration as nanopb emits it: 1a 00",
        ),
        data(
            "metadata_bar30_init_failed",
            "time: 1002 metadata { sensor: BLUE_ROBOTICS__BAR30 calibration { } "
            "payload_board_version: 5 init_failed: true }",
        ),
        data(
            "metadata_oem_ph",
            "time: 1003 metadata { sensor: ATLAS_SCIENTIFIC__OEM_PH "
            "calibration { confirmation: 3 } payload_board_version: 5 }",
        ),
        data(
            "metadata_oem_do",
            "time: 1004 metadata { sensor: ATLAS_SCIENTIFIC__OEM_DO "
            "calibration { confirmation: 1 } payload_board_version: 5 }",
        ),
        data(
            "metadata_c_fluor_instance_1",
            "time: 1005 metadata { sensor: TURNER__C_FLUOR calibration { } "
            "payload_board_version: 5 instance: INSTANCE_1 }",
        ),
        data(
            "metadata_c_fluor_instance_2",
            "time: 1006 metadata { sensor: TURNER__C_FLUOR calibration { } "
            "payload_board_version: 5 instance: INSTANCE_2 }",
        ),
        data(
            "metadata_aml",
            "time: 1007 metadata { sensor: AML__SENSOR calibration { } payload_board_version: 5 }",
        ),
        data(
            "metadata_tsys01",
            "time: 1008 metadata { sensor: TSYS01__SENSOR calibration { } "
            "payload_board_version: 5 }",
            "P3 only, and only when the TSYS01 answered at boot",
        ),
        data(
            "metadata_oem_ec_confirmation_zero",
            "time: 1009 metadata { sensor: ATLAS_SCIENTIFIC__OEM_EC "
            "calibration { confirmation: 0 } payload_board_version: 4 }",
            "a zero confirmation is present on the wire: 1a 02 18 00",
        ),
        # board -> host: data -----------------------------------------------------
        data(
            "data_oem_ec",
            "time: 123456 oem_ec { conductivity_raw: 52000.5 total_dissolved_solids: 28080.25 "
            "salinity: 34.5 }",
            "field 5 carries the chip's own salinity (§1.5, §6.2 #12)",
        ),
        data(
            "data_oem_ec_empty",
            "time: 123457 oem_ec { }",
            "read failed: the board still sends the empty sub-message, 62 00 (§4.7)",
        ),
        data(
            "data_bar30",
            "time: 123458 bar30 { pressure: 1013.25 temperature: 18.75 }",
            "mbar relative to the first reading after boot",
        ),
        data(
            "data_oem_ph",
            "time: 123459 oem_ph { ph_raw: 7.875 temperature: 21.25 temperature_voltage: 0.5 }",
        ),
        data(
            "data_oem_do",
            "time: 123460 oem_do { do_raw: 8.25 temperature: 12.5 temperature_voltage: 0.625 }",
        ),
        data(
            "data_c_fluor",
            "time: 123461 c_fluor { concentration: 3.5 concentration_voltage: 1.25 }",
            "P2: no instance field",
        ),
        data(
            "data_c_fluor_instance_2",
            "time: 123462 c_fluor { concentration: 0.75 concentration_voltage: 0.125 "
            "instance: INSTANCE_2 }",
        ),
        data(
            "data_aml",
            "time: 123463 aml { sensor: CONDUCTIVITY conductivity: 45.125 temperature: 18 }",
        ),
        data(
            "data_tsys01",
            "time: 123464 tsys01 { temperature: 19.875 }",
            "tag 18 is INFERRED (§1.1): check against a real P3 board",
        ),
        data(
            "data_time_wrapped_tick",
            "time: 4294967295 bar30 { pressure: 0 temperature: 20 }",
            "the tick is 32-bit ms since boot (§6.2 #10): its largest value",
        ),
    ]


# --------------------------------------------------------------------------- COBS


def _zero_free(n: int, seed: int = 0) -> bytes:
    """n bytes without 0x00, a fixed pattern (1..255 repeating, shifted by seed)."""
    return bytes(((i + seed) % 255) + 1 for i in range(n))


def _zero_free_with_zero_free_crc(n: int) -> bytes:
    """n zero-free payload bytes whose big-endian CRC32 also has no 0x00 byte.

    So that payload + CRC is one zero-free run of n + 4 bytes, and the name of
    the case says what COBS sees.
    """
    for seed in range(255):
        payload = _zero_free(n, seed)
        if 0 not in (zlib.crc32(payload) & 0xFFFFFFFF).to_bytes(4, "big"):
            return payload
    raise SystemExit(f"no zero-free CRC for {n} bytes")  # pragma: no cover


def _alt(encoded: bytes) -> bytes | None:
    """The firmware's form of ``encoded``, if it differs from the canonical one.

    The firmware's encoder always emits a final code byte, so when the last
    block is a full 254 run (code 0xFF reaching the end) it adds a 01 (§2.3).
    """
    i = last = 0
    while i < len(encoded):
        last = i
        i += encoded[i]
    if encoded and encoded[last] == 0xFF and last + 255 == len(encoded):
        return encoded + b"\x01"
    return None


def cobs_cases() -> tuple[list[Case], list[Case]]:
    raw: list[Case] = []
    for n in (0, 1, 253, 254, 255, 508):
        decoded = _zero_free(n)
        encoded: bytes = cobs.encode(decoded)
        case: Case = {
            "name": f"zero_free_{n}",
            "decoded_hex": hexs(decoded),
            "encoded_hex": hexs(encoded),
        }
        alt = _alt(encoded)
        if alt is not None:
            if cobs.decode(alt) != decoded:  # pragma: no cover - guards the generator
                raise SystemExit(f"alternative form of {n} does not decode")
            case["encoded_alt_hex"] = hexs(alt)
        raw.append(case)
    for name, decoded in (
        ("one_zero", b"\x00"),
        ("two_zeros", b"\x00\x00"),
        ("zero_after_254_run", _zero_free(254) + b"\x00"),
        ("zero_ends_254_run_block", _zero_free(253) + b"\x00"),
        ("mixed", b"\x11\x22\x00\x33"),
    ):
        enc = cobs.encode(decoded)
        raw.append({"name": name, "decoded_hex": hexs(decoded), "encoded_hex": hexs(enc)})

    framed: list[Case] = []
    sizes = (
        # (payload length, what it exercises)
        (1, "one payload byte"),
        (249, "body of 253 zero-free bytes: one block, code 0xFE"),
        (250, "body of exactly 254 zero-free bytes: code 0xFF, alternative form ends in 01"),
        (251, "body of 255 zero-free bytes: a 254 run, then a 1-byte block"),
        (253, "253 zero-free payload bytes"),
        (254, "254 zero-free payload bytes: the 254 run ends inside the payload"),
        (255, "255 zero-free payload bytes"),
        (504, "body of 508 zero-free bytes: two full runs, alternative form ends in 01"),
        (508, "508 zero-free payload bytes"),
    )
    for n, why in sizes:
        payload = _zero_free_with_zero_free_crc(n)
        frame = encode_frame(payload)
        case = {"name": f"payload_{n}", "note": why, "payload_hex": hexs(payload)}
        case["frame_hex"] = hexs(frame)
        alt = _alt(frame[:-1])
        if alt is not None:
            case["frame_alt_hex"] = hexs(alt + b"\x00")
        framed.append(case)
    return raw, framed


# --------------------------------------------------------------------------- nudge


def _first_zero_lsb(template: SensorRequest) -> SensorRequest:
    """``template`` with the first time from T_HOST up whose CRC ends in 0x00."""
    msg = SensorRequest()
    msg.CopyFrom(template)
    for t in range(T_HOST, T_HOST + 10_000):
        msg.time = t
        if zlib.crc32(msg.SerializeToString()) & 0xFF == 0:
            return msg
    raise SystemExit("no zero CRC low byte found")  # pragma: no cover


def nudge_cases() -> list[Case]:
    cfg = text_format.Parse(_cfg("ATLAS_SCIENTIFIC__OEM_EC"), SensorRequest())
    cases: list[Case] = []
    for template in (SensorRequest(request_metadata=True), cfg):
        msg = _first_zero_lsb(template)
        frame = encode_request(msg)
        (out,) = FrameDecoder().feed(frame)
        if isinstance(out, FrameError):  # pragma: no cover - guards the generator
            raise SystemExit(f"nudged frame rejected: {out}")
        sent = SensorRequest.FromString(out.payload)
        unnudged = msg.SerializeToString()
        cases.append(
            {
                "name": f"nudge_{msg.WhichOneof('request_data')}",
                "direction": "host_to_board",
                "message_type": "SensorRequest",
                "message": _text(msg),
                "original_time": msg.time,
                "original_crc": f"0x{zlib.crc32(unnudged) & 0xFFFFFFFF:08X}",
                "original_payload_hex": hexs(unnudged),
                "original_frame_hex": hexs(encode_frame(unnudged)),
                "nudged_time": sent.time,
                "nudged_crc": f"0x{zlib.crc32(out.payload) & 0xFFFFFFFF:08X}",
                "payload_hex": hexs(out.payload),
                "frame_hex": hexs(frame),
            }
        )
    return cases


# --------------------------------------------------------------------------- bad input


def _bad(name: str, stream: bytes, events: list[Case], note: str, **params: int) -> Case:
    case: Case = {"name": name, "note": note, "stream_hex": hexs(stream)}
    case.update(params)
    case["expect"] = events
    # The generator checks itself against the decoder, so a typo here fails now;
    # the test checks the decoder against the file.
    dec = FrameDecoder(**params)
    got: list[Case] = []
    for item in dec.feed(stream):
        if isinstance(item, FrameError):
            got.append({"error": item.kind.value, "dropped": item.dropped})
        else:
            got.append({"frame": hexs(item.payload)})
    if got != events:
        raise SystemExit(f"{name}: decoder gives {got}, expected {events}")
    return case


def bad_input_cases() -> tuple[list[Case], list[Case]]:
    good = text_format.Parse("time: 5 bar30 { pressure: 1 temperature: 2 }", SensorData())
    pb = good.SerializeToString()
    frame = encode_frame(pb)
    body = frame[:-1]
    flipped = bytearray(body)
    flipped[5] ^= 0x40
    text = b"UART Queue full!\r\n"
    cfg = encode_frame(
        text_format.Parse(_cfg("ATLAS_SCIENTIFIC__OEM_EC"), SensorRequest()).SerializeToString()
    )
    phantom = bytearray(cfg[:-1])
    run = phantom.index(b"\x01\x01\x01\x01\x01") + 5
    phantom[run] = 0
    stream_cases = [
        _bad("lone_delimiter", b"\x00", [{"error": "empty", "dropped": 1}], "counted, harmless"),
        _bad(
            "leading_delimiter",
            b"\x00" + frame,
            [{"error": "empty", "dropped": 1}, {"frame": hexs(pb)}],
            "the frame after it is kept (the board would lose it, §2.4)",
        ),
        _bad(
            "double_delimiter_between_frames",
            frame + b"\x00" + frame,
            [{"frame": hexs(pb)}, {"error": "empty", "dropped": 1}, {"frame": hexs(pb)}],
            "goby closed the port here (§6.2 #4); we count and go on",
        ),
        _bad(
            "empty_payload",
            b"\x01\x01\x01\x01\x01\x00",
            [{"error": "too_short", "dropped": 6}],
            "COBS of 00 00 00 00: an empty payload with its CRC (CRC32 of nothing is 0); no "
            "message of this link is empty, so refused",
        ),
        _bad(
            "no_phantom_empty_frame_in_zero_run",
            bytes(phantom) + b"\x00",
            [
                {"error": "crc_mismatch", "dropped": run + 1},
                {"error": "cobs", "dropped": len(phantom) - run},
            ],
            "a cfg frame with its byte after the five 01 codes of sample_freq's zero run "
            "corrupted to 00: the first half ends in 01 01 01 01 01, which must not be "
            "recovered as an empty frame",
        ),
        _bad(
            "cobs_error",
            b"\x05\x61\x62\x00",
            [{"error": "cobs", "dropped": 4}],
            "length code 05 points past the end of the frame",
        ),
        _bad(
            "too_short",
            b"\x03\x11\x22\x00",
            [{"error": "too_short", "dropped": 4}],
            "decodes to 2 bytes: fewer than the 4 CRC bytes",
        ),
        _bad(
            "crc_mismatch",
            bytes(flipped) + b"\x00" + frame,
            [{"error": "crc_mismatch", "dropped": len(frame)}, {"frame": hexs(pb)}],
            "one bit flipped in the payload; the next frame is intact",
        ),
        _bad(
            "crc_byte_order_little_endian",
            cobs.encode(pb + (zlib.crc32(pb) & 0xFFFFFFFF).to_bytes(4, "little")) + b"\x00",
            [{"error": "crc_mismatch", "dropped": len(frame)}],
            "the CRC is big-endian on this link (§2.2): little-endian is rejected",
        ),
        _bad(
            "oversize",
            b"\x41" * 40 + b"\x00" + frame,
            [{"error": "oversize", "dropped": 41}, {"frame": hexs(pb)}],
            "longer than max_frame_size without a delimiter: dropped unbuffered",
            max_frame_size=32,
        ),
        _bad(
            "garbage_prefix_recovered",
            text + frame,
            [{"error": "garbage_prefix", "dropped": len(text)}, {"frame": hexs(pb)}],
            "board debug text right before a frame, no delimiter between (§6.2 #5)",
        ),
        _bad(
            "garbage_prefix_recovery_off",
            text + frame,
            [{"error": "cobs", "dropped": len(text) + len(frame)}],
            "the same with resync_window=0: the text's first byte (U = 0x55) is read as a "
            "COBS code",
            resync_window=0,
        ),
        _bad(
            "garbage_alone",
            text + b"\x00",
            [{"error": "cobs", "dropped": len(text) + 1}],
            "text ended by a delimiter: its first byte as a COBS code points past the end",
        ),
    ]

    def message_error(name: str, pb_bytes: bytes, error: str, note: str) -> Case:
        return {
            "name": name,
            "note": note,
            "payload_hex": hexs(pb_bytes),
            "frame_hex": hexs(encode_frame(pb_bytes)),
            "message_error": error,
        }

    message_cases = [
        message_error(
            "missing_time",
            bytes.fromhex("6a 12 09 00 00 00 00 00 00 f0 3f 11 00 00 00 00 00 00 00 40"),
            "missing_required",
            "bar30 data without the required time (field 1)",
        ),
        message_error(
            "metadata_missing_sensor",
            bytes.fromhex("08 05 5a 04 1a 00 30 05"),
            "missing_required",
            "metadata without its required sensor (field 1)",
        ),
        message_error(
            "truncated_varint",
            bytes.fromhex("08 80"),
            "decode",
            "time's varint is cut off: the CRC was fine, the protobuf is not",
        ),
        message_error(
            "sub_message_past_end",
            bytes.fromhex("08 05 6a 12 09 00"),
            "decode",
            "bar30 claims 18 bytes, 2 follow",
        ),
        message_error(
            "unknown_sensor",
            bytes.fromhex("08 05 5a 06 08 63 1a 00 30 05"),
            "unknown_sensor",
            "metadata.sensor = 99: a sensor type newer than this schema",
        ),
        message_error(
            "invalid_utf8_string",
            bytes.fromhex("08 05 82 01 03 22 01 ff"),
            "decode",
            "c_fluor.analyte_name is not UTF-8; never handed on as a str field holding bytes",
        ),
    ]
    return stream_cases, message_cases


# --------------------------------------------------------------------------- files


def _doc(description: str, **lists: list[Case]) -> dict[str, Any]:
    return {"description": description, "generated_by": "scripts/make_vectors.py", **lists}


def files() -> dict[str, dict[str, Any]]:
    raw, framed = cobs_cases()
    stream, message = bad_input_cases()
    return {
        "messages.json": _doc(
            "Every message type in both directions. 'message' is protobuf text format "
            "(package jaiabot.sensor.protobuf), 'payload_hex' its serialization in tag order "
            "(as nanopb and the C++ runtime emit it), 'frame_hex' = COBS(payload || CRC32 "
            "big-endian) 00. Host requests here all have a non-zero CRC low byte, so the "
            "old-board nudge leaves them alone (see crc_lsb_nudge.json). See specs/wire.md.",
            cases=message_cases(),
        ),
        "cobs.json": _doc(
            "COBS edge cases. 'cobs': plain COBS (no CRC, no delimiter): decoded bytes and the "
            "canonical encoding (no final 01 after a trailing 254 run); 'encoded_alt_hex' is "
            "the form the firmware emits (final 01 code, §2.3) and must decode the same. "
            "'frames': payloads of zero-free bytes framed as on the link; the payload is chosen "
            "so that its CRC has no 00 byte, so the COBS input is one zero-free run of "
            "payload + 4 bytes. 'frame_alt_hex' must be accepted as the same frame. Frames "
            "longer than 255 bytes are beyond what the board can send (§2.4) but within the "
            "host decoder's default bound.",
            cobs=raw,
            frames=framed,
        ),
        "crc_lsb_nudge.json": _doc(
            "Requests whose CRC ends in 00 before the old-board workaround (§2.3, §6.2 #1). "
            "encode_request(message) (workaround on) gives 'frame_hex', whose time is "
            "'nudged_time' (original_time + 1 µs per step until the CRC low byte is not 00); "
            "with the workaround off it gives 'original_frame_hex'.",
            cases=nudge_cases(),
        ),
        "bad_input.json": _doc(
            "What the host decoder makes of bad input. 'streams': bytes fed to a "
            "FrameDecoder (default max_frame_size 1024 and resync_window 255 unless given) "
            "and the items it must return in order: {'frame': payload hex} or "
            "{'error': kind, 'dropped': bytes}. 'messages': frames that pass COBS and CRC but "
            "must not be handed on as a SensorData: decode_sensor_data gives the error kind.",
            streams=stream,
            messages=message,
        ),
    }


def render(doc: dict[str, Any]) -> str:
    return json.dumps(doc, indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare, do not write")
    args = parser.parse_args(argv)
    stale = []
    for name, doc in files().items():
        path = VECTORS / name
        text = render(doc)
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(name)
        else:
            path.write_text(text)
            print(path.relative_to(ROOT))
    if stale:
        print("differs from the generator:", ", ".join(stale), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
