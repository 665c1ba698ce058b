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
    ResetCause,
    Sample,
    SensorAnnounced,
    SensorState,
    UnknownSensor,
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
    t = 1.0
    while t < 120:
        t = round(t + 0.1, 1)
        e.tick(t)
        if requests(e):
            sent_at.append(t)
        if e.sensor_state(EC) is SensorState.FAILED:
            break
    assert e.sensor_state(EC) is SensorState.FAILED
    gaps = [round(b - a) for a, b in itertools.pairwise(sent_at)]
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
