"""Hypothesis drives the engine and the simulated board through any interleaving.

Rules: time passing, resets, silence, unplug and replug, garbage on the line,
duplicated metadata, calibration start and stop, on a board whose faults
(corruption, drops, duplicates, delays, text) are drawn at the start.
Invariants at every step: nothing escapes, no request is lost to an idle-window
collision, every queue stays within its bound, the engine keeps its pacing.
At the end, with the line quiet: the host's view converges to the board's —
every announced, non-failed, enabled sensor streams at its configured rate.

``fuzz/run`` runs :class:`EngineAgainstBoard` under the long ``fuzz`` profile
with every fault switched on (``ALL_FAULTS``).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
)

from jaiabot_sensors.engine import CommandRefused, Engine
from jaiabot_sensors.events import HostState, SensorState
from jaiabot_sensors.messages import CalibrationType
from jaiabot_sensors.settings import EngineSettings, SensorSettings
from jaiabot_sensors.sim import FaultConfig, McuState, SimConfig, SimulatedBoard
from jaiabot_sensors.sim.pair import LinkPair
from jaiabot_sensors.wire import DEFAULT_MAX_FRAME_SIZE

_P3_KEYS = SimConfig(profile="p3").fitted
_P2_KEYS = SimConfig(profile="p2").fitted

#: Settings tuned for simulated time: a quicker refresh lets a sensor whose
#: announcement was corrupted be found again within the settle time.
SETTINGS = EngineSettings(metadata_refresh_interval=10.0)

_GARBAGE = st.one_of(
    st.just(b"UART Queue full!\r\n"),
    st.binary(min_size=1, max_size=64),
    st.binary(min_size=200, max_size=300).map(lambda b: b.replace(b"\x00", b"\x01")),
    st.just(b"\x00\x00\x00"),
)


class EngineAgainstBoard(RuleBasedStateMachine):
    """The engine and the firmware model, with faults; see the module docstring."""

    #: Force every fault kind on (the fuzz job sets this).
    ALL_FAULTS = False

    def __init__(self) -> None:
        super().__init__()
        self.pair: LinkPair | None = None
        self.unplugged = False

    @initialize(
        profile=st.sampled_from(["p2", "p3"]),
        subset=st.integers(min_value=1, max_value=255),
        failed=st.integers(min_value=0, max_value=255),
        rate=st.sampled_from([1, 2, 5, 10]),
        corrupt=st.sampled_from([0.0, 0.02]),
        drop=st.sampled_from([0.0, 0.02]),
        duplicate=st.sampled_from([0.0, 0.02]),
        delay=st.sampled_from([0.0, 0.02]),
        garbage=st.sampled_from([0.0, 0.02]),
        seed=st.integers(min_value=0, max_value=2**16),
    )
    def setup(
        self,
        profile: str,
        subset: int,
        failed: int,
        rate: int,
        corrupt: float,
        drop: float,
        duplicate: float,
        delay: float,
        garbage: float,
        seed: int,
    ) -> None:
        keys = _P3_KEYS if profile == "p3" else _P2_KEYS
        fitted = tuple(k for i, k in enumerate(keys) if subset >> i & 1) or keys[:1]
        sensors = {k.sensor for k in fitted}
        # Each sensor's init fails with probability about 1/4.
        failed_set = frozenset(
            s for i, s in enumerate(sorted(sensors)) if (failed >> (2 * i % 8)) & 3 == 3
        )
        if self.ALL_FAULTS:
            corrupt = drop = duplicate = delay = garbage = 0.02
        faults = FaultConfig(
            corrupt=corrupt, drop=drop, duplicate=duplicate, delay=delay, garbage_text=garbage
        )
        config = SimConfig(profile=profile, sensors=fitted, failed=failed_set, seed=seed)  # type: ignore[arg-type]
        first = fitted[0]
        engine = Engine(
            EngineSettings(
                metadata_refresh_interval=SETTINGS.metadata_refresh_interval,
                sensors={first: SensorSettings(sample_rate=rate)},
            )
        )
        self.pair = LinkPair(engine, SimulatedBoard(config, faults), keep_events=False)
        self.pair.connect()

    @property
    def p(self) -> LinkPair:
        assert self.pair is not None
        return self.pair

    # ------------------------------------------------------------------ rules

    @rule(seconds=st.floats(min_value=0.01, max_value=6.0))
    def time_passes(self, seconds: float) -> None:
        self._run(seconds)

    @rule()
    def board_resets(self) -> None:
        self.p.reset_board()

    @rule(seconds=st.floats(min_value=0.5, max_value=10.0))
    def board_goes_silent(self, seconds: float) -> None:
        self.p.silence_board(seconds)

    @precondition(lambda self: not self.unplugged)
    @rule(power_cycled=st.booleans())
    def unplug(self, power_cycled: bool) -> None:
        self.p.disconnect()
        if power_cycled:
            self.p.reset_board()
        self.unplugged = True

    @precondition(lambda self: self.unplugged)
    @rule()
    def replug(self) -> None:
        self.p.connect()
        self.unplugged = False

    @precondition(lambda self: not self.unplugged)
    @rule(data=_GARBAGE)
    def garbage_on_the_line(self, data: bytes) -> None:
        self.p.inject(data)

    @precondition(lambda self: not self.unplugged)
    @rule()
    def metadata_again(self) -> None:
        try:
            self.p.engine.request_metadata()
        except CommandRefused:
            assert self.p.engine.host_state in (HostState.IDLE, HostState.BOOTLOADER)

    @precondition(lambda self: not self.unplugged)
    @rule(
        which=st.sampled_from(["START_EC_CALIBRATION", "START_PH_CALIBRATION", "STOP_CALIBRATION"])
    )
    def calibration(self, which: str) -> None:
        try:
            self.p.engine.calibrate(CalibrationType.Value(which))
        except CommandRefused:
            # Only refused while the board's firmware version is unknown, or
            # with the command queue at its bound.
            engine = self.p.engine
            full = engine.health(self.p.now).commands_queued >= engine.settings.max_queued_requests
            assert engine.board_version is None or full

    # ------------------------------------------------------------------ invariants

    @invariant()
    def no_request_lost_to_a_collision(self) -> None:
        if self.pair is None:
            return
        stats = self.p.board.stats
        assert stats.collisions == 0
        assert stats.queue_overflows == 0
        assert stats.half_transfer_fragments == 0

    @invariant()
    def queues_bounded(self) -> None:
        if self.pair is None:
            return
        h = self.p.engine.health(self.p.now)
        assert h.commands_queued <= self.p.engine.settings.max_queued_requests
        assert self.p.engine._decoder.stats().buffered <= DEFAULT_MAX_FRAME_SIZE
        assert self.p.board.stats.queue_depth <= 31

    @invariant()
    def paced(self) -> None:
        if self.pair is None:
            return
        sent = self.p.sent_at[-2:]
        if len(sent) == 2:
            assert sent[1] - sent[0] >= self.p.engine.settings.min_send_interval - 1e-9

    # ------------------------------------------------------------------ convergence

    def teardown(self) -> None:
        if self.pair is None:
            return
        p = self.p
        if self.unplugged:
            p.connect()
        # Let queued commands leave first: a START still queued would begin a
        # calibration after the STOP below.
        # (Each STOP puts every cfg ahead of the next command: allow for it.)
        p.run_until(lambda q: q.engine.health(q.now).commands_queued == 0, timeout=600.0)
        if p.engine.host_state is HostState.CALIBRATING:
            p.engine.calibrate(CalibrationType.Value("STOP_CALIBRATION"))
        # Enough for a refresh to find every sensor and a cfg backoff to finish;
        # then a window in which to see which sensors the board really streams.
        p.run(35.0)
        sent_before = dict(p.board.stats.samples_sent)
        p.run(10.0)
        sent_after = p.board.stats.samples_sent
        streamed = {k for k, n in sent_after.items() if n > sent_before.get(k, 0)}
        # Compare with the board's own view: after a STOP_CALIBRATION a sensor
        # whose init failed runs and is announced healthy (§4.8).
        board_states = p.board.sensor_states
        # A sensor the board runs but cannot read (a failed AML sends nothing,
        # §4.7) is not expected to stream; it ends FAILED after its attempts.
        expected = [
            k
            for k, state in board_states.items()
            if state is not McuState.FAILED
            and k in p.board.config.fitted
            and p.engine.settings.for_sensor(k).enabled
            and k in streamed
        ]
        for key in expected:
            state = p.engine.sensor_state(key)
            assert state is SensorState.STREAMING, f"{key}: {state}"
            assert board_states[key] is McuState.REQUESTED, key
            assert p.board.periods_ms[key] == p.engine.settings.for_sensor(key).period_ms, key
        for key, board_state in board_states.items():
            if board_state is McuState.FAILED and p.engine.settings.for_sensor(key).enabled:
                assert p.engine.sensor_state(key) is SensorState.FAILED, key
        # Only an optional sensor (the AML, or one first announced after a
        # calibration command) is ever "announced, no data" (SILENT).
        for s in p.engine.health(p.now).sensors:
            if s.state is SensorState.SILENT:
                assert not s.required, s.key
        # The host streams unless the board announces a sensor that cannot
        # stream: an absent one a calibration command woke (§4.8), or a
        # failed AML the board always announces (§6.2 #20); a required one
        # ends FAILED after max_cfg_attempts, which can take longer than the
        # settle time.
        known = [
            k
            for k in p.engine.sensor_keys
            if p.engine.sensor_state(k)
            not in (SensorState.DISABLED, SensorState.FAILED, SensorState.SILENT)
        ]
        if expected and all(k in expected for k in known):
            assert p.engine.host_state is HostState.STREAMING

    def _run(self, seconds: float) -> None:
        self.p.run(seconds)


_examples = 40 if os.getenv("HYPOTHESIS_PROFILE") != "fuzz" else None
if _examples is not None:
    EngineAgainstBoard.TestCase.settings = settings(
        settings.default,
        max_examples=_examples,
        stateful_step_count=15,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow],
    )

TestEngineAgainstBoard = EngineAgainstBoard.TestCase
