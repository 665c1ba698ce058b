"""atheris harness: the message decoders and the engine behind them (x86_64 only).

    python -m fuzz.atheris_decoder [libFuzzer flags] [CORPUS_DIR ... | CRASH_FILE]

Each input is a frame *payload*: the CRC gate stops blind mutation long
before the protobuf parser (specs/libraries.md §6), so this harness starts behind
it. ``decode_sensor_data`` and ``decode_request`` must never raise and must
return either a :class:`MessageError` holding the input or an initialised
message that serialises again; then the payload, framed, goes to an engine
that has just discovered a P3 board's sensors, which must take it without
raising and report only events.

With ``PROTOCOL_BUFFERS_PYTHON_IMPLEMENTATION=python`` the pure-Python
protobuf runtime is used and instrumented, so the parser itself guides the
search (upb, the default, is C and invisible to atheris); ``fuzz/run`` then
re-runs the corpus so found under upb, the backend the robot uses.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

PYTHON_BACKEND = os.environ.get("PROTOCOL_BUFFERS_PYTHON_IMPLEMENTATION") == "python"

#: Findings reported and not fixed yet. A hit is not a crash: the input is kept
#: as ``fuzz/crashes/known-<name>`` and ``fuzz/run`` prints it on every run, so
#: the search goes on past a bug that is already someone's work.
KNOWN: dict[str, str] = {}
_noted: set[str] = set()


def known_finding(exc: BaseException) -> str | None:
    """The name of the known finding ``exc`` is, or None (none is open now)."""
    return None


def _note(name: str, data: bytes) -> None:
    if name in _noted:
        return
    _noted.add(name)
    from fuzz import CRASH_DIR

    CRASH_DIR.mkdir(parents=True, exist_ok=True)
    (CRASH_DIR / f"known-{name}").write_bytes(data)


def load() -> Callable[[bytes], None]:
    """Import the code under test instrumented, and return the check of one input."""
    import atheris

    include = ["jaiabot_sensors", *(["google.protobuf"] if PYTHON_BACKEND else [])]
    with atheris.instrument_imports(include=include):
        from jaiabot_sensors import engine, events, messages, wire
    return make_check(wire, messages, engine, events)


def _preamble(wire: Any, messages: Any) -> bytes:
    # The metadata burst of a P3 board, as the simulator's board sends it (§2.5).
    keys = [(2, 1), (3, 1), (4, 1), (5, 1), (6, 1), (6, 2), (7, 1), (8, 1)]
    out = b""
    for i, (sensor, instance) in enumerate(keys):
        msg = messages.SensorData(time=100 + i)
        md = msg.metadata
        md.sensor = sensor
        md.calibration.SetInParent()
        md.payload_board_version = 5
        if instance != 1:
            md.instance = instance
        out += wire.encode_sensor_data(msg)
    return bytes(out)


def make_check(wire: Any, messages: Any, engine: Any, events: Any) -> Callable[[bytes], None]:
    """The property checked on each input (apart from :func:`load`, which instruments)."""
    preamble = _preamble(wire, messages)
    event_type = events.Event  # a union: isinstance takes it
    kinds = set(wire.MessageErrorKind)

    def decoded(result: Any, cls: Any, data: bytes) -> None:
        if isinstance(result, wire.MessageError):
            if result.kind not in kinds or result.payload != data:
                raise AssertionError(f"bad error {result!r}")
            return
        if not isinstance(result, cls) or not result.IsInitialized():
            raise AssertionError(f"{type(result).__name__} is not an initialised {cls.__name__}")
        once = result.SerializeToString()
        if cls.FromString(once).SerializeToString() != once:
            raise AssertionError("the message does not serialise back to itself")

    def check(data: bytes) -> None:
        try:
            sensor_data = wire.decode_sensor_data(data)
            request = wire.decode_request(data)
        except Exception as exc:
            name = known_finding(exc)
            if name is None:
                raise
            _note(name, data)
            return
        decoded(sensor_data, messages.SensorData, data)
        decoded(request, messages.SensorRequest, data)
        e = engine.Engine()
        got = e.connection_made(0.0)
        got += e.receive_data(preamble, 0.1)
        got += e.tick(1.0)
        got += e.receive_data(wire.encode_frame(data), 1.5)
        got += e.tick(3.0)
        for event in got:
            if not isinstance(event, event_type):
                raise AssertionError(f"not an event: {event!r}")
        e.health(3.0)

    return check


def main(argv: list[str] | None = None) -> None:
    import atheris

    check = load()
    atheris.Setup(sys.argv if argv is None else argv, check)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
