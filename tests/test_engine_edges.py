"""The engine's edges, fed hand-made frames: what it says, and the bounds of each rule.

Most of these were found by mutation testing (specs/mutation.md): each pins a
line of the engine (src/jaiabot_sensors/engine/) that tests/test_engine.py
reached without noticing a change.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import zlib
from collections.abc import Callable

import pytest
from test_engine import BAR30, EC, FLUOR2, PH, discovered, host, md, requests, sample

from jaiabot_sensors.engine import (
    BOOTLOADER_CONFIRMATION,
    CommandRefused,
    Engine,
    EngineHealth,
    SensorHealth,
)
from jaiabot_sensors.events import (
    BoardReset,
    CommandSent,
    Event,
    FrameRejected,
    HostState,
    HostStateChanged,
    ResetCause,
    Sample,
    SensorAnnounced,
    SensorInfo,
    SensorState,
    SensorStateChanged,
    UnknownSensor,
)
from jaiabot_sensors.messages import CalibrationType, CompensationType, SensorData, SensorRequest
from jaiabot_sensors.settings import EngineSettings, SensorSettings
from jaiabot_sensors.wire import (
    Frame,
    FrameDecoder,
    MessageError,
    decode_sensor_data,
    encode_frame,
    encode_sensor_data,
)

H = HostState
S = SensorState

#: A LogRecord's own attributes; the rest are the key/values the engine logged.
_RECORD = set(logging.LogRecord("", 0, "", 0, "", None, None).__dict__) | {"message", "asctime"}


def _logged(caplog: pytest.LogCaptureFixture) -> list[tuple[str, str, dict[str, object]]]:
    return [
        (r.levelname, r.getMessage(), {k: v for k, v in r.__dict__.items() if k not in _RECORD})
        for r in caplog.records
        if r.name == "jaiabot_sensors.engine"
    ]


def _story(events: list[Event]) -> list[tuple[object, ...]]:
    """What changed, and why, in order: state changes, requests, resets."""
    out: list[tuple[object, ...]] = []
    for ev in events:
        if isinstance(ev, HostStateChanged):
            out.append((ev.now, "host", ev.old, ev.new, ev.reason))
        elif isinstance(ev, SensorStateChanged):
            out.append((ev.now, str(ev.key), ev.old, ev.new, ev.reason))
        elif isinstance(ev, CommandSent):
            out.append((ev.now, "sent", ev.what, ev.size))
        elif isinstance(ev, BoardReset):
            out.append((ev.now, "reset", ev.cause, ev.last_tick_ms, ev.new_tick_ms))
    return out


# ----------------------------------------------------------------------------- what it says

EC_NAME = "ATLAS_SCIENTIFIC__OEM_EC/1"


def test_every_change_says_why_in_its_event_and_its_log(caplog: pytest.LogCaptureFixture) -> None:
    # The events and the log are the operator's account of the link: each
    # state change, request and reset, with its reason, in order.
    caplog.set_level(logging.INFO, logger="jaiabot_sensors.engine")
    e = Engine()
    events = e.connection_made(0.0)
    requests(e)
    events += e.receive_data(md(1000, EC), 0.5)
    t = 0.5
    for _ in range(10):
        t = round(t + 0.1, 1)
        events += e.tick(t)
        requests(e)
    events += e.receive_data(sample(2000, EC), 1.6)
    events += e.tick(4.0)  # no sample for 2.4 s: stale
    requests(e)
    events += e.receive_data(sample(5000, EC), 4.5)
    events += e.receive_data(sample(100, EC), 4.6)  # the tick went back
    events += e.tick(5.2)
    requests(e)
    events += e.tick(30.0)  # the cfg after the reset went unanswered: again
    requests(e)
    events += e.tick(40.0)  # unanswered again (a board seen rebooting is not left calibrating)
    events += e.connection_lost(41.0)
    cfg = f"cfg {EC_NAME} 10 Hz"
    assert _story(events) == [
        (0.0, "host", H.IDLE, H.DISCOVERY, "port open"),
        (0.0, "sent", "request_metadata", 10),
        (0.5, EC_NAME, None, S.ANNOUNCED, "announced"),
        (1.0, "host", H.DISCOVERY, H.CONFIGURING, "1 sensor(s) announced"),
        (1.1, "sent", cfg, 23),
        (1.1, EC_NAME, S.ANNOUNCED, S.CONFIGURING, "cfg sent"),
        (1.6, EC_NAME, S.CONFIGURING, S.STREAMING, "first sample"),
        (1.6, "host", H.CONFIGURING, H.STREAMING, "1 sensor(s) streaming"),
        (4.0, EC_NAME, S.STREAMING, S.STALE, "no sample for 2.4 s"),
        (4.0, "host", H.STREAMING, H.CONFIGURING, f"not streaming: {EC_NAME}"),
        (4.0, "sent", cfg, 24),
        (4.5, EC_NAME, S.STALE, S.STREAMING, "first sample"),
        (4.5, "host", H.CONFIGURING, H.STREAMING, "1 sensor(s) streaming"),
        (4.6, "reset", ResetCause.TICK_BACKWARDS, 5000, 100),
        (4.6, EC_NAME, S.STREAMING, S.CONFIGURING, "board reset (tick_backwards)"),
        (4.6, "host", H.STREAMING, H.CONFIGURING, "board reset (tick_backwards)"),
        (5.2, "sent", cfg, 24),
        (30.0, "sent", cfg, 24),
        (40.0, "sent", cfg, 24),
        (41.0, "host", H.CONFIGURING, H.IDLE, "port lost"),
        (41.0, EC_NAME, S.CONFIGURING, S.LOST, "port lost"),
    ]

    def state(sensor: str | None, old: str | None, new: str, reason: str) -> tuple[object, ...]:
        if sensor is None:
            return ("INFO", "host_state", {"old": old, "new": new, "reason": reason})
        kv = {"sensor": sensor, "old": old, "new": new, "reason": reason}
        return ("INFO", "sensor_state", kv)

    assert _logged(caplog) == [
        state(None, "idle", "discovery", "port open"),
        state(EC_NAME, None, "announced", "announced"),
        state(None, "discovery", "configuring", "1 sensor(s) announced"),
        state(EC_NAME, "announced", "configuring", "cfg sent"),
        state(EC_NAME, "configuring", "streaming", "first sample"),
        state(None, "configuring", "streaming", "1 sensor(s) streaming"),
        state(EC_NAME, "streaming", "stale", "no sample for 2.4 s"),
        state(None, "streaming", "configuring", f"not streaming: {EC_NAME}"),
        # 3 s of the board's ticks at the asked 100 ms (no delta measured yet)
        (
            "INFO",
            "samples_lost",
            {"sensor": EC_NAME, "lost": 29, "gap_s": 3.0, "basis": "board ticks"},
        ),
        state(EC_NAME, "stale", "streaming", "first sample"),
        state(None, "configuring", "streaming", "1 sensor(s) streaming"),
        ("WARNING", "board_reset", {"cause": "tick_backwards", "last_tick": 5000, "new_tick": 100}),
        state(EC_NAME, "streaming", "configuring", "board reset (tick_backwards)"),
        state(None, "streaming", "configuring", "board reset (tick_backwards)"),
        state(None, "configuring", "idle", "port lost"),
        state(EC_NAME, "configuring", "lost", "port lost"),
    ]


def _decoded(frame: bytes) -> SensorData:
    (item,) = FrameDecoder().feed(frame)
    assert isinstance(item, Frame)
    msg = decode_sensor_data(item.payload)
    assert isinstance(msg, SensorData)
    return msg


def test_announcements_and_samples_carry_what_the_board_said() -> None:
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    first = md(1000, EC, version=4)
    events = e.receive_data(first, 0.5)
    info = SensorInfo(EC, 4, False, None)
    assert [x for x in events if isinstance(x, SensorAnnounced)] == [
        SensorAnnounced(0.5, info, False, 1000)
    ]
    e.tick(1.1)
    requests(e)
    frame = sample(1700, EC)
    events = e.receive_data(frame, 1.7)
    assert [x for x in events if isinstance(x, Sample)] == [
        Sample(1.7, EC, 1700, _decoded(frame), info)
    ]
    (h,) = e.health(1.7).sensors
    assert (h.state, h.achieved_rate) == (S.STREAMING, None)  # one sample: no rate yet
    # A sample of a sensor never announced: passed on without info, and asked about.
    events = e.receive_data(sample(1800, PH), 1.8)
    assert [x for x in events if isinstance(x, Sample)] == [
        Sample(1.8, PH, 1800, _decoded(sample(1800, PH)), None)
    ]
    # A repeated announcement (solicited: no reset) says so, with what changed.
    e.request_metadata()
    e.tick(2.2)
    assert requests(e)[0].request_metadata
    d = SensorData(time=2300)
    d.metadata.sensor = EC.sensor  # type: ignore[assignment]
    d.metadata.calibration.confirmation = 3
    events = e.receive_data(encode_sensor_data(d), 2.3)
    assert [x for x in events if isinstance(x, SensorAnnounced)] == [
        SensorAnnounced(2.3, SensorInfo(EC, None, False, 3), True, 2300)
    ]
    assert e.board_version == 4  # an announcement without a version keeps the last one
    (h,) = e.health(2.3).sensors
    assert (h.firmware_version, h.calibration_confirmation) == (None, 3)
    assert not [x for x in events if isinstance(x, BoardReset)]


def test_health_counts_every_kind_of_input() -> None:
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    e.receive_data(md(500, EC) + md(500, BAR30, failed=True) + md(500, FLUOR2), 0.5)
    e.tick(1.0)
    e.tick(1.25)
    (cfg,) = requests(e)
    assert cfg.cfg.sensor == EC.sensor
    # 100 ms apart, one sample missing (a 200 ms delta): one lost, 10 Hz delivered.
    for tick, t in [(2000, 2.0), (2100, 2.125), (2200, 2.25), (2400, 2.5), (2500, 2.625)]:
        e.receive_data(sample(tick, EC), t)
    unknown = SensorData(time=2700)
    unknown.metadata.ParseFromString(bytes.fromhex("0863"))  # sensor = 99
    e.receive_data(encode_frame(unknown.SerializePartialToString()), 2.75)
    e.receive_data(b"\x05ab\x00", 2.75)  # not COBS
    e.receive_data(encode_frame(b"\xff\xff\xff"), 2.75)  # not a SensorData
    e.receive_data(sample(2700, FLUOR2), 2.75)  # disabled
    e.receive_data(sample(2700, PH), 2.75)  # never announced
    # a payload under a tag this schema lacks (19): counted by tag
    e.receive_data(encode_frame(SensorData(time=2750).SerializeToString() + b"\x98\x01\x01"), 2.75)
    sensor = SensorHealth(
        key=EC,
        state=S.STREAMING,
        enabled=True,
        configured_rate=10.0,
        expected_rate=10.0,
        achieved_rate=10.0,
        last_sample_age=0.375,
        samples=5,
        samples_lost=1,
        cfgs_sent=1,
        init_failed=False,
        firmware_version=5,
        calibration_confirmation=None,
        required=True,
        longest_gap=0.2,
    )
    failed = dataclasses.replace(
        sensor,
        key=BAR30,
        state=S.FAILED,
        achieved_rate=None,
        last_sample_age=None,
        samples=0,
        samples_lost=0,
        cfgs_sent=0,
        init_failed=True,
        longest_gap=None,
    )
    disabled = dataclasses.replace(failed, key=FLUOR2, state=S.DISABLED, enabled=False, samples=1)
    disabled = dataclasses.replace(disabled, init_failed=False)
    h = e.health(3.0)
    assert h == EngineHealth(
        now=3.0,
        host_state=H.STREAMING,
        state_age=1.0,
        connected=True,
        board_version=5,
        frames_ok=13,
        frames_recovered=0,
        frame_errors={
            "empty": 0,
            "cobs": 1,
            "too_short": 0,
            "crc_mismatch": 0,
            "oversize": 0,
            "garbage_prefix": 0,
        },
        message_errors={"decode": 1, "missing_required": 0, "unknown_sensor": 1},
        bytes_in=236,
        bytes_dropped=4,
        last_frame_age=0.25,
        resets=0,
        connections=1,
        requests_sent=2,
        commands_queued=0,
        unannounced_samples=1,
        disabled_samples=1,
        unknown_sensors=2,
        sensors=(sensor, failed, disabled),
        none_announcements=0,
        unknown_fields={"19": 1},
        calibrations_ended=0,
    )
    assert h.frame_errors_total == 1
    # Before any input: nothing known, and no age for the initial IDLE.
    fresh = Engine().health(7.0)
    assert (fresh.host_state, fresh.connected, fresh.state_age) == (H.IDLE, False, 0.0)
    assert (fresh.connections, fresh.requests_sent, fresh.last_frame_age) == (0, 0, None)


# ----------------------------------------------------------------------------- commands

CT = CalibrationType
EC_TEMP = CompensationType.Value("SET_EC_TEMPERATURE_COMPENSATION")
# not the enum's first value, which an unset field reads as
DO_SALINITY = CompensationType.Value("SET_DO_SALINITY_COMPENSATION")


def _refused(call: Callable[[], object]) -> str:
    with pytest.raises(CommandRefused) as info:
        call()
    return str(info.value)


def test_each_refused_command_says_why() -> None:
    e = Engine()
    start = CT.Value("START_EC_CALIBRATION")
    dry = CT.Value("CALIBRATE_EC_DRY")
    assert _refused(lambda: e.calibrate(start)) == (
        "START_EC_CALIBRATION: not allowed in host state idle"
    )
    assert _refused(e.request_metadata) == "request_metadata: not allowed in host state idle"
    assert _refused(lambda: e.enter_bootloader(BOOTLOADER_CONFIRMATION)) == (
        "enter_bootloader: not allowed in host state idle"
    )
    e.connection_made(0.0)
    assert _refused(lambda: e.calibrate(start)) == (
        "START_EC_CALIBRATION: the board's firmware version is unknown (no announcement yet); "
        "calibration numbering differs between versions, so nothing is sent"
    )
    e.receive_data(md(500, EC, version=3), 0.5)
    assert _refused(lambda: e.calibrate(start)) == (
        "START_EC_CALIBRATION: board firmware version 3 uses another CalibrationType "
        "numbering; commands need version >= 4"
    )
    assert _refused(lambda: e.compensate(EC_TEMP, 1.0)).startswith(
        "SET_EC_TEMPERATURE_COMPENSATION: board firmware version 3 "
    )
    e.receive_data(md(600, EC, version=4), 0.6)  # 4 is the first version that may
    assert _refused(lambda: e.calibrate(999)) == "calibration_type 999 is not a known value"
    assert _refused(lambda: e.compensate(999, 1.0)) == "compensation_type 999 is not a known value"
    assert _refused(lambda: e.calibrate(dry, math.nan)) == (
        "CALIBRATE_EC_DRY: calibration_value must be finite, got nan"
    )
    for bad in (math.inf, -0.5):
        assert _refused(lambda: e.compensate(EC_TEMP, bad)) == (  # noqa: B023
            f"SET_EC_TEMPERATURE_COMPENSATION: value must be finite and >= 0, got {bad}"
        )
    assert _refused(lambda: e.enter_bootloader("yes")) == (
        "enter_bootloader erases the board's application; "
        "pass confirm='erase-application' to mean it"
    )
    assert e.health(0.6).commands_queued == 0
    e.compensate(EC_TEMP, 0.0)  # zero is a value
    for _ in range(29):
        e.calibrate(dry, 1.5)
    assert _refused(lambda: e.calibrate(dry, 1.5)) == (
        "calibration CALIBRATE_EC_DRY 1.5: 30 commands already queued"
    )
    assert e.health(0.6).commands_queued == 30


def test_commands_leave_in_order_with_their_values_and_the_time(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # SensorRequest.time is µs since the epoch: now + epoch_offset (§1.1).
    e = Engine(epoch_offset=1000.0)
    e.connection_made(0.0)
    (first,) = requests(e)
    assert first.time == 1_000_000_000
    e.receive_data(md(500, EC), 0.5)
    e.tick(1.0)
    e.tick(1.25)
    requests(e)  # EC's cfg
    e.receive_data(sample(1300, EC), 1.3)
    e.compensate(DO_SALINITY, 21.5)
    e.calibrate(CT.Value("CALIBRATE_EC_DRY"))
    e.calibrate(CT.Value("CALIBRATE_EC_LOW"), 12880.0)
    sent: list[SensorRequest] = []
    events: list[Event] = []
    t = 1.25
    for i in range(40):  # EC streams at 8 Hz meanwhile
        t = 1.25 + i * 0.125
        events += e.receive_data(sample(1300 + 125 * i, EC), t)
        events += e.tick(t)
        sent += requests(e)
    commands = [c for c in events if isinstance(c, CommandSent)]
    assert [c.what for c in commands] == [
        "compensation SET_DO_SALINITY_COMPENSATION 21.5",
        "calibration CALIBRATE_EC_DRY",
        "calibration CALIBRATE_EC_LOW 12880.0",
    ]
    assert [r.time for r in sent] == [int((c.now + 1000.0) * 1_000_000) for c in commands]
    assert [c.now for c in commands] == [2.375, 3.5, 4.625]  # paced: 1.125 s apart
    assert sent[0].compensation_type == DO_SALINITY
    assert sent[0].compensation_value == 21.5
    assert sent[1].calibration_type == CT.Value("CALIBRATE_EC_DRY")
    assert not sent[1].HasField("calibration_value")
    assert sent[2].calibration_value == 12880.0
    assert e.health(t).requests_sent == 5


# ----------------------------------------------------------------------------- bounds of each rule


def _slow_streaming(settings: EngineSettings) -> Engine:
    """EC streaming at 10 Hz from t = 5.5 (tick = ms since t = -1), cfg sent at 5.0."""
    e = Engine(settings)
    e.connection_made(0.0)
    requests(e)
    e.receive_data(md(1500, EC), 0.5)
    e.tick(1.0)
    assert host(e) is H.CONFIGURING
    e.tick(5.0)
    (cfg,) = requests(e)
    assert cfg.cfg.sensor == EC.sensor
    for i in range(6):
        e.receive_data(sample(6500 + 100 * i, EC), 5.5 + i / 10)
    assert host(e) is H.STREAMING
    return e


SLOW = EngineSettings(min_send_interval=5.0, silence_timeout=10.0)  # silence > pacing (issue 9.5)


@pytest.mark.parametrize(("after", "reset"), [(4.0, False), (4.5, True)])
def test_an_announcement_within_solicit_window_of_a_reset_is_not_another_reset(
    after: float, reset: bool
) -> None:
    # One reboot, seen by the tick, is followed by the board's own burst
    # within solicit_window (4 s): the same reboot, not a second one.
    e = _slow_streaming(SLOW)
    (first,) = [x for x in e.receive_data(sample(100, EC), 6.0) if isinstance(x, BoardReset)]
    assert first.cause is ResetCause.TICK_BACKWARDS
    # (the cfg that restarts EC leaves at 10.0; the metadata refresh only after it)
    events = e.receive_data(md(round(after * 1000) + 100, EC), 6.0 + after)
    causes = [x.cause for x in events if isinstance(x, BoardReset)]
    assert causes == ([ResetCause.UNSOLICITED_METADATA] if reset else [])
    assert e.health(6.0 + after).resets == (2 if reset else 1)


@pytest.mark.parametrize(("after", "reset"), [(4.0, False), (4.5, True)])
def test_an_announcement_within_solicit_window_of_our_request_is_its_answer(
    after: float, reset: bool
) -> None:
    e = _slow_streaming(SLOW)
    e.request_metadata()
    e.tick(10.0)
    (req,) = requests(e)
    assert req.request_metadata
    # The host read the port 0.2 s before, and found nothing: the answer came after that.
    e.tick(10.0 + after - 0.2)
    events = e.receive_data(md(round((10.0 + after) * 1000) + 1000, EC), 10.0 + after)
    causes = [x.cause for x in events if isinstance(x, BoardReset)]
    assert causes == ([ResetCause.UNSOLICITED_METADATA] if reset else [])


@pytest.mark.parametrize(("jump", "reset"), [(2.0, False), (2.25, True)])
def test_a_tick_late_by_up_to_reset_tolerance_is_latency_not_a_reset(
    jump: float, reset: bool
) -> None:
    e = Engine()
    e.connection_made(0.0)
    e.receive_data(md(1000, EC), 1.0)  # the board booted at 0.0
    e.tick(1.9 + jump)  # the host runs (a longer gap of its own excuses more, below)
    events = e.receive_data(md(2000, PH), 2.0 + jump)  # as if it booted at `jump`
    assert [x.last_tick_ms for x in events if isinstance(x, BoardReset)] == (
        [1000] if reset else []
    )


@pytest.mark.parametrize(("start_before", "stop"), [(4.0, True), (4.5, False)])
def test_a_reset_right_after_a_start_sends_stop_first(start_before: float, stop: bool) -> None:
    # The rebooted board may have run the START_x that left just before the
    # reset (§4.2): a STOP_CALIBRATION first makes its state known.
    e = _slow_streaming(SLOW)
    e.calibrate(CT.Value("START_EC_CALIBRATION"))
    e.receive_data(sample(11000, EC), 10.0)
    (start,) = requests(e)
    assert start.calibration_type == CT.Value("START_EC_CALIBRATION")
    events = e.receive_data(sample(50, EC), 10.0 + start_before)  # rebooted
    assert [x.cause for x in events if isinstance(x, BoardReset)] == [ResetCause.TICK_BACKWARDS]
    events = e.tick(15.0)
    sent = requests(e)
    (what,) = [c.what for c in events if isinstance(c, CommandSent)]
    if stop:
        assert what == "calibration STOP_CALIBRATION (after a reset)"
        assert sent[0].calibration_type == CT.Value("STOP_CALIBRATION")
    else:
        assert what == f"cfg {EC_NAME} 10 Hz"


def test_the_tick_delta_bounds_of_the_rate() -> None:
    # 1 ms apart is a delta; the same tick again is a repeat; a tick exactly
    # half the 32-bit range ahead reads as one from before (a delayed frame).
    e = _slow_streaming(SLOW)
    base = 6500 + 100 * 5
    for tick, t in [(base + 1, 6.125), (base + 1, 6.25), ((base + 1 + 2**31) % 2**32, 6.375)]:
        e.receive_data(sample(tick, EC), t)
    (h,) = e.health(6.5).sensors
    assert (h.samples, h.samples_lost) == (9, 0)
    assert h.longest_gap == 0.1  # the 1-ms delta counted, the others did not
    # the moving average of the periods: five of 100 ms, then one of 1 ms
    assert h.achieved_rate == pytest.approx(1000 / (100 + 0.2 * (1 - 100)))


def test_the_achieved_rate_is_a_moving_average_of_the_deltas() -> None:
    e = _slow_streaming(SLOW)
    e.receive_data(sample(6500 + 500 + 140, EC), 6.125)  # 140 ms: late, not a gap
    (h,) = e.health(6.25).sensors
    # After 100, 100, 100, 100, 100 and 140 ms: 100 + 0.2 x (140 - 100) = 108 ms.
    assert h.achieved_rate == pytest.approx(1000 / 108)
    assert h.samples_lost == 0


@pytest.mark.parametrize("avoid", [True, False])
def test_a_request_whose_crc_ends_in_zero_is_moved_by_a_microsecond(avoid: bool) -> None:
    # P0-P2 boards lose a frame whose CRC's last byte is 0x00 (§2.3, §6.2 #1).
    t = next(
        i / 1000
        for i in range(100_000)
        if zlib.crc32(SensorRequest(time=i * 1000, request_metadata=True).SerializeToString())
        & 0xFF
        == 0
    )
    e = Engine(EngineSettings(avoid_zero_crc_lsb=avoid))
    e.connection_made(t)
    (req,) = requests(e)
    assert req.request_metadata
    assert (req.time > int(t * 1_000_000)) is avoid


def test_an_unanswered_cfg_after_our_own_calibration_sends_no_stop() -> None:
    # We calibrated this board ourselves (START, then STOP): it is not left
    # calibrating, so an unanswered cfg is only that, and the sensor fails.
    e = _slow_streaming(EngineSettings())
    e.calibrate(CT.Value("START_EC_CALIBRATION"))
    e.calibrate(CT.Value("STOP_CALIBRATION"))
    sent: list[SensorRequest] = []
    events: list[Event] = []
    for i in range(1, 600):  # a board that answers nothing from 6.1 on
        events += e.tick(6.0 + i / 10)
        sent += requests(e)
    calibrations = [CT.Name(r.calibration_type) for r in sent if r.HasField("calibration_type")]
    assert calibrations == ["START_EC_CALIBRATION", "STOP_CALIBRATION"]
    assert e.sensor_state(EC) is S.FAILED
    assert e.health(66.0).calibrations_ended == 0


def test_a_board_left_calibrating_is_sent_one_stop_per_board_session() -> None:
    # A board that stays silent after our STOP: no second STOP; the sensor
    # fails, is retried once a minute, and fails again at once.
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    e.receive_data(md(500, EC), 0.5)
    events: list[Event] = []
    for i in range(1, 1400):
        events += e.tick(0.5 + i / 10)
        requests(e)
    cfg = f"cfg {EC_NAME} 10 Hz"
    assert _story(events) == [
        (1.0, "host", H.DISCOVERY, H.CONFIGURING, "1 sensor(s) announced"),
        (1.1, "sent", cfg, 23),
        (1.1, EC_NAME, S.ANNOUNCED, S.CONFIGURING, "cfg sent"),
        (4.1, "sent", cfg, 24),  # first_sample_timeout (3 s) after the cfg: one lost cfg?
        (
            10.1,  # twice that after the second: no NONE, but a second cfg unanswered
            "sent",
            "calibration STOP_CALIBRATION (ending a calibration the board may have been left in)",
            14,
        ),
        (11.2, "sent", cfg, 24),  # every cfg again after the STOP, with the backoff
        (14.2, "sent", cfg, 24),
        (20.2, "sent", cfg, 24),
        (32.2, "sent", cfg, 24),
        (56.2, EC_NAME, S.CONFIGURING, S.FAILED, "no sample after 4 cfg(s)"),
        (61.0, "sent", "request_metadata", 13),  # the periodic refresh
        (116.2, "sent", cfg, 24),  # failed_retry_interval (60 s) later
        (116.2, EC_NAME, S.FAILED, S.CONFIGURING, "cfg sent"),
        (121.0, "sent", "request_metadata", 13),
        (140.2, EC_NAME, S.CONFIGURING, S.FAILED, "no sample after 4 cfg(s)"),
    ]
    assert e.health(140.0).calibrations_ended == 1


PH_NAME = "ATLAS_SCIENTIFIC__OEM_PH/1"


def _tick_at_deadlines(e: Engine, count: int) -> list[Event]:
    """Tick ``count`` times, each at the deadline ``next_deadline()`` gave, as runtime.py
    does; the deadline just served must never be due still (a busy loop)."""
    events: list[Event] = []
    for _ in range(count):
        deadline = e.next_deadline()
        assert deadline is not None
        events += e.tick(deadline)
        requests(e)
        later = e.next_deadline()
        assert later is None or later > deadline
    return events


def _rounded_story(events: list[Event]) -> list[tuple[object, ...]]:
    return [tuple(round(x, 6) if isinstance(x, float) else x for x in s) for s in _story(events)]


def test_driven_only_by_next_deadline_every_timer_fires_on_time() -> None:
    # A caller that sleeps until next_deadline() and ticks then (runtime.py)
    # sees each timer fire at its deadline, and never finds the deadline it
    # just served still due (a busy loop). EC streams for 2 s, then both
    # sensors fall silent on a board that answers nothing: their cfg
    # timeouts, the silence, then discovery's backoff.
    e = Engine()
    events = e.connection_made(0.0)
    requests(e)
    events += e.receive_data(md(500, EC) + md(500, PH), 0.25)
    events += e.tick(1.25)
    requests(e)
    for i in range(20):
        t = 1.5 + i / 10
        events += e.receive_data(sample(round(t * 1000) + 250, EC), t)
        requests(e)
    events += _tick_at_deadlines(e, 16)
    story = _rounded_story(events)
    ec, ph = f"cfg {EC_NAME} 10 Hz", f"cfg {PH_NAME} 10 Hz"
    assert story[4:] == [
        (1.25, "host", H.DISCOVERY, H.CONFIGURING, "2 sensor(s) announced"),
        (1.25, "sent", ec, 23),
        (1.25, EC_NAME, S.ANNOUNCED, S.CONFIGURING, "cfg sent"),
        (1.5, EC_NAME, S.CONFIGURING, S.STREAMING, "first sample"),
        (2.4, "sent", ph, 24),  # paced: min_send_interval after EC's
        (2.4, PH_NAME, S.ANNOUNCED, S.CONFIGURING, "cfg sent"),
        (4.4, EC_NAME, S.STREAMING, S.STALE, "no sample for 1.0 s"),  # stale_timeout
        (4.4, "sent", ec, 24),
        (5.5, "sent", ph, 24),  # unanswered at 5.4, once: no STOP; paced after EC's
        (7.4, "sent", ec, 24),
        (8.4, "host", H.CONFIGURING, H.DISCOVERY, "no valid frame for 5.0 s"),  # silence
        (8.4, EC_NAME, S.STALE, S.LOST, "board silent"),
        (8.4, PH_NAME, S.CONFIGURING, S.LOST, "board silent"),
        (8.5, "sent", "request_metadata", 13),  # paced after EC's cfg
        (9.6, "sent", "request_metadata", 13),  # discovery_backoff: 1 s, doubling to 30 s
        (11.4, "sent", "request_metadata", 13),
        (15.4, "sent", "request_metadata", 13),
        (23.4, "sent", "request_metadata", 13),
        (39.4, "sent", "request_metadata", 13),
        (69.4, "sent", "request_metadata", 13),
        (99.4, "sent", "request_metadata", 13),
        (129.4, "sent", "request_metadata", 13),
        (159.4, "sent", "request_metadata", 13),
    ]


def test_each_bad_message_is_an_event_and_counted_by_kind(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="jaiabot_sensors.engine")
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    unknown = SensorData(time=300)
    unknown.metadata.ParseFromString(bytes.fromhex("0863"))  # sensor = 99
    bad = [encode_frame(unknown.SerializePartialToString()), encode_frame(b"\xff\xff\xff")]
    errors = [decode_sensor_data(_payload(f)) for f in bad]
    events: list[Event] = []
    for i in range(2):
        events += e.receive_data(b"".join(bad), 0.25 + i / 8)
    rejected = [x for x in events if isinstance(x, (FrameRejected, UnknownSensor))]
    u, d = errors
    assert isinstance(u, MessageError)
    assert isinstance(d, MessageError)
    assert rejected == [
        UnknownSensor(0.25, 99, u.detail),
        FrameRejected(0.25, d),
        UnknownSensor(0.375, 99, u.detail),
        FrameRejected(0.375, d),
    ]
    h = e.health(0.5)
    assert h.message_errors == {"decode": 2, "missing_required": 0, "unknown_sensor": 2}
    assert h.unknown_sensors == 2
    # Frames lost during discovery may have been announcements: ask again, once
    # the quiet period shows the burst is over, and say why. The two that do
    # not parse count; the two whole announcements of sensor 99 do not.
    e.receive_data(md(400, EC), 0.5)
    e.tick(1.0)
    repeated = [kv for _, msg, kv in _logged(caplog) if msg == "discovery_repeated"]
    assert repeated == [{"missing": [], "late": [], "frame_errors": 2}]
    e.tick(1.1)
    assert requests(e)[0].request_metadata


def _payload(frame: bytes) -> bytes:
    (item,) = FrameDecoder().feed(frame)
    assert isinstance(item, Frame)
    return item.payload


def test_an_unknown_field_is_warned_about_once_per_tag(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="jaiabot_sensors.engine")
    e = Engine()
    e.connection_made(0.0)
    for i in range(3):
        e.receive_data(
            encode_frame(SensorData(time=300 + i).SerializeToString() + b"\x98\x01\x01"), 0.25
        )
    assert e.health(0.5).unknown_fields == {"19": 3}
    assert [(lvl, msg, kv) for lvl, msg, kv in _logged(caplog) if msg == "unknown_field"] == [
        (
            "WARNING",
            "unknown_field",
            {
                "field": "19",
                "detail": "SensorData carries a field this host does not know; counted, not used",
            },
        )
    ]


def test_bootloader_command_is_said_and_ends_everything() -> None:
    e = _slow_streaming(EngineSettings())
    e.calibrate(CT.Value("CALIBRATE_EC_DRY"))  # queued, never sent: the erase goes first
    e.enter_bootloader(BOOTLOADER_CONFIRMATION)
    events = e.tick(6.25)
    (req,) = requests(e)
    assert req.mcu_command == 1
    assert _story(events) == [
        (6.25, "sent", "mcu_command ENTER_BOOTLOADER_MODE", 14),
        (6.25, "host", H.STREAMING, H.BOOTLOADER, "ENTER_BOOTLOADER_MODE sent"),
    ]
    assert e.next_deadline() is None
    assert e.health(6.25).commands_queued == 0


def test_a_start_for_a_stopped_sensor_lets_it_stream_and_stop_resets_every_rate() -> None:
    # START_EC stops PH; START_PH then makes PH the target: the board streams
    # it at 1 Hz with no cfg of ours (§4.8), so its sample counts. STOP sets
    # every rate to 10 Hz until each cfg is sent again.
    settings = EngineSettings(sensors={PH: SensorSettings(sample_rate=4)})
    e = discovered([EC, PH], settings)
    t = 1.0
    while host(e) is not H.STREAMING:
        t = round(t + 0.1, 1)
        for k in (EC, PH):
            e.receive_data(sample(round(t * 1000), k), t)
        e.tick(t)
        requests(e)
    for name in ("START_EC_CALIBRATION", "START_PH_CALIBRATION", "STOP_CALIBRATION"):
        e.calibrate(CT.Value(name))
    events: list[Event] = []
    rates: dict[float, tuple[float, float]] = {}
    start = t
    streaming = True  # the board streams both until the first START arrives
    for i in range(1, 60):
        t = round(start + i / 10, 1)
        if streaming:
            for k in (EC, PH):
                events += e.receive_data(sample(round(t * 1000), k), t)
        events += e.tick(t)
        for r in requests(e):
            streaming = streaming and not r.HasField("calibration_type")
            if r.calibration_type == CT.Value("START_PH_CALIBRATION"):
                events += e.receive_data(sample(round(t * 1000) + 500, PH), t + 0.05)
        ec, ph = e.health(t).sensors
        rates[t] = (ec.expected_rate, ph.expected_rate)
    story = [s for s in _story(events) if s[1] != "sent"]
    sent = [x.now for x in events if isinstance(x, CommandSent)]
    s1, s2, s3 = sent[:3]
    assert story == [
        (s1, "host", H.STREAMING, H.CALIBRATING, "START_EC_CALIBRATION"),
        (s1, PH_NAME, S.STREAMING, S.STOPPED, "START_EC_CALIBRATION sent"),
        (s2, EC_NAME, S.STREAMING, S.STOPPED, "START_PH_CALIBRATION sent"),
        (s2, PH_NAME, S.STOPPED, S.CONFIGURING, "START_PH_CALIBRATION sent"),
        (s2 + 0.05, PH_NAME, S.CONFIGURING, S.STREAMING, "first sample"),
        (s3, "host", H.CALIBRATING, H.CONFIGURING, "STOP_CALIBRATION sent"),
        (s3, EC_NAME, S.STOPPED, S.CONFIGURING, "STOP_CALIBRATION reset every rate to 10 Hz"),
        (s3, PH_NAME, S.STREAMING, S.CONFIGURING, "STOP_CALIBRATION reset every rate to 10 Hz"),
    ]
    assert rates[s1] == (1.0, 4.0)  # EC is START_EC's target: 1 Hz
    assert rates[s2] == (1.0, 1.0)
    assert rates[s3] == (10.0, 10.0)  # until our cfgs leave
    assert rates[round(start + 5.9, 1)] == (10.0, 4.0)


def test_a_sensor_streaming_unannounced_is_asked_about_once_per_window() -> None:
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    e.receive_data(sample(100, PH), 0.25)  # discovering: its burst will tell
    e.receive_data(md(500, EC), 0.5)
    e.tick(1.0)
    assert host(e) is H.CONFIGURING
    e.tick(1.1)
    requests(e)  # EC's cfg
    e.receive_data(sample(1500, EC), 1.5)  # answered
    # The metadata request left at 0.0: its window is over at 4.0.
    asked: list[float] = []
    ticks = [4.0, *(4.125 + i / 8 for i in range(40))]
    for i, now in enumerate(ticks):
        e.receive_data(sample(3900 + 125 * i, PH), now)
        e.tick(now)
        asked += [now for r in requests(e) if r.request_metadata]
    # Asked once (paced behind EC's stale cfg), not again within its window.
    assert len(asked) == 1
    assert 4.125 < asked[0] < 4.125 + 4.0
    assert e.health(9.0).unannounced_samples == 42


def test_driven_only_by_next_deadline_a_board_that_never_answers() -> None:
    # As above, on a board that announces two sensors and then sends nothing:
    # their cfg backoff, the STOP (each sensor's second cfg unanswered), the
    # backoff again, FAILED, the refresh and the slow retry all come on time.
    e = Engine()
    events = e.connection_made(0.0)
    requests(e)
    events += e.receive_data(md(500, EC) + md(500, PH), 0.25)
    events += _tick_at_deadlines(e, 40)
    story = _rounded_story(events)
    ec, ph = f"cfg {EC_NAME} 10 Hz", f"cfg {PH_NAME} 10 Hz"
    stop = "calibration STOP_CALIBRATION (ending a calibration the board may have been left in)"
    assert story[4:27] == [
        (0.75, "host", H.DISCOVERY, H.CONFIGURING, "2 sensor(s) announced"),  # discovery_quiet
        (1.1, "sent", ec, 23),  # min_send_interval after the metadata request
        (1.1, EC_NAME, S.ANNOUNCED, S.CONFIGURING, "cfg sent"),
        (2.2, "sent", ph, 24),
        (2.2, PH_NAME, S.ANNOUNCED, S.CONFIGURING, "cfg sent"),
        (4.1, "sent", ec, 24),  # first_sample_timeout: one lost cfg?
        (5.2, "sent", ph, 24),
        (10.1, "sent", stop, 14),  # EC's second, unanswered 6 s on
        (11.2, "sent", ec, 24),  # every cfg again after the STOP, with the backoff
        (12.3, "sent", ph, 24),
        (14.2, "sent", ec, 24),
        (15.3, "sent", ph, 24),
        (20.2, "sent", ec, 24),
        (21.3, "sent", ph, 24),
        (32.2, "sent", ec, 24),
        (33.3, "sent", ph, 24),
        (56.2, EC_NAME, S.CONFIGURING, S.FAILED, "no sample after 4 cfg(s)"),
        (57.3, PH_NAME, S.CONFIGURING, S.FAILED, "no sample after 4 cfg(s)"),
        (60.75, "sent", "request_metadata", 13),  # metadata_refresh_interval
        (116.2, "sent", ec, 24),  # failed_retry_interval after giving up
        (116.2, EC_NAME, S.FAILED, S.CONFIGURING, "cfg sent"),
        (117.3, "sent", ph, 24),
        (117.3, PH_NAME, S.FAILED, S.CONFIGURING, "cfg sent"),
    ]
