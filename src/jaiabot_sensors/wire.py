"""The wire layer: COBS/CRC32 framing and the message codec. Sans-I/O.

A frame on the line, in both directions, is::

    COBS( protobuf bytes || CRC32(protobuf bytes) big-endian ) 0x00

(``specs/wire.md`` is the normative text; facts in specs/reference.md §2).
Nothing here reads a port, a clock or starts a thread: bytes go in, typed frames
and errors come out.

Corruption is data, misuse is an exception: :meth:`FrameDecoder.feed` never
raises on any input and reports each bad frame as a :class:`FrameError`; the
encoders raise :class:`EncodeError` when the caller asks for something the
board cannot take (an incomplete message, a frame of 128 bytes or more).
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass
from typing import Any, TypeVar

from cobs import cobs
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import DecodeError as _PbDecodeError
from google.protobuf.message import EncodeError as _PbEncodeError
from google.protobuf.message import Message
from google.protobuf.unknown_fields import UnknownFieldSet

from jaiabot_sensors.messages import SensorData, SensorRequest

__all__ = [
    "BOARD_MAX_FRAME",
    "CRC_SIZE",
    "DEFAULT_MAX_FRAME_SIZE",
    "MAX_REQUEST_FRAME",
    "DecoderStats",
    "EncodeError",
    "Frame",
    "FrameDecoder",
    "FrameError",
    "FrameErrorKind",
    "MessageError",
    "MessageErrorKind",
    "crc32",
    "decode_frame_body",
    "decode_request",
    "decode_sensor_data",
    "encode_frame",
    "encode_request",
    "encode_sensor_data",
]

DELIMITER = b"\x00"
CRC_SIZE = 4
#: Shortest valid frame body: 1 payload byte + 4 CRC bytes + 1 COBS code byte.
_MIN_FRAME = CRC_SIZE + 2

#: Largest frame the board can send or receive, delimiter included (its COBS
#: buffers are 256 bytes with an 8-bit length counter, §2.4).
BOARD_MAX_FRAME = 255

#: Frames to the board must stay *below* this size, delimiter included: the
#: board's RX DMA does not filter half-transfer events, so a frame of 128 bytes
#: or more is also queued as a bogus 128-byte fragment (§2.4, §6.2 #8).
MAX_REQUEST_FRAME = 127

#: Default bound on one encoded frame (without its delimiter) in the decoder.
#: Generous against the board's 255 so that a future board with bigger buffers
#: is not rejected, small enough to bound memory.
DEFAULT_MAX_FRAME_SIZE = 1024

#: On a bad frame, suffixes of at most this many bytes are tried in search of a
#: valid frame hidden behind garbage (the board's "UART Queue full!" text lands
#: right before the next frame, with no delimiter between them, §6.2 #5).
DEFAULT_RESYNC_WINDOW = BOARD_MAX_FRAME


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC, the zlib/Ethernet CRC both ends use (§2.2)."""
    return zlib.crc32(data) & 0xFFFFFFFF


class EncodeError(ValueError):
    """The caller asked for a frame the board cannot take."""


def encode_frame(payload: bytes) -> bytes:
    """Frame ``payload``: COBS(payload + CRC32 big-endian) followed by one 0x00.

    No leading delimiter is ever written: the board would turn it into an empty
    queue entry and lose the frame (§6.2 #7). An empty payload is framed
    (``01 01 01 01 01 00``) but refused by :class:`FrameDecoder` as
    ``TOO_SHORT``: no message of this link is empty.
    """
    body = bytes(payload) + (zlib.crc32(payload) & 0xFFFFFFFF).to_bytes(4, "big")
    encoded: bytes = cobs.encode(body)
    return encoded + DELIMITER


# --------------------------------------------------------------------------- decoder


class FrameErrorKind(enum.Enum):
    """Why a stretch of bytes between two delimiters was not a frame."""

    #: Two delimiters in a row (or one at the very start). Harmless, but counted.
    EMPTY = "empty"
    #: Not valid COBS (a length code pointing past the end of the frame).
    COBS = "cobs"
    #: No payload: at most the 4 CRC bytes after COBS decoding. An empty
    #: payload is refused too: no message of this link is empty (``time`` is
    #: required), and its CRC is 0, so its frame ``01 01 01 01 01`` sits inside
    #: the encoding of every run of 4+ zero bytes (every double like 10.0):
    #: one corrupted byte there would otherwise make a "valid" frame.
    TOO_SHORT = "too_short"
    #: The CRC over the payload does not match the last 4 bytes.
    CRC_MISMATCH = "crc_mismatch"
    #: More than ``max_frame_size`` bytes without a delimiter; dropped unbuffered.
    OVERSIZE = "oversize"
    #: Bytes in front of a valid frame that was recovered from the same window.
    GARBAGE_PREFIX = "garbage_prefix"


@dataclass(frozen=True, slots=True)
class Frame:
    """One valid frame: its protobuf bytes, CRC already checked and stripped."""

    payload: bytes
    #: True when the frame was found behind garbage in its window (resync).
    recovered: bool = False


@dataclass(frozen=True, slots=True)
class FrameError:
    """A stretch of input that was dropped, and why.

    ``dropped`` counts every input byte given up, the delimiter included, so
    that the sum over errors plus the valid frames' wire sizes equals the
    bytes fed. ``sample`` keeps at most the first 32 dropped bytes, for logs.
    """

    kind: FrameErrorKind
    dropped: int
    sample: bytes = b""


@dataclass(frozen=True, slots=True)
class DecoderStats:
    """A snapshot of a :class:`FrameDecoder`'s counters."""

    bytes_in: int
    frames: int
    recovered: int
    errors: dict[FrameErrorKind, int]
    bytes_dropped: int
    buffered: int
    discarding: bool

    @property
    def error_total(self) -> int:
        """All errors of every kind, except harmless empty frames."""
        return sum(n for kind, n in self.errors.items() if kind is not FrameErrorKind.EMPTY)


_SAMPLE = 32


class FrameDecoder:
    """Splits a byte stream into frames at 0x00 and checks COBS and CRC.

    Feed it whatever the port returns, in any chunking; it returns the frames
    and errors completed by that chunk, in stream order. It never raises on any
    input, never holds more than ``max_frame_size`` bytes, and resynchronises at
    the next 0x00 after any error.
    """

    __slots__ = (
        "_buf",
        "_bytes_dropped",
        "_bytes_in",
        "_discarded",
        "_errors",
        "_frames",
        "_max",
        "_recovered",
        "_resync",
        "_tail",
    )

    def __init__(
        self,
        max_frame_size: int = DEFAULT_MAX_FRAME_SIZE,
        *,
        resync_window: int = DEFAULT_RESYNC_WINDOW,
    ) -> None:
        """Create a decoder.

        Args:
            max_frame_size: largest encoded frame accepted, without its
                delimiter; longer runs are dropped as they arrive and reported
                as one ``OVERSIZE`` error at the next delimiter.
            resync_window: on a bad frame, try its suffixes up to this length
                for a valid frame behind garbage; 0 turns recovery off.

        Raises:
            ValueError: if ``max_frame_size`` cannot hold even a 1-byte payload.
        """
        if max_frame_size < _MIN_FRAME:
            raise ValueError(f"max_frame_size must be >= {_MIN_FRAME}, got {max_frame_size}")
        if resync_window < 0:
            raise ValueError(f"resync_window must be >= 0, got {resync_window}")
        self._max = max_frame_size
        self._resync = min(resync_window, max_frame_size)
        self._buf = bytearray()
        #: the last resync_window bytes of an oversize frame being dropped
        self._tail = bytearray()
        #: bytes of the current (oversize) frame dropped so far; None when not discarding
        self._discarded: int | None = None
        self._bytes_in = 0
        self._frames = 0
        self._recovered = 0
        self._bytes_dropped = 0
        self._errors = dict.fromkeys(FrameErrorKind, 0)

    @property
    def max_frame_size(self) -> int:
        return self._max

    def stats(self) -> DecoderStats:
        """The counters as they stand now."""
        return DecoderStats(
            bytes_in=self._bytes_in,
            frames=self._frames,
            recovered=self._recovered,
            errors=dict(self._errors),
            bytes_dropped=self._bytes_dropped + (self._discarded or 0),
            buffered=len(self._buf),
            discarding=self._discarded is not None,
        )

    def reset(self) -> None:
        """Forget a partial frame (e.g. after the port was reopened). Counters stay."""
        self._bytes_dropped += (self._discarded or 0) + len(self._buf)
        self._buf.clear()
        self._tail.clear()
        self._discarded = None

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame | FrameError]:
        """Take the next bytes of the stream; return what they complete, in order."""
        out: list[Frame | FrameError] = []
        if not data:
            return out
        if not isinstance(data, bytes):
            data = bytes(data)
        self._bytes_in += len(data)
        parts = data.split(DELIMITER)
        tail = parts.pop()
        for part in parts:
            if self._discarded is not None:
                self._keep_tail(part)
                self._end_oversize(self._discarded + len(part), out)
                self._discarded = None
                continue
            body = part
            if self._buf:
                self._buf += part
                body = bytes(self._buf)
                self._buf.clear()
            if len(body) > self._max:
                self._keep_tail(body)
                self._end_oversize(len(body), out)
            else:
                self._frame(body, out)
        if tail:
            if self._discarded is not None:
                self._discarded += len(tail)
                self._keep_tail(tail)
            elif len(self._buf) + len(tail) > self._max:
                # Give the partial frame up now instead of growing: count it,
                # report it at the delimiter that ends it. Keep only its last
                # resync_window bytes: a frame glued to the end of a flood of
                # garbage (no 0x00 between) is found there.
                self._discarded = len(self._buf) + len(tail)
                self._tail.clear()
                self._keep_tail(bytes(self._buf))
                self._keep_tail(tail)
                self._buf.clear()
            else:
                self._buf += tail
        return out

    def _keep_tail(self, data: bytes) -> None:
        # The last resync_window bytes of the run, nothing with recovery off.
        if self._resync:
            self._tail += data[-self._resync :]
            del self._tail[: -self._resync]

    def _end_oversize(self, total: int, out: list[Frame | FrameError]) -> None:
        """An oversize frame of ``total`` bytes ended; ``_tail`` holds its last bytes.

        The longest valid frame ending the run is delivered (recovered), the
        rest reported as one OVERSIZE error.
        """
        tail = bytes(self._tail)
        self._tail.clear()
        n = len(tail)
        for start in range(n):
            payload = _check(tail[start:])
            if isinstance(payload, bytes):
                self._oversize(total - (n - start), out)
                self._frames += 1
                self._recovered += 1
                out.append(Frame(payload, recovered=True))
                return
        self._oversize(total + 1, out)

    # One frame's worth of bytes, delimiter already removed.
    def _frame(self, body: bytes, out: list[Frame | FrameError]) -> None:
        if not body:
            self._error(FrameErrorKind.EMPTY, 1, b"", out)
            return
        kind = _check(body)
        if isinstance(kind, bytes):
            self._frames += 1
            out.append(Frame(kind))
            return
        if self._resync and self._recover(body, out):
            return
        self._error(kind, len(body) + 1, body[:_SAMPLE], out)

    def _recover(self, body: bytes, out: list[Frame | FrameError]) -> bool:
        # Shortest suffixes last: prefer the longest valid frame, so that a
        # valid frame is never cut down to a valid-looking tail of itself.
        n = len(body)
        for start in range(max(1, n - self._resync), n):
            payload = _check(body[start:])
            if isinstance(payload, bytes):
                self._error(FrameErrorKind.GARBAGE_PREFIX, start, body[: min(start, _SAMPLE)], out)
                self._frames += 1
                self._recovered += 1
                out.append(Frame(payload, recovered=True))
                return True
        return False

    def _oversize(self, dropped: int, out: list[Frame | FrameError]) -> None:
        self._error(FrameErrorKind.OVERSIZE, dropped, b"", out)

    def _error(
        self, kind: FrameErrorKind, dropped: int, sample: bytes, out: list[Frame | FrameError]
    ) -> None:
        self._errors[kind] += 1
        self._bytes_dropped += dropped
        out.append(FrameError(kind, dropped, sample))


_cobs_decode = cobs.decode
_crc32 = zlib.crc32
_be32 = struct.Struct(">I").unpack_from


def _check(body: bytes) -> bytes | FrameErrorKind:
    """COBS-decode and CRC-check one frame body: the payload, or why not."""
    try:
        decoded: bytes = _cobs_decode(body)
    except cobs.DecodeError:
        return FrameErrorKind.COBS
    if len(decoded) <= CRC_SIZE:
        return FrameErrorKind.TOO_SHORT
    payload = decoded[:-CRC_SIZE]
    if _crc32(payload) != _be32(decoded, len(decoded) - CRC_SIZE)[0]:
        return FrameErrorKind.CRC_MISMATCH
    return payload


def decode_frame_body(body: bytes) -> bytes | FrameErrorKind:
    """Check one frame body (COBS bytes, no delimiter): its payload, or why not.

    The single-frame form of :class:`FrameDecoder`, for callers (like the
    simulated board) that split the stream themselves. Never raises.
    """
    return _check(bytes(body))


# --------------------------------------------------------------------------- messages


class MessageErrorKind(enum.Enum):
    """Why a frame with a good CRC still did not carry a usable message."""

    #: The protobuf parser rejected the bytes (wire format corrupt).
    DECODE = "decode"
    #: A required field is missing (proto2 parsers do not enforce ``required``).
    MISSING_REQUIRED = "missing_required"
    #: ``metadata.sensor`` holds a value this schema does not know (a newer board).
    UNKNOWN_SENSOR = "unknown_sensor"


@dataclass(frozen=True, slots=True)
class MessageError:
    """A valid frame whose payload is not a usable message. Never partially used."""

    kind: MessageErrorKind
    detail: str
    payload: bytes = b""
    #: For ``UNKNOWN_SENSOR``: the raw enum value the board sent.
    value: int | None = None


_M = TypeVar("_M", bound=Message)


def _decode_detail(exc: Exception) -> str:
    # upb hands a non-UTF-8 string back as bytes (checked after the parse);
    # the pure-Python backend raises UnicodeDecodeError: say the same either way.
    if isinstance(exc, UnicodeDecodeError):
        return f"a string field is not valid UTF-8 ({exc.reason})"
    return str(exc)


def _parse(cls: type[_M], payload: bytes) -> _M | MessageError:
    # Two checks the parser does not do for us: required fields (proto2
    # parsers accept a message without them, §6.2 #3) and UTF-8 in string
    # fields (upb hands non-UTF-8 back as ``bytes`` where the stubs promise
    # ``str``; neither end's nanopb checks either).
    msg = cls()
    try:
        msg.ParseFromString(payload)
    except (_PbDecodeError, UnicodeDecodeError) as exc:
        return MessageError(MessageErrorKind.DECODE, _decode_detail(exc), payload)
    if not msg.IsInitialized():
        return MessageError(
            MessageErrorKind.MISSING_REQUIRED,
            ", ".join(msg.FindInitializationErrors()),  # type: ignore[attr-defined]
            payload,
        )
    bad = _non_utf8_field(msg)
    if bad is not None:
        return MessageError(MessageErrorKind.DECODE, f"{bad} is not valid UTF-8", payload)
    return msg


def _non_utf8_field(msg: Message) -> str | None:
    """The name of the first set string field (at any depth) not holding text, or None.

    Only the fields that can hold a string (:func:`_text_fields`) are looked
    at: a Bar30 sample has none, so it costs two ``HasField``.
    """
    for field in _text_fields(msg.DESCRIPTOR):
        name = field.name
        if field.is_repeated:
            values = getattr(msg, name)
        elif msg.HasField(name):
            values = (getattr(msg, name),)
        else:
            continue
        if field.type == FieldDescriptor.TYPE_STRING:
            if not all(isinstance(v, str) for v in values):
                return str(name)
        else:
            for sub in values:
                inner = _non_utf8_field(sub)
                if inner is not None:
                    return f"{name}.{inner}"
    return None


_TEXT_FIELDS: dict[Any, tuple[FieldDescriptor, ...]] = {}


def _text_fields(descriptor: Any) -> tuple[FieldDescriptor, ...]:
    """The fields of a message type that are strings, or messages that hold one at
    some depth, in declaration order (worked out once per type). ``descriptor``
    is a ``Descriptor`` (the stubs type upb's apart from the Python one)."""
    fields = _TEXT_FIELDS.get(descriptor)
    if fields is None:
        fields = tuple(f for f in descriptor.fields if _holds_text(f, set()))
        _TEXT_FIELDS[descriptor] = fields
    return fields


def _holds_text(field: FieldDescriptor, seen: set[str]) -> bool:
    if field.type == FieldDescriptor.TYPE_STRING:
        return True
    sub = field.message_type
    if sub is None or sub.full_name in seen:  # a recursive type is looked at once
        return False
    seen.add(sub.full_name)
    return any(_holds_text(f, seen) for f in sub.fields)


def decode_sensor_data(payload: bytes) -> SensorData | MessageError:
    """Parse a frame's payload as the board's ``SensorData``. Never raises.

    A message that lacks a required field is an error, not a partial message
    (the original host published partially decoded messages, §6.2 #3). An
    announcement of a sensor type this schema does not know is reported as
    ``UNKNOWN_SENSOR`` with the value, so the caller can say what it ignored.
    """
    result = _parse(SensorData, payload)
    if isinstance(result, MessageError) and result.kind is MessageErrorKind.MISSING_REQUIRED:
        unknown = _unknown_metadata_sensor(payload)
        if unknown is not None:
            return MessageError(
                MessageErrorKind.UNKNOWN_SENSOR,
                f"metadata.sensor = {unknown} is not a known Sensor",
                payload,
                unknown,
            )
    return result


def _unknown_metadata_sensor(payload: bytes) -> int | None:
    # A closed proto2 enum keeps an unknown value as an unknown field of the
    # sub-message, so the required field reads as missing.
    msg = SensorData()
    try:
        msg.ParseFromString(payload)
    except (_PbDecodeError, UnicodeDecodeError):  # pragma: no cover - _parse succeeded
        return None
    if msg.WhichOneof("data") != "metadata" or msg.metadata.HasField("sensor"):
        return None
    unknown = UnknownFieldSet(msg.metadata)
    for i in range(len(unknown)):
        field = unknown[i]
        if field.field_number == 1 and isinstance(field.data, int):
            return field.data
    return None


def decode_request(payload: bytes) -> SensorRequest | MessageError:
    """Parse a frame's payload as a host ``SensorRequest`` (used by the simulator)."""
    return _parse(SensorRequest, payload)


def encode_sensor_data(msg: SensorData) -> bytes:
    """Frame a ``SensorData`` as the board sends it (used by the simulator).

    Raises:
        EncodeError: if a required field is missing.
    """
    try:
        return encode_frame(msg.SerializeToString())
    except _PbEncodeError as exc:
        raise EncodeError(str(exc)) from exc


def encode_request(
    request: SensorRequest,
    *,
    avoid_zero_crc_lsb: bool = True,
    max_frame: int = MAX_REQUEST_FRAME,
) -> bytes:
    """Frame a ``SensorRequest`` for the board.

    Args:
        request: the request; it is not modified.
        avoid_zero_crc_lsb: boards with the old COBS decoder (P0-P2) guess the
            frame length by scanning back for the last non-zero byte, so a
            request whose CRC ends in 0x00 fails their CRC check and is lost
            (about 1 in 256, §2.3, §6.2 #1). The board ignores ``time``'s
            value, so we add 1 µs to it until the CRC's last byte is not zero.
        max_frame: largest frame allowed, delimiter included (default 127, see
            :data:`MAX_REQUEST_FRAME`).

    Raises:
        EncodeError: if a required field is missing or the frame would be
            longer than ``max_frame``.
    """
    msg = request
    try:
        payload = msg.SerializeToString()
        if avoid_zero_crc_lsb and zlib.crc32(payload) & 0xFF == 0:
            msg = SensorRequest()
            msg.CopyFrom(request)
            while zlib.crc32(payload) & 0xFF == 0:
                msg.time = (msg.time + 1) & 0xFFFF_FFFF_FFFF_FFFF
                payload = msg.SerializeToString()
    except _PbEncodeError as exc:
        raise EncodeError(str(exc)) from exc
    frame = encode_frame(payload)
    if len(frame) > max_frame:
        raise EncodeError(
            f"request frame is {len(frame)} bytes; the board takes at most {max_frame}"
        )
    return frame
