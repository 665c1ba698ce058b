"""The simulated board (jaiabot_sensors.sim.board), driven sans I/O.

Requests are made with wire.encode_request and sent at chosen board times;
what comes back is decoded with FrameDecoder + decode_sensor_data. Time is
simulated: a test covers seconds or minutes of board time without sleeping.
Each firmware quirk under test cites specs/reference.md.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

import pytest
from golden import cases, unhex
from hypothesis import given, settings
from hypothesis import strategies as st

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.messages import (
    AML,
    CalibrationType,
    CompensationType,
    MCUCommand,
    Sensor,
    SensorData,
    SensorRequest,
)
from jaiabot_sensors.sim import (
    CONSTANT_VALUES,
    QUEUE_FULL_TEXT,
    TRANSITIONS,
    FaultConfig,
    FaultKind,
    McuState,
    Profile,
    RejectKind,
    SimConfig,
    SimulatedBoard,
    Trigger,
)
from jaiabot_sensors.wire import (
    Frame,
    FrameDecoder,
    FrameError,
    FrameErrorKind,
    MessageError,
    crc32,
    decode_sensor_data,
    encode_frame,
    encode_request,
)

EC = Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC")
BAR30 = Sensor.Value("BLUE_ROBOTICS__BAR30")
PH = Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH")
DO = Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO")
C_FLUOR = Sensor.Value("TURNER__C_FLUOR")
AML_SENSOR = Sensor.Value("AML__SENSOR")
TSYS01 = Sensor.Value("TSYS01__SENSOR")

P3_KEYS = [
    SensorKey(EC),
    SensorKey(BAR30),
    SensorKey(PH),
    SensorKey(DO),
    SensorKey(C_FLUOR, 1),
    SensorKey(C_FLUOR, 2),
    SensorKey(AML_SENSOR),
    SensorKey(TSYS01),
]
P2_KEYS = [SensorKey(s) for s in (EC, BAR30, PH, DO, C_FLUOR, AML_SENSOR)]
NONE = Sensor.Value("NONE")
HOST_TIME = 1_700_000_000_000_000
WRAP = 2**32


# --------------------------------------------------------------------------- helpers


def metadata_request(time: int = HOST_TIME) -> SensorRequest:
    return SensorRequest(time=time, request_metadata=True)


def cfg_request(
    sensor: int,
    hz: float | None = 10.0,
    *,
    instance: int | None = None,
    pairs: Iterable[tuple[str, str]] = (),
) -> SensorRequest:
    req = SensorRequest(time=HOST_TIME)
    req.cfg.sensor = sensor  # type: ignore[assignment]
    if hz is not None:
        req.cfg.sample_freq = hz
    if instance is not None:
        req.cfg.instance = instance  # type: ignore[assignment]
    for key, value in pairs:
        entry = req.cfg.cfg.add()
        entry.key, entry.value = key, value
    return req


def calibration_request(name: str, value: float | None = None) -> SensorRequest:
    req = SensorRequest(time=HOST_TIME)
    req.calibration_type = CalibrationType.Value(name)  # type: ignore[assignment]
    if value is not None:
        req.calibration_value = value
    return req


def frame(req: SensorRequest, **kwargs: bool | int) -> bytes:
    return encode_request(req, **kwargs)  # type: ignore[arg-type]


def decode_all(data: bytes) -> list[SensorData]:
    """Every frame in ``data``; fails on anything that is not a valid SensorData."""
    out = []
    for item in FrameDecoder().feed(data):
        assert isinstance(item, Frame), item
        msg = decode_sensor_data(item.payload)
        assert not isinstance(msg, MessageError), msg
        out.append(msg)
    return out


def feed(board: SimulatedBoard, *frames: tuple[float, bytes]) -> None:
    for at, data in frames:
        board.receive_data(data, at)


def run(board: SimulatedBoard, until: float) -> list[SensorData]:
    return decode_all(board.data_to_send(until))


def metadata_of(msgs: Sequence[SensorData]) -> list[SensorData]:
    return [m for m in msgs if m.WhichOneof("data") == "metadata"]


def samples_of(msgs: Sequence[SensorData], field: str) -> list[SensorData]:
    return [m for m in msgs if m.WhichOneof("data") == field]


def keys_announced(msgs: Sequence[SensorData]) -> list[SensorKey]:
    return [
        SensorKey(m.metadata.sensor, m.metadata.instance)
        for m in msgs
        if m.WhichOneof("data") == "metadata"
    ]


def board_with(*requests: SensorRequest, config: SimConfig | None = None) -> SimulatedBoard:
    """A board that got ``requests`` at 0.1 s, 1.2 s, 2.3 s, ... (one per 1-s slot)."""
    board = SimulatedBoard(config or SimConfig())
    for i, req in enumerate(requests):
        board.receive_data(frame(req), 0.1 + 1.1 * i)
    return board


def tick_deltas(msgs: Sequence[SensorData]) -> list[int]:
    return [(b.time - a.time) % WRAP for a, b in itertools.pairwise(msgs)]


# --------------------------------------------------------------------------- state table


def test_transition_table_is_total_and_as_documented() -> None:
    """§4.2, §4.8: every (state, trigger) pair is in the table."""
    assert set(TRANSITIONS) == {(s, t) for s in McuState for t in Trigger}
    for state in McuState:
        expected_cfg = McuState.STOPPED if state is McuState.STOPPED else McuState.REQUESTED
        assert TRANSITIONS[state, Trigger.CFG] is expected_cfg
        assert TRANSITIONS[state, Trigger.START_TARGET] is McuState.REQUESTED
        assert TRANSITIONS[state, Trigger.START_OTHER] is McuState.STOPPED
        assert TRANSITIONS[state, Trigger.STOP_CALIBRATION] is McuState.REQUESTED


# --------------------------------------------------------------------------- metadata


def _burst_frames(config: SimConfig) -> list[bytes]:
    """The burst's frames, each with its 0x00."""
    out = board_with(metadata_request(), config=config).data_to_send(2.0)
    return [part + b"\x00" for part in out.split(b"\x00")[:-1]]


def _key_of(frame_bytes: bytes) -> SensorKey:
    (msg,) = decode_all(frame_bytes)
    return SensorKey(msg.metadata.sensor, msg.metadata.instance)


@pytest.mark.parametrize(
    ("name", "config"),
    [
        ("board_metadata_bar30_p2", SimConfig(profile="p2", sensors=(SensorKey(BAR30),))),
        ("board_metadata_oem_ec_confirmation_0", SimConfig(sensors=(SensorKey(EC),))),
        (
            "board_metadata_bar30_init_failed",
            SimConfig(profile="p2", sensors=(SensorKey(BAR30),), failed=frozenset({BAR30})),
        ),
        (
            "board_metadata_c_fluor_instance_2_p3",
            SimConfig(sensors=(SensorKey(C_FLUOR, 2),)),
        ),
    ],
)
def test_metadata_matches_the_worked_examples_byte_for_byte(name: str, config: SimConfig) -> None:
    """§2.5, by hand from the reference: the board's frames, bytes exactly."""
    case = next(c for c in cases("worked_examples.json") if c["name"] == name)
    wanted = unhex(case["frame_hex"])
    (expected,) = decode_all(wanted)
    key = SensorKey(expected.metadata.sensor, expected.metadata.instance)
    # Choose the boot tick so that the example's frame goes out at its time
    # (for a small time, that also wraps the tick: it starts near 2**32).
    # C-FLUOR and AML are in every burst (§4.5): pick the example's frame.
    (first,) = [decode_all(f)[0].time for f in _burst_frames(config) if _key_of(f) == key]
    cfg = SimConfig(
        profile=config.profile,
        sensors=config.sensors,
        failed=config.failed,
        boot_tick_ms=(expected.time - first) % WRAP,
    )
    assert [f for f in _burst_frames(cfg) if _key_of(f) == key] == [wanted]


def test_p3_burst_order_instances_and_fields() -> None:
    """§4.5, §2.5 notes: ascending enum, C-FLUOR twice with instances, version 5."""
    msgs = run(board_with(metadata_request()), 2.0)
    assert len(msgs) == 8
    assert keys_announced(msgs) == P3_KEYS
    for m in msgs:
        md = m.metadata
        assert md.payload_board_version == 5
        assert md.HasField("calibration")
        assert md.calibration.HasField("confirmation") == (md.sensor in (EC, PH, DO))
        assert not md.HasField("init_failed")
        assert md.HasField("instance") == (md.sensor == C_FLUOR)
    # One tick per frame creation; the whole burst is in the same second.
    assert all(1000 <= m.time < 1100 for m in msgs)
    assert [m.time for m in msgs] == sorted(m.time for m in msgs)


def test_p2_burst_has_one_fluorometer_without_instance() -> None:
    msgs = run(board_with(metadata_request(), config=SimConfig(profile="p2")), 2.0)
    assert keys_announced(msgs) == P2_KEYS
    assert all(m.metadata.payload_board_version == 4 for m in msgs)
    assert not any(m.metadata.HasField("instance") for m in msgs)


def test_failed_sensor_is_announced_failed_then_streams_empty_when_configured() -> None:
    """§4.2: FAILED is announced with init_failed; a cfg still makes it REQUESTED (§4.7)."""
    config = SimConfig(failed=frozenset({BAR30}))
    board = board_with(metadata_request(), cfg_request(BAR30, 10), config=config)
    msgs = run(board, 1.9)
    failed = [m.metadata.sensor for m in msgs if m.metadata.init_failed]
    assert failed == [BAR30]
    assert board.sensor_states[SensorKey(BAR30)] is McuState.FAILED
    bar30 = samples_of(run(board, 4.0), "bar30")
    assert board.sensor_states[SensorKey(BAR30)] is McuState.REQUESTED
    assert len(bar30) > 10
    assert all(m.bar30.ListFields() == [] for m in bar30)


def test_absent_sensor_is_not_announced_but_c_fluor_and_aml_always_are() -> None:
    """§4.2, §4.5: only a probed sensor is announced; C-FLUOR and AML cannot be probed."""
    config = SimConfig(sensors=(SensorKey(EC), SensorKey(BAR30)))
    msgs = run(board_with(metadata_request(), config=config), 2.0)
    assert keys_announced(msgs) == [
        SensorKey(EC),
        SensorKey(BAR30),
        SensorKey(C_FLUOR, 1),
        SensorKey(C_FLUOR, 2),
        SensorKey(AML_SENSOR),
    ]
    states = SimulatedBoard(config).sensor_states
    assert states[SensorKey(TSYS01)] is McuState.UNINITIALIZED
    assert states[SensorKey(NONE)] is McuState.UNINITIALIZED


def test_board_sends_nothing_unasked() -> None:
    board = SimulatedBoard()
    assert board.data_to_send(600.0) == b""
    assert board.next_deadline() == float("inf")


# --------------------------------------------------------------------------- request pacing


def test_one_request_per_second_from_a_timer_since_boot() -> None:
    """§4.3, §4.4 #2: one queued request per 1000 ms slot since boot."""
    board = SimulatedBoard(SimConfig(sensors=(SensorKey(EC),)))
    for i in range(4):  # separate idle windows, all queued at once
        board.receive_data(frame(metadata_request(HOST_TIME + i)), 0.1 + 0.01 * i)
    msgs = run(board, 10.0)
    ec = [m for m in msgs if m.metadata.sensor == EC]
    assert [m.time // 1000 for m in ec] == [1, 2, 3, 4]
    # A request arriving mid-slot waits for the next slot (P3 idle: every 1002 ms).
    board.receive_data(frame(metadata_request()), 10.5)
    late = [m for m in run(board, 12.0) if m.metadata.sensor == EC]
    assert len(late) == 1
    assert 11_000 < late[0].time < 11_050  # boot-aligned, drifting (§4.11 "Queue")


def test_queue_overflow_prints_text_on_the_data_line() -> None:
    """§2.4, §4.4 #1: 31 usable slots on P3, 32 on P2; overflow text without 0x00."""
    profiles: tuple[tuple[Profile, int], ...] = (("p3", 31), ("p2", 32))
    for profile, slots in profiles:
        board = SimulatedBoard(SimConfig(profile=profile, sensors=(SensorKey(EC),)))
        for i in range(40):
            board.receive_data(frame(metadata_request(HOST_TIME + i)), 0.01 + 0.005 * i)
        out = board.data_to_send(0.5)
        assert out == QUEUE_FULL_TEXT * (40 - slots)
        stats = board.stats
        assert (stats.queue_overflows, stats.queue_depth) == (40 - slots, slots)
        assert stats.text_lines_sent == 40 - slots


def test_stats_account_for_every_queue_entry() -> None:
    board = SimulatedBoard()
    feed(board, (0.1, frame(metadata_request())), (0.2, b"\x00\x00"), (0.3, b"garbage\x00"))
    feed(board, (0.4, b"\x00"))  # one byte: ignored (§4.11), not an entry
    board.data_to_send(2.5)
    s = board.stats
    assert s.requests_received == s.requests_processed + sum(s.requests_rejected.values()) + (
        s.queue_depth
    )
    assert s.requests_received == 3
    assert s.short_windows == 1


# --------------------------------------------------------------------------- receive path quirks


def test_two_frames_in_one_idle_window_lose_the_second() -> None:
    """§2.4 strcpy: a second frame in the same window is lost, and counted."""
    board = SimulatedBoard()
    board.receive_data(frame(metadata_request()) + frame(cfg_request(EC, 10)), 0.1)
    msgs = run(board, 3.0)
    assert len(metadata_of(msgs)) == 8
    assert not samples_of(msgs, "oem_ec")
    assert board.stats.collisions == 1
    assert board.stats.requests_received == 1


def test_two_writes_closer_than_the_idle_gap_share_a_window() -> None:
    board = SimulatedBoard()
    feed(board, (0.1, frame(metadata_request())), (0.1005, frame(cfg_request(EC, 10))))
    run(board, 3.0)
    assert board.stats.collisions == 1


def test_frames_far_apart_do_not_collide() -> None:
    board = board_with(metadata_request(), cfg_request(EC, 10))
    msgs = run(board, 3.0)
    assert board.stats.collisions == 0
    assert len(metadata_of(msgs)) == 8
    assert samples_of(msgs, "oem_ec")


def test_leading_zero_loses_the_whole_window() -> None:
    """§2.4, §6.2 #7: a leading 0x00 makes an empty entry."""
    board = SimulatedBoard()
    board.receive_data(b"\x00" + frame(metadata_request()), 0.1)
    assert board.data_to_send(3.0) == b""
    s = board.stats
    assert s.collisions == 1
    assert s.requests_rejected[RejectKind.TOO_SHORT] == 1


def test_large_frame_also_queues_a_half_transfer_fragment() -> None:
    """§2.4, §6.2 #8: a window of 128+ bytes queues its first 128 bytes too."""
    pairs = [("offset", "0." + "1" * 40), ("coefficient", "1." + "2" * 40), ("serial_number", "7")]
    big = frame(cfg_request(C_FLUOR, 10, pairs=pairs), max_frame=255)
    assert 128 <= len(big) < 256
    board = SimulatedBoard()
    board.receive_data(big, 0.1)
    board.data_to_send(1.5)
    s = board.stats
    assert s.half_transfer_fragments == 1
    assert s.requests_rejected[RejectKind.CRC] + s.requests_rejected[RejectKind.COBS] == 1
    assert board.sensor_states[SensorKey(C_FLUOR)] is McuState.INITIALIZED  # not yet
    board.data_to_send(2.5)  # the full frame, one slot later
    assert board.sensor_states[SensorKey(C_FLUOR)] is McuState.REQUESTED
    assert board.fluorometer[SensorKey(C_FLUOR)].offset == pytest.approx(0.1111111111)

    small = SimulatedBoard()
    small.receive_data(frame(cfg_request(C_FLUOR, 10)), 0.1)
    small.data_to_send(1.5)
    assert small.stats.half_transfer_fragments == 0


def test_half_transfer_repeats_a_short_first_frame_of_a_long_window() -> None:
    """§2.4: the fragment is strcpy'd too, so it stops at the first frame's 0x00."""
    first = frame(metadata_request())
    filler = frame(cfg_request(C_FLUOR, 10, pairs=[("offset", "1" * 60), ("coefficient", "2")]))
    assert len(first) < 128 <= len(first + filler)
    board = SimulatedBoard(SimConfig(sensors=(SensorKey(EC),)))
    board.receive_data(first + filler, 0.1)
    msgs = run(board, 3.0)
    assert keys_announced(msgs).count(SensorKey(EC)) == 2  # the same request, processed twice
    s = board.stats
    assert (s.half_transfer_fragments, s.collisions, s.requests_processed) == (1, 1, 2)


def test_window_of_256_bytes_is_discarded() -> None:
    board = SimulatedBoard()
    board.receive_data(bytes(range(1, 256)) + b"\x01", 0.1)
    board.data_to_send(3.0)
    assert board.stats.oversize_windows == 1


def _zero_lsb_request() -> SensorRequest:
    case = cases("crc_lsb_nudge.json")[0]
    req = SensorRequest(time=case["original_time"], request_metadata=True)
    assert crc32(req.SerializeToString()) & 0xFF == 0
    return req


@pytest.mark.parametrize(
    ("config", "avoid", "answered"),
    [
        (SimConfig(profile="p2"), False, False),
        (SimConfig(profile="p2"), True, True),
        (SimConfig(profile="p3"), False, True),
        (SimConfig(profile="p3", old_decoder=True), False, False),
    ],
)
def test_old_decoder_drops_a_request_whose_crc_ends_in_zero(
    config: SimConfig, avoid: bool, answered: bool
) -> None:
    """§2.3, §6.2 #1: the backward zero scan cuts the CRC's last byte off."""
    board = SimulatedBoard(config)
    board.receive_data(frame(_zero_lsb_request(), avoid_zero_crc_lsb=avoid), 0.1)
    msgs = run(board, 2.0)
    assert bool(msgs) is answered
    assert board.stats.requests_rejected[RejectKind.CRC] == (0 if answered else 1)


@pytest.mark.parametrize(
    ("data", "kind"),
    [
        (encode_frame(b"\x08\x01\x58\x01")[:-1] + b"\x55\x00", RejectKind.COBS),
        (b"\x02\x08\x00", RejectKind.TOO_SHORT),
        (bytearray(encode_frame(metadata_request().SerializeToString())), RejectKind.CRC),
        (encode_frame(b"\xff\xff\xff"), RejectKind.PROTOBUF),
        (encode_frame(b"\x58\x01"), RejectKind.PROTOBUF),  # required time missing
    ],
)
def test_bad_requests_are_dropped_silently(data: bytes | bytearray, kind: RejectKind) -> None:
    """§4.4 #2: no reply, no side effect."""
    if isinstance(data, bytearray):
        data[3] ^= 0x10  # corrupt one payload byte
    board = SimulatedBoard()
    board.receive_data(bytes(data), 0.1)
    assert board.data_to_send(3.0) == b""
    assert board.stats.requests_rejected[kind] == 1
    assert board.stats.requests_processed == 0


def test_cfg_beyond_nanopb_bounds_is_dropped() -> None:
    """§1.4: max_size 16 counts the NUL: a 16-byte key fails pb_decode."""
    board = board_with(cfg_request(EC, 10, pairs=[("k" * 16, "v")]))
    board.data_to_send(2.0)
    assert board.stats.requests_rejected[RejectKind.PROTOBUF] == 1
    assert board.sensor_states[SensorKey(EC)] is McuState.INITIALIZED


# --------------------------------------------------------------------------- cfg


@pytest.mark.parametrize(
    ("hz", "period"),
    [(10.0, 100), (3.0, 333), (2.9, 500), (1.0, 1000), (7.0, 142), (0.5, None), (None, None)],
)
def test_period_is_int_1000_over_int_hz(hz: float | None, period: int | None) -> None:
    """§4.3, §6.2 #9: hz_to_ms(int(sample_freq)); < 1 Hz or absent never sends."""
    board = board_with(cfg_request(EC, hz))
    msgs = samples_of(run(board, 6.0), "oem_ec")
    assert board.sensor_states[SensorKey(EC)] is McuState.REQUESTED
    assert board.periods_ms[SensorKey(EC)] == period
    if period is None:
        assert msgs == []
        return
    deltas = tick_deltas(msgs)
    assert deltas
    # Checked once per main-loop pass (3 ms on P3, §4.3): never early, at most a pass late.
    assert all(period <= d <= period + 3 for d in deltas)


def test_cfg_for_an_absent_sensor_announces_it_but_it_never_streams() -> None:
    """§4.2: the firmware only tests for STOPPED; §4.11: no hardware, no frames."""
    config = SimConfig(sensors=(SensorKey(EC),))
    board = board_with(cfg_request(TSYS01, 5), metadata_request(), config=config)
    msgs = run(board, 4.0)
    assert SensorKey(TSYS01) in keys_announced(msgs)
    assert board.sensor_states[SensorKey(TSYS01)] is McuState.REQUESTED
    assert samples_of(msgs, "tsys01") == []


def test_p2_reads_cfluor_cfg_by_position() -> None:
    """§4.6: P2 takes cfg[0..2] as offset, coefficient, serial number, whatever the keys."""
    pairs = [("coefficient", "2.0"), ("offset", "0.5"), ("serial_number", "7")]
    config = SimConfig(profile="p2", constant_values=True)
    board = board_with(cfg_request(C_FLUOR, 10, pairs=pairs), config=config)
    fluor = samples_of(run(board, 3.0), "c_fluor")
    held = board.fluorometer[SensorKey(C_FLUOR)]
    assert (held.offset, held.coefficient, held.serial_number) == (2.0, 0.5, 7.0)
    volts = CONSTANT_VALUES["c_fluor"]["concentration_voltage"]
    assert fluor
    for m in fluor:
        assert m.c_fluor.concentration_voltage == volts
        assert m.c_fluor.concentration == pytest.approx((volts - 2.0) * 0.5)
        assert not m.c_fluor.HasField("instance")


def test_p2_missing_positional_entries_read_as_zero() -> None:
    """§4.6: a lone offset leaves the coefficient at atof("") = 0."""
    config = SimConfig(profile="p2", constant_values=True)
    board = board_with(cfg_request(C_FLUOR, 10, pairs=[("offset", "0.25")]), config=config)
    fluor = samples_of(run(board, 3.0), "c_fluor")
    assert board.fluorometer[SensorKey(C_FLUOR)].coefficient == 0.0
    assert all(m.c_fluor.concentration == 0.0 for m in fluor)


def test_p3_reads_cfluor_cfg_by_key_and_instance() -> None:
    pairs = [("coefficient", "2.0"), ("offset", "0.5"), ("serial_number", "7")]
    config = SimConfig(constant_values=True)
    board = board_with(cfg_request(C_FLUOR, 10, instance=2, pairs=pairs), config=config)
    fluor = samples_of(run(board, 3.0), "c_fluor")
    assert board.fluorometer[SensorKey(C_FLUOR, 2)].offset == 0.5
    assert board.fluorometer[SensorKey(C_FLUOR, 1)].offset == 0.0
    assert board.sensor_states[SensorKey(C_FLUOR, 1)] is McuState.INITIALIZED
    volts = CONSTANT_VALUES["c_fluor"]["concentration_voltage"]
    assert fluor
    for m in fluor:
        assert m.c_fluor.instance == 2
        assert m.c_fluor.concentration == pytest.approx((volts - 0.5) * 2.0)


def test_p3_cfluor_cfg_without_instance_is_instance_1() -> None:
    board = board_with(cfg_request(C_FLUOR, 10))
    run(board, 2.0)
    assert board.sensor_states[SensorKey(C_FLUOR, 1)] is McuState.REQUESTED
    assert board.sensor_states[SensorKey(C_FLUOR, 2)] is McuState.INITIALIZED


@pytest.mark.parametrize(
    ("text", "value"),
    [("1.5", 1.5), ("  -2e3xyz", -2000.0), ("abc", 0.0), ("", 0.0), ("0x10", 16.0), (".5", 0.5)],
)
def test_cfluor_values_are_parsed_like_atof(text: str, value: float) -> None:
    board = board_with(cfg_request(C_FLUOR, 10, pairs=[("offset", text)]))
    board.data_to_send(2.0)
    assert board.fluorometer[SensorKey(C_FLUOR)].offset == value


# --------------------------------------------------------------------------- calibration


def test_start_calibration_stops_every_other_sensor() -> None:
    """§4.8, §6.2 #19: target at 1 Hz, others STOPPED and deaf to cfgs until STOP."""
    board = board_with(cfg_request(PH, 10))
    msgs = run(board, 2.0)
    assert samples_of(msgs, "oem_ph")
    feed(
        board,
        (2.1, frame(calibration_request("START_EC_CALIBRATION"))),
        (3.2, frame(cfg_request(PH, 10))),
    )
    msgs = run(board, 8.0)
    states = board.sensor_states
    assert states[SensorKey(EC)] is McuState.REQUESTED
    assert board.periods_ms[SensorKey(EC)] == 1000
    assert all(s is McuState.STOPPED for k, s in states.items() if k != SensorKey(EC))
    # Every calibration command answers with metadata, NONE included from now on (§4.11).
    assert keys_announced(msgs) == [SensorKey(NONE), *P3_KEYS]
    ec = samples_of(msgs, "oem_ec")
    # Scheduled from the start of a pass, stamped when sent: the first one came
    # out after the burst in the same pass (§4.11).
    assert all(985 <= d <= 1010 for d in tick_deltas(ec))
    ph_after = [m for m in samples_of(msgs, "oem_ph") if m.time > 3010]
    assert ph_after == []


def test_calibration_points_update_the_confirmation_in_the_next_burst() -> None:
    """§3.5, §4.8: each calibrate call waits 1 s, then the board re-sends all metadata."""
    board = board_with(
        calibration_request("START_EC_CALIBRATION"),
        calibration_request("CALIBRATE_EC_DRY", 0),
        calibration_request("CALIBRATE_EC_LOW", 12880),
        calibration_request("CALIBRATE_EC_HIGH", 80000),
        calibration_request("CALIBRATE_PH_MID", 7.0),
        calibration_request("CLEAR_EC_CALIBRATION"),
    )
    msgs = metadata_of(run(board, 20.0))
    ec = [m for m in msgs if m.metadata.sensor == EC]
    assert [m.metadata.calibration.confirmation for m in ec] == [
        0,
        1,
        5,
        13,
        13,
        0,
    ]  # bit 0 dry, 2 low, 3 high
    ph = [m.metadata.calibration.confirmation for m in msgs if m.metadata.sensor == PH]
    assert ph == [0, 0, 0, 0, 2, 2]
    # The settle delay: the DRY burst goes out a second after its slot.
    # DRY is processed in the 2 s slot; its burst follows the 1 s settle delay.
    dry_burst = ec[1].time
    assert 3_000 <= dry_burst < 3_100


def test_stop_calibration_sets_everything_to_10_hz_even_failed_and_absent() -> None:
    """§4.8, §6.2 #18: configured rates are lost; §4.11: absent sensors never stream;
    §4.12: P3 keeps the C-FLUOR instances' own periods."""
    config = SimConfig(sensors=tuple(P3_KEYS[:-1]), failed=frozenset({BAR30}))  # no TSYS01
    board = board_with(
        cfg_request(EC, 1),
        calibration_request("START_PH_CALIBRATION"),
        calibration_request("STOP_CALIBRATION"),
        config=config,
    )
    msgs = run(board, 3.9)
    stop_burst = metadata_of(msgs)[-9:]
    # The formerly absent TSYS01 is REQUESTED now, so it is announced; the
    # failed Bar30 is REQUESTED too, so it is no longer announced as failed.
    assert keys_announced(stop_burst) == [SensorKey(NONE), *P3_KEYS]
    assert not any(m.metadata.init_failed for m in stop_burst)
    assert set(board.sensor_states.values()) == {McuState.REQUESTED}
    periods = board.periods_ms
    assert {k: p for k, p in periods.items() if k.sensor != C_FLUOR} == dict.fromkeys(
        [SensorKey(NONE), *(k for k in P3_KEYS if k.sensor != C_FLUOR)], 100
    )
    assert periods[SensorKey(C_FLUOR, 1)] is None  # never configured: silent
    msgs = run(board, 6.0)
    ec = samples_of(msgs, "oem_ec")
    assert all(100 <= d <= 110 for d in tick_deltas(ec))
    bar30 = samples_of(msgs, "bar30")
    assert len(bar30) > 15
    assert all(m.bar30.ListFields() == [] for m in bar30)  # failed: empty (§4.7)
    assert samples_of(msgs, "tsys01") == []
    assert samples_of(msgs, "c_fluor") == []


def test_compensation_writes_the_register_and_sends_nothing() -> None:
    """§4.8: value × 100 into a uint32; negatives wrap; no reply."""
    reqs = []
    for ct, value in (
        ("SET_EC_TEMPERATURE_COMPENSATION", 18.25),
        ("SET_DO_PRESSURE_COMPENSATION", 101.325),
        ("SET_PH_TEMPERATURE_COMPENSATION", -1.5),
    ):
        req = SensorRequest(time=HOST_TIME)
        req.compensation_type = CompensationType.Value(ct)  # type: ignore[assignment]
        req.compensation_value = value
        reqs.append(req)
    board = board_with(*reqs)
    assert board.data_to_send(5.0) == b""
    assert board.stats.requests_processed == 3
    assert dict(board.compensation) == {
        CompensationType.Value("SET_EC_TEMPERATURE_COMPENSATION"): 1825,
        CompensationType.Value("SET_DO_PRESSURE_COMPENSATION"): 10132,
        CompensationType.Value("SET_PH_TEMPERATURE_COMPENSATION"): WRAP - 150,
    }


def test_bootloader_is_silent_forever() -> None:
    """§4.9: no acknowledgement, nothing more sent or heard, even after a reset."""
    req = SensorRequest(time=0, mcu_command=MCUCommand.ENTER_BOOTLOADER_MODE)
    board = board_with(cfg_request(EC, 10), req)
    assert samples_of(run(board, 2.1), "oem_ec")
    board.receive_data(frame(metadata_request()), 2.5)
    board.data_to_send(2.5)
    assert board.stats.in_bootloader
    assert board.data_to_send(60.0) == b""
    board.reset(61.0)
    board.receive_data(frame(metadata_request()), 62.0)
    assert board.data_to_send(120.0) == b""
    assert board.stats.in_bootloader
    assert board.next_deadline() == float("inf")


# --------------------------------------------------------------------------- reset and tick


def test_reset_restarts_the_tick_and_forgets_configuration() -> None:
    board = board_with(cfg_request(EC, 10), cfg_request(BAR30, 10))
    msgs = run(board, 20.0)
    assert msgs[-1].time > 19_000
    board.reset(20.0)
    assert board.tick_ms(20.5) == 500
    assert board.data_to_send(40.0) == b""  # nothing unasked, and nothing streams
    assert board.sensor_states[SensorKey(EC)] is McuState.INITIALIZED
    assert board.periods_ms[SensorKey(EC)] is None
    assert board.stats.resets == 1
    board.receive_data(frame(cfg_request(BAR30, 10)), 40.1)
    bar30 = samples_of(run(board, 42.0), "bar30")
    # The tick restarted at the reset, and the Bar30 zero was taken again.
    assert bar30[0].time < 2000 + 20_000
    assert abs(bar30[0].bar30.pressure) < 30.0


def test_reset_keeps_calibration_but_drops_pending_requests() -> None:
    board = board_with(calibration_request("CALIBRATE_DO_HIGH"))
    board.data_to_send(3.0)
    board.receive_data(frame(metadata_request()), 3.1)
    board.reset(3.2)
    assert board.data_to_send(10.0) == b""
    assert board.stats.queue_depth == 0
    board.receive_data(frame(metadata_request()), 10.1)
    do = [m for m in run(board, 12.0) if m.metadata.sensor == DO]
    assert do[0].metadata.calibration.confirmation == 1


def test_tick_wraps_at_32_bits() -> None:
    """§1.1: HAL_GetTick() is 32 bits; the period holds across the wrap."""
    board = board_with(cfg_request(EC, 10), config=SimConfig(boot_tick_ms=WRAP - 5_000))
    ec = samples_of(run(board, 10.0), "oem_ec")
    times = [m.time for m in ec]
    assert max(times) > WRAP - 1000
    assert min(times) < 1000
    assert all(100 <= d <= 103 for d in tick_deltas(ec))


def test_output_a_caller_does_not_read_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("jaiabot_sensors.sim.board._MAX_UNREAD", 500)
    board = board_with(*ALL_CFG)
    board.receive_data(b"", 20.0)  # advances the board without reading it
    s = board.stats
    assert s.unread_dropped > 0
    assert s.frames_sent - s.unread_dropped == 500
    # The last frame may still be on its way at 20 s.
    assert 499 <= len(decode_all(board.data_to_send(20.0))) <= 500


def test_time_cannot_go_backwards() -> None:
    board = SimulatedBoard()
    board.data_to_send(5.0)
    with pytest.raises(ValueError, match="backwards"):
        board.receive_data(b"x", 4.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"profile": "p4"},
        {"profile": "p2", "sensors": (SensorKey(C_FLUOR, 2),)},
        {"profile": "p2", "sensors": (SensorKey(TSYS01),)},
        {"failed": frozenset({TSYS01}), "sensors": (SensorKey(EC),)},
        {"disconnected": frozenset({SensorKey(EC)})},
        {"boot_tick_ms": WRAP},
        {"idle_gap": 0.0},
    ],
)
def test_invalid_config_is_refused(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):  # noqa: PT011 - each case has its own message
        SimConfig(**kwargs)  # type: ignore[arg-type]


def test_invalid_fault_probability_is_refused() -> None:
    with pytest.raises(ValueError, match="probability"):
        FaultConfig(drop=1.5)


# --------------------------------------------------------------------------- values


ALL_CFG = [cfg_request(k.sensor, 10, instance=k.instance) for k in P3_KEYS]


def test_streamed_values_are_plausible() -> None:
    """§4.7 fields, with values near the brief's: sea water at about 18 °C."""
    board = board_with(*ALL_CFG)
    msgs = run(board, 30.0)
    ec = samples_of(msgs, "oem_ec")[-1].oem_ec
    assert 40_000 < ec.conductivity_raw < 50_000
    assert ec.total_dissolved_solids == pytest.approx(ec.conductivity_raw * 0.54, rel=1e-3)
    assert 33 < ec.salinity < 35.5
    assert not ec.HasField("conductivity")  # the host computes it
    ph = samples_of(msgs, "oem_ph")[-1].oem_ph
    assert 7.9 < ph.ph_raw < 8.3
    assert 16 < ph.temperature < 20
    assert 0.3 < ph.temperature_voltage < 0.34
    do = samples_of(msgs, "oem_do")[-1].oem_do
    assert 7.0 < do.do_raw < 8.0
    bar30 = samples_of(msgs, "bar30")
    assert abs(bar30[0].bar30.pressure) < 5
    assert all(abs(m.bar30.pressure) < 20 for m in bar30)
    fluor = samples_of(msgs, "c_fluor")
    assert {m.c_fluor.instance for m in fluor} == {1, 2}
    aml = samples_of(msgs, "aml")[-1].aml
    assert aml.sensor == AML.CONDUCTIVITY
    assert 40 < aml.conductivity < 50
    assert 16 < samples_of(msgs, "tsys01")[-1].tsys01.temperature < 20
    # Slowly varying: consecutive EC readings differ little, but they do vary.
    cond = [m.oem_ec.conductivity_raw for m in samples_of(msgs, "oem_ec")]
    assert len(set(cond)) > 10
    assert max(abs(a - b) for a, b in itertools.pairwise(cond)) < 100


def test_constant_values_are_exact() -> None:
    board = board_with(*ALL_CFG, config=SimConfig(constant_values=True))
    msgs = run(board, 12.0)
    for field, values in CONSTANT_VALUES.items():
        got = samples_of(msgs, field)
        assert got, field
        for m in got:
            sub = getattr(m, field)
            for name, value in values.items():
                assert getattr(sub, name) == value, (field, name)


def test_disconnected_inputs_are_announced_but_read_nothing() -> None:
    """§6.2 #20: the board cannot tell; an AML without lines never sends."""
    config = SimConfig(disconnected=frozenset({SensorKey(AML_SENSOR), SensorKey(C_FLUOR, 2)}))
    board = board_with(
        metadata_request(),
        cfg_request(AML_SENSOR, 10),
        cfg_request(C_FLUOR, 10, instance=2),
        config=config,
    )
    msgs = run(board, 6.0)
    assert keys_announced(msgs) == P3_KEYS
    assert samples_of(msgs, "aml") == []
    fluor = samples_of(msgs, "c_fluor")
    assert fluor
    assert all(m.c_fluor.concentration_voltage == 0.0 for m in fluor)


# --------------------------------------------------------------------------- determinism, faults


def _script(board: SimulatedBoard, times: Sequence[float]) -> bytes:
    """The same requests, read out at the given times."""
    pending = [(0.1 + 1.1 * i, frame(r)) for i, r in enumerate([metadata_request(), *ALL_CFG])]
    out = bytearray()
    for t in sorted(times):
        while pending and pending[0][0] <= t:
            at, data = pending.pop(0)
            out += board.data_to_send(at)
            board.receive_data(data, at)
        out += board.data_to_send(t)
    return bytes(out)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.floats(0.0, 15.0), max_size=60))
def test_output_does_not_depend_on_when_it_is_read(times: list[float]) -> None:
    """Reading at any instants gives the same byte stream as reading once."""
    once = _script(SimulatedBoard(), [15.0])
    assert _script(SimulatedBoard(), [*times, 15.0]) == once


def test_next_deadline_is_enough_to_drive_the_board() -> None:
    board = board_with(metadata_request(), cfg_request(EC, 10))
    out = bytearray()
    t = 1.2  # the second request went in at 1.2 s
    steps = 0
    while t < 5.0:
        # A deadline in the past means bytes are already waiting.
        t = max(t, min(board.next_deadline(), 5.0))
        out += board.data_to_send(t)
        steps += 1
    reference = board_with(metadata_request(), cfg_request(EC, 10)).data_to_send(5.0)
    assert bytes(out) == reference
    assert steps < 200  # wakes for work, not at every loop pass


FAULTS = FaultConfig(
    corrupt=0.1, drop=0.1, duplicate=0.1, delay=0.1, max_delay=0.2, garbage_text=0.1
)


def _faulty(seed: int, faults: FaultConfig = FAULTS) -> SimulatedBoard:
    board = SimulatedBoard(SimConfig(seed=seed), faults)
    for i, req in enumerate(ALL_CFG):
        board.receive_data(frame(req), 0.1 + 1.1 * i)
    return board


def test_faults_are_deterministic_per_seed() -> None:
    a, b, c = (_faulty(s).data_to_send(30.0) for s in (1, 1, 2))
    assert a == b
    assert a != c


@pytest.mark.parametrize("kind", list(FaultKind))
def test_each_fault_is_applied_at_about_its_rate(kind: FaultKind) -> None:
    board = _faulty(3, FaultConfig(**{kind.value: 0.2}))
    out = board.data_to_send(30.0)
    s = board.stats
    assert s.frames_sent > 1000
    assert s.faults[kind] / s.frames_sent == pytest.approx(0.2, abs=0.04)
    assert sum(s.faults.values()) == s.faults[kind]
    items = FrameDecoder().feed(out)
    good = sum(isinstance(i, Frame) for i in items)
    errors = [i for i in items if isinstance(i, FrameError)]
    # The last frame sent may still be on its way at 30 s (twice if duplicated).
    if kind is FaultKind.DROP:
        assert 0 <= s.frames_sent - s.faults[kind] - good <= 1
    elif kind is FaultKind.DUPLICATE:
        assert 0 <= s.frames_sent + s.faults[kind] - good <= 2
    elif kind is FaultKind.CORRUPT:
        assert s.frames_sent - good >= 0.9 * s.faults[kind]
        assert errors
    elif kind is FaultKind.GARBAGE_TEXT:
        assert out.count(QUEUE_FULL_TEXT) == s.faults[kind]
        assert any(i.kind is FrameErrorKind.GARBAGE_PREFIX for i in errors)
    elif kind is FaultKind.DELAY:
        assert s.frames_sent - 10 <= good <= s.frames_sent  # the last ones still on their way
        ticks = [decode_all(encode_frame(i.payload))[0].time for i in items if isinstance(i, Frame)]
        assert ticks != sorted(ticks)  # some arrive after later frames


def test_silence_loses_frames_and_then_resumes() -> None:
    board = board_with(cfg_request(EC, 10))
    run(board, 5.0)
    board.silence(5.0, 2.0)
    quiet = board.data_to_send(7.0)
    assert quiet == b""
    after = samples_of(run(board, 9.0), "oem_ec")
    assert len(after) > 15
    assert board.stats.frames_silenced >= 18
