"""The simulated board against §4.11 and §4.12 of specs/reference.md, row by row.

§4.11 (P2, SW v4) and §4.12 (P3, SW v5) are what the firmware's own code did
when it was compiled for a PC and driven over a pty. Each test here is named
after one row (``test_p2_...`` / ``test_p3_...`` / ``test_row_...`` for both)
and fails if the simulator stops doing what that row says. Everything runs on
the pure board, in simulated time (no pty, no sleeping).
"""

from __future__ import annotations

import itertools
import re
import statistics
from collections.abc import Sequence

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_sim import (
    AML_SENSOR,
    BAR30,
    C_FLUOR,
    DO,
    EC,
    HOST_TIME,
    NONE,
    P2_KEYS,
    P3_KEYS,
    PH,
    TSYS01,
    calibration_request,
    cfg_request,
    decode_all,
    feed,
    frame,
    keys_announced,
    metadata_of,
    metadata_request,
    run,
    samples_of,
    tick_deltas,
)

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.messages import SensorData, SensorRequest
from jaiabot_sensors.processing.bar30 import Bar30Reading
from jaiabot_sensors.processing.tsys01 import TSYS01Reading
from jaiabot_sensors.sim import McuState, Profile, RejectKind, SimConfig, SimulatedBoard
from jaiabot_sensors.wire import crc32

# The five sensors a P2 board streams (§4.11), and P3's six (§4.12).
P2_FIVE = [SensorKey(s) for s in (EC, BAR30, PH, DO, C_FLUOR)]
P3_SIX = [*P2_FIVE[:4], SensorKey(C_FLUOR, 1), SensorKey(TSYS01)]
NO_AML_P2 = SimConfig(profile="p2", sensors=tuple(k for k in P2_KEYS if k.sensor != AML_SENSOR))
NO_AML_P3 = SimConfig(profile="p3", sensors=tuple(k for k in P3_KEYS if k.sensor != AML_SENSOR))


def configured(config: SimConfig, keys: Sequence[SensorKey], hz: float = 10.0) -> SimulatedBoard:
    """A board that got one cfg per key, one per 1-s slot, from 0.1 s on."""
    board = SimulatedBoard(config)
    for i, key in enumerate(keys):
        instance = key.instance if config.profile == "p3" and key.sensor == C_FLUOR else None
        board.receive_data(frame(cfg_request(key.sensor, hz, instance=instance)), 0.1 + 1.1 * i)
    return board


def rates(board: SimulatedBoard, start: float, end: float) -> dict[SensorKey, float]:
    board.data_to_send(start)
    before = dict(board.stats.samples_sent)
    board.data_to_send(end)
    after = board.stats.samples_sent
    return {k: (after[k] - before[k]) / (end - start) for k in after if after[k] > before[k]}


def arrivals(board: SimulatedBoard, start: float, end: float) -> list[tuple[float, SensorData]]:
    """Each frame with the time its last byte reached the host (read every 0.1 ms)."""
    board.data_to_send(start)
    out = []
    steps = round((end - start) / 0.0001)
    for i in range(1, steps + 1):
        t = start + i * 0.0001
        out += [(t, m) for m in decode_all(board.data_to_send(t))]
    return out


def run_p2(board: SimulatedBoard, until: float) -> list[SensorData]:
    """``run``, without the ``SENSOR: n`` lines P2 prints on START_x (§4.11)."""
    return decode_all(re.sub(rb"SENSOR: \d\r\n", b"", board.data_to_send(until)))


def payload(msg: SensorData) -> str:
    return msg.WhichOneof("data") or ""


# --------------------------------------------------------------------------- achieved rates


def test_p2_achieved_rates_five_sensors_at_10_hz_stream_at_7_3_to_7_9_hz() -> None:
    """§4.11 "Achieved rates": 10 ms per pass, 10 ms after every frame, TX time,
    2 × 20 ms per Bar30 read, scheduling from the start of the pass."""
    board = configured(NO_AML_P2, P2_FIVE)
    got = rates(board, 20.0, 80.0)
    assert set(got) == set(P2_FIVE)
    for key, hz in got.items():
        assert 7.3 <= hz <= 7.9, (key, hz)
    cycles = tick_deltas(samples_of(run(board, 90.0), "oem_ec"))
    assert all(125 <= d <= 169 for d in cycles), cycles


def test_p2_with_the_aml_streaming_too_is_slower_still() -> None:
    """§4.3: six streams at 10 Hz saturate the P2 loop: every frame costs ≥ 11 ms."""
    board = configured(SimConfig(profile="p2"), [*P2_FIVE, SensorKey(AML_SENSOR)])
    got = rates(board, 20.0, 80.0)
    assert len(got) == 6
    assert all(6.0 <= hz < 7.3 for hz in got.values()), got


def test_p3_achieved_rates_six_sensors_at_10_hz_stream_at_9_8_to_9_9_hz() -> None:
    """§4.12 "Achieved rates": 3 ms passes, interrupt TX: close to the asked rate."""
    board = configured(NO_AML_P3, P3_SIX)
    got = rates(board, 20.0, 80.0)
    assert set(got) == set(P3_SIX)
    for key, hz in got.items():
        assert 9.75 <= hz <= 9.95, (key, hz)


@pytest.mark.parametrize(("profile", "cycle"), [("p2", 25), ("p3", 21)])
def test_row_pass_costs_loop_delay_and_p2_frames_cost_tx_plus_10_ms(
    profile: Profile, cycle: int
) -> None:
    """§4.3, §4.11: one EC asked for 50 Hz (20 ms). P2: its frame's TX (≈3.4 ms,
    10 bits per byte at 115200), HAL_Delay(10) after it and HAL_Delay(10) at the
    end of the pass make every cycle 25 ms; P3 (2 ms loop, TX by interrupt) sends
    at the first 3-ms pass 20 ms after the last."""
    board = configured(SimConfig(profile=profile), [SensorKey(EC)], hz=50)
    ec = samples_of(run(board, 5.0), "oem_ec")
    assert len(ec) > 100
    assert set(tick_deltas(ec)) == {cycle}


def test_row_frame_reaches_the_host_after_its_transmit_time() -> None:
    """§4.3: 10 bits per byte at 115200 baud; a frame is visible once its last byte left."""
    config = SimConfig(sensors=(SensorKey(EC),))
    twin = SimulatedBoard(config)
    twin.receive_data(frame(metadata_request()), 0.1)
    first_frame = twin.data_to_send(2.0).split(b"\x00")[0] + b"\x00"
    tx = len(first_frame) * 10 / 115_200
    board = SimulatedBoard(config)
    board.receive_data(frame(metadata_request()), 0.1)
    # P3 idle passes every 3 ms: the first slot is the pass at 1002 ms.
    assert board.data_to_send(1.002 + tx - 1e-5) == b""
    assert board.data_to_send(1.002 + tx + 1e-6) == first_frame


def test_row_each_next_sample_is_scheduled_from_the_start_of_the_pass() -> None:
    """§4.11: ``last = tick at the start of the pass``. START_EC_CALIBRATION puts
    the EC at 1 Hz in a pass that first prints the text and sends the burst
    (≈ 90 ms on P2), so that EC frame is stamped late; its next one is due 1000 ms
    after the pass *began*, so the first gap is ≈ 910 ms, the later ones ≥ 1000."""
    board = SimulatedBoard(SimConfig(profile="p2"))
    board.receive_data(frame(calibration_request("START_EC_CALIBRATION")), 0.1)
    msgs = run_p2(board, 6.0)
    burst = metadata_of(msgs)
    ec = samples_of(msgs, "oem_ec")
    assert ec[0].time > burst[-1].time
    gaps = tick_deltas(ec)
    assert 880 <= gaps[0] <= 950, gaps
    assert all(1000 <= g <= 1012 for g in gaps[1:]), gaps


# --------------------------------------------------------------------------- metadata burst


@pytest.mark.parametrize(("profile", "low", "high"), [("p2", 11, 13), ("p3", 0, 2)])
def test_row_metadata_burst_one_frame_per_step_each_its_own_later_tick(
    profile: Profile, low: int, high: int
) -> None:
    """§4.11 "Metadata burst": P2 sends each frame blocking + 10 ms (≈ 12 ms apart),
    each with the tick at its own creation; P3's interrupt TX sends them back to back."""
    board = SimulatedBoard(SimConfig(profile=profile))
    board.receive_data(frame(metadata_request()), 0.1)
    burst = metadata_of(run(board, 3.0))
    assert len(burst) == (6 if profile == "p2" else 8)
    deltas = tick_deltas(burst)
    assert all(low <= d <= high for d in deltas), deltas
    if profile == "p2":
        assert len({m.time for m in burst}) == len(burst)


# --------------------------------------------------------------------------- Bar30 tick


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_bar30_time_is_taken_before_its_40_ms_read(profile: Profile) -> None:
    """§4.11 "Bar30 time": the tick is ≈ 44 ms older than the frame on the line
    (two HAL_Delay(20) conversions, then ≈ 2.6 ms of TX); an EC's tick is only its TX old."""
    board = configured(SimConfig(profile=profile), [SensorKey(EC), SensorKey(BAR30)])
    got = arrivals(board, 5.0, 6.0)
    bar30 = [at * 1000 - m.time for at, m in got if payload(m) == "bar30"]
    ec = [at * 1000 - m.time for at, m in got if payload(m) == "oem_ec"]
    assert len(bar30) >= 7
    assert all(42 <= age <= 47 for age in bar30), bar30
    assert all(0 <= age <= 5 for age in ec), ec
    # What the host tags each reading with is that difference (the read, not the TX).
    read_ms = statistics.median(bar30) - statistics.median(ec)
    assert read_ms == pytest.approx(Bar30Reading.TICK_LATENCY * 1000, abs=2)


def test_p3_tsys01_time_is_taken_before_its_10_ms_conversion() -> None:
    """§4.3 "TSYS01: conversion 10 ms": HAL_Delay(10) between the tick and the frame."""
    board = configured(SimConfig(), [SensorKey(TSYS01), SensorKey(EC)])
    got = arrivals(board, 5.0, 6.0)
    ages = [at * 1000 - m.time for at, m in got if payload(m) == "tsys01"]
    ec = [at * 1000 - m.time for at, m in got if payload(m) == "oem_ec"]
    assert len(ages) >= 9
    assert all(10 <= age <= 14 for age in ages), ages
    read_ms = statistics.median(ages) - statistics.median(ec)
    assert read_ms == pytest.approx(TSYS01Reading.TICK_LATENCY * 1000, abs=2)


# --------------------------------------------------------------------------- after calibration


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_after_any_calibration_command_none_is_announced_and_never_streams(
    profile: Profile,
) -> None:
    """§4.11/§4.12 "After any calibration command": Sensors[] is indexed by enum
    value; START_x makes every other entry (NONE too) STOPPED, STOP every entry
    REQUESTED at 10 Hz; a burst announces every entry >= 1 not UNINITIALIZED."""
    board = SimulatedBoard(SimConfig(profile=profile))
    board.receive_data(frame(metadata_request()), 0.1)
    msgs = run(board, 1.2)
    assert SensorKey(NONE) not in keys_announced(msgs)  # before: not announced
    board.receive_data(frame(calibration_request("START_EC_CALIBRATION")), 1.3)
    msgs = run_p2(board, 2.9)
    assert keys_announced(msgs)[0] == SensorKey(NONE)
    assert board.sensor_states[SensorKey(NONE)] is McuState.STOPPED
    board.receive_data(frame(calibration_request("STOP_CALIBRATION")), 3.0)
    msgs = run(board, 10.0)
    assert keys_announced(msgs)[0] == SensorKey(NONE)  # the STOP burst
    assert board.sensor_states[SensorKey(NONE)] is McuState.REQUESTED
    assert board.periods_ms[SensorKey(NONE)] == 100
    assert board.stats.samples_sent[SensorKey(NONE)] == 0
    assert {payload(m) for m in msgs} >= {"oem_ec", "bar30", "oem_ph", "oem_do"}


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_an_atlas_chip_that_does_not_answer_at_init_leaves_a_board_in_a_boot_loop(
    profile: Profile,
) -> None:
    """§4.2: an Atlas I²C activation failure calls Error_Handler() (IRQs off, an
    endless loop) before the main loop; the IWDG resets the board every ≈ 33 s."""
    board = SimulatedBoard(SimConfig(profile=profile, missing_atlas=frozenset({PH})))
    for at in (0.5, 2.0):
        board.receive_data(frame(metadata_request()), at)
    assert run(board, 32.9) == []
    assert board.stats.resets == 0
    assert run(board, 33.0) == []
    assert board.stats.resets == 1  # and the init fails again
    board.receive_data(frame(metadata_request()), 40.0)
    assert run(board, 100.0) == []
    assert board.stats.resets == 3
    assert board.stats.requests_processed == 0
    assert board.next_deadline() == pytest.approx(132.0)  # only the watchdog's next reset
    assert board.stats.metadata_sent == 0
    with pytest.raises(ValueError, match="EC, pH and DO only"):
        SimConfig(missing_atlas=frozenset({BAR30}))


def test_p3_absent_hardware_is_announced_after_calibration_and_never_streams() -> None:
    """§4.11/§4.12: an entry whose hardware is absent (a P3 board without TSYS01)
    is announced from START on and REQUESTED by STOP, but never sends a frame."""
    config = SimConfig(sensors=tuple(k for k in P3_KEYS if k.sensor != TSYS01))
    board = SimulatedBoard(config)
    board.receive_data(frame(metadata_request()), 0.1)
    msgs = run(board, 1.9)
    assert SensorKey(TSYS01) not in keys_announced(msgs)
    feed(
        board,
        (2.0, frame(calibration_request("START_PH_CALIBRATION"))),
        (3.1, frame(calibration_request("STOP_CALIBRATION"))),
        (4.2, frame(cfg_request(TSYS01, 10))),
    )
    msgs = run(board, 10.0)
    assert SensorKey(TSYS01) in keys_announced(msgs)
    assert board.sensor_states[SensorKey(TSYS01)] is McuState.REQUESTED
    assert samples_of(msgs, "tsys01") == []
    assert samples_of(msgs, "oem_ph")


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_start_calibration_text_only_on_p2_glued_to_the_first_metadata_frame(
    profile: Profile,
) -> None:
    """§4.11 "START_x_CALIBRATION text (P2)": seven lines ``SENSOR: 0`` …
    ``SENSOR: 6``, no 0x00 between them and the burst's first frame; §4.12: P3 none."""
    board = SimulatedBoard(SimConfig(profile=profile))
    board.receive_data(frame(calibration_request("START_DO_CALIBRATION")), 0.1)
    out = board.data_to_send(3.0)
    text = b"".join(f"SENSOR: {i}\r\n".encode() for i in range(7))
    if profile == "p2":
        assert out.startswith(text)
        rest = out[len(text) :]
        assert rest[0] != 0
        assert keys_announced(decode_all(rest))[0] == SensorKey(NONE)
        assert board.stats.text_lines_sent == 7
    else:
        assert b"SENSOR" not in out
        assert keys_announced(decode_all(out))[0] == SensorKey(NONE)


# --------------------------------------------------------------------------- calibration replies


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_calibration_step_blocks_1_s_then_reads_confirmation_then_bursts(
    profile: Profile,
) -> None:
    """§4.11 "Calibration replies": streaming pauses for the settle delay; the
    burst after it carries the register read *after* the step."""
    board = configured(SimConfig(profile=profile), [SensorKey(PH)])
    board.receive_data(frame(calibration_request("CALIBRATE_PH_MID", 7.0)), 1.5)
    msgs = run(board, 6.0)
    burst = metadata_of(msgs)
    assert burst
    start = burst[0].time
    ph = [m.time for m in samples_of(msgs, "oem_ph")]
    before = [t for t in ph if t < start]
    assert before
    slot = max(before)  # the last sample before the step
    assert not [t for t in ph if slot < t < start]
    assert start - slot >= 1000
    assert [m.metadata.calibration.confirmation for m in burst if m.metadata.sensor == PH] == [2]
    assert [t for t in ph if t > start]  # streaming resumes


# --------------------------------------------------------------------------- confirmation bits


def _confirmations(
    profile: Profile, steps: Sequence[tuple[str, float | None]], sensor: int
) -> list[int]:
    board = SimulatedBoard(SimConfig(profile=profile))
    feed(
        board,
        *((0.1 + 2.2 * i, frame(calibration_request(n, v))) for i, (n, v) in enumerate(steps)),
    )
    msgs = metadata_of(run(board, 2.2 * len(steps) + 3.0))
    return [m.metadata.calibration.confirmation for m in msgs if m.metadata.sensor == sensor]


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_confirmation_registers_are_the_datasheets_bits(profile: Profile) -> None:
    """§4.11 "Confirmation registers": EC bit0 dry, bit2 low, bit3 high (bit1 single
    point has no command); DO bit0 atmospheric, bit1 zero; pH bit0 low, bit1 mid,
    bit2 high, a mid clears low and high; CLEAR → 0."""
    ec = _confirmations(
        profile,
        [
            ("CALIBRATE_EC_DRY", 0.0),
            ("CALIBRATE_EC_LOW", 12880.0),
            ("CALIBRATE_EC_HIGH", 80000.0),
            ("CLEAR_EC_CALIBRATION", None),
        ],
        EC,
    )
    assert ec == [0b0001, 0b0101, 0b1101, 0]
    do = _confirmations(
        profile,
        [("CALIBRATE_DO_HIGH", None), ("CALIBRATE_DO_LOW", None), ("CLEAR_DO_CALIBRATION", None)],
        DO,
    )
    assert do == [0b01, 0b11, 0]
    ph = _confirmations(
        profile,
        [
            ("CALIBRATE_PH_LOW", 4.0),
            ("CALIBRATE_PH_HIGH", 10.0),
            ("CALIBRATE_PH_MID", 7.0),
            ("CALIBRATE_PH_LOW", 4.0),
            ("CLEAR_PH_CALIBRATION", None),
        ],
        PH,
    )
    assert ph == [0b001, 0b101, 0b010, 0b011, 0]


# --------------------------------------------------------------------------- receive path


def _zero_lsb_request() -> SensorRequest:
    for t in itertools.count(HOST_TIME):
        req = metadata_request(t)
        if crc32(req.SerializeToString()) & 0xFF == 0:
            return req
    raise AssertionError  # pragma: no cover


@pytest.mark.parametrize(("profile", "answered"), [("p2", False), ("p3", True)])
def test_row_request_whose_crc_ends_in_0x00_is_dropped_on_p2(
    profile: Profile, answered: bool
) -> None:
    """§4.11 "CRC whose last byte is 0x00 (P2)": the backward zero scan cuts it."""
    board = SimulatedBoard(SimConfig(profile=profile))
    board.receive_data(frame(_zero_lsb_request(), avoid_zero_crc_lsb=False), 0.1)
    assert bool(run(board, 3.0)) is answered
    assert board.stats.requests_rejected[RejectKind.CRC] == (0 if answered else 1)


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_frame_of_128_bytes_wastes_a_slot_then_is_processed_a_second_later(
    profile: Profile,
) -> None:
    """§4.11 "Frames ≥ 128 bytes": the half-transfer fragment takes the first slot."""
    pairs = [("offset", "0." + "1" * 40), ("coefficient", "1." + "2" * 40), ("serial_number", "7")]
    big = frame(cfg_request(C_FLUOR, 10, pairs=pairs), max_frame=255)
    assert 128 <= len(big) < 256
    board = SimulatedBoard(SimConfig(profile=profile))
    board.receive_data(big, 0.1)
    fluor = samples_of(run(board, 4.0), "c_fluor")
    assert board.stats.half_transfer_fragments == 1
    assert fluor
    assert 2000 <= fluor[0].time < 2100  # the second slot, not the first


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_leading_0x00_queues_an_empty_entry_that_uses_a_slot(profile: Profile) -> None:
    """§4.11 "Leading 0x00": the empty entry is popped in slot 1, the next request waits."""
    board = SimulatedBoard(SimConfig(profile=profile))
    feed(board, (0.1, b"\x00" + frame(metadata_request())), (0.5, frame(metadata_request())))
    msgs = run(board, 4.0)
    assert board.stats.requests_rejected[RejectKind.TOO_SHORT] == 1
    assert len(metadata_of(msgs)) == len(P2_KEYS if profile == "p2" else P3_KEYS)
    assert 2000 <= msgs[0].time < 2100


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_two_frames_in_one_write_lose_the_second(profile: Profile) -> None:
    """§4.11 "two frames in one write": strcpy stops at the first 0x00."""
    board = SimulatedBoard(SimConfig(profile=profile))
    board.receive_data(frame(cfg_request(EC, 10)) + frame(cfg_request(PH, 10)), 0.1)
    msgs = run(board, 4.0)
    assert samples_of(msgs, "oem_ec")
    assert not samples_of(msgs, "oem_ph")
    assert board.stats.collisions == 1


@pytest.mark.parametrize(("profile", "slots"), [("p2", 32), ("p3", 31)])
def test_row_queue_has_32_slots_p3_31(profile: Profile, slots: int) -> None:
    """§4.11 "Queue": 32 slots (P3's SPSC ring keeps one empty)."""
    board = SimulatedBoard(SimConfig(profile=profile))
    for i in range(slots + 3):
        board.receive_data(frame(metadata_request(HOST_TIME + i)), 0.01 + 0.005 * i)
    board.data_to_send(0.9)
    assert (board.stats.queue_depth, board.stats.queue_overflows) == (slots, 3)


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_queue_ignores_1_byte_idle_windows(profile: Profile) -> None:
    """§4.11 "Queue": an idle event of one byte queues nothing (it uses no slot)."""
    board = SimulatedBoard(SimConfig(profile=profile))
    feed(board, (0.1, b"\x00"), (0.2, b"\x01"), (0.5, frame(metadata_request())))
    msgs = run(board, 3.0)
    assert board.stats.short_windows == 2
    assert board.stats.requests_received == 1
    assert 1000 <= msgs[0].time < 1100  # answered in the first slot


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_request_slots_are_boot_aligned_and_drift(profile: Profile) -> None:
    """§4.11 "Queue": the first slot ≈ 1 s after boot; each next one opens at the
    first pass 1000 ms after the last (``last = tick``), so the slots drift."""
    board = SimulatedBoard(SimConfig(profile=profile, sensors=(SensorKey(EC),)))
    for i in range(8):
        board.receive_data(frame(metadata_request(HOST_TIME + i)), 0.01 + 0.005 * i)
    ec = [m.time for m in run(board, 12.0) if m.metadata.sensor == EC]
    assert len(ec) == 8
    assert 1000 <= ec[0] < 1012
    gaps = tick_deltas([SensorData(time=t) for t in ec])
    # Up to one pass late each time: P2's passes are 11 ms, P3's 3 ms.
    assert all(1000 <= g <= (1011 if profile == "p2" else 1003) for g in gaps), gaps
    drift = [t - 1000 * (i + 1) for i, t in enumerate(ec)]
    assert drift == sorted(drift)
    if profile == "p2":
        assert drift[-1] >= drift[0] + 20


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(["p2", "p3"]), st.floats(0.0, 200.0))
def test_row_idle_request_slots_follow_the_pass_grid(profile: Profile, arrival: float) -> None:
    """§4.11 "Queue": an idle board's passes lie on a grid of ``step`` ms (11 on
    P2, 3 on P3) and every slot opens on the first pass 1000 ms after the last,
    so the slots are the multiples of ceil(1000 / step) * step ms; a request is
    answered in the first slot after its idle window closed. (The board skips
    idle passes arithmetically; this is the pass-by-pass count.)"""
    step = 11 if profile == "p2" else 3
    interval = -(-1000 // step) * step
    data = frame(metadata_request())
    # In µs as the board counts: ten bits per byte, rounded up, then the 2 ms idle gap.
    closed_us = round(arrival * 1e6) + -(-len(data) * 10_000_000 // 115_200) + 2000
    expected = -(-closed_us // (interval * 1000)) * interval
    board = SimulatedBoard(SimConfig(profile=profile))
    board.receive_data(data, arrival)
    msgs = run(board, arrival + 3.0)
    assert msgs[0].time == expected


# --------------------------------------------------------------------------- C-FLUOR


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_c_fluor_reads_0_before_a_cfg_with_entries(profile: Profile) -> None:
    """§4.11 "C-FLUOR before its cfg": the coefficient starts at 0. A cfg without
    entries leaves it there; a cfg with a coefficient makes the concentration move."""
    config = SimConfig(profile=profile, constant_values=True)
    board = configured(config, [SensorKey(C_FLUOR)])
    fluor = samples_of(run(board, 3.0), "c_fluor")
    assert fluor
    assert all(m.c_fluor.concentration == 0.0 for m in fluor)
    assert all(m.c_fluor.concentration_voltage > 0.5 for m in fluor)
    pairs = [("offset", "0.0"), ("coefficient", "2.0"), ("serial_number", "1")]
    board.receive_data(frame(cfg_request(C_FLUOR, 10, pairs=pairs)), 3.1)
    later = samples_of(run(board, 6.0), "c_fluor")
    assert later[-1].c_fluor.concentration == pytest.approx(
        2.0 * later[-1].c_fluor.concentration_voltage
    )


def test_p2_stop_calibration_sets_c_fluor_to_10_hz_too() -> None:
    """§4.11: on P2, STOP sets every entry to 10 Hz, C-FLUOR included (coefficient still 0)."""
    board = configured(SimConfig(profile="p2"), [SensorKey(C_FLUOR)], hz=2)
    feed(
        board,
        (2.3, frame(calibration_request("START_EC_CALIBRATION"))),
        (3.4, frame(calibration_request("STOP_CALIBRATION"))),
    )
    run_p2(board, 5.0)
    assert board.periods_ms[SensorKey(C_FLUOR)] == 100
    fluor = samples_of(run(board, 10.0), "c_fluor")
    assert len(fluor) > 30
    assert all(m.c_fluor.concentration == 0.0 for m in fluor)


def test_p3_stop_calibration_keeps_each_c_fluor_instance_rate() -> None:
    """§4.12 "After any calibration command": P3's STOP sets everything to 10 Hz
    except the C-FLUOR instances; an instance never configured stays silent."""
    board = SimulatedBoard(SimConfig())
    feed(
        board,
        (0.1, frame(cfg_request(C_FLUOR, 2, instance=1))),
        (1.2, frame(cfg_request(EC, 1))),
        (2.3, frame(calibration_request("START_EC_CALIBRATION"))),
        (3.4, frame(calibration_request("STOP_CALIBRATION"))),
    )
    run(board, 5.0)
    periods = board.periods_ms
    assert periods[SensorKey(C_FLUOR, 1)] == 500
    assert periods[SensorKey(C_FLUOR, 2)] is None
    assert periods[SensorKey(EC)] == 100
    assert board.sensor_states[SensorKey(C_FLUOR, 2)] is McuState.REQUESTED
    fluor = samples_of(run(board, 15.0), "c_fluor")
    assert {m.c_fluor.instance for m in fluor} == {1}
    assert all(495 <= d <= 505 for d in tick_deltas(fluor))


def test_p3_second_c_fluor_is_announced_with_instance_2_and_keyed() -> None:
    """§4.12 "C-FLUOR ×2": announced with instance = 2; cfg matched by key and instance."""
    board = SimulatedBoard(SimConfig(constant_values=True))
    pairs = [("serial_number", "9"), ("coefficient", "3.0"), ("offset", "0.25")]
    feed(
        board,
        (0.1, frame(metadata_request())),
        (1.2, frame(cfg_request(C_FLUOR, 10, instance=2, pairs=pairs))),
    )
    msgs = run(board, 4.0)
    md = [m.metadata for m in metadata_of(msgs) if m.metadata.sensor == C_FLUOR]
    assert [m.instance for m in md] == [1, 2]
    fluor = samples_of(msgs, "c_fluor")
    assert {m.c_fluor.instance for m in fluor} == {2}
    v = fluor[0].c_fluor.concentration_voltage
    assert fluor[0].c_fluor.concentration == pytest.approx((v - 0.25) * 3.0)


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_row_c_fluor_is_always_announced_and_reads_0_v_when_not_fitted(profile: Profile) -> None:
    """§4.5, §3.2 rule 4: the board cannot detect a C-FLUOR; an empty input reads 0 V."""
    config = SimConfig(profile=profile, sensors=(SensorKey(EC),))
    board = SimulatedBoard(config)
    feed(board, (0.1, frame(metadata_request())), (1.2, frame(cfg_request(C_FLUOR, 10))))
    msgs = run(board, 4.0)
    assert SensorKey(C_FLUOR) in keys_announced(msgs)
    fluor = samples_of(msgs, "c_fluor")
    assert fluor
    assert all(m.c_fluor.concentration_voltage == 0.0 for m in fluor)


# --------------------------------------------------------------------------- AML


@pytest.mark.parametrize("config", [NO_AML_P2, NO_AML_P3], ids=["p2", "p3"])
def test_row_aml_is_always_announced_and_silent_without_a_probe(config: SimConfig) -> None:
    """§4.12 "AML": announced (the board cannot detect it), nothing ever sent for
    it: not after its cfg, not after STOP_CALIBRATION's 10 Hz."""
    board = SimulatedBoard(config)
    feed(
        board,
        (0.1, frame(metadata_request())),
        (1.2, frame(cfg_request(AML_SENSOR, 10))),
        (2.3, frame(cfg_request(EC, 10))),
        (3.4, frame(calibration_request("START_EC_CALIBRATION"))),
        (4.5, frame(calibration_request("STOP_CALIBRATION"))),
    )
    msgs = run_p2(board, 20.0)
    assert keys_announced(msgs)[: len(config.fitted) + 1].count(SensorKey(AML_SENSOR)) == 1
    assert board.sensor_states[SensorKey(AML_SENSOR)] is McuState.REQUESTED
    assert samples_of(msgs, "aml") == []
    assert samples_of(msgs, "oem_ec")
    fitted = SimulatedBoard(SimConfig(profile=config.profile))
    feed(fitted, (0.1, frame(cfg_request(AML_SENSOR, 10))))
    assert samples_of(run(fitted, 3.0), "aml")  # with a probe it streams


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_aml_sends_only_the_lines_its_probe_prints(profile: Profile) -> None:
    """§4.7 "AML": a sample goes out only when a new line came in, so an AML
    whose probe prints 2 lines/s streams at 2 Hz whatever rate it was asked
    for: a sensor that really under-delivers (the dry run must fail it)."""
    aml = SensorKey(AML_SENSOR)
    slow = configured(SimConfig(profile=profile, aml_line_rate=2.0), [SensorKey(EC), aml])
    got = rates(slow, 10.0, 40.0)
    assert got[aml] == pytest.approx(2.0, abs=0.05)
    assert got[SensorKey(EC)] > 7.0  # the others are not held back
    gaps = tick_deltas(samples_of(run(slow, 45.0), "aml"))
    assert all(470 <= d <= 540 for d in gaps), gaps  # a line, then the next pass
    fast = configured(SimConfig(profile=profile, aml_line_rate=25.0), [SensorKey(EC), aml])
    assert rates(fast, 10.0, 40.0)[aml] > 7.0  # lines faster than asked: the asked rate rules


# --------------------------------------------------------------------------- P3 transmit


def test_p3_tx_waits_for_the_previous_frame_and_drops_after_the_timeout(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """§4.3, §4.10: P3 transmits by interrupt; a new frame waits for the previous
    one (at most 25 ms), else it is dropped. No frame lasts 25 ms (≤ 255 bytes),
    so a shortened timeout shows the drop: a burst then loses every other frame."""
    board = SimulatedBoard(SimConfig())
    board.receive_data(frame(metadata_request()), 0.1)
    whole = metadata_of(run(board, 3.0))
    assert board.stats.tx_dropped == 0
    # Waiting is what spaces the burst: each frame starts when the previous ended.
    assert whole[-1].time - whole[0].time >= 8
    monkeypatch.setattr("jaiabot_sensors.sim.board._P3_TX_WAIT_US", 500)
    short = SimulatedBoard(SimConfig())
    short.receive_data(frame(metadata_request()), 0.1)
    got = metadata_of(run(short, 3.0))
    assert short.stats.tx_dropped > 0
    assert len(got) + short.stats.tx_dropped == len(whole)
