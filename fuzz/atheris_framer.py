"""atheris harness: the frame decoder, coverage-guided (x86_64 only).

    python -m fuzz.atheris_framer [libFuzzer flags] [CORPUS_DIR ... | CRASH_FILE]

Each input is a byte stream as the port could deliver it. It is fed to a
:class:`FrameDecoder` whole and, separately, cut at points derived from the
input (so a crash reproduces from the input alone), for two frame bounds; the
two runs must give the same frames, errors and counters, the buffer must stay
within its bound, every frame must carry a payload that frames again to
itself, every dropped byte must be counted.

atheris sees only Python bytecode, and the ``cobs`` C extension hides the
COBS decoder from it (specs/libraries.md §6), so the decoder is routed through the
package's pure-Python fallback, instrumented; and every stretch between two
delimiters is also decoded by the C extension, which must agree with the
fallback (a Raspberry Pi without a compiler silently gets the fallback, specs/libraries.md §1).
Run by ``fuzz/run``; a crashing input lands in ``fuzz/crashes/``.
"""

from __future__ import annotations

import random
import sys
import zlib
from collections.abc import Callable
from typing import Any

#: Frame bounds tried: the default, and a tiny one that makes every path hit the bound.
MAX_FRAME_SIZES = (1024, 16)
#: Stretches compared between the C extension and the fallback, per input.
MAX_DIFFERENTIAL = 64


def load() -> Callable[[bytes], None]:
    """Import the code under test instrumented, and return the check of one input."""
    import atheris

    if "jaiabot_sensors.wire" in sys.modules:
        # It would keep the C extension (it binds cobs.decode at import) and
        # run uninstrumented.
        raise RuntimeError("jaiabot_sensors.wire was imported before the harness set it up")
    with atheris.instrument_imports(include=["jaiabot_sensors", "cobs"]):
        from cobs import cobs
        from cobs.cobs import _cobs_py

        ext_decode = cobs.decode
        ext_error: type[Exception] = cobs.DecodeError
        # Before wire.py is imported: it binds cobs.decode once, at import.
        cobs.decode = _cobs_py.decode
        cobs.encode = _cobs_py.encode
        cobs.DecodeError = _cobs_py.DecodeError
        from jaiabot_sensors import wire

    return make_check(wire, ext_decode, ext_error, _cobs_py.decode, _cobs_py.DecodeError)


def make_check(
    wire: Any,
    ext_decode: Callable[[bytes], bytes],
    ext_error: type[Exception],
    py_decode: Callable[[bytes], bytes],
    py_error: type[Exception],
) -> Callable[[bytes], None]:
    """The property checked on each input (apart from :func:`load`, which instruments)."""

    def outcome(decode: Callable[[bytes], bytes], error: type[Exception], body: bytes) -> object:
        try:
            return decode(body)
        except error:
            return error

    def check(data: bytes) -> None:
        for max_size in MAX_FRAME_SIZES:
            whole = wire.FrameDecoder(max_size)
            items = whole.feed(data)
            rng = random.Random(zlib.crc32(data) ^ max_size)
            cuts = sorted(rng.randrange(len(data) + 1) for _ in range(rng.randrange(8)))
            chunked = wire.FrameDecoder(max_size)
            got: list[object] = []
            start = 0
            for cut in [*cuts, len(data)]:
                got += chunked.feed(data[start:cut])
                start = cut
            if got != items:
                raise AssertionError(f"chunking at {cuts} changed the result (max {max_size})")
            stats = whole.stats()
            if chunked.stats() != stats:
                raise AssertionError("chunking changed the counters")
            if stats.bytes_in != len(data) or stats.buffered > max_size:
                raise AssertionError(f"bad counters {stats}")
            frames = [i for i in items if isinstance(i, wire.Frame)]
            errors = [i for i in items if isinstance(i, wire.FrameError)]
            if stats.frames != len(frames):
                raise AssertionError("frame count")
            if not stats.discarding and sum(e.dropped for e in errors) != stats.bytes_dropped:
                raise AssertionError("dropped bytes not accounted for")
            for f in frames:
                if not f.payload or wire.decode_frame_body(wire.encode_frame(f.payload)[:-1]) != (
                    f.payload
                ):
                    raise AssertionError(f"frame {f!r} does not frame again to itself")
            for e in errors:
                if e.dropped < 1 or len(e.sample) > 32:
                    raise AssertionError(f"bad error {e!r}")
            whole.reset()
            if whole.stats().buffered != 0:
                raise AssertionError("reset kept bytes")
        for body in data.split(b"\x00")[:MAX_DIFFERENTIAL]:
            a = outcome(ext_decode, ext_error, body)
            b = outcome(py_decode, py_error, body)
            if (a is ext_error) != (b is py_error) or (a is not ext_error and a != b):
                raise AssertionError(f"cobs C extension and fallback differ on {body.hex()}")

    return check


def main(argv: list[str] | None = None) -> None:
    import atheris

    check = load()
    atheris.Setup(sys.argv if argv is None else argv, check)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
