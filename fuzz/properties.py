"""Properties only the fuzz job runs: wider inputs than the test suite's, same rules.

The suite's own properties (``tests/test_wire.py``, ``tests/test_messages.py``)
run in the fuzz job too; these add what a quick suite cannot afford:

- the framer on streams mixing frames and any garbage, under *random* bounds
  (frame size, resync window) and any chunking;
- the message decoders on *mutated* valid payloads (bit flips, splices,
  truncations): the CRC gate hides the parser from random bytes, so it is
  reached here from behind it;
- the engine fed any message with a valid CRC, in any order and timing;
- capture and replay of a faulty session with a random schedule: exact.

``fuzz/run`` executes this file afresh for every round, so that ``@given``
picks up the round's settings. Tests-directory helpers are imported by name
(``tests/`` is on ``sys.path`` in the job).
"""

from __future__ import annotations

import importlib
import tempfile
import zlib
from pathlib import Path
from typing import Any

from hypothesis import assume, given
from hypothesis import strategies as st

from fuzz.seeds import decoder_seeds
from jaiabot_sensors.capture import CaptureWriter, capture_files, read_capture
from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import Event
from jaiabot_sensors.messages import SensorData, SensorRequest
from jaiabot_sensors.replay import replay
from jaiabot_sensors.settings import EngineSettings
from jaiabot_sensors.sim import FaultConfig, SimConfig, SimulatedBoard
from jaiabot_sensors.wire import (
    Frame,
    FrameDecoder,
    FrameError,
    MessageError,
    decode_frame_body,
    decode_request,
    decode_sensor_data,
    encode_frame,
)

_SIZES = st.one_of(st.sampled_from([0, 1, 2, 3, *range(245, 260), 504, 508]), st.integers(0, 300))


@st.composite
def _payload(draw: st.DrawFn) -> bytes:
    n = draw(_SIZES)
    raw = draw(st.binary(min_size=n, max_size=n))
    how = draw(st.sampled_from(("raw", "zero_free", "sparse")))
    if how == "zero_free":
        raw = raw.replace(b"\x00", b"\x01")
    elif how == "sparse":
        raw = bytes(b if b % 7 == 0 else 0 for b in raw)
    return raw


_GARBAGE = st.one_of(
    st.binary(min_size=1, max_size=64),
    st.binary(min_size=1, max_size=300).map(lambda b: b.replace(b"\x00", b"\x41")),
    st.sampled_from([b"UART Queue full!\r\n", b"\x00", b"\x00\x00", b"\x01\x01\x01\x01\x01"]),
    st.integers(1, 3000).map(lambda n: b"\xff" * n),
)


@st.composite
def _stream(draw: st.DrawFn) -> tuple[bytes, list[tuple[int, bytes, bytes]]]:
    """A byte stream, and the (offset, frame, payload) of every valid frame in it."""
    out = bytearray()
    frames = []
    for _ in range(draw(st.integers(1, 10))):
        if draw(st.booleans()):
            out += draw(_GARBAGE)
        else:
            payload = draw(_payload())
            assume(payload)
            frame = encode_frame(payload)
            frames.append((len(out), frame, payload))
            out += frame
    return bytes(out), frames


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({min(c, len(data)) for c in cuts})
    pieces, start = [], 0
    for p in [*points, len(data)]:
        pieces.append(data[start:p])
        start = p
    return pieces


@given(
    _stream(),
    st.one_of(st.sampled_from([6, 16, 255, 1024]), st.integers(6, 1100)),
    st.integers(0, 300),
    st.lists(st.integers(0, 20_000), max_size=16),
)
def test_framer_any_stream_any_bounds_any_chunking(
    stream: tuple[bytes, list[tuple[int, bytes, bytes]]],
    max_size: int,
    window: int,
    cuts: list[int],
) -> None:
    data, frames = stream
    whole = FrameDecoder(max_size, resync_window=window)
    items = whole.feed(data)
    chunked = FrameDecoder(max_size, resync_window=window)
    got = [item for piece in _chunks(data, cuts) for item in chunked.feed(piece)]
    assert got == items
    stats = whole.stats()
    assert chunked.stats() == stats
    assert stats.buffered <= max_size
    assert stats.bytes_in == len(data)
    for item in items:
        if isinstance(item, Frame):
            assert item.payload
            assert decode_frame_body(encode_frame(item.payload)[:-1]) == item.payload
        else:
            assert isinstance(item, FrameError)
            assert item.dropped >= 1
    if not stats.discarding:
        assert sum(i.dropped for i in items if isinstance(i, FrameError)) == stats.bytes_dropped
    # A frame with a delimiter (or the start) right before it, within the
    # bound, is never lost nor taken for a recovery, whatever surrounds it.
    clean = [
        payload
        for at, frame, payload in frames
        if (at == 0 or data[at - 1] == 0) and len(frame) - 1 <= max_size
    ]
    delivered = iter(i.payload for i in items if isinstance(i, Frame) and not i.recovered)
    assert all(any(p == d for d in delivered) for p in clean)


def _suite_module(name: str) -> Any:
    # Imported here, not inside a test: a test module's @given tests are
    # decorated at import, and Hypothesis refuses that inside a running test.
    try:
        return importlib.import_module(name)
    except ImportError:  # pragma: no cover - the suite moved
        return None


_SUITE = _suite_module("test_messages")
_REPLAY_SUITE = _suite_module("test_replay")
_VALID = st.sampled_from(decoder_seeds())
if _SUITE is not None and hasattr(_SUITE, "sensor_data"):
    _VALID = st.one_of(
        _VALID,
        _SUITE.sensor_data().map(lambda m: m.SerializeToString()),
        _SUITE.sensor_requests().map(lambda m: m.SerializeToString()),
    )


@st.composite
def _mutated(draw: st.DrawFn) -> bytes:
    data = bytearray(draw(_VALID))
    for _ in range(draw(st.integers(0, 4))):
        how = draw(st.sampled_from(("flip", "set", "insert", "delete", "splice", "cut", "dup")))
        at = draw(st.integers(0, len(data)))
        if how == "flip" and at < len(data):
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif how == "set" and at < len(data):
            data[at] = draw(st.sampled_from([0x00, 0x01, 0x7F, 0x80, 0xFF, 0x08, 0x12, 0x5A]))
        elif how == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=12))
        elif how == "delete":
            del data[at : at + draw(st.integers(1, 8))]
        elif how == "splice":
            data[at:] = draw(_VALID)
        elif how == "cut":
            del data[at:]
        elif how == "dup":
            data[at:at] = data[at : at + draw(st.integers(1, 16))]
    return bytes(data)


def _total(result: object, cls: type[SensorData] | type[SensorRequest], data: bytes) -> None:
    if isinstance(result, MessageError):
        assert result.payload == data
        return
    assert isinstance(result, cls)
    assert result.IsInitialized()
    once = result.SerializeToString()
    assert cls.FromString(once).SerializeToString() == once


@given(_mutated())
def test_decoders_take_any_mutation_of_a_valid_payload(data: bytes) -> None:
    _total(decode_sensor_data(data), SensorData, data)
    _total(decode_request(data), SensorRequest, data)


@given(
    st.lists(
        st.tuples(st.floats(0.0, 3.0), _mutated(), st.integers(1, 64)),
        min_size=1,
        max_size=12,
    )
)
def test_engine_takes_any_message_with_a_good_crc(steps: list[tuple[float, bytes, int]]) -> None:
    engine = Engine(EngineSettings(discovery_quiet=0.2))
    now = 10.0
    events: list[object] = list(engine.connection_made(now))
    for dt, payload, chunk in steps:
        now += dt
        frame = encode_frame(payload)
        for start in range(0, len(frame), chunk):
            events += engine.receive_data(frame[start : start + chunk], now)
        events += engine.tick(now + 0.05)
        engine.data_to_send()
    assert all(isinstance(e, Event) for e in events)
    engine.health(now)


_ACTIONS = st.lists(
    st.one_of(
        st.tuples(st.just("run"), st.floats(0.05, 8.0)),
        st.tuples(st.just("reset"), st.just(0.0)),
        st.tuples(st.just("unplug"), st.floats(0.0, 2.0)),
        st.tuples(st.just("metadata"), st.just(0.0)),
    ),
    max_size=8,
)
_RATE = st.sampled_from([0.0, 0.03, 0.1])


@given(
    st.integers(0, 2**16),
    st.sampled_from(["p2", "p3"]),
    st.builds(
        FaultConfig, corrupt=_RATE, drop=_RATE, duplicate=_RATE, delay=_RATE, garbage_text=_RATE
    ),
    _ACTIONS,
)
def test_a_capture_replays_to_the_live_events(
    seed: int, profile: str, faults: FaultConfig, actions: list[tuple[str, float]]
) -> None:
    assert _REPLAY_SUITE is not None, "tests/test_replay.py (RecordedSession) is gone"
    session_cls = _REPLAY_SUITE.RecordedSession
    board = SimulatedBoard(SimConfig(profile=profile, seed=seed), faults, now=100.0)  # type: ignore[arg-type]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.capture"
        with CaptureWriter(path, max_bytes=16_384, backups=10_000) as rec:
            s = session_cls(
                board, rec, start=100.0 + (zlib.crc32(seed.to_bytes(4, "big")) & 0xFF) / 7
            )
            s.open()
            s.run(4.0)
            for what, value in actions:
                if what == "run":
                    s.run(value)
                elif what == "reset":
                    board.reset(s.now)
                elif what == "unplug" and s.connected:
                    s.close()
                    s.run(value)
                    s.open()
                elif what == "metadata" and s.engine.host_state.value not in ("idle", "bootloader"):
                    s.call("request_metadata")
            s.close()
        records = [r for f in capture_files(path) for r in read_capture(f)]
        assert list(replay(records)) == s.live
