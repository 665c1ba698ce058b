"""The engine against the simulated firmware, in memory: each behaviour of the issue."""

from __future__ import annotations

import itertools

import pytest

from jaiabot_sensors.dryrun import rate_bounds
from jaiabot_sensors.engine import BOOTLOADER_CONFIRMATION, Engine
from jaiabot_sensors.events import (
    BoardReset,
    CommandSent,
    HostState,
    Sample,
    SensorAnnounced,
    SensorState,
    SensorStateChanged,
)
from jaiabot_sensors.messages import CalibrationType, Sensor, SensorData, SensorRequest
from jaiabot_sensors.processing import Processor
from jaiabot_sensors.settings import (
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
    SensorSettings,
)
from jaiabot_sensors.sim import FaultConfig, McuState, SimConfig, SimulatedBoard
from jaiabot_sensors.sim.pair import LinkPair
from jaiabot_sensors.wire import Frame, FrameDecoder, decode_sensor_data, encode_request

EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
BAR30 = SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30"))
PH = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH"))
DO = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO"))
FLUOR1 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 1)
FLUOR2 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2)


def make(
    config: SimConfig | None = None,
    faults: FaultConfig | None = None,
    settings: EngineSettings | None = None,
) -> LinkPair:
    board = SimulatedBoard(config or SimConfig(), faults or FaultConfig())
    pair = LinkPair(Engine(settings), board)
    pair.connect()
    return pair


def streaming(pair: LinkPair) -> bool:
    return pair.engine.host_state is HostState.STREAMING


def active_keys(pair: LinkPair) -> list[SensorKey]:
    cfg = pair.board.config
    return [
        k
        for k in cfg.fitted
        if k.sensor not in cfg.failed and pair.engine.settings.for_sensor(k).enabled
    ]


def assert_converged(pair: LinkPair) -> None:
    """Every fitted, healthy, enabled sensor streams at its configured rate, on both sides."""
    assert streaming(pair)
    for key in active_keys(pair):
        wanted = pair.engine.settings.for_sensor(key)
        assert pair.engine.sensor_state(key) is SensorState.STREAMING, key
        assert pair.board.sensor_states[key] is McuState.REQUESTED, key
        assert pair.board.periods_ms[key] == wanted.period_ms, key
    assert pair.board.stats.collisions == 0
    assert pair.board.stats.queue_overflows == 0


def pacing_ok(pair: LinkPair) -> bool:
    sent = pair.sent_at
    return all(
        b - a >= pair.engine.settings.min_send_interval - 1e-9 for a, b in itertools.pairwise(sent)
    )


# The faithful board (§4.11) streams six sensors at ≈ 6.9 Hz on P2; the
# expectation of 10 Hz ± 15 % is the host side's to revise (issue 8).


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_every_sensor_streams_at_its_rate(profile: str) -> None:
    pair = make(SimConfig(profile=profile))  # type: ignore[arg-type]
    assert pair.run_until(streaming, timeout=20)
    n = len(active_keys(pair))
    # pacing-bound: the metadata answer, then one cfg per 1.1 s
    assert pair.now < 1.1 * (n + 1) + 1.0
    pair.run(10)
    assert_converged(pair)
    assert pacing_ok(pair)
    # A P2 board sends with a blocking write plus 10 ms per frame: six streams
    # at 10 Hz saturate its main loop and it falls behind (§4.3, §4.11). The
    # rate is what the firmware's loop can deliver, never more than asked, and
    # a slower board is not a lossy one (issue 9.3).
    h = pair.engine.health(pair.now)
    streams = [(s.key.sensor, s.expected_rate) for s in h.sensors if s.enabled]
    for s in h.sensors:
        if s.enabled:
            bounds = rate_bounds(h.board_version, 10.0, streams)
            assert s.achieved_rate is not None
            assert bounds.low * 0.9 <= s.achieved_rate <= 10.0 * 1.02, s.key
            assert s.samples_lost <= 1, s.key
    sizes = [e.size for e in pair.events if isinstance(e, CommandSent)]
    assert max(sizes) < 128


def test_configured_rate_and_fluorometer_coefficients_reach_the_board() -> None:
    settings = EngineSettings(
        sensors={
            EC: SensorSettings(sample_rate=3),
            FLUOR2: SensorSettings(
                enabled=True,
                fluorometer=FluorometerCoefficients(offset=0.25, coefficient=2.5, serial_number=7),
            ),
        }
    )
    pair = make(SimConfig(profile="p3"), settings=settings)
    assert pair.run_until(streaming, timeout=20)
    pair.run(5)
    assert_converged(pair)
    assert pair.board.periods_ms[EC] == 333  # int(1000 / 3)
    fl = pair.board.fluorometer[FLUOR2]
    assert (fl.offset, fl.coefficient, fl.serial_number) == (0.25, 2.5, 7)
    h = pair.engine.health(pair.now)
    (ec,) = [s for s in h.sensors if s.key == EC]
    # 3 Hz asked is a 333 ms period; the board's loop (Bar30 reads block it for
    # 40 ms, §4.3, §4.11) makes it a little slower, never faster (§4.12).
    streams = [(s.key.sensor, s.expected_rate) for s in h.sensors if s.enabled]
    bounds = rate_bounds(h.board_version, 3.0, streams)
    assert ec.achieved_rate is not None
    assert bounds.low * 0.9 <= ec.achieved_rate <= 3.0 * 1.001
    assert ec.samples_lost == 0


def test_init_failed_sensor_is_reported_and_not_configured() -> None:
    pair = make(SimConfig(profile="p3", failed=frozenset({BAR30.sensor})))
    assert pair.run_until(streaming, timeout=20)
    pair.run(5)
    assert pair.engine.sensor_state(BAR30) is SensorState.FAILED
    assert pair.board.sensor_states[BAR30] is McuState.FAILED  # never sent a cfg
    (bar,) = [s for s in pair.engine.health(pair.now).sensors if s.key == BAR30]
    assert bar.init_failed
    assert bar.cfgs_sent == 0
    assert_converged(pair)


def test_reset_is_detected_and_every_cfg_resent() -> None:
    pair = make(
        SimConfig(profile="p3"),
        settings=EngineSettings(sensors={EC: SensorSettings(sample_rate=5)}),
    )
    assert pair.run_until(streaming, timeout=20)
    pair.run(3)
    pair.reset_board()
    t0 = pair.now
    n0 = len(pair.events)
    assert pair.run_until(
        lambda p: any(isinstance(e, BoardReset) for e in p.events[n0:]) and streaming(p), timeout=30
    )
    recovery = pair.now - t0
    assert recovery < 1.5 + 1.1 * (len(active_keys(pair)) + 1)
    pair.run(3)
    assert_converged(pair)  # EC back at 5 Hz, not the board's default


def test_tick_wrap_is_not_a_reset() -> None:
    pair = make(SimConfig(profile="p3", boot_tick_ms=2**32 - 15_000))
    assert pair.run_until(streaming, timeout=20)
    pair.run(20)  # the tick wraps about 6 s after streaming starts
    assert not [e for e in pair.events if isinstance(e, BoardReset)]
    assert_converged(pair)
    ticks = [e.mcu_time_ms for e in pair.events if isinstance(e, Sample)]
    assert min(ticks) < 10_000 < 2**32 - 20_000 < max(ticks)


def test_unplug_and_replug_resume_streaming() -> None:
    pair = make()
    assert pair.run_until(streaming, timeout=20)
    pair.disconnect()
    assert pair.engine.host_state is HostState.IDLE
    assert all(pair.engine.sensor_state(k) is SensorState.LOST for k in active_keys(pair))
    pair.run(3)
    pair.connect()
    assert pair.run_until(streaming, timeout=20)
    pair.run(3)
    assert_converged(pair)
    assert pair.engine.sensor_state(FLUOR2) is SensorState.DISABLED  # not LOST


def test_silent_board_is_rediscovered() -> None:
    pair = make()
    assert pair.run_until(streaming, timeout=20)
    pair.silence_board(8.0)
    pair.run(8.0)
    assert any(getattr(e, "new", None) is HostState.DISCOVERY for e in pair.events), (
        "silence did not lead back to discovery"
    )
    assert pair.run_until(streaming, timeout=30)
    pair.run(3)
    assert_converged(pair)


def test_faults_on_the_line_are_survived() -> None:
    faults = FaultConfig(corrupt=0.02, drop=0.01, duplicate=0.01, delay=0.01, garbage_text=0.01)
    pair = make(SimConfig(profile="p3", seed=3), faults)
    assert pair.run_until(streaming, timeout=60)
    pair.run(30)
    h = pair.engine.health(pair.now)
    assert h.frame_errors_total > 0  # the faults happened and were counted
    assert h.frames_recovered > 0  # frames behind the queue-full text were kept
    assert pair.run_until(streaming, timeout=30)
    pair.run(2)
    assert_converged(pair)
    assert pacing_ok(pair)


def test_calibration_stops_others_then_restores_configured_rates() -> None:
    settings = EngineSettings(sensors={PH: SensorSettings(sample_rate=4)})
    pair = make(SimConfig(profile="p3"), settings=settings)
    assert pair.run_until(streaming, timeout=20)
    pair.run(2)
    pair.engine.calibrate(CalibrationType.Value("START_EC_CALIBRATION"))
    assert pair.run_until(lambda p: p.engine.host_state is HostState.CALIBRATING, timeout=3)
    pair.run(3)
    assert pair.board.sensor_states[PH] is McuState.STOPPED
    assert pair.engine.sensor_state(PH) is SensorState.STOPPED
    assert pair.engine.sensor_state(EC) is SensorState.STREAMING  # at 1 Hz, not stale
    n0 = len(pair.events)
    pair.engine.calibrate(CalibrationType.Value("CALIBRATE_EC_DRY"), 0.0)
    pair.run(4)
    answers = [e for e in pair.events[n0:] if isinstance(e, SensorAnnounced) and e.info.key == EC]
    assert answers
    assert answers[-1].repeated
    assert (
        answers[-1].info.calibration_confirmation == pair.board.calibration_confirmation[EC.sensor]
    )
    assert not [e for e in pair.events[n0:] if isinstance(e, BoardReset)]
    pair.engine.calibrate(CalibrationType.Value("STOP_CALIBRATION"))
    assert pair.run_until(streaming, timeout=20)
    pair.run(3)
    assert_converged(pair)  # PH at 4 Hz again, every other sensor at its rate
    assert pair.board.periods_ms[PH] == 250
    # P3's STOP keeps each C-FLUOR instance's own rate (§4.12): the disabled
    # second fluorometer was never configured, so it stays silent, while every
    # other entry (NONE included) is set to 10 Hz; NONE is never configured.
    assert pair.board.periods_ms[FLUOR2] is None
    h = pair.engine.health(pair.now)
    assert h.disabled_samples == 0
    assert h.none_announcements > 0
    assert pair.engine.sensor_state(SensorKey(Sensor.Value("NONE"))) is None


def test_bootloader_then_silence_for_good() -> None:
    pair = make()
    assert pair.run_until(streaming, timeout=20)
    pair.engine.enter_bootloader(BOOTLOADER_CONFIRMATION)
    pair.run(2)
    assert pair.board.stats.in_bootloader
    assert pair.engine.host_state is HostState.BOOTLOADER
    before = pair.bytes_to_board
    pair.run(30)
    assert pair.bytes_to_board == before


@pytest.mark.parametrize("profile", ["p2", "p3"])
def test_board_left_calibrating_by_an_earlier_session_is_recovered(profile: str) -> None:
    # An earlier session sent START_EC_CALIBRATION and was killed (issue 9.1):
    # EC streams at 1 Hz, every other sensor is STOPPED and ignores cfgs.
    board = SimulatedBoard(SimConfig(profile=profile))  # type: ignore[arg-type]
    start = SensorRequest(time=1, calibration_type="START_EC_CALIBRATION")
    board.receive_data(encode_request(start), 0.5)
    board.data_to_send(3.0)  # the burst that answered it went to nobody
    assert board.sensor_states[PH] is McuState.STOPPED
    pair = LinkPair(Engine(), board, start=3.0)
    pair.connect()
    assert pair.run_until(streaming, timeout=40)
    pair.run(5)
    assert_converged(pair)
    h = pair.engine.health(pair.now)
    assert h.calibrations_ended == 1
    stops = [e for e in pair.events if isinstance(e, CommandSent) and "STOP_CALIBRATION" in e.what]
    assert len(stops) == 1


def test_a_finished_calibration_and_an_absent_tsys01_send_no_stop() -> None:
    # §4.11/§4.12: after START and STOP a P3 board without its TSYS01 announces
    # NONE and the TSYS01, which never answers. That is not a board left
    # calibrating: no STOP, every fitted sensor streams, the TSYS01 is SILENT.
    tsys01 = SensorKey(Sensor.Value("TSYS01__SENSOR"))
    fitted = tuple(k for k in SimConfig().fitted if k != tsys01)
    board = SimulatedBoard(SimConfig(sensors=fitted))
    start = SensorRequest(time=1, calibration_type="START_EC_CALIBRATION")
    stop = SensorRequest(time=2, calibration_type="STOP_CALIBRATION")
    board.receive_data(encode_request(start), 0.5)
    board.receive_data(encode_request(stop), 1.8)
    board.data_to_send(4.0)  # their bursts went to nobody
    pair = LinkPair(Engine(), board, start=4.0)
    pair.connect()
    assert pair.run_until(streaming, timeout=40)
    pair.run(10)
    assert pair.engine.sensor_state(tsys01) is SensorState.SILENT
    assert pair.engine.health(pair.now).calibrations_ended == 0
    assert not [e for e in pair.events if isinstance(e, CommandSent) and "STOP" in e.what]


def test_the_flat_line_of_a_p2_board_counts_its_delivered_rate() -> None:
    # P2 streams below the asked rate (§4.11; here six sensors, the AML too,
    # at 6.9 Hz each). A stuck EC (constant values) is SUSPECT after the
    # configured 10 s of flat line counted in the delivered spacing: 68
    # samples, not the 100 of the asked 10 Hz (14.5 s).
    pair = LinkPair(Engine(), SimulatedBoard(SimConfig(profile="p2", constant_values=True)))
    processor = Processor()
    ec = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
    pair.connect()
    ticks: list[int] = []
    suspect_at = None
    while suspect_at is None and pair.now < 60:
        for event in pair.run(0.5):
            if isinstance(event, Sample) and event.key == ec:
                qc = processor.process(event, pair.now).qc
                assert qc is not None
                ticks.append(event.mcu_time_ms)
                if qc["conductivity_raw"]["flat_line_test"] == 3 and suspect_at is None:
                    suspect_at = len(ticks) - 1
    assert suspect_at is not None
    steps = [b - a for a, b in itertools.pairwise(ticks[: suspect_at + 1])]
    median_ms = sorted(steps[-16:])[7:9]
    assert median_ms == [145, 145]  # six sensors streaming: 6.9 Hz, not 10
    assert suspect_at == 68  # int(10 s / 0.145 s): 100 at the asked 10 Hz


AML = SensorKey(Sensor.Value("AML__SENSOR"))


class _LosesOneAnnouncement:
    """The board, with the first metadata frame of ``key`` lost on the line.

    ``corrupt``: its bytes arrive damaged (a CRC error the host can see);
    otherwise the frame vanishes without a trace.
    """

    def __init__(self, board: SimulatedBoard, key: SensorKey, *, corrupt: bool) -> None:
        self._board = board
        self._key = key
        self._corrupt = corrupt
        self._pending = b""
        self.lost = False

    def __getattr__(self, name: str) -> object:
        return getattr(self._board, name)

    def data_to_send(self, now: float) -> bytes:
        data = self._pending + self._board.data_to_send(now)
        if self.lost:
            return data
        *frames, self._pending = data.split(b"\x00")
        out = []
        for frame in frames:
            decoded = [i for i in FrameDecoder().feed(frame + b"\x00") if isinstance(i, Frame)]
            msg = decode_sensor_data(decoded[0].payload) if decoded else None
            if (
                not self.lost
                and isinstance(msg, SensorData)
                and msg.WhichOneof("data") == "metadata"
                and SensorKey(msg.metadata.sensor, msg.metadata.instance) == self._key
            ):
                self.lost = True
                if not self._corrupt:
                    continue
                damaged = frame[:3] + bytes([frame[3] ^ 0x55 or 1]) + frame[4:]
                out.append(damaged + b"\x00")
                continue
            out.append(frame + b"\x00")
        return b"".join(out)


@pytest.mark.parametrize(
    ("corrupt", "settings"),
    [
        (True, EngineSettings()),  # a CRC error during the burst
        (False, EngineSettings(sensors={AML: SensorSettings()})),  # configured, not heard
    ],
    ids=["corrupted", "configured"],
)
def test_a_lost_announcement_is_recovered_within_seconds(
    corrupt: bool, settings: EngineSettings
) -> None:
    # With 5 % corrupted frames the AML's metadata frame was lost and AML
    # streamed only after the 60 s metadata refresh (issue 9.4).
    # The host opens the port 0.6 s after the board's request slot, so the
    # burst ends discovery before a second request of the discovery backoff
    # would leave: only noticing the loss brings the AML back.
    sim = SimulatedBoard(SimConfig(profile="p3"), now=0.0)
    board = _LosesOneAnnouncement(sim, AML, corrupt=corrupt)
    pair = LinkPair(Engine(settings), board, start=0.6)  # type: ignore[arg-type]
    pair.connect()
    assert pair.run_until(lambda p: p.engine.sensor_state(AML) is not None, timeout=10.0)
    assert board.lost
    assert pair.now < 0.6 + 10.0
    # then configured like any other, paced: the pacing bound of eight sensors
    assert pair.run_until(streaming, timeout=20)
    assert pair.engine.sensor_state(AML) is SensorState.STREAMING
    assert pair.now < 0.6 + 1.1 * 10
    # The repeat's burst brought a sensor the first lacked: one more repeat
    # (more may have been lost), and no more than discovery_retries.
    pair.run(10.0)
    asked = [e for e in pair.events if isinstance(e, CommandSent) and e.what == "request_metadata"]
    assert len(asked) == 1 + pair.engine.settings.discovery_retries


def test_p3_board_without_an_aml_streams_and_stops_asking() -> None:
    # The board announces the AML whether a probe is fitted or not (§4.12).
    pair = make(SimConfig(profile="p3", disconnected=frozenset({AML})))
    assert pair.run_until(streaming, timeout=20)
    pair.run(120)
    assert streaming(pair)
    assert pair.engine.sensor_state(AML) is SensorState.SILENT
    cfgs = [e for e in pair.events if isinstance(e, CommandSent) and e.what.startswith("cfg AML")]
    assert len(cfgs) == pair.engine.settings.for_sensor(AML).max_cfg_attempts


# ----------------------------------------------------------------------------- host pauses, gaps


def _changes(pair: LinkPair, since: int) -> list[object]:
    return [
        e
        for e in pair.events[since:]
        if isinstance(e, BoardReset | SensorStateChanged)
        or (isinstance(e, CommandSent) and e.what.startswith("cfg"))
    ]


def test_a_paused_host_is_no_board_reset_and_reconfigures_nothing() -> None:
    # A SIGSTOP of the host for 5 s: the board streams on, its frames wait in
    # the host's buffer and are read late, in one go. Nothing about the board
    # changed: no reset, no state change, no cfg, nothing lost.
    pair = make()
    assert pair.run_until(streaming, timeout=20)
    pair.run(3)
    n0 = len(pair.events)
    read = pair.pause_host(5.0)
    assert sum(isinstance(e, Sample) for e in read) > 5 * 9 * len(active_keys(pair))
    pair.run(3)
    assert _changes(pair, n0) == []
    h = pair.engine.health(pair.now)
    assert h.resets == 0
    assert [s.samples_lost for s in h.sensors] == [0] * len(h.sensors)
    assert_converged(pair)


def test_a_backlog_read_in_pieces_after_a_pause_is_no_board_reset() -> None:
    # A tty hands over 4 kB a read: after the pause the backlog comes in
    # several reads close together, the later ones as old as the first. The
    # host's gap counts from its last read that left nothing behind.
    pair = make()
    assert pair.run_until(streaming, timeout=20)
    pair.run(3)
    n0 = len(pair.events)
    read = pair.pause_host(5.0, read_size=4095)
    assert sum(isinstance(e, Sample) for e in read) > 5 * 9 * len(active_keys(pair))
    assert pair.bytes_to_host > 3 * 4095  # several reads
    pair.run(3)
    assert _changes(pair, n0) == []
    assert pair.engine.health(pair.now).resets == 0


def test_a_pause_while_the_board_answers_a_request_is_no_unsolicited_metadata() -> None:
    # The answer to a metadata request comes during the pause and is read
    # more than solicit_window (4 s) after the request left: still its answer.
    pair = make()
    assert pair.run_until(streaming, timeout=20)
    pair.run(3)
    pair.engine.request_metadata()
    n0 = len(pair.events)
    assert pair.run_until(
        lambda p: any(isinstance(e, CommandSent) for e in p.events[n0:]), timeout=3
    )
    read = pair.pause_host(5.0)
    assert any(isinstance(e, SensorAnnounced) for e in read)
    pair.run(3)
    assert _changes(pair, n0) == []
    assert pair.engine.health(pair.now).resets == 0


def _lost(pair: LinkPair) -> dict[SensorKey, tuple[int, float | None]]:
    h = pair.engine.health(pair.now)
    return {s.key: (s.samples_lost, s.longest_gap) for s in h.sensors if s.key in active_keys(pair)}


def _host_gaps(pair: LinkPair, since: int) -> dict[SensorKey, float]:
    times: dict[SensorKey, list[float]] = {}
    for e in pair.events[since:]:
        if isinstance(e, Sample):
            times.setdefault(e.key, []).append(e.now)
    return {k: max(b - a for a, b in itertools.pairwise(t)) for k, t in times.items()}


def test_an_unplug_counts_the_samples_it_cost_from_the_board_ticks() -> None:
    # The board streams on while the port is away (3 s): what the host got plus
    # what it counts lost is what the board sent, and longest_gap is the gap.
    pair = make()
    assert pair.run_until(streaming, timeout=20)
    pair.run(3)
    sent0 = dict(pair.board.stats.samples_sent)
    got0 = {k: s.samples for k, s in ((s.key, s) for s in pair.engine.health(pair.now).sensors)}
    pair.disconnect()
    pair.run(3)
    pair.connect()
    assert pair.run_until(streaming, timeout=20)
    pair.run(2)
    h = {s.key: s for s in pair.engine.health(pair.now).sensors}
    for key in active_keys(pair):
        sent = pair.board.stats.samples_sent[key] - sent0[key]
        got = h[key].samples - got0[key]
        # (a frame may still be on the line; the delivered period varies by a few ms)
        assert abs(sent - (got + h[key].samples_lost)) <= 2, key
        assert h[key].samples_lost > 25, key
        gap = h[key].longest_gap
        assert gap is not None, key
        assert gap > 3.0, key


def test_a_reset_counts_the_samples_it_cost_from_the_host_clock() -> None:
    # After a reset the tick starts again and the board sends nothing until
    # each cfg is re-sent: the gap is taken from the host's clock, at the rate
    # the sensor delivered before.
    pair = make()
    assert pair.run_until(streaming, timeout=20)
    pair.run(3)
    n0 = len(pair.events)
    pair.reset_board()
    assert pair.run_until(
        lambda p: any(isinstance(e, BoardReset) for e in p.events[n0:]) and streaming(p), timeout=30
    )
    pair.run(2)
    gaps = _host_gaps(pair, n0 - 200)
    lost = _lost(pair)
    for key in active_keys(pair):
        n, longest = lost[key]
        assert longest is not None, key
        assert longest == pytest.approx(gaps[key], abs=0.01), key
        # at the ~9.9 Hz the P3 board delivers (§4.12)
        assert n == pytest.approx(gaps[key] / 0.101 - 1, abs=2), key
        assert n > 5, key


def test_data_on_an_unknown_tag_is_no_board_left_calibrating() -> None:
    # A freshly booted board whose TSYS01 payload comes under a tag this host
    # does not know: the TSYS01's cfgs look unanswered, but the board streams
    # (§4.12). No STOP_CALIBRATION: every other sensor keeps its rate.
    tsys01 = SensorKey(Sensor.Value("TSYS01__SENSOR"))
    pair = make(SimConfig(profile="p3", tsys01_tag=19))
    pair.run(40)
    h = pair.engine.health(pair.now)
    assert h.unknown_fields.get("19", 0) > 100
    assert h.calibrations_ended == 0
    assert not [e for e in pair.events if isinstance(e, CommandSent) and "STOP" in e.what]
    for key in active_keys(pair):
        if key != tsys01:
            assert pair.engine.sensor_state(key) is SensorState.STREAMING, key
