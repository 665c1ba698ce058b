"""The engine alone, fed hand-made frames: each rule of specs/protocol.md."""

from __future__ import annotations

import dataclasses
import itertools
from typing import TypeVar

import pytest

from jaiabot_sensors.engine import BOOTLOADER_CONFIRMATION, CommandRefused, Engine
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
    SensorState,
    SensorStateChanged,
    UnknownSensor,
    restarts_ticks,
)
from jaiabot_sensors.machines import ProtocolStateError
from jaiabot_sensors.messages import (
    CalibrationType,
    CompensationType,
    Sensor,
    SensorData,
    SensorRequest,
)
from jaiabot_sensors.settings import (
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
    SensorSettings,
)
from jaiabot_sensors.wire import (
    Frame,
    FrameDecoder,
    decode_request,
    encode_frame,
    encode_sensor_data,
)

EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
BAR30 = SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30"))
PH = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH"))
FLUOR1 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 1)
FLUOR2 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2)


def md(tick: int, key: SensorKey, *, version: int = 5, failed: bool = False) -> bytes:
    d = SensorData(time=tick)
    d.metadata.sensor = key.sensor  # type: ignore[assignment]
    d.metadata.calibration.SetInParent()
    d.metadata.payload_board_version = version
    if failed:
        d.metadata.init_failed = True
    if key.sensor == FLUOR1.sensor:
        d.metadata.instance = key.instance  # type: ignore[assignment]
    return encode_sensor_data(d)


def sample(tick: int, key: SensorKey) -> bytes:
    d = SensorData(time=tick)
    if key.sensor == EC.sensor:
        d.oem_ec.conductivity_raw = 45000.0
    elif key.sensor == BAR30.sensor:
        d.bar30.pressure = 12.5
    elif key.sensor == PH.sensor:
        d.oem_ph.ph_raw = 8.1
    elif key.sensor == FLUOR1.sensor:
        d.c_fluor.concentration = 1.0
        d.c_fluor.instance = key.instance  # type: ignore[assignment]
    return encode_sensor_data(d)


def requests(engine: Engine) -> list[SensorRequest]:
    out = engine.data_to_send()
    result: list[SensorRequest] = []
    for item in FrameDecoder().feed(out):
        assert isinstance(item, Frame)
        req = decode_request(item.payload)
        assert isinstance(req, SensorRequest)
        result.append(req)
    return result


def discovered(keys: list[SensorKey], settings: EngineSettings | None = None) -> Engine:
    """An engine past discovery with ``keys`` announced at t = 0.5."""
    e = Engine(settings)
    e.connection_made(0.0)
    assert len(requests(e)) == 1
    e.receive_data(b"".join(md(1000, k) for k in keys), 0.5)
    e.tick(1.0)
    assert host(e) is HostState.CONFIGURING
    return e


def run(
    e: Engine, streaming: list[SensorKey], t0: float, t1: float, dt: float = 0.1
) -> list[SensorRequest]:
    """Tick from t0 to t1, the board streaming ``streaming`` at 10 Hz; the requests sent."""
    sent: list[SensorRequest] = []
    steps = round((t1 - t0) / dt)
    for i in range(1, steps + 1):
        t = t0 + i * dt
        for k in streaming:
            e.receive_data(sample(round(t * 1000) + 5000, k), t)
        e.tick(t)
        sent += requests(e)
    return sent


T = TypeVar("T")


def of(events: list[Event], kind: type[T]) -> list[T]:
    return [e for e in events if isinstance(e, kind)]


def host(e: Engine) -> HostState:
    """The host state, read fresh (mypy would narrow ``e.host_state`` across calls)."""
    return e.host_state


# ----------------------------------------------------------------------------- discovery


def test_metadata_requested_at_once_then_with_backoff() -> None:
    e = Engine()
    events = e.connection_made(10.0)
    assert host(e) is HostState.DISCOVERY
    sent = requests(e)
    assert len(sent) == 1
    assert sent[0].request_metadata
    times = []
    t = 10.0
    while t < 140.0:
        t += 0.05
        if any(isinstance(x, CommandSent) for x in e.tick(t)):
            times.append(round(t - 10.0, 1))
            requests(e)
    gaps = [b - a for a, b in zip([0.0, *times], times, strict=False)]
    # 1 s is below the pacing interval, so the first gap is 1.1 s; then 2, 4 ... 30.
    assert gaps[:6] == pytest.approx([1.1, 2.0, 4.0, 8.0, 16.0, 30.0], abs=0.11)
    assert all(g == pytest.approx(30.0, abs=0.11) for g in gaps[6:])
    assert of(events, CommandSent)


def test_discovery_ends_after_quiet_period_and_cfgs_are_paced() -> None:
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    e.receive_data(md(1000, EC) + md(1000, BAR30) + md(1000, PH), 0.4)
    assert host(e) is HostState.DISCOVERY
    e.tick(0.8)
    assert host(e) is HostState.DISCOVERY
    e.tick(0.95)
    assert host(e) is HostState.CONFIGURING
    sent_at: list[tuple[float, SensorRequest]] = []
    t = 0.95
    while t < 3.5:  # before the first cfg's response timeout (1.1 + 3 s)
        t = round(t + 0.05, 2)
        e.tick(t)
        sent_at.extend((t, r) for r in requests(e))
    cfgs = [(t, r.cfg.sensor) for t, r in sent_at]
    assert [s for _, s in cfgs] == [EC.sensor, BAR30.sensor, PH.sensor]
    times = [t for t, _ in cfgs]
    assert times[0] == pytest.approx(1.1)
    assert all(b - a >= 1.1 - 1e-9 for a, b in itertools.pairwise(times))


def test_first_sample_makes_streaming_then_all_streaming() -> None:
    e = discovered([EC, BAR30])
    t = 1.0
    while e.sensor_state(BAR30) is not SensorState.CONFIGURING:
        t += 0.1
        e.tick(t)
        requests(e)
    assert e.sensor_state(EC) is SensorState.CONFIGURING
    events = e.receive_data(sample(3000, EC), t + 0.1)
    assert e.sensor_state(EC) is SensorState.STREAMING
    assert host(e) is HostState.CONFIGURING
    assert [s.key for s in of(events, Sample)] == [EC]
    e.receive_data(sample(3100, BAR30), t + 0.2)
    assert host(e) is HostState.STREAMING


def test_repeated_announcement_is_recognised() -> None:
    e = discovered([EC])
    e.request_metadata()
    e.tick(1.2)
    events = e.receive_data(md(2000, EC), 1.5)
    ann = of(events, SensorAnnounced)
    assert len(ann) == 1
    assert ann[0].repeated
    assert not of(events, BoardReset)


def test_init_failed_is_not_configured_and_clears_later() -> None:
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    e.receive_data(md(1000, BAR30, failed=True), 0.5)
    assert e.sensor_state(BAR30) is SensorState.FAILED
    for i in range(40):
        e.tick(1.0 + i * 0.1)
        assert requests(e) == []
    e.request_metadata()
    e.tick(5.0)
    requests(e)
    e.receive_data(md(5000, BAR30), 5.5)
    assert e.sensor_state(BAR30) is SensorState.ANNOUNCED
    e.tick(6.2)
    (cfg,) = requests(e)
    assert cfg.cfg.sensor == BAR30.sensor


def test_unknown_sensor_is_reported_and_ignored() -> None:
    e = Engine()
    e.connection_made(0.0)
    d = SensorData(time=5)
    d.metadata.ParseFromString(bytes.fromhex("0863"))  # sensor = 99
    events = e.receive_data(encode_frame(d.SerializePartialToString()), 0.3)
    (unknown,) = of(events, UnknownSensor)
    assert unknown.value == 99
    assert e.sensor_keys == ()


def test_disabled_second_fluorometer_is_announced_but_never_configured() -> None:
    e = discovered([FLUOR1, FLUOR2])
    assert e.sensor_state(FLUOR2) is SensorState.DISABLED
    sent = run(e, [], 1.0, 3.5)
    assert [(r.cfg.sensor, r.cfg.instance) for r in sent] == [(FLUOR1.sensor, 1)]
    assert not of(e.receive_data(sample(4000, FLUOR2), 6.0), Sample)
    assert e.health(6.0).disabled_samples == 1


def test_fluorometer_cfg_has_all_three_keys_in_order_and_instance() -> None:
    settings = EngineSettings(
        sensors={
            FLUOR2: SensorSettings(
                fluorometer=FluorometerCoefficients(offset=0.125, coefficient=3.5, serial_number=42)
            )
        }
    )
    e = discovered([FLUOR2], settings)
    e.tick(1.2)
    (req,) = requests(e)
    cfg = req.cfg
    assert [(c.key, c.value) for c in cfg.cfg] == [
        ("offset", "0.125"),
        ("coefficient", "3.5"),
        ("serial_number", "42"),
    ]
    assert cfg.instance == 2
    assert cfg.sample_freq == 10.0


# ----------------------------------------------------------------------------- timeouts


def test_unanswered_cfg_is_resent_with_backoff_then_failed() -> None:
    e = discovered([EC])
    sent_at = []
    stops = []
    t = 1.0
    while t < 120:
        t = round(t + 0.1, 1)
        e.tick(t)
        for r in requests(e):
            if r.HasField("cfg"):
                sent_at.append(t)
            elif r.calibration_type == CalibrationType.Value("STOP_CALIBRATION"):
                stops.append(t)
        if e.sensor_state(EC) is SensorState.FAILED:
            break
    assert e.sensor_state(EC) is SensorState.FAILED
    # A second unanswered cfg (no NONE announced, so one lost cfg is not
    # enough) may mean a board left calibrating: one STOP, then the cfgs
    # again, with backoff (see the calibration tests below).
    assert round(sent_at[1] - sent_at[0]) == 3
    assert stops == [pytest.approx(sent_at[1] + 6.0, abs=0.11)]
    gaps = [round(b - a) for a, b in itertools.pairwise(sent_at[2:])]
    assert gaps == [3, 6, 12]
    # retried slowly, and a sample then brings it back
    while t < 250 and e.sensor_state(EC) is SensorState.FAILED:
        t = round(t + 0.5, 1)
        e.tick(t)
        requests(e)
    assert e.sensor_state(EC) is SensorState.CONFIGURING
    e.receive_data(sample(round(t * 1000) + 1500, EC), t + 0.5)
    assert e.sensor_state(EC) is SensorState.STREAMING


def test_stale_after_missed_periods_and_cfg_resent() -> None:
    e = discovered([EC])
    e.tick(1.2)
    requests(e)
    for i in range(10):
        e.receive_data(sample(2000 + 100 * i, EC), 2.0 + 0.1 * i)
    assert host(e) is HostState.STREAMING
    e.tick(3.5)
    assert e.sensor_state(EC) is SensorState.STREAMING
    e.tick(4.0)
    assert e.sensor_state(EC) is SensorState.STALE
    assert host(e) is HostState.CONFIGURING
    (req,) = requests(e)
    assert req.cfg.sensor == EC.sensor
    e.receive_data(sample(5000, EC), 4.5)
    assert e.sensor_state(EC) is SensorState.STREAMING


def test_samples_lost_and_achieved_rate_from_the_tick() -> None:
    e = discovered([EC])
    e.tick(1.2)
    requests(e)
    ticks = [2000 + 100 * i for i in range(30) if i not in (10, 11, 20)]
    for tick in ticks:
        e.receive_data(sample(tick, EC), 1.5 + tick / 1000.0 - 2.0)
    (h,) = e.health(4.5).sensors
    assert h.samples_lost == 3
    assert h.achieved_rate == pytest.approx(10.0, rel=0.01)


def test_silence_goes_back_to_discovery() -> None:
    e = discovered([EC])
    e.tick(1.2)
    requests(e)
    e.receive_data(sample(2000, EC), 2.0)
    sent = run(e, [], 2.0, 6.9)
    assert host(e) is not HostState.DISCOVERY
    assert sent
    assert all(r.cfg.sensor == EC.sensor for r in sent)
    sent = run(e, [], 6.9, 8.3)
    assert host(e) is HostState.DISCOVERY
    assert e.sensor_state(EC) is SensorState.LOST
    assert any(getattr(r, "request_metadata", False) for r in sent)


# ----------------------------------------------------------------------------- resets


def _streaming(keys: list[SensorKey]) -> tuple[Engine, float]:
    e = discovered(keys)
    t = 1.0
    while any(e.sensor_state(k) is not SensorState.CONFIGURING for k in keys):
        t = round(t + 0.1, 1)
        e.tick(t)
        requests(e)
    run(e, keys, t, t + 0.5)
    assert host(e) is HostState.STREAMING
    return e, t + 0.5


def test_backwards_tick_is_a_reset_and_every_cfg_is_resent() -> None:
    e, t = _streaming([EC, BAR30])
    events = e.receive_data(sample(200, EC), t + 0.05)
    (reset,) = of(events, BoardReset)
    assert reset.cause is ResetCause.TICK_BACKWARDS
    assert host(e) is HostState.CONFIGURING
    assert e.sensor_state(BAR30) is SensorState.CONFIGURING
    sent = []
    for i in range(1, 31):
        e.tick(t + 0.1 * i)
        sent += requests(e)
    kinds = [0 if r.request_metadata else r.cfg.sensor for r in sent]
    # cfgs first (data resumes), then the metadata request that relearns the board
    assert sorted(kinds[:-1]) == sorted([EC.sensor, BAR30.sensor])
    assert kinds[-1] == 0
    assert e.health(t + 7).resets == 1


def test_reboot_while_silent_is_detected_from_the_boot_time() -> None:
    e, t = _streaming([EC])
    # Board up for only a few seconds, reboots, and is configured again 3 s later:
    # its tick is higher than before, yet it restarted.
    # (the tick of the last sample was round(t * 1000) + 5000)
    for i in range(1, 8):  # the host runs meanwhile (its own gap would excuse the jump)
        e.tick(t + i / 2)
    events = e.receive_data(sample(round(t * 1000) + 6000, EC), t + 4.0)
    assert of(events, BoardReset)


def test_tick_wrap_is_not_a_reset() -> None:
    e = Engine()
    e.connection_made(0.0)
    top = 2**32 - 150
    e.receive_data(md(top, EC), 0.5)
    events = e.receive_data(md((top + 1000) % 2**32, BAR30), 1.5)
    assert not of(events, BoardReset)
    events = e.receive_data(md((top + 2000) % 2**32, PH), 2.5)
    assert not of(events, BoardReset)
    # a real reset after the wrap is still seen
    for t in range(3, 13):  # the host runs meanwhile (its own gap would excuse the jump)
        e.tick(t)
    events = e.receive_data(md(300, PH), 12.5)
    assert of(events, BoardReset)


def test_unsolicited_metadata_of_known_sensor_is_a_reset() -> None:
    e, t = _streaming([EC])
    run(e, [EC], t, t + 3.0)  # the answer window of the last metadata request closes
    events = e.receive_data(md(round((t + 3.0) * 1000) + 5050, EC), t + 3.05)
    causes = [r.cause for r in of(events, BoardReset)]
    assert ResetCause.UNSOLICITED_METADATA in causes


# ----------------------------------------------------------------------------- commands


def test_calibration_refused_without_known_firmware_version() -> None:
    e = Engine()
    e.connection_made(0.0)
    with pytest.raises(CommandRefused, match="unknown"):
        e.calibrate(CalibrationType.Value("START_EC_CALIBRATION"))
    e.receive_data(md(1000, EC, version=3), 0.5)
    with pytest.raises(CommandRefused, match="version 3"):
        e.calibrate(CalibrationType.Value("START_EC_CALIBRATION"))
    with pytest.raises(CommandRefused):
        e.compensate(CompensationType.Value("SET_EC_TEMPERATURE_COMPENSATION"), 20.0)


def test_calibration_stops_others_and_stop_resends_every_cfg() -> None:
    e, t = _streaming([EC, PH])
    e.calibrate(CalibrationType.Value("START_EC_CALIBRATION"))
    (start,) = run(e, [EC, PH], t, t + 1.2)
    t += 1.2
    assert start.calibration_type == CalibrationType.Value("START_EC_CALIBRATION")
    assert host(e) is HostState.CALIBRATING
    assert e.sensor_state(PH) is SensorState.STOPPED
    # the burst that answers it is solicited: no reset
    tick = round(t * 1000) + 5000
    events = e.receive_data(md(tick, EC) + md(tick, PH), t + 0.5)
    assert not of(events, BoardReset)
    # the target at 1 Hz is not stale; stopped sensors are never stale
    assert run(e, [], t + 0.5, t + 1.0) == []
    for i in range(8):
        e.receive_data(sample(tick + 1000 * (i + 1), EC), t + 1.0 + i)
        assert e.data_to_send() == b""
    t += 8.0
    assert e.sensor_state(EC) is SensorState.STREAMING
    assert e.sensor_state(PH) is SensorState.STOPPED
    e.calibrate(CalibrationType.Value("STOP_CALIBRATION"))
    e.tick(t)
    (stop,) = requests(e)
    assert stop.calibration_type == CalibrationType.Value("STOP_CALIBRATION")
    assert host(e) is HostState.CONFIGURING
    sent = run(e, [EC, PH], t, t + 3.0)
    assert sorted(r.cfg.sensor for r in sent) == sorted([EC.sensor, PH.sensor])
    assert host(e) is HostState.STREAMING


def test_compensation_value_must_be_non_negative() -> None:
    e, _ = _streaming([EC])
    with pytest.raises(CommandRefused, match=">= 0"):
        e.compensate(CompensationType.Value("SET_EC_TEMPERATURE_COMPENSATION"), -1.0)
    e.compensate(CompensationType.Value("SET_EC_TEMPERATURE_COMPENSATION"), 21.5)


def test_bootloader_needs_confirmation_and_then_nothing_is_sent() -> None:
    e, t = _streaming([EC])
    with pytest.raises(CommandRefused, match="erases"):
        e.enter_bootloader("yes")
    e.enter_bootloader(BOOTLOADER_CONFIRMATION)
    (req,) = run(e, [EC], t, t + 1.2)
    assert req.mcu_command == 1
    assert host(e) is HostState.BOOTLOADER
    for i in range(100):
        e.receive_data(sample(90000 + i, EC), t + 2 + i)
        assert e.data_to_send() == b""
    with pytest.raises(CommandRefused):
        e.request_metadata()
    e.connection_lost(t + 200)
    assert host(e) is HostState.BOOTLOADER


# ----------------------------------------------------------------------------- misuse and garbage


def test_receive_data_before_connection_is_a_state_error() -> None:
    with pytest.raises(ProtocolStateError, match="receive_data"):
        Engine().receive_data(b"\x00", 0.0)


def test_garbage_is_reported_never_raised() -> None:
    e = discovered([EC])
    events = e.receive_data(
        b"UART Queue full!\r\n\x00\x05ab\x00" + bytes(range(1, 200)) + b"\x00", 1.5
    )
    assert of(events, FrameRejected)
    h = e.health(1.5)
    assert h.frame_errors_total >= 2
    assert host(e) is HostState.CONFIGURING


# ----------------------------------------------------------------------------- the hot path


def test_samples_are_plain_frozen_sample_events() -> None:
    e, t = _streaming([EC, FLUOR1])
    now = t + 0.1
    tick = round(now * 1000) + 5000
    events = e.receive_data(sample(tick, EC) + sample(tick + 1, FLUOR1), now)
    samples = of(events, Sample)
    assert [s.key for s in samples] == [EC, FLUOR1]
    for s, i in zip(samples, (0, 1), strict=True):
        assert type(s) is Sample
        assert s.info is not None
        assert s.info.key == s.key
        assert s == Sample(now, s.key, tick + i, s.data, s.info)
        assert s.data.time == tick + i
        with pytest.raises(dataclasses.FrozenInstanceError):
            s.now = 0.0  # type: ignore[misc]


def test_refresh_still_runs_when_discovery_ends_in_a_calibration() -> None:
    """A START sent while rediscovering skips the quiet period; the refresh must survive."""
    e = Engine(EngineSettings(metadata_refresh_interval=10.0))
    e.connection_made(0.0)
    requests(e)
    e.receive_data(md(1000, EC), 0.3)
    run(e, [EC], 0.3, 2.0)
    assert host(e) is HostState.STREAMING
    run(e, [], 2.0, 8.0)  # silent: back to discovery, the board version still known
    assert host(e) is HostState.DISCOVERY
    e.calibrate(CalibrationType.Value("START_EC_CALIBRATION"))
    sent = run(e, [], 8.0, 10.5)
    assert CalibrationType.Value("START_EC_CALIBRATION") in [r.calibration_type for r in sent]
    assert host(e) is HostState.CALIBRATING
    e.calibrate(CalibrationType.Value("STOP_CALIBRATION"))
    run(e, [], 10.5, 12.0)
    assert host(e) is not HostState.CALIBRATING
    sent = run(e, [], 12.0, 25.0)
    assert any(r.request_metadata for r in sent), "no metadata refresh after the calibration"


# ----------------------------------------------------------------- the real firmware (§4.11, §4.12)

NONE = SensorKey(Sensor.Value("NONE"))
AML = SensorKey(Sensor.Value("AML__SENSOR"))
TSYS01 = SensorKey(Sensor.Value("TSYS01__SENSOR"))


def _aml_or_other(tick: int, key: SensorKey) -> bytes:
    if key == AML:
        d = SensorData(time=tick)
        d.aml.conductivity = 41.0
        return encode_sensor_data(d)
    if key == TSYS01:
        d = SensorData(time=tick)
        d.tsys01.temperature = 12.0
        return encode_sensor_data(d)
    return sample(tick, key)


def _cfgs(sent: list[SensorRequest]) -> list[int]:
    return [r.cfg.sensor for r in sent if r.HasField("cfg")]


def test_none_in_metadata_is_counted_never_configured_nor_waited_for() -> None:
    # After any calibration command every burst starts with NONE (§4.11).
    e = discovered([NONE, EC, PH])
    assert NONE not in e.sensor_keys
    sent = run(e, [EC, PH], 1.0, 5.0)
    assert NONE.sensor not in _cfgs(sent)
    assert sorted(_cfgs(sent)) == sorted([EC.sensor, PH.sensor])
    assert host(e) is HostState.STREAMING
    h = e.health(5.0)
    assert h.none_announcements == 1
    assert [s.key for s in h.sensors] == [EC, PH]


def test_aml_announced_but_silent_is_announced_no_data_and_holds_nothing_up() -> None:
    # P3 always announces the AML; with no probe nothing is ever sent (§4.12).
    e = discovered([EC, AML])
    sent = run(e, [EC], 1.0, 8.0)
    assert e.sensor_state(AML) is SensorState.SILENT
    assert host(e) is HostState.STREAMING
    (aml,) = [s for s in e.health(8.0).sensors if s.key == AML]
    assert not aml.required
    # Its cfg is re-sent, but only max_cfg_attempts times, ever.
    sent += run(e, [EC], 8.0, 300.0, dt=0.5)
    assert _cfgs(sent).count(AML.sensor) == SensorSettings().max_cfg_attempts
    assert e.sensor_state(AML) is SensorState.SILENT
    assert host(e) is HostState.STREAMING
    # and it sets no deadline any more (a past one would make the caller spin)
    deadline = e.next_deadline()
    assert deadline is not None
    assert deadline > 300.0
    # A probe plugged in later: its first sample makes it STREAMING.
    e.receive_data(_aml_or_other(400_000, AML), 300.1)
    assert e.sensor_state(AML) is SensorState.STREAMING


def test_an_optional_sensor_with_one_cfg_attempt_is_silent_not_failed() -> None:
    # max_cfg_attempts = 1: its first cfg is also its last, and an optional
    # sensor that never answers is still "announced, no data", not FAILED.
    settings = EngineSettings(sensors={AML: SensorSettings(max_cfg_attempts=1, required=False)})
    e = discovered([EC, AML], settings)
    sent = run(e, [EC], 1.0, 60.0, dt=0.5)
    assert e.sensor_state(AML) is SensorState.SILENT
    assert _cfgs(sent).count(AML.sensor) == 1
    assert host(e) is HostState.STREAMING


def test_a_required_aml_that_never_streams_fails() -> None:
    e = discovered([EC, AML], EngineSettings(sensors={AML: SensorSettings(required=True)}))
    t = 1.0
    run(e, [EC], t, 8.0)
    assert e.sensor_state(AML) is SensorState.CONFIGURING
    assert host(e) is HostState.CONFIGURING  # a required sensor is waited for
    run(e, [EC], 8.0, 60.0, dt=0.5)
    assert e.sensor_state(AML) is SensorState.FAILED
    assert host(e) is HostState.STREAMING


def test_sensor_first_announced_after_our_calibration_is_optional() -> None:
    # START_x/STOP make the firmware announce absent entries too (§4.11).
    e, t = _streaming([EC])
    e.calibrate(CalibrationType.Value("START_EC_CALIBRATION"))
    run(e, [EC], t, t + 1.2)
    t += 1.2
    tick = round(t * 1000) + 5000
    e.receive_data(md(tick, NONE) + md(tick, EC) + md(tick, TSYS01), t + 0.3)
    (ts,) = [s for s in e.health(t).sensors if s.key == TSYS01]
    assert not ts.required
    e.calibrate(CalibrationType.Value("STOP_CALIBRATION"))
    run(e, [EC], t + 0.3, t + 15.0)
    assert e.sensor_state(TSYS01) is SensorState.SILENT
    assert host(e) is HostState.STREAMING


def test_sensor_first_announced_after_none_on_a_board_calibrated_earlier_is_optional() -> None:
    # A board calibrated in an earlier session announces NONE, then every
    # entry, absent ones too (§4.11): one that never streams is no failure.
    e = discovered([NONE, EC, TSYS01])
    run(e, [EC], 1.0, 30.0)
    assert e.sensor_state(TSYS01) is SensorState.SILENT
    assert host(e) is HostState.STREAMING
    # Without NONE it is required: waited for, then FAILED.
    e = discovered([EC, TSYS01])
    run(e, [EC], 1.0, 30.0)
    assert e.sensor_state(TSYS01) is SensorState.CONFIGURING
    assert host(e) is HostState.CONFIGURING
    # A sensor with a table of its own in the settings is as that table says,
    # NONE or not: there, a TSYS01 that never streams is still a failure.
    own = EngineSettings(sensors={TSYS01: SensorSettings(required=True)})
    e = discovered([NONE, EC, TSYS01], own)
    run(e, [EC], 1.0, 30.0)
    assert e.sensor_state(TSYS01) is SensorState.CONFIGURING
    assert host(e) is HostState.CONFIGURING


def test_disabled_fluorometer_streaming_before_its_announcement_is_not_published() -> None:
    # After a calibration the board streams every entry, C-FLUOR/2 included,
    # into the next session (§4.11): before the metadata answer, those samples
    # were published as unannounced readings.
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    events = []
    for i in range(9):
        events += e.receive_data(sample(2000 + 100 * i, FLUOR2), 0.1 + 0.1 * i)
    assert not of(events, Sample)
    h = e.health(1.0)
    assert h.disabled_samples == 9
    assert h.unannounced_samples == 0
    # The enabled one, unannounced, is still passed on.
    assert of(e.receive_data(sample(3000, FLUOR1), 1.0), Sample)


def test_disabled_sensor_stays_disabled_across_an_unplug() -> None:
    e = discovered([FLUOR1, FLUOR2])
    e.connection_lost(2.0)
    assert e.sensor_state(FLUOR2) is SensorState.DISABLED
    e.connection_made(3.0)
    requests(e)
    # The board streams it (after a calibration) before any announcement.
    events = e.receive_data(sample(9000, FLUOR2), 3.2)
    assert not of(events, Sample)
    assert e.health(3.2).disabled_samples == 1


def test_text_glued_to_the_front_of_a_frame_still_yields_the_frame() -> None:
    # P2 writes seven "SENSOR: n" lines onto the data line on START_x, glued
    # to the first metadata frame with no 0x00 between (§4.11).
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    text = b"".join(f"SENSOR: {n}\r\n".encode() for n in range(7))
    events = e.receive_data(text + md(1000, NONE) + md(1000, EC), 0.4)
    (ann,) = of(events, SensorAnnounced)
    assert ann.info.key == EC
    assert e.health(0.4).none_announcements == 1
    assert e.health(0.4).frames_recovered == 1


def _with_unknown(tick: int, tag: int, inner: bytes = b"\x0d\x00\x00\x80\x3f") -> bytes:
    """A SensorData whose payload sits under ``tag`` (a LEN field), e.g. a wrong TSYS01 tag."""
    body = SensorData(time=tick).SerializeToString()
    key = tag << 3 | 2
    varint = bytes([key]) if key < 0x80 else bytes([key & 0x7F | 0x80, key >> 7])
    return encode_frame(body + varint + bytes([len(inner)]) + inner)


def test_unknown_fields_are_counted_by_tag_and_warned_once(
    caplog: pytest.LogCaptureFixture,
) -> None:
    e, t = _streaming([EC])
    caplog.set_level("WARNING", logger="jaiabot_sensors.engine")
    tick = round(t * 1000) + 5000
    for i in range(3):
        e.receive_data(_with_unknown(tick + i, 19), t + 0.01 * i)
    e.receive_data(_with_unknown(tick + 5, 30), t + 0.05)
    # a field unknown inside a known payload: oem_ec field 9 (varint 7)
    d = SensorData(time=tick + 6)
    d.oem_ec.conductivity_raw = 45000.0
    ec = d.oem_ec.SerializeToString() + b"\x48\x07"
    nested = SensorData(time=tick + 6).SerializeToString() + b"\x62" + bytes([len(ec)]) + ec
    events = e.receive_data(encode_frame(nested), t + 0.06)
    assert [s.key for s in of(events, Sample)] == [EC]  # the known part is still used
    h = e.health(t + 0.1)
    assert h.unknown_fields == {"19": 3, "30": 1, "oem_ec.9": 1}
    warned = [r for r in caplog.records if r.getMessage() == "unknown_field"]
    assert [r.__dict__["field"] for r in warned] == ["19", "30", "oem_ec.9"]


def test_rate_and_loss_follow_the_rate_the_board_delivers() -> None:
    # 20 Hz asked, the board delivers 7.1 Hz (141 ms): that is its rate, not
    # loss (issue 9.3; the asked period gave samples_lost=447 of 267).
    e = discovered([EC], EngineSettings(sensors={EC: SensorSettings(sample_rate=20)}))
    e.tick(1.2)
    requests(e)
    ticks = [2000 + 141 * i for i in range(267)]
    for tick in ticks:
        e.receive_data(sample(tick, EC), tick / 1000.0)
    (h,) = e.health(ticks[-1] / 1000.0).sensors
    assert h.samples_lost == 0
    assert h.achieved_rate == pytest.approx(1000 / 141, rel=0.01)
    assert h.longest_gap == pytest.approx(0.141)
    # Real losses at that rate are still seen, and do not lower the rate.
    last = ticks[-1]
    more = [last + 141 * i for i in range(1, 40) if i not in (10, 20, 21)]
    for tick in more:
        e.receive_data(sample(tick, EC), tick / 1000.0)
    (h,) = e.health(more[-1] / 1000.0).sensors
    assert h.samples_lost == 3
    assert h.achieved_rate == pytest.approx(1000 / 141, rel=0.01)
    assert h.longest_gap == pytest.approx(0.423)


def test_rate_follows_a_board_that_slows_down() -> None:
    e = discovered([EC])
    e.tick(1.2)
    requests(e)
    tick = 2000
    for _ in range(20):
        tick += 100
        e.receive_data(sample(tick, EC), tick / 1000.0)
    for _ in range(30):
        tick += 200
        e.receive_data(sample(tick, EC), tick / 1000.0)
    (h,) = e.health(tick / 1000.0).sensors
    # A few deltas count as gaps until the median moves; then none.
    assert h.samples_lost <= 4
    assert h.achieved_rate == pytest.approx(5.0, rel=0.05)


def test_state_age_before_the_first_state_change_is_not_the_uptime() -> None:
    e = Engine()
    assert e.health(5000.0).state_age == 0.0
    e.connection_made(5000.0)
    assert e.health(5002.5).state_age == pytest.approx(2.5)


def test_a_corrupted_announcement_makes_discovery_ask_again_within_seconds() -> None:
    # With corruption on the line the AML's metadata frame was lost and AML
    # streamed only after the 60 s refresh (issue 9.4).
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    bad = bytearray(md(1000, AML))
    bad[3] ^= 0x55  # its CRC fails
    e.receive_data(md(1000, EC) + md(1000, PH) + bytes(bad), 0.4)
    assert AML not in e.sensor_keys
    t, found_at = 0.4, None
    while t < 10.0:
        t = round(t + 0.1, 1)
        for r in (sent := [*requests(e)]):
            if r.request_metadata:
                # the board answers every metadata request with its whole burst
                e.receive_data(md(round(t * 1000), EC) + md(round(t * 1000), PH), t + 0.05)
                e.receive_data(md(round(t * 1000), AML), t + 0.06)
        del sent
        e.tick(t)
        if e.sensor_state(AML) is not None and found_at is None:
            found_at = t
    assert found_at is not None
    assert found_at < 2.0
    assert AML in e.sensor_keys


def test_a_sensor_known_before_an_unplug_and_not_heard_again_is_asked_for() -> None:
    e = discovered([EC, PH])
    run(e, [EC, PH], 1.0, 4.0)
    e.connection_lost(4.0)
    e.connection_made(5.0)
    (first,) = requests(e)
    assert first.request_metadata
    e.receive_data(md(10_000, EC), 5.4)  # PH's announcement lost without a trace
    assert e.sensor_state(PH) is SensorState.LOST
    e.tick(5.9)  # discovery over, without PH: asked again, paced
    assert requests(e) == []
    e.tick(6.2)
    (again,) = requests(e)
    assert again.request_metadata
    e.receive_data(md(11_200, EC) + md(11_200, PH), 6.3)
    assert e.sensor_state(PH) is SensorState.ANNOUNCED
    sent = run(e, [], 6.3, 9.0)
    assert sorted(_cfgs(sent)) == sorted([EC.sensor, PH.sensor])


@pytest.mark.parametrize(
    "extra",
    [
        "unknown sensor",  # a whole announcement of a type this schema lacks
        "empty frames",  # two delimiters in a row
        "text before a frame",  # recovered from behind it
    ],
)
def test_a_burst_with_nothing_lost_is_not_asked_for_again(extra: str) -> None:
    # Only an error that may have been a lost announcement repeats the
    # metadata request: each repeat costs the cfgs behind it a 1.1 s slot.
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    burst = md(1000, EC) + md(1000, PH)
    if extra == "unknown sensor":
        unknown = SensorData(time=1000)
        unknown.metadata.ParseFromString(bytes.fromhex("0863"))  # sensor = 99
        burst += encode_frame(unknown.SerializePartialToString())
    elif extra == "empty frames":
        burst += b"\x00\x00"
    else:
        burst = b"SENSOR: 3\r\n" + burst
    e.receive_data(burst, 0.4)
    # The first slot after the quiet period goes to a cfg, not a metadata request.
    (first,) = run(e, [], 0.4, 1.6)
    assert first.HasField("cfg")
    sent = run(e, [EC, PH], 1.6, 6.0)
    assert not any(r.request_metadata for r in [first, *sent])
    assert sorted(_cfgs([first, *sent])) == sorted([EC.sensor, PH.sensor])


def test_discovery_repeats_are_bounded() -> None:
    # A configured sensor the board does not have: asked for twice, no more.
    e = Engine(EngineSettings(sensors={TSYS01: SensorSettings()}))
    e.connection_made(0.0)
    requests(e)
    sent: list[SensorRequest] = []
    t = 0.0
    e.receive_data(md(1000, EC), 0.4)
    while t < 30.0:
        t = round(t + 0.1, 1)
        e.tick(t)
        for r in requests(e):
            sent.append(r)
            if r.request_metadata:
                e.receive_data(md(round(t * 1000) + 1000, EC), t + 0.05)
        e.receive_data(sample(round(t * 1000) + 1000, EC), t + 0.06)
    assert sum(1 for r in sent if r.request_metadata) == EngineSettings().discovery_retries
    assert host(e) is HostState.STREAMING


# ----------------------------------------------------------------------------- calibration


def test_board_left_calibrating_is_ended_and_every_sensor_configured() -> None:
    # An earlier session was killed during `calibrate ec`: EC streams at 1 Hz,
    # every other sensor is STOPPED and ignores cfgs, NONE is announced (§4.2,
    # §4.11). The host sends STOP_CALIBRATION itself, then every cfg.
    e = Engine()
    e.connection_made(0.0)
    requests(e)
    keys = [EC, BAR30, PH]
    e.receive_data(md(50_000, NONE) + b"".join(md(50_000, k) for k in keys), 0.4)
    board_stopped = True
    sent: list[SensorRequest] = []
    t = 0.4
    stop_at = None
    while t < 30.0:
        t = round(t + 0.1, 1)
        tick = 50_000 + round(t * 1000)
        streaming = keys if not board_stopped else ([EC] if round(t * 10) % 10 == 0 else [])
        for k in streaming:
            e.receive_data(sample(tick, k), t)
        e.tick(t)
        for r in requests(e):
            sent.append(r)
            if r.calibration_type == CalibrationType.Value("STOP_CALIBRATION"):
                board_stopped = False
                stop_at = t
                e.receive_data(
                    md(tick + 5, NONE) + b"".join(md(tick + 5, k) for k in keys), t + 0.05
                )
    assert stop_at is not None
    assert stop_at < 6.0  # NONE announced: at the first unanswered cfg (BAR30's)
    stops = [r for r in sent if r.calibration_type == CalibrationType.Value("STOP_CALIBRATION")]
    assert len(stops) == 1
    after = sent[sent.index(stops[0]) + 1 :]
    assert sorted(set(_cfgs(after))) == sorted(k.sensor for k in keys)
    assert host(e) is HostState.STREAMING
    assert e.health(t).calibrations_ended == 1


def _cfgs_until_streaming(e: Engine, key: SensorKey, lost: int, t: float) -> list[SensorRequest]:
    """Tick a board streaming everything else; ``key`` answers only its cfg after ``lost``."""
    sent: list[SensorRequest] = []
    cfgs = 0
    others = [k for k in e.sensor_keys if k != key]
    while t < 40.0 and e.sensor_state(key) is not SensorState.STREAMING:
        t = round(t + 0.1, 1)
        tick = round(t * 1000) + 5000
        for k in others + ([key] if cfgs > lost else []):
            e.receive_data(sample(tick, k), t)
        e.tick(t)
        for r in requests(e):
            sent.append(r)
            cfgs += r.HasField("cfg") and r.cfg.sensor == key.sensor
    return sent


def _stops(sent: list[SensorRequest]) -> int:
    stop = CalibrationType.Value("STOP_CALIBRATION")
    return sum(r.HasField("calibration_type") and r.calibration_type == stop for r in sent)


def test_one_lost_cfg_on_a_healthy_board_is_only_sent_again() -> None:
    # No NONE in its metadata: the board ran no calibration command, so it
    # cannot have been left calibrating. A STOP would cost every configured
    # rate (10 Hz until each cfg is re-sent); the lost cfg only goes again.
    e = discovered([EC, PH])
    sent = _cfgs_until_streaming(e, PH, lost=1, t=1.0)
    assert e.sensor_state(PH) is SensorState.STREAMING
    assert _stops(sent) == 0
    assert _cfgs(sent).count(PH.sensor) == 2
    assert e.health(40.0).calibrations_ended == 0


def _left_calibrating_logs(
    caplog: pytest.LogCaptureFixture,
) -> list[tuple[object, object, object]]:
    return [
        (r.__dict__["sensor"], r.__dict__["none_announced"], r.__dict__["detail"])
        for r in caplog.records
        if r.getMessage() == "board_left_calibrating"
    ]


def test_a_second_unanswered_cfg_without_none_sends_the_stop(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # NONE's announcement may have been lost: a sensor that ignores two cfgs
    # is taken for one the board keeps STOPPED (a board left calibrating).
    e = discovered([EC, PH])
    sent = _cfgs_until_streaming(e, PH, lost=2, t=1.0)
    assert _stops(sent) == 1
    assert e.health(40.0).calibrations_ended == 1
    assert _left_calibrating_logs(caplog) == [
        (str(PH), False, "2 cfgs unanswered: sending STOP_CALIBRATION")
    ]


def test_with_a_single_cfg_attempt_the_first_unanswered_one_sends_the_stop() -> None:
    settings = EngineSettings(default_sensor=SensorSettings(max_cfg_attempts=1))
    e = discovered([EC, PH], settings)
    sent = _cfgs_until_streaming(e, PH, lost=1, t=1.0)
    assert _stops(sent) == 1


def test_none_and_one_sensor_unanswered_is_absent_hardware_after_a_finished_calibration() -> None:
    # §4.11: after any calibration command, ended or not, a board announces
    # NONE and its absent hardware (a P3 without TSYS01), which never
    # answers. One silent sensor is that; no STOP, and it is optional.
    e = discovered([NONE, EC, TSYS01])
    sent = run(e, [EC], 1.0, 30.0)
    assert _stops(sent) == 0
    assert e.sensor_state(TSYS01) is SensorState.SILENT
    assert e.health(30.0).calibrations_ended == 0


def test_none_and_one_unanswered_cfg_of_a_sensor_that_always_answers_send_the_stop(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # Left calibrating, the board stops every sensor but its target; fitted,
    # a pH chip always answers (absent, the board would not run at all).
    e = discovered([NONE, EC, PH])
    sent = run(e, [EC], 1.0, 12.0)
    stop = next(i for i, r in enumerate(sent) if r.HasField("calibration_type"))
    assert [r.cfg.sensor for r in sent[:stop] if r.HasField("cfg")] == [EC.sensor, PH.sensor]
    assert _stops(sent) == 1
    assert e.health(12.0).calibrations_ended == 1
    assert _left_calibrating_logs(caplog) == [
        (str(PH), True, "NONE announced and a cfg unanswered: sending STOP_CALIBRATION")
    ]


def test_with_none_an_absent_tsys01_beside_a_lost_cfg_sends_the_stop_for_the_other() -> None:
    # The TSYS01 is never the sign; the pH's unanswered cfg is.
    e = discovered([NONE, EC, TSYS01, PH])
    sent = run(e, [EC], 1.0, 8.0)  # cfgs at 1.1, 2.2, 3.3 s; PH's times out at 6.3 s
    stops = [i for i, r in enumerate(sent) if r.HasField("calibration_type")]
    cfgs = [(i, r.cfg.sensor) for i, r in enumerate(sent) if r.HasField("cfg")]
    assert len(stops) == 1
    # TSYS01's timeout (5.2 s) only sends its cfg again.
    before = [c for i, c in cfgs if i < stops[0]]
    assert before == [EC.sensor, TSYS01.sensor, PH.sensor, TSYS01.sensor]


def test_a_board_seen_rebooting_is_not_taken_for_one_left_calibrating() -> None:
    # After a reset every sensor is INITIALIZED (§4.2): no calibration command
    # but ours can have reached it, and an unanswered cfg is only that.
    e, t = _streaming([EC, PH])
    tick = round(t * 1000) + 5000
    e.receive_data(sample(tick, EC), t + 0.05)
    e.receive_data(sample(100, EC), t + 0.1)  # the tick went back: a reset
    sent = run(e, [], t + 0.1, t + 40.0)
    assert _stops(sent) == 0
    assert e.health(t + 40.0).resets == 1


def test_no_stop_is_sent_on_a_board_we_calibrate_ourselves() -> None:
    e, t = _streaming([EC, PH])
    e.calibrate(CalibrationType.Value("START_EC_CALIBRATION"))
    sent = run(e, [EC, PH], t, t + 1.2)
    t += 1.2
    tick = round(t * 1000) + 5000
    e.receive_data(md(tick, NONE) + md(tick, EC) + md(tick, PH), t + 0.3)
    sent += run(e, [], t + 0.3, t + 30.0)
    assert not [r for r in sent if r.calibration_type == CalibrationType.Value("STOP_CALIBRATION")]
    assert e.health(t + 30).calibrations_ended == 0


def test_calibration_over_the_real_timing() -> None:
    # Each step blocks the board about 1 s, then a burst (with NONE) answers
    # it; the target streams at 1 Hz meanwhile (§4.11). No stale alarm, no
    # silence; after STOP every configured rate, C-FLUOR's included, is re-sent
    # and the host streams again with NONE announced.
    settings = EngineSettings(sensors={PH: SensorSettings(sample_rate=4)})
    keys = [EC, PH, FLUOR1]
    e = discovered(keys, settings)
    t = 1.0
    run(e, keys, t, 6.0)
    assert host(e) is HostState.STREAMING
    t = 6.0
    changes: list[Event] = []
    e.calibrate(CalibrationType.Value("START_EC_CALIBRATION"))
    for step in (
        "CLEAR_EC_CALIBRATION",
        "CALIBRATE_EC_DRY",
        "CALIBRATE_EC_LOW",
        "STOP_CALIBRATION",
    ):
        e.calibrate(CalibrationType.Value(step), 0.0 if "CALIBRATE" in step else None)
    blocked_until = -1.0
    stopped = False
    sent: list[SensorRequest] = []
    while t < 30.0:
        t = round(t + 0.1, 1)
        tick = round(t * 1000) + 5000
        if t >= blocked_until:
            if stopped:
                streaming = keys
            elif host(e) is HostState.CALIBRATING:
                streaming = [EC] if round(t * 10) % 10 == 0 else []
            else:
                streaming = keys
            for k in streaming:
                changes += e.receive_data(sample(tick, k), t)
        changes += e.tick(t)
        for r in requests(e):
            sent.append(r)
            if r.HasField("calibration_type"):
                # the 1-s settle delay, then the burst
                blocked_until = t + 1.0
                changes += e.receive_data(
                    md(tick + 1000, NONE) + b"".join(md(tick + 1000, k) for k in keys), t + 1.0
                )
                stopped = r.calibration_type == CalibrationType.Value("STOP_CALIBRATION")
    alarms = [
        c
        for c in changes
        if isinstance(c, SensorStateChanged) and c.new in (SensorState.STALE, SensorState.LOST)
    ]
    assert alarms == []
    assert not of(changes, BoardReset)
    stop = next(
        i
        for i, r in enumerate(sent)
        if r.calibration_type == CalibrationType.Value("STOP_CALIBRATION")
    )
    after = [r.cfg for r in sent[stop + 1 :] if r.HasField("cfg")]
    assert sorted((c.sensor, c.sample_freq) for c in after) == sorted(
        [(EC.sensor, 10.0), (PH.sensor, 4.0), (FLUOR1.sensor, 10.0)]
    )
    assert host(e) is HostState.STREAMING
    assert e.health(t).none_announcements >= 5


def test_a_delayed_frame_with_an_older_tick_counts_no_loss() -> None:
    # A frame delayed on the line arrives after a newer one: its tick is a
    # little older (not a reset, §6.2 #10), and must not read as a 2**32 ms gap.
    e = discovered([EC])
    e.tick(1.2)
    requests(e)
    ticks = [2000 + 100 * i for i in range(30)]
    ticks[10], ticks[11] = ticks[11], ticks[10]  # one late frame
    ticks.insert(20, ticks[20])  # one duplicate
    for i, tick in enumerate(ticks):
        e.receive_data(sample(tick, EC), 2.0 + 0.1 * i)
    (h,) = e.health(5.0).sensors
    # The late one looks lost when the next arrives, and nothing more.
    assert h.samples_lost == 1
    assert h.achieved_rate == pytest.approx(10.0, rel=0.05)
    assert not e.health(5.0).resets


# ----------------------------------------------------------------------------- the settings it adds


def test_required_and_discovery_retries_settings_and_their_toml_keys() -> None:
    from jaiabot_sensors.config import ConfigError, parse_config

    # The AML is optional unless its own table says otherwise; every other sensor required.
    default = EngineSettings()
    assert not default.for_sensor(AML).required
    assert default.for_sensor(EC).required
    config = parse_config("[sensor_defaults]\nrequired = true\n")
    assert not config.engine.for_sensor(AML).required
    config = parse_config(
        "[sensors.AML__SENSOR]\nrequired = true\n[sensors.TSYS01__SENSOR]\nrequired = false\n"
    )
    assert config.engine.for_sensor(AML).required
    assert not config.engine.for_sensor(TSYS01).required
    assert parse_config("[link]\ndiscovery_retries = 0\n").engine.discovery_retries == 0
    for bad in ("-1", "11", "true"):
        with pytest.raises(ConfigError, match=r"link\.discovery_retries"):
            parse_config(f"[link]\ndiscovery_retries = {bad}\n")
    with pytest.raises(ConfigError, match="required"):
        parse_config('[sensors.AML__SENSOR]\nrequired = "no"\n')
    with pytest.raises(TypeError, match="required"):
        SensorSettings(required=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="discovery_retries"):
        EngineSettings(discovery_retries=-1)


def test_a_reset_and_the_port_opening_restart_the_tick_series() -> None:
    e = Engine()
    opened = e.connection_made(0.0)
    assert [restarts_ticks(ev) for ev in opened if isinstance(ev, HostStateChanged)] == [True]
    reset = BoardReset(1.0, ResetCause.TICK_BACKWARDS, 5000, 100)
    assert restarts_ticks(reset)
    later = HostStateChanged(2.0, HostState.DISCOVERY, HostState.CONFIGURING, "announced")
    assert not restarts_ticks(later)
    assert not restarts_ticks(HostStateChanged(3.0, HostState.CONFIGURING, HostState.IDLE, "lost"))


def test_the_health_json_is_each_count_under_its_own_key() -> None:
    """EngineHealth.to_json / SensorHealth.to_json (specs/json.md §6), every
    field a distinct value so that a key given the wrong field shows."""
    from jaiabot_sensors.engine import EngineHealth, SensorHealth

    sensor = SensorHealth(
        key=SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2),
        state=SensorState.STREAMING,
        enabled=True,
        configured_rate=4.0,
        expected_rate=5.0,
        achieved_rate=3.9,
        last_sample_age=0.25,
        samples=11,
        samples_lost=12,
        cfgs_sent=13,
        init_failed=False,
        firmware_version=14,
        calibration_confirmation=15,
        required=False,
        longest_gap=1.75,
    )
    health = EngineHealth(
        now=100.0,
        host_state=HostState.CALIBRATING,
        state_age=1.23456,
        connected=True,
        board_version=5,
        frames_ok=21,
        frames_recovered=22,
        frame_errors={"crc_mismatch": 23},
        message_errors={"decode": 24},
        bytes_in=25,
        bytes_dropped=26,
        last_frame_age=0.5,
        resets=27,
        connections=28,
        requests_sent=29,
        commands_queued=30,
        unannounced_samples=31,
        disabled_samples=32,
        unknown_sensors=33,
        sensors=(sensor,),
        none_announcements=34,
        unknown_fields={"19": 35},
        calibrations_ended=36,
        uncatalogued_payloads={"tsys01": 37},
    )
    assert health.to_json() == {
        "host_state": "calibrating",
        "state_age": 1.235,
        "board_version": 5,
        "frames_ok": 21,
        "frame_errors": {"crc_mismatch": 23},
        "message_errors": {"decode": 24},
        "resets": 27,
        "none_announcements": 34,
        "unknown_fields": {"19": 35},
        "uncatalogued_payloads": {"tsys01": 37},
        "calibrations_ended": 36,
        "sensors": [
            {
                "sensor": "TURNER__C_FLUOR",
                "instance": 2,
                "state": "streaming",
                "configured_rate": 4.0,
                "achieved_rate": 3.9,
                "last_sample_age": 0.25,
                "samples": 11,
                "samples_lost": 12,
                "required": False,
                "longest_gap": 1.75,
            }
        ],
    }
