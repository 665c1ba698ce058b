"""The framing layer of jaiabot_sensors.wire: encode_frame and FrameDecoder.

Properties, each under any chunking of the input (one byte at a time, all at
once, or cut anywhere): payloads round-trip; garbage never makes a frame and
never costs a frame it did not touch; the buffer stays within its bound; every
byte fed is accounted for exactly once. Strategies lean on the sizes where
COBS and the bounds change behaviour (specs/libraries.md §6: a plain st.binary() does
not find a bug at 254).
"""

from __future__ import annotations

import itertools
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import pytest
from cobs import cobs
from hypothesis import assume, given
from hypothesis import strategies as st

from jaiabot_sensors.wire import (
    BOARD_MAX_FRAME,
    CRC_SIZE,
    DEFAULT_MAX_FRAME_SIZE,
    DEFAULT_RESYNC_WINDOW,
    Frame,
    FrameDecoder,
    FrameError,
    FrameErrorKind,
    crc32,
    decode_frame_body,
    encode_frame,
)

Item = Frame | FrameError

#: Payload sizes where COBS or the bounds change behaviour: tiny, around one
#: full 254 run of the body (payload + 4 CRC bytes), around the board's 255-byte
#: frame, around two runs.
BOUNDARY_SIZES = (0, 1, 2, 3, 4, *range(245, 260), 504, 508)


def _zero_free(data: bytes) -> bytes:
    return data.replace(b"\x00", b"\x01")


def _sparse(data: bytes) -> bytes:
    # Mostly zeros: every block is short, many code bytes.
    return bytes(b if b > 0xE0 else 0 for b in data)


def payloads(max_size: int = 300, min_size: int = 1) -> st.SearchStrategy[bytes]:
    """Payload bytes biased to BOUNDARY_SIZES and to zero-free / zero-heavy content.

    Empty payloads are left out by default: the decoder refuses them (TOO_SHORT).
    """
    sizes = st.one_of(
        st.sampled_from([n for n in BOUNDARY_SIZES if min_size <= n <= max_size]),
        st.integers(min_size, max_size),
    )
    return sizes.flatmap(
        lambda n: st.binary(min_size=n, max_size=n).flatmap(
            lambda b: st.sampled_from((b, _zero_free(b), _sparse(b)))
        )
    )


@st.composite
def chunkings(draw: st.DrawFn, data: bytes) -> list[bytes]:
    """``data`` cut into the pieces a serial port might return."""
    mode = draw(st.sampled_from(("whole", "bytewise", "cuts", "uart")))
    if mode == "whole" or not data:
        return [data]
    if mode == "bytewise":
        return [data[i : i + 1] for i in range(len(data))]
    if mode == "uart":
        size = draw(st.integers(1, 64))
        return [data[i : i + size] for i in range(0, len(data), size)]
    cuts = sorted(draw(st.lists(st.integers(0, len(data)), max_size=12)))
    bounds = [0, *cuts, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(bounds)]


def feed_all(decoder: FrameDecoder, chunks: Sequence[bytes]) -> list[Item]:
    out: list[Item] = []
    for chunk in chunks:
        out.extend(decoder.feed(chunk))
        assert decoder.stats().buffered <= decoder.max_frame_size
    return out


def frames_of(items: Sequence[Item]) -> list[bytes]:
    return [i.payload for i in items if isinstance(i, Frame)]


def errors_of(items: Sequence[Item]) -> list[FrameError]:
    return [i for i in items if isinstance(i, FrameError)]


def summary(items: Sequence[Item]) -> list[bytes | tuple[FrameErrorKind, int]]:
    """Payloads, and (kind, dropped) for errors: what a test compares."""
    return [i.payload if isinstance(i, Frame) else (i.kind, i.dropped) for i in items]


def alt_form(frame: bytes) -> bytes | None:
    """The firmware's form of a frame (final 01 after a trailing 254 run), if it differs."""
    body = frame[:-1]
    i = last = 0
    while i < len(body):
        last = i
        i += body[i]
    if body[last] == 0xFF and last + 255 == len(body):
        return body + b"\x01\x00"
    return None


# --------------------------------------------------------------------------- encode


def test_encode_frame_layout() -> None:
    # COBS(payload + CRC32 big-endian) 00, no leading delimiter (§2.1-§2.3, §6.2 #7).
    payload = b"123456789"
    frame = encode_frame(payload)
    assert frame.endswith(b"\x00")
    assert frame.count(0) == 1
    assert cobs.decode(frame[:-1]) == payload + bytes.fromhex("cbf43926")
    assert crc32(payload) == 0xCBF43926  # the CRC-32/ISO-HDLC check value (§2.2)


def test_empty_payload_is_framed_but_refused() -> None:
    # CRC32 of nothing is 0: the body is four zero bytes, and 01 01 01 01 01
    # appears inside the encoding of any run of zeros (every double like 10.0).
    assert encode_frame(b"") == bytes.fromhex("01 01 01 01 01 00")
    assert summary(FrameDecoder().feed(encode_frame(b""))) == [(FrameErrorKind.TOO_SHORT, 6)]


@given(st.integers(4, 300), st.integers(0, 300))
def test_corrupting_a_zero_run_never_makes_a_frame(zeros: int, at: int) -> None:
    # One byte inside a zero run's 01 codes turned into 00 splits the frame.
    payload = b"\x08\x05" + bytes(zeros) + b"\x40"
    frame = bytearray(encode_frame(payload))
    frame[1 + at % (len(frame) - 2)] = 0
    assert frames_of(FrameDecoder().feed(bytes(frame))) == []


@given(payloads(600, min_size=0))
def test_encode_frame_is_cobs_of_payload_and_big_endian_crc(payload: bytes) -> None:
    frame = encode_frame(payload)
    assert frame.index(0) == len(frame) - 1
    body = cobs.decode(frame[:-1])
    assert body[:-CRC_SIZE] == payload
    assert int.from_bytes(body[-CRC_SIZE:], "big") == zlib.crc32(payload)
    # The bound of §2.3: at most n + 1 + n // 254 for the n body bytes.
    n = len(payload) + CRC_SIZE
    assert len(frame) - 1 <= n + 1 + n // 254


# --------------------------------------------------------------------------- round trip


@given(st.data(), st.lists(payloads(min_size=0), min_size=1, max_size=6))
def test_payloads_round_trip_under_any_chunking(data: st.DataObject, sent: list[bytes]) -> None:
    stream = b"".join(encode_frame(p) for p in sent)
    decoder = FrameDecoder()
    out = feed_all(decoder, data.draw(chunkings(stream)))
    empty = (FrameErrorKind.TOO_SHORT, 6)  # the one payload refused: b""
    assert summary(out) == [p if p else empty for p in sent]
    assert not any(isinstance(i, Frame) and i.recovered for i in out)
    stats = decoder.stats()
    n_empty = sent.count(b"")
    assert (stats.frames, stats.bytes_in) == (len(sent) - n_empty, len(stream))
    assert (stats.bytes_dropped, stats.error_total) == (6 * n_empty, n_empty)
    assert (stats.buffered, stats.discarding) == (0, False)


@given(st.data(), st.sampled_from((250, 504)), st.binary(min_size=504, max_size=504))
def test_firmware_form_of_a_254_run_is_accepted(data: st.DataObject, size: int, raw: bytes) -> None:
    # The firmware always ends with a code byte: FF <254 bytes> 01 (§2.3).
    payload = _zero_free(raw[:size])
    alt = alt_form(encode_frame(payload))
    assume(alt is not None)  # the CRC must have no zero byte for the run to reach the end
    assert alt is not None
    out = feed_all(FrameDecoder(), data.draw(chunkings(alt + encode_frame(b"next"))))
    assert out == [Frame(payload), Frame(b"next")]


@given(st.data(), payloads(400))
def test_max_frame_size_is_exact(data: st.DataObject, payload: bytes) -> None:
    frame = encode_frame(payload)
    size = len(frame) - 1  # the bound counts encoded bytes, not the delimiter
    chunks = data.draw(chunkings(frame + frame))
    assert feed_all(FrameDecoder(max_frame_size=size), chunks) == [Frame(payload)] * 2
    if size - 1 >= CRC_SIZE + 2:
        smaller = FrameDecoder(max_frame_size=size - 1)
        out = feed_all(smaller, chunks)
        assert out == [FrameError(FrameErrorKind.OVERSIZE, size + 1)] * 2
        assert smaller.stats().bytes_dropped == 2 * (size + 1)


def test_decoder_rejects_bad_bounds() -> None:
    with pytest.raises(ValueError, match="max_frame_size"):
        FrameDecoder(max_frame_size=CRC_SIZE + 1)
    with pytest.raises(ValueError, match="resync_window"):
        FrameDecoder(resync_window=-1)
    assert FrameDecoder().max_frame_size == DEFAULT_MAX_FRAME_SIZE


# --------------------------------------------------------------------------- garbage


@dataclass(frozen=True)
class Piece:
    """One piece of the stream: a frame sent intact, a corrupted one, or garbage."""

    kind: str  # "frame", "corrupt" or "garbage"
    wire: bytes
    payload: bytes = b""


def _corrupt(frame: bytes, how: str, at: int, mask: int) -> bytes:
    body = bytearray(frame[:-1])
    i = at % len(body)
    if how == "flip":
        body[i] ^= mask
        return bytes(body) + b"\x00"
    if how == "cut":  # a piece missing from the middle
        return bytes(body[:i] + body[i + 1 :]) + b"\x00"
    if how == "truncate":  # the tail and the delimiter lost: it runs into what follows
        return bytes(body[: max(i, 1)])
    return bytes(body)  # "no_delimiter": only the delimiter lost


GARBAGE = st.one_of(
    st.binary(min_size=1, max_size=40),
    st.binary(min_size=1, max_size=40).map(_zero_free),
    st.sampled_from((b"UART Queue full!\r\n", b"UART Queue full!", b"\x00", b"\x00\x00\x00")),
    st.integers(1, 2 * DEFAULT_MAX_FRAME_SIZE).map(lambda n: b"\x41" * n),
)


@st.composite
def streams(draw: st.DrawFn) -> list[Piece]:
    """Valid frames, corrupted frames and garbage, in any order."""
    unique = draw(st.lists(payloads(260), min_size=1, max_size=8, unique=True))
    pieces: list[Piece] = []
    for payload in unique:
        for _ in range(draw(st.integers(0, 2))):
            pieces.append(Piece("garbage", draw(GARBAGE)))
        frame = encode_frame(payload)
        if draw(st.integers(0, 3)) == 0:
            how = draw(st.sampled_from(("flip", "cut", "truncate", "no_delimiter")))
            at = draw(st.integers(0, len(frame)))
            mask = draw(st.integers(1, 255))
            pieces.append(Piece("corrupt", _corrupt(frame, how, at, mask), payload))
        else:
            pieces.append(Piece("frame", frame, payload))
    return pieces


def _on_line(payload: bytes, stream: bytes) -> int:
    """The wire size of ``payload``'s frame if either COBS form of it is in ``stream``, else 0."""
    frame = encode_frame(payload)
    if frame in stream:
        return len(frame)
    alt = alt_form(frame)
    return len(alt) if alt is not None and alt in stream else 0


def _garbage_runs(pieces: Sequence[Piece]) -> list[bytes]:
    """Stretches of pure garbage between two sent frames (intact or not)."""
    runs, run = [], b""
    for piece in pieces:
        if piece.kind == "garbage":
            run += piece.wire
        elif run:
            runs.append(run)
            run = b""
    return [*runs, run] if run else runs


@given(st.data(), streams())
def test_garbage_never_makes_or_costs_an_untouched_frame(
    data: st.DataObject, pieces: list[Piece]
) -> None:
    # Garbage that holds a valid frame of its own (by a 2^-32 chance, or
    # because a shrinker found one) is not the decoder's fault: left out.
    for run in _garbage_runs(pieces):
        assume(not frames_of(FrameDecoder().feed(run + b"\x00")))

    stream = b"".join(p.wire for p in pieces) + b"\x00"
    decoder = FrameDecoder()
    out = feed_all(decoder, data.draw(chunkings(stream)))

    # A frame may only come out if its exact bytes are on the line: sent
    # intact, or put back together by chance (a frame that lost only its
    # delimiter, followed by a 0x00; two corruptions that cancel out; a lost
    # delimiter followed by 01 00, which is the firmware's form of a frame
    # ending in a 254 run).
    on_line = {p.payload: _on_line(p.payload, stream) for p in pieces}
    order = {p.payload: i for i, p in enumerate(pieces) if on_line[p.payload]}
    got = frames_of(out)
    assert all(p in order for p in got), "a frame came out that is not on the line"
    indices = [order[p] for p in got]
    assert indices == sorted(set(indices))
    # Every intact frame that garbage did not touch (one that starts right
    # after a delimiter, or at the start) comes out.
    for i, piece in enumerate(pieces):
        untouched = i == 0 or pieces[i - 1].wire.endswith(b"\x00")
        if piece.kind == "frame" and untouched:
            assert i in indices, f"untouched frame {i} lost"
    # Every byte is either in a frame that came out or counted as dropped.
    dropped = sum(e.dropped for e in errors_of(out))
    assert dropped + sum(on_line[p] for p in got) == len(stream)
    stats = decoder.stats()
    assert stats.bytes_in == len(stream)
    assert stats.bytes_dropped == dropped
    assert stats.frames == len(got)
    assert stats.buffered == 0
    assert sum(stats.errors.values()) == len(errors_of(out))


@given(st.data(), st.binary(max_size=300).map(_zero_free), payloads(240))
def test_frame_behind_garbage_is_recovered(
    data: st.DataObject, garbage: bytes, payload: bytes
) -> None:
    # Board text right before a frame, no delimiter between (§6.2 #5, §9.1 #9).
    frame = encode_frame(payload)
    body_len = len(frame) - 1
    stream = garbage + frame
    out = feed_all(FrameDecoder(), data.draw(chunkings(stream)))
    expected_recovery = body_len <= DEFAULT_RESYNC_WINDOW and len(stream) - 1 <= (
        DEFAULT_MAX_FRAME_SIZE
    )
    if not garbage:
        assert out == [Frame(payload)]
    elif expected_recovery:
        whole = decode_frame_body(stream[:-1])
        assume(not isinstance(whole, bytes))  # garbage + frame valid as a whole: 2^-32
        assert out == [
            FrameError(FrameErrorKind.GARBAGE_PREFIX, len(garbage), garbage[:32]),
            Frame(payload, recovered=True),
        ]
    else:
        assert frames_of(out) == []
        assert sum(e.dropped for e in errors_of(out)) == len(stream)


@given(st.data(), st.binary(max_size=2000))
def test_no_input_raises_and_every_byte_is_counted(data: st.DataObject, junk: bytes) -> None:
    stream = junk + b"\x00"
    decoder = FrameDecoder(max_frame_size=256)
    out = feed_all(decoder, data.draw(chunkings(stream)))
    assert all(isinstance(i, Frame | FrameError) for i in out)
    dropped = sum(e.dropped for e in errors_of(out))
    assert dropped + sum(len(encode_frame(p)) for p in frames_of(out)) <= len(stream)
    assert decoder.stats().bytes_dropped == dropped
    assert decoder.stats().bytes_in == len(stream)
    assert decoder.stats().buffered == 0


@given(
    st.data(),
    st.integers(0, 60_000),
    st.sampled_from((16, 255, DEFAULT_MAX_FRAME_SIZE)),
    st.sampled_from((b"A", b"\xff", b"UART Queue full!\r\n")),
)
def test_garbage_flood_stays_within_the_bound(
    data: st.DataObject, n: int, bound: int, pattern: bytes
) -> None:
    flood = (pattern * (n // len(pattern) + 1))[:n]
    # At most ~2000 reads: byte-at-a-time feeding of a small flood, bigger
    # reads of a big one (60,000 one-byte feeds took ~0.5 s an example).
    size = data.draw(st.integers(max(1, n // 2000), 4096))
    decoder = FrameDecoder(max_frame_size=bound)
    for i in range(0, n, size):
        decoder.feed(flood[i : i + size])
        assert decoder.stats().buffered <= bound
    assert decoder.stats().discarding == (n > bound)
    out = decoder.feed(b"\x00" + encode_frame(b"after"))
    assert out[-1] == Frame(b"after")
    errors = errors_of(out)
    if n > bound:
        assert errors == [FrameError(FrameErrorKind.OVERSIZE, n + 1)]
    assert sum(e.dropped for e in errors) == n + 1
    stats = decoder.stats()
    assert stats.bytes_dropped == n + 1
    assert stats.bytes_in == n + 1 + len(encode_frame(b"after"))


def test_megabyte_flood_in_one_call_is_not_buffered() -> None:
    decoder = FrameDecoder()
    decoder.feed(b"\x7e" * (1 << 20))
    assert decoder.stats().buffered == 0
    assert decoder.stats().discarding
    assert decoder.stats().bytes_dropped == 1 << 20
    assert decoder.feed(b"\x00") == [FrameError(FrameErrorKind.OVERSIZE, (1 << 20) + 1)]


# --------------------------------------------------------------------------- each kind


def _one(stream: bytes, **kw: int) -> list[Item]:
    return FrameDecoder(**kw).feed(stream)


@pytest.mark.parametrize(
    ("stream", "kind"),
    [
        (b"\x00", FrameErrorKind.EMPTY),
        (b"\x05\x61\x62\x00", FrameErrorKind.COBS),
        (b"\x01\x00", FrameErrorKind.TOO_SHORT),
        (b"\x01\x01\x01\x01\x01\x00", FrameErrorKind.TOO_SHORT),
        (b"\x04\x11\x22\x33\x00", FrameErrorKind.TOO_SHORT),
        (b"\x05\x11\x22\x33\x44\x00", FrameErrorKind.TOO_SHORT),
        (b"\x06\x11\x22\x33\x44\x55\x00", FrameErrorKind.CRC_MISMATCH),
    ],
)
def test_each_error_kind(stream: bytes, kind: FrameErrorKind) -> None:
    (err,) = _one(stream)
    assert isinstance(err, FrameError)
    assert (err.kind, err.dropped) == (kind, len(stream))


def test_crc_must_be_big_endian() -> None:
    payload = b"\x08\x05"
    little = (zlib.crc32(payload)).to_bytes(4, "little")
    (err,) = _one(cobs.encode(payload + little) + b"\x00")
    assert isinstance(err, FrameError)
    assert err.kind is FrameErrorKind.CRC_MISMATCH


@given(payloads(200), st.integers(0, 10_000), st.integers(0, 7))
def test_any_single_bit_flip_is_rejected(payload: bytes, at: int, bit: int) -> None:
    frame = bytearray(encode_frame(payload))
    frame[at % (len(frame) - 1)] ^= 1 << bit
    out = _one(bytes(frame) + encode_frame(b"next"))
    # CRC32 detects every single-bit error in the body; a flip in a code byte
    # changes the body too. Nothing but "next" comes out.
    assert frames_of(out) == [b"next"]


def test_error_sample_and_counters() -> None:
    decoder = FrameDecoder(resync_window=0)
    text = b"x" * 100
    (err,) = decoder.feed(text + b"\x00")
    assert isinstance(err, FrameError)
    assert err.sample == text[:32]
    decoder.feed(b"\x00")
    stats = decoder.stats()
    assert stats.errors[FrameErrorKind.EMPTY] == 1
    assert stats.error_total == 1  # empty frames are harmless and not in the total


def test_reset_drops_the_partial_frame_and_counts_it() -> None:
    decoder = FrameDecoder(max_frame_size=16)
    frame = encode_frame(b"hello")
    decoder.feed(frame[:5])
    decoder.reset()
    assert decoder.stats().bytes_dropped == 5
    assert decoder.feed(frame) == [Frame(b"hello")]
    decoder.feed(b"z" * 40)  # discarding an oversize run
    decoder.reset()
    assert decoder.stats().bytes_dropped == 45
    assert not decoder.stats().discarding
    assert decoder.feed(frame) == [Frame(b"hello")]


@pytest.mark.parametrize("wrap", [bytes, bytearray, memoryview])
def test_feed_takes_any_bytes_like(wrap: Callable[[bytes], bytes]) -> None:
    assert FrameDecoder().feed(wrap(encode_frame(b"abc"))) == [Frame(b"abc")]
    assert FrameDecoder().feed(wrap(b"")) == []


def test_board_limits() -> None:
    # §2.4: 256-byte buffers with an 8-bit counter; our decoder's default is
    # generous on top of that so a bigger future board is not rejected.
    assert BOARD_MAX_FRAME == 255
    assert DEFAULT_MAX_FRAME_SIZE >= BOARD_MAX_FRAME
    assert DEFAULT_RESYNC_WINDOW == BOARD_MAX_FRAME


def test_a_frame_glued_to_the_end_of_a_flood_is_recovered() -> None:
    """A flood of non-zero bytes, then a valid frame with no 0x00 between them."""
    frame = encode_frame(b"\x08\x01payload")
    for chunk in (1, 7, 4096, None):
        decoder = FrameDecoder(max_frame_size=1024)
        stream = b"\x41" * 100_000 + frame + encode_frame(b"\x08\x02next")
        items: list[Frame | FrameError] = []
        if chunk is None:
            items = decoder.feed(stream)
        else:
            for i in range(0, len(stream), chunk):
                items += decoder.feed(stream[i : i + chunk])
                assert decoder.stats().buffered <= 1024
        frames = [i for i in items if isinstance(i, Frame)]
        assert [f.payload for f in frames] == [b"\x08\x01payload", b"\x08\x02next"]
        assert frames[0].recovered
        errors = [i for i in items if isinstance(i, FrameError)]
        assert [e.kind for e in errors] == [FrameErrorKind.OVERSIZE]
        assert errors[0].dropped == 100_000  # the flood exactly, not the frame
        assert decoder.stats().bytes_dropped == 100_000


# ------------------------------------------------------------- edges (mutation testing)


def _bad_crc(payload: bytes) -> bytes:
    """The frame of ``payload`` with its CRC's last byte flipped, without delimiter."""
    body = payload + ((crc32(payload) ^ 0x01).to_bytes(4, "big"))
    encoded: bytes = cobs.encode(body)
    return encoded


def test_recovered_frames_are_counted() -> None:
    decoder = FrameDecoder(max_frame_size=64)
    out = decoder.feed(b"junk" + encode_frame(b"one"))  # behind garbage, in its window
    assert out == [FrameError(FrameErrorKind.GARBAGE_PREFIX, 4, b"junk"), Frame(b"one", True)]
    assert decoder.stats().recovered == 1
    out = decoder.feed(b"\x41" * 100 + encode_frame(b"two"))  # at the end of an oversize run
    assert out[-1] == Frame(b"two", recovered=True)
    assert decoder.feed(encode_frame(b"three")) == [Frame(b"three")]  # not recovered
    stats = decoder.stats()
    assert (stats.frames, stats.recovered) == (3, 2)


def test_a_bad_frame_of_exactly_max_frame_size_is_not_oversize() -> None:
    payload = bytes(range(1, 58))  # zero-free: COBS adds one byte, 57 + 4 + 1 = 62
    bad = _bad_crc(payload)
    assert len(bad) == 62
    decoder = FrameDecoder(max_frame_size=62, resync_window=0)
    assert decoder.feed(bad + b"\x00") == [
        FrameError(FrameErrorKind.CRC_MISMATCH, 63, bad[:32]),
    ]
    assert decoder.feed(encode_frame(payload)) == [Frame(payload)]  # a good one is taken
    # One byte more is oversize, whether it comes in one read or byte by byte.
    decoder = FrameDecoder(max_frame_size=61, resync_window=0)
    assert decoder.feed(bad + b"\x00") == [FrameError(FrameErrorKind.OVERSIZE, 63)]
    decoder = FrameDecoder(max_frame_size=61, resync_window=0)
    out = [item for byte in bad + b"\x00" for item in decoder.feed(bytes([byte]))]
    assert out == [FrameError(FrameErrorKind.OVERSIZE, 63)]


def test_a_partial_frame_of_exactly_max_frame_size_stays_buffered() -> None:
    frame = encode_frame(bytes(range(1, 58)))
    decoder = FrameDecoder(max_frame_size=62)
    decoder.feed(frame[:30])
    decoder.feed(frame[30:-1])
    assert (decoder.stats().buffered, decoder.stats().discarding) == (62, False)
    assert decoder.feed(b"\x00") == [Frame(bytes(range(1, 58)))]


def test_the_shortest_frame_at_the_end_of_an_oversize_run_is_recovered() -> None:
    frame = encode_frame(b"\x07")  # 6 bytes and the delimiter: the shortest valid frame
    assert len(frame) == 7
    for chunk in (1, 1000):
        decoder = FrameDecoder(max_frame_size=32)
        stream = b"\x41" * 50 + frame
        out = [i for n in range(0, len(stream), chunk) for i in decoder.feed(stream[n : n + chunk])]
        assert out == [FrameError(FrameErrorKind.OVERSIZE, 50), Frame(b"\x07", recovered=True)]


def test_one_garbage_byte_before_a_frame() -> None:
    decoder = FrameDecoder()
    assert decoder.feed(b"\x41" + encode_frame(b"ab")) == [
        FrameError(FrameErrorKind.GARBAGE_PREFIX, 1, b"\x41"),
        Frame(b"ab", recovered=True),
    ]


def test_recovery_looks_only_inside_the_resync_window() -> None:
    frame = encode_frame(b"0123456789")
    assert len(frame) == 16  # 15 bytes and the delimiter
    stream = b"junk" + frame
    assert FrameDecoder(resync_window=15).feed(stream)[-1] == Frame(b"0123456789", True)
    (err,) = FrameDecoder(resync_window=14).feed(stream)
    assert isinstance(err, FrameError)
    assert err.kind is not FrameErrorKind.GARBAGE_PREFIX
    assert err.dropped == len(stream)
    # At the end of an oversize run too.
    flood = b"\x41" * 100 + frame
    assert FrameDecoder(max_frame_size=50, resync_window=15).feed(flood)[-1] == Frame(
        b"0123456789", True
    )
    assert FrameDecoder(max_frame_size=50, resync_window=14).feed(flood) == [
        FrameError(FrameErrorKind.OVERSIZE, len(flood))
    ]


def test_resync_window_is_capped_at_max_frame_size() -> None:
    # A window larger than the largest frame cannot look further back than it.
    flood = b"\x41" * 100 + encode_frame(b"0123456789")
    out = FrameDecoder(max_frame_size=14, resync_window=500).feed(flood)
    assert out == [FrameError(FrameErrorKind.OVERSIZE, len(flood))]


def test_smallest_max_frame_size_takes_the_shortest_frame() -> None:
    decoder = FrameDecoder(max_frame_size=6)
    assert decoder.max_frame_size == 6
    assert decoder.feed(encode_frame(b"\x07")) == [Frame(b"\x07")]
    with pytest.raises(ValueError, match=">= 6"):
        FrameDecoder(max_frame_size=5)
    with pytest.raises(ValueError, match="resync_window"):
        FrameDecoder(resync_window=-1)
    (err,) = FrameDecoder(resync_window=0).feed(b"x" + encode_frame(b"ab"))  # recovery off
    assert isinstance(err, FrameError)


def test_reset_while_not_discarding_counts_only_the_buffer() -> None:
    decoder = FrameDecoder()
    decoder.feed(b"abc")
    decoder.reset()
    decoder.reset()  # nothing buffered, not discarding: nothing more dropped
    assert decoder.stats().bytes_dropped == 3


def test_an_empty_frame_is_one_byte_with_no_sample() -> None:
    decoder = FrameDecoder()
    assert decoder.feed(b"\x00\x00") == [FrameError(FrameErrorKind.EMPTY, 1, b"")] * 2
    assert decoder.stats().bytes_dropped == 2


def test_every_recovery_is_counted() -> None:
    decoder = FrameDecoder()
    stream = b"".join(b"??" + encode_frame(bytes([65 + i])) for i in range(3))
    out = decoder.feed(stream + encode_frame(b"plain"))
    assert frames_of(out) == [b"A", b"B", b"C", b"plain"]
    stats = decoder.stats()
    assert (stats.frames, stats.recovered) == (4, 3)
    assert stats.errors[FrameErrorKind.GARBAGE_PREFIX] == 3
