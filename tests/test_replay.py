"""Replay gives the live run's events back, exactly, and notices when it cannot.

The sans-I/O tests drive an engine against the simulated board with the
runtime's recording discipline (:class:`RecordedSession`: every engine input
recorded, in the engine's order, with the ``now`` it was given; every output
recorded as ``tx``), which is what ``specs/capture.md`` asks of the runtime.
The pty test records a real :class:`SensorLink` over a pseudo-terminal.
"""

from __future__ import annotations

import dataclasses
import json
import struct
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaiabot_sensors import catalog
from jaiabot_sensors.capture import (
    CaptureWriter,
    Record,
    RecordKind,
    capture_files,
    encode_call,
    encode_engine_config,
    read_capture,
)
from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import (
    BoardReset,
    CommandSent,
    Event,
    FrameRejected,
    HostState,
    HostStateChanged,
    Sample,
    SensorAnnounced,
)
from jaiabot_sensors.messages import CalibrationType
from jaiabot_sensors.processing import ProcessingSettings, Processor, Reading
from jaiabot_sensors.replay import CaptureReplay, ReplayDivergence, Replayer, replay
from jaiabot_sensors.settings import EngineSettings, SensorKey, SensorSettings
from jaiabot_sensors.sim import FaultConfig, SimConfig, SimulatedBoard

#: The runtime's read timeout: with nothing read for this long it ticks the engine.
READ_TIMEOUT = 0.1
WALL0 = 1_765_432_100.123
TSYS01 = SensorKey(catalog.TSYS01.sensor)
ALL_FAULTS = FaultConfig(corrupt=0.05, drop=0.03, duplicate=0.05, delay=0.05, garbage_text=0.05)
#: Quicker than the defaults so that a short session sees recovery.
SETTINGS = EngineSettings(silence_timeout=2.0, metadata_refresh_interval=7.0)


class RecordedSession:
    """An engine against a simulated board, recorded as the runtime must record."""

    def __init__(
        self,
        board: SimulatedBoard,
        recorder: CaptureWriter,
        *,
        settings: EngineSettings = SETTINGS,
        start: float = 81_234.5678,
        epoch_offset: float = WALL0 - 81_234.5678,
        record_engine: bool = True,
    ) -> None:
        self.board = board
        self.rec = recorder
        self.engine = Engine(settings, epoch_offset=epoch_offset)
        self.now = start
        self.connected = False
        self.live: list[Event] = []
        self._last_input = start
        if record_engine:
            recorder.record(
                "engine",
                start,
                self.wall(),
                encode_engine_config(settings, epoch_offset=epoch_offset),
            )

    def wall(self) -> float:
        # Not a whole offset from ``now``: the two clocks are read separately.
        return WALL0 + (self.now - 81_234.5678) * 1.000_000_3

    def _input(self, kind: str, data: bytes = b"") -> None:
        now, wall = self.now, self.wall()
        self.rec.record(kind, now, wall, data)
        if kind == "open":
            events = self.engine.connection_made(now)
        elif kind == "rx":
            events = self.engine.receive_data(data, now)
        elif kind == "tick":
            events = self.engine.tick(now)
        else:
            events = self.engine.connection_lost(now)
        out = self.engine.data_to_send()
        if out:
            self.rec.record("tx", now, wall, out)
            if self.connected:
                self.board.receive_data(out, now)
        self.live += events
        self._last_input = now

    def open(self) -> None:
        self.connected = True
        self.board.data_to_send(self.now)  # what the board sent while unplugged is lost
        self._input("open")

    def close(self) -> None:
        self.connected = False
        self._input("close")

    def call(self, method: str, *args: int | float | str | None) -> None:
        getattr(self.engine, method)(*args)
        self.rec.record("call", self.now, self.wall(), encode_call(method, *args))

    def run(self, duration: float) -> None:
        end = self.now + duration
        while self.now < end:
            timeout = self._last_input + READ_TIMEOUT if self.connected else end
            wake = min(self.board.next_deadline(), timeout, end)
            self.now = max(wake, self.now + 1e-4)
            data = self.board.data_to_send(self.now)
            if not self.connected:
                continue
            if data:
                self._input("rx", data)
            elif self.now - self._last_input >= READ_TIMEOUT:
                self._input("tick")


def records_of(path: Path) -> Iterator[Record]:
    for file in capture_files(path):
        reader = read_capture(file)
        yield from reader
        assert reader.truncated is None


def faulty_session(
    path: Path, *, seed: int = 3, faults: FaultConfig = ALL_FAULTS, **writer: Any
) -> RecordedSession:
    """Discovery, streaming, a board reset, an unplug, a calibration, all with faults."""
    board = SimulatedBoard(SimConfig(profile="p3", seed=seed), faults, now=81_234.5678 - 3.21)
    with CaptureWriter(path, **writer) as rec:
        s = RecordedSession(board, rec)
        s.open()
        s.run(9.0)
        board.reset(s.now)
        s.run(7.0)
        s.close()
        board.reset(s.now)
        s.run(0.7)
        s.open()
        s.run(9.0)
        if s.engine.board_version is not None and s.engine.host_state is not HostState.IDLE:
            s.call("calibrate", CalibrationType.Value("START_EC_CALIBRATION"))
            s.run(3.0)
            s.call("calibrate", CalibrationType.Value("STOP_CALIBRATION"), None)
            s.run(6.0)
        s.close()
    return s


def test_replay_of_a_faulty_session_gives_the_live_events(tmp_path: Path) -> None:
    path = tmp_path / "s.capture"
    s = faulty_session(path)
    kinds = {type(e) for e in s.live}
    # The session saw what it was meant to: faults, a reset, a second connection, data.
    assert {Sample, FrameRejected, BoardReset, CommandSent, HostStateChanged} <= kinds
    assert (
        sum(1 for e in s.live if isinstance(e, HostStateChanged) and e.new is HostState.IDLE) == 2
    )
    replayer = Replayer(strict=True)
    replayed = [e for r in records_of(path) for e in replayer.feed(r)]
    assert replayed == s.live
    summary = replayer.finish()
    assert summary.ok
    assert summary.tx_exact
    assert not summary.partial
    assert summary.tx_checked == sum(1 for e in s.live if isinstance(e, CommandSent))
    assert summary.events == len(s.live)


_RATE = st.sampled_from([0.0, 0.1])
FAULT_MIXES = st.builds(
    FaultConfig, corrupt=_RATE, drop=_RATE, duplicate=_RATE, delay=_RATE, garbage_text=_RATE
)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**16), faults=FAULT_MIXES)
def test_replay_is_exact_for_any_fault_mix(
    tmp_path_factory: pytest.TempPathFactory, seed: int, faults: FaultConfig
) -> None:
    path = tmp_path_factory.mktemp("mix") / "s.capture"
    s = faulty_session(path, seed=seed, faults=faults)
    assert list(replay(records_of(path))) == s.live


def test_a_rotated_capture_replays_exactly_across_its_files(tmp_path: Path) -> None:
    path = tmp_path / "s.capture"
    s = faulty_session(path, max_bytes=8192, backups=1000)
    files = capture_files(path)
    assert len(files) > 3
    assert list(replay(records_of(path))) == s.live


def test_a_file_whose_predecessors_are_gone_replays_partially(tmp_path: Path) -> None:
    path = tmp_path / "s.capture"
    faulty_session(path, max_bytes=8192, backups=2)
    files = capture_files(path)
    assert len(files) == 3
    first = list(read_capture(files[0]))
    assert [r.kind for r in first[:2]] == [RecordKind.ENGINE, RecordKind.RESUME]
    replayer = Replayer(strict=True)
    events = [e for r in records_of(path) for e in replayer.feed(r)]
    summary = replayer.finish()
    assert summary.partial
    assert summary.ok
    assert any(isinstance(e, Sample) for e in events)


def _rewrite(src: Path, dst: Path, change: dict[int, Record | None]) -> None:
    with CaptureWriter(dst) as w:
        for i, r in enumerate(read_capture(src)):
            new = change.get(i, r)
            if new is not None:
                w.record(new.kind, new.now, new.wall, new.data)


@pytest.fixture(scope="module")
def session_capture(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Event]]:
    path = tmp_path_factory.mktemp("ref") / "s.capture"
    return path, faulty_session(path).live


def test_a_changed_tx_byte_is_a_divergence(
    session_capture: tuple[Path, list[Event]], tmp_path: Path
) -> None:
    src, _ = session_capture
    records = list(read_capture(src))
    i = next(i for i, r in enumerate(records) if r.kind is RecordKind.TX and i > 50)
    r = records[i]
    tampered = dataclasses.replace(r, data=r.data[:3] + bytes([r.data[3] ^ 0x01]) + r.data[4:])
    dst = tmp_path / "t.capture"
    _rewrite(src, dst, {i: tampered})
    replayer = Replayer()
    for record in read_capture(dst):
        replayer.feed(record)
    (d,) = replayer.finish().divergences
    assert d.index == i
    assert d.expected == tampered.data
    assert d.actual == r.data
    with read_capture(dst) as reader, pytest.raises(ReplayDivergence):
        list(replay(reader))


def test_a_missing_tick_is_a_divergence(
    session_capture: tuple[Path, list[Event]], tmp_path: Path
) -> None:
    # The runtime must record its ticks: a tick that sent something, left out,
    # makes the replay send nothing where the live run sent a frame.
    src, _ = session_capture
    records = list(read_capture(src))
    i = next(
        i
        for i, r in enumerate(records)
        if r.kind is RecordKind.TICK and records[i + 1].kind is RecordKind.TX
    )
    dst = tmp_path / "t.capture"
    _rewrite(src, dst, {i: None})
    with read_capture(dst) as reader, pytest.raises(ReplayDivergence, match="engine did not give"):
        list(replay(reader))


def test_other_settings_diverge(session_capture: tuple[Path, list[Event]]) -> None:
    src, live = session_capture
    replayer = Replayer(EngineSettings())  # the session ran with SETTINGS
    events = [e for r in read_capture(src) for e in replayer.feed(r)]
    assert events != live
    assert not replayer.finish().ok


def test_without_an_engine_record_tx_is_compared_without_the_request_time(
    tmp_path: Path,
) -> None:
    path = tmp_path / "s.capture"
    board = SimulatedBoard(SimConfig(profile="p2", seed=1), now=10.0)
    with CaptureWriter(path) as rec:
        s = RecordedSession(board, rec, settings=EngineSettings(), record_engine=False)
        s.open()
        s.run(6.0)
        s.close()
    assert any(isinstance(e, Sample) for e in s.live)
    replayer = Replayer(strict=True)
    replayed = [e for r in read_capture(path) for e in replayer.feed(r)]
    # Only the size of each request differs: its ``time`` is now + epoch offset.
    assert [_sizeless(e) for e in replayed] == [_sizeless(e) for e in s.live]
    assert replayed != s.live
    summary = replayer.finish()
    assert summary.tx_checked > 0
    assert not summary.tx_exact
    # Given, the offset makes the comparison exact again, and a wrong one shows.
    assert list(replay(read_capture(path), epoch_offset=WALL0 - 81_234.5678)) == s.live
    with read_capture(path) as reader, pytest.raises(ReplayDivergence, match="differ"):
        list(replay(reader, epoch_offset=0.0))


def _sizeless(event: Event) -> Event:
    return dataclasses.replace(event, size=0) if isinstance(event, CommandSent) else event


def test_records_out_of_order_are_divergences_not_crashes() -> None:
    records = [
        Record(RecordKind.RX, 1.0, 2.0, b"\x00"),  # bytes before the port opened
        Record(RecordKind.OPEN, 2.0, 3.0),
        Record(RecordKind.OPEN, 3.0, 4.0),  # opened twice
        Record(RecordKind.TX, 3.5, 4.5, b"\x01\x02\x00"),  # sent, but not by the engine
    ]
    replayer = Replayer()
    for r in records:
        replayer.feed(r)
    reasons = [d.reason for d in replayer.finish().divergences]
    assert len(reasons) == 4, reasons
    assert "refused rx" in reasons[0]
    assert "does not show sent" in reasons[1]  # the metadata request of the first open
    assert "refused open" in reasons[2]
    assert "did not give" in reasons[3]


def test_a_refused_call_is_a_divergence() -> None:
    replayer = Replayer()
    replayer.feed(Record(RecordKind.CALL, 1.0, 2.0, encode_call("request_metadata")))
    (d,) = replayer.finish().divergences
    assert "refused" in d.reason


# --------------------------------------------------------------------------- over a real pty


@pytest.mark.pty
def test_replay_of_a_live_link_over_a_pty_gives_its_events(tmp_path: Path) -> None:
    """SensorLink + PtyBoard, faults, a command, a reset, an unplug: the capture replays exactly."""
    pytest.importorskip("termios")
    from jaiabot_sensors.runtime import SensorLink
    from jaiabot_sensors.sim import PtyBoard

    fitted = (SensorKey(2), SensorKey(3))  # EC and BAR30: two cfgs, a short session
    faults = FaultConfig(corrupt=0.05, duplicate=0.05, garbage_text=0.05)
    board = SimulatedBoard(
        SimConfig(profile="p3", sensors=fitted, seed=5), faults, now=time.monotonic()
    )
    path = tmp_path / "live.capture"
    live: list[object] = []
    lock = threading.Lock()

    def on_item(item: object) -> None:
        with lock:
            live.append(item)

    def wait_for(predicate: object, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with lock:
                if predicate(list(live)):  # type: ignore[operator]
                    return
            time.sleep(0.02)
        raise AssertionError(f"timed out; last events {live[-5:]}")

    def samples(items: list[object]) -> int:
        return sum(isinstance(i, Sample) for i in items)

    settings = EngineSettings(silence_timeout=1.5, metadata_refresh_interval=30.0)
    with PtyBoard(board, symlink=tmp_path / "bio-payload") as pty:
        recorder = CaptureWriter(path)
        link = SensorLink(
            str(tmp_path / "bio-payload"),
            settings=settings,
            on_item=on_item,
            queue_size=0,
            reconnect_backoff=(0.05, 0.2),
            recorder=recorder,
        )
        with link:
            wait_for(lambda items: samples(items) >= 20, 10.0)
            link.request_metadata()  # a supervisor command: a "call" record
            pty.reset()
            n = samples(live)
            wait_for(lambda items: samples(items) >= n + 20, 10.0)
            pty.unplug(0.3)
            n = samples(live)
            wait_for(lambda items: samples(items) >= n + 20, 10.0)
    records = list(read_capture(path))
    kinds = [r.kind for r in records]
    assert kinds.count(RecordKind.OPEN) == 2
    assert any(isinstance(e, FrameRejected) for e in live)
    # The runtime records its ticks (specs/capture.md §3): without them, no exact replay.
    assert RecordKind.TICK in kinds
    assert kinds[0] is RecordKind.ENGINE
    assert RecordKind.CALL in kinds
    replayer = Replayer(strict=True)
    replayed = [e for r in records for e in replayer.feed(r)]
    assert replayed == live
    assert replayer.finish().tx_checked > 0


def test_floats_replay_bit_for_bit(tmp_path: Path) -> None:
    # Events carry the recorded ``now`` itself, not a rounded copy.
    nows = [81_234.567_891_234_5, 1e-300, 5e-324, 2.0**52 + 0.5, 0.1 + 0.2]
    path = tmp_path / "f.capture"
    with CaptureWriter(path) as w:
        for now in nows:
            w.record("tick", now, now)
    back = [r.now for r in read_capture(path)]
    assert [struct.pack(">d", x) for x in back] == [struct.pack(">d", x) for x in nows]


@pytest.mark.pty
def test_one_rotated_file_replayed_alone_reports_no_false_resets(tmp_path: Path) -> None:
    """A file whose predecessors are gone starts mid-session (specs/capture.md §4.1):
    the board's answers to the live engine's metadata requests must not read as
    resets in its replay; a real reset still does. Every cut point of a real
    session is tried, as rotation could have put it anywhere."""
    pytest.importorskip("termios")
    from jaiabot_sensors.runtime import SensorLink
    from jaiabot_sensors.sim import PtyBoard

    fitted = (SensorKey(2), SensorKey(3))  # EC and BAR30
    board = SimulatedBoard(SimConfig(profile="p3", sensors=fitted), now=time.monotonic())
    path = tmp_path / "whole.capture"
    live: list[object] = []
    # The engine's own metadata refresh every 5 s: a replay that starts
    # mid-session runs its own timers, out of phase with the live ones, and
    # sees answers to requests it never made.
    off = SensorSettings(enabled=False)
    settings = EngineSettings(
        metadata_refresh_interval=5.0,
        sensors={SensorKey(6, 1): off, SensorKey(6, 2): off, SensorKey(7): off},
    )
    with (
        PtyBoard(board, symlink=tmp_path / "bio-payload") as pty,
        SensorLink(
            str(tmp_path / "bio-payload"),
            settings=settings,
            on_item=live.append,
            queue_size=0,
            recorder=CaptureWriter(path),
        ),
    ):
        time.sleep(13.0)
        pty.reset()
        time.sleep(7.0)
    real = [e.now for e in live if isinstance(e, BoardReset)]
    assert len(real) == 1
    records = list(read_capture(path))
    engine_record = next(r for r in records if r.kind is RecordKind.ENGINE)
    opened = next(i for i, r in enumerate(records) if r.kind is RecordKind.OPEN)
    answered = 0
    false_resets: list[tuple[int, float]] = []
    # What a rotated file holds (capture.md §4.1): the engine record, a
    # resume (port open) at the cut, then the records from the cut on.
    for cut in range(opened + 1, len(records), 7):
        head = [engine_record, Record(RecordKind.RESUME, records[cut].now, 0.0, b"\x01")]
        replayer = Replayer(strict=False)
        events = [e for r in head + records[cut:] for e in replayer.feed(r)]
        assert replayer.finish().partial
        answered += sum(isinstance(e, SensorAnnounced) and e.repeated for e in events)
        false_resets += [
            (cut, e.now)
            for e in events
            if isinstance(e, BoardReset) and not real[0] <= e.now <= real[0] + 3.0
        ]
    assert answered > 0  # answers to requests the replay never made were there
    assert false_resets == []


# --------------------------------------------------------------------------- offline


def _recorded(path: Path, processing: ProcessingSettings, duration: float = 12.0) -> Path:
    """A session against the simulated P3 board, recorded with ``processing``."""
    board = SimulatedBoard(SimConfig(profile="p3"), now=81_230.0)
    with CaptureWriter(path, processing=processing) as rec:
        session = RecordedSession(board, rec)
        session.open()
        session.run(duration)
        session.close()
    return path


def test_a_qc_table_alone_is_no_difference_in_the_processing_settings(tmp_path: Path) -> None:
    # A capture never holds the QC, so a --config with a [qc] table always
    # "differed" from the recorded settings, and replay said it used its own.
    from click.testing import CliRunner

    from jaiabot_sensors.cli import main

    cap = _recorded(tmp_path / "run.jsc", ProcessingSettings())
    cfg = tmp_path / "qc.toml"
    cfg.write_text("[qc.temperature.qartod]\ngross_range_test = {fail_span = [100.0, 200.0]}\n")
    result = CliRunner().invoke(main, ["replay", "--json", str(cap), "--config", str(cfg)])
    assert result.exit_code == 0, result.output
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    summary = lines[-1]
    assert summary["processing_settings"] == "capture"
    assert summary["notes"] == []
    assert "differ" not in result.stderr
    # The recorded settings, with the QC of the --config: 17 °C fails 100..200.
    temperature = [
        line["qc"]["temperature"]
        for line in lines
        if line["event"] == "reading" and line["sensor"] == "TSYS01__SENSOR"
    ]
    assert temperature
    assert all(qc["gross_range_test"] == 4 for qc in temperature)


class _BrokenDriver(Processor):
    """A processor whose TSYS01 driver raises on some samples: a driver bug."""

    def __init__(self, failing: set[int]) -> None:
        super().__init__()
        self.failing = failing
        self.seen = 0

    def process(self, sample: Sample, host_time: float) -> Reading:
        if sample.key == TSYS01:
            self.seen += 1
            if self.seen in self.failing:
                raise ZeroDivisionError("float division by zero")
        return super().process(sample, host_time)


def test_a_sample_the_processor_raises_on_is_counted_and_skipped_as_live(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # The live link counts, logs and skips such a sample; replay raised out of
    # items() and lost the rest of the capture (export too, plot too).
    cap = _recorded(tmp_path / "run.jsc", ProcessingSettings())
    whole = CaptureReplay.open(cap)
    every = [i for i in whole.items(Processor()) if isinstance(i, Reading)]
    caplog.set_level("WARNING", logger="jaiabot_sensors.replay")
    run = CaptureReplay.open(cap)
    readings = [i for i in run.items(_BrokenDriver({3, 5})) if isinstance(i, Reading)]
    run.finish()
    tsys01 = [r for r in every if r.key == TSYS01]
    lost = {(TSYS01, tsys01[2].mcu_time_ms), (TSYS01, tsys01[4].mcu_time_ms)}
    # Those two, and nothing else: the samples after them are processed.
    assert [(r.key, r.mcu_time_ms) for r in readings] == [
        (r.key, r.mcu_time_ms) for r in every if (r.key, r.mcu_time_ms) not in lost
    ]
    assert run.processing_errors == 2
    summary = run.to_json()
    assert summary["processing_errors"] == 2
    assert summary["ok"] is False
    assert summary["problems"] == [
        "TSYS01__SENSOR/1: 2 sample(s) not processed (ZeroDivisionError: float division by zero)"
    ]
    # Once per sensor and error, not once per sample; no traceback.
    warned = [r for r in caplog.records if r.getMessage() == "processing_failed"]
    assert len(warned) == 1
    assert warned[0].exc_info is None
    assert warned[0].__dict__["sensor"] == "TSYS01__SENSOR/1"


def test_a_capture_replays_under_the_identity_its_header_names(tmp_path: Path) -> None:
    from jaiabot_sensors.capture import CaptureWriter
    from jaiabot_sensors.fleet.identity import Session
    from jaiabot_sensors.replay import CaptureReplay

    path = tmp_path / "run.capture"
    with CaptureWriter(path, session="65f0a1b2c3d4e5f6", bot=4) as w:
        w.record("open", 0.0, WALL0)
    assert CaptureReplay.open(path).identity() == Session(4, "65f0a1b2c3d4e5f6")
    # Written before identities (a 32-digit session): no identity to give again.
    old = tmp_path / "old.capture"
    with CaptureWriter(old) as w:
        w.record("open", 0.0, WALL0)
    assert CaptureReplay.open(old).identity() is None
    # Rotated with every file kept: the live run's; its first files gone: its
    # seq would not be the live run's, so no identity.
    for backups, identity in ((20, Session(4, "65f0a1b2c3d4e5f6")), (1, None)):
        rotated = tmp_path / f"rotated-{backups}.capture"
        with CaptureWriter(
            rotated, max_bytes=4096, backups=backups, session="65f0a1b2c3d4e5f6", bot=4
        ) as w:
            for i in range(200):
                w.record("rx", 0.01 * i, WALL0, b"\x01" * 100)
            assert 2 <= w.stats().rotations < 20
        assert CaptureReplay.open(rotated).identity() == identity, backups
