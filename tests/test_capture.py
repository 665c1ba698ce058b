"""The capture format: exact round trips, typed errors, bounded rotation, no I/O error escapes."""

from __future__ import annotations

import dataclasses
import errno
import struct
import threading
import zlib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaiabot_sensors import capture
from jaiabot_sensors._version import __version__
from jaiabot_sensors.capture import (
    MAGIC,
    VERSION,
    BadMagic,
    CaptureMeta,
    CaptureWriter,
    CorruptCapture,
    Record,
    RecordKind,
    TruncatedCapture,
    UnsupportedVersion,
    capture_files,
    decode_call,
    decode_engine_config,
    decode_processing,
    encode_call,
    encode_engine_config,
    encode_processing,
    read_capture,
    session_files,
)
from jaiabot_sensors.processing import ProcessingSettings
from jaiabot_sensors.settings import (
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
    SensorSettings,
)

#: The fixed part of a header: magic, version, flags.
FIXED_HEADER = 12
#: A whole header of a first file (its meta names a 32-digit session, file 0).
HEADER = len(capture._header(CaptureMeta("0" * 32, 0, __version__).to_json()))

_KINDS_WITH_DATA = st.sampled_from(["rx", "tx", "call", "engine"])
_KINDS_WITHOUT = st.sampled_from(["open", "close", "tick"])
_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)


@st.composite
def records(draw: st.DrawFn) -> tuple[str, float, float, bytes]:
    if draw(st.booleans()):
        kind = draw(_KINDS_WITH_DATA)
        data = draw(st.one_of(st.binary(max_size=40), st.binary(min_size=127, max_size=300)))
    else:
        kind, data = draw(_KINDS_WITHOUT), b""
    return kind, draw(_ANY_FLOAT), draw(_ANY_FLOAT), data


def _bits(x: float) -> bytes:
    return struct.pack(">d", x)


def _key(r: tuple[str, float, float, bytes] | Record) -> tuple[str, bytes, bytes, bytes]:
    if isinstance(r, Record):
        return r.kind.value, _bits(r.now), _bits(r.wall), r.data
    return r[0], _bits(r[1]), _bits(r[2]), r[3]


def write(path: Path, recs: list[tuple[str, float, float, bytes]], **kw: Any) -> CaptureWriter:
    with CaptureWriter(path, **kw) as w:
        for r in recs:
            w.record(*r)
    return w


@given(st.lists(records(), max_size=30))
def test_every_record_reads_back_bit_for_bit(
    tmp_path_factory: pytest.TempPathFactory, recs: list[tuple[str, float, float, bytes]]
) -> None:
    path = tmp_path_factory.mktemp("rt") / "c.capture"
    write(path, recs)
    reader = read_capture(path)
    assert reader.version == VERSION
    assert [_key(r) for r in reader] == [_key(r) for r in recs]
    assert reader.truncated is None
    assert reader.records == len(recs)


def test_header_layout(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    write(path, [("tick", 1.5, 2.5, b"")])
    raw = path.read_bytes()
    assert raw[:8] == MAGIC
    assert raw[8:12] == b"\x00\x02\x00\x00"
    # meta: LEB128 length, JSON, CRC32 of the JSON
    length = raw[12]
    assert length < 128
    meta = raw[13 : 13 + length]
    assert raw[13 + length : 17 + length] == struct.pack(">I", zlib.crc32(meta))
    assert CaptureMeta.from_json(meta).file == 0
    assert 17 + length == HEADER
    # kind, now, wall, length 0, CRC32 of all that.
    body = b"\x05" + struct.pack(">dd", 1.5, 2.5) + b"\x00"
    assert raw[HEADER:] == body + struct.pack(">I", zlib.crc32(body))


def test_length_is_a_varint(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    write(path, [("rx", 0.0, 0.0, b"x" * 300)])
    raw = path.read_bytes()
    assert raw[HEADER + 17 : HEADER + 19] == bytes([0x80 | (300 & 0x7F), 300 >> 7])


def test_not_a_capture(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    path.write_bytes(b"hello world, not a capture")
    with pytest.raises(BadMagic):
        read_capture(path)
    path.write_bytes(b"\x8aJSX")
    with pytest.raises(BadMagic):
        read_capture(path)


def test_another_version(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    path.write_bytes(MAGIC + b"\x00\x03\x00\x00")
    with pytest.raises(UnsupportedVersion) as info:
        read_capture(path)
    assert info.value.version == 3


RECS = [
    ("engine", 0.5, 1.5, encode_engine_config()),
    ("open", 1.0, 2.0, b""),
    ("tx", 1.0, 2.0, b"\x05hello\x00"),
    ("rx", 1.25, 2.25, bytes(range(1, 200))),
    ("tick", 1.35, 2.35, b""),
    ("close", 1.5, 2.5, b""),
]


@given(st.data())
def test_a_cut_anywhere_keeps_every_complete_record(
    tmp_path_factory: pytest.TempPathFactory, data: st.DataObject
) -> None:
    path = tmp_path_factory.mktemp("cut") / "c.capture"
    write(path, RECS)
    raw = path.read_bytes()
    cut = data.draw(st.integers(0, len(raw) - 1))
    path.write_bytes(raw[:cut])
    ends = _record_ends(raw)
    complete = sum(1 for e in ends if e <= cut)
    reader = read_capture(path)
    got = list(reader)
    assert [_key(r) for r in got] == [_key(r) for r in RECS[:complete]]
    if cut in ends or cut == HEADER:
        assert reader.truncated is None
    else:
        assert reader.truncated is not None
        assert reader.truncated.records == complete
        assert reader.truncated.offset == ([HEADER, *ends][complete] if cut >= HEADER else 0)
        with pytest.raises(TruncatedCapture):
            list(read_capture(path, strict=True))


def _record_ends(raw: bytes) -> list[int]:
    ends, pos = [], HEADER
    while pos < len(raw):
        length, shift, p = 0, 0, pos + 17
        while True:
            b = raw[p]
            p += 1
            length |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                break
        pos = p + length + 4
        ends.append(pos)
    return ends


@given(st.data())
def test_a_damaged_byte_is_never_a_wrong_record(
    tmp_path_factory: pytest.TempPathFactory, data: st.DataObject
) -> None:
    path = tmp_path_factory.mktemp("flip") / "c.capture"
    write(path, RECS)
    raw = bytearray(path.read_bytes())
    at = data.draw(st.integers(FIXED_HEADER, len(raw) - 1))  # the meta too
    raw[at] ^= data.draw(st.integers(1, 255))
    path.write_bytes(bytes(raw))
    got: list[Record] = []
    corrupt: CorruptCapture | None = None
    reader = None
    try:
        reader = read_capture(path)  # a damaged header meta is refused at once
        got.extend(reader)
    except CorruptCapture as exc:
        corrupt = exc
    if corrupt is not None:
        assert corrupt.records == len(got)
    else:
        assert reader is not None
        # A damaged length can make the record run past the end: a truncation.
        assert reader.truncated is not None
    # Whatever was yielded is a prefix of what was written, and stops before the damage.
    assert [_key(r) for r in got] == [_key(r) for r in RECS[: len(got)]]
    assert len(got) < len(RECS)


@given(st.data())
def test_resync_skips_only_the_damaged_record(
    tmp_path_factory: pytest.TempPathFactory, data: st.DataObject
) -> None:
    """Issue 15.10: one flipped bit mid-capture lost every record after it."""
    path = tmp_path_factory.mktemp("resync") / "c.capture"
    write(path, RECS)
    raw = bytearray(path.read_bytes())
    ends = _record_ends(bytes(raw))
    at = data.draw(st.integers(HEADER, len(raw) - 1))
    raw[at] ^= data.draw(st.integers(1, 255))
    path.write_bytes(bytes(raw))
    hit = next(i for i, end in enumerate(ends) if at < end)
    reader = read_capture(path, resync=True)
    got = list(reader)
    assert [_key(r) for r in got] == [_key(r) for i, r in enumerate(RECS) if i != hit]
    if hit == len(RECS) - 1 and reader.truncated is not None:
        assert reader.damaged == 0  # the last record ran past the end: a truncation
    else:
        start = ([HEADER, *ends])[hit]
        assert reader.damaged == 1
        assert reader.skips[0].offset == start
        assert reader.skips[0].size == ends[hit] - start
        assert reader.skips[0].records == hit
    with pytest.raises((CorruptCapture, TruncatedCapture)):  # strict: no resync
        list(read_capture(path, strict=True, resync=True))


def test_a_zero_filled_tail_is_a_truncation(tmp_path: Path) -> None:
    # After a power cut, ext4 can leave the file grown but its last blocks zero.
    path = tmp_path / "c.capture"
    write(path, RECS)
    path.write_bytes(path.read_bytes() + bytes(500))
    reader = read_capture(path)
    assert len(list(reader)) == len(RECS)
    assert reader.truncated is not None


def test_an_empty_file_is_a_truncated_header(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    path.write_bytes(MAGIC[:5])
    reader = read_capture(path)
    assert list(reader) == []
    assert reader.truncated is not None
    assert reader.version is None


# --------------------------------------------------------------------------- writer


def test_rotation_bounds_the_files_and_each_stands_alone(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    engine = encode_engine_config()
    recs = [("engine", 0.0, 0.0, engine), ("open", 0.0, 0.0, b"")]
    recs += [("rx", 0.01 * i, 100 + 0.01 * i, bytes([i % 255 + 1]) * 50) for i in range(1000)]
    w = write(path, recs, max_bytes=4096, backups=3)
    files = capture_files(path)
    last = w.stats().rotations
    assert last > 3
    # Rotated files carry the session and their index: only this run's are ever named.
    assert files == [
        *(path.with_name(f"c.capture.{w.session}.{n}") for n in range(last - 3, last)),
        path,
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in files)
    kept: list[Record] = []
    for f in files:
        assert f.stat().st_size <= 4096
        body = list(read_capture(f))
        # Every rotated file repeats the engine record, then says it resumes a session.
        assert body[0].kind is RecordKind.ENGINE
        assert body[0].data == engine
        assert body[1].kind is RecordKind.RESUME
        assert body[1].data == b"\x01"  # the port was open
        kept += body[2:]
    # What is left is the newest records, contiguous, in order.
    assert [_key(r) for r in kept] == [_key(r) for r in recs[-len(kept) :]]


def test_an_existing_capture_is_rotated_away_not_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    first = write(path, [("tick", 1.0, 1.0, b"")])
    write(path, [("tick", 2.0, 2.0, b"")])
    # Moved to the name its own header gives it, as if its writer had rotated it.
    assert [r.now for r in read_capture(path.with_name(f"c.capture.{first.session}.0"))] == [1.0]
    assert [r.now for r in read_capture(path)] == [2.0]


def test_no_backups_keeps_one_bounded_file(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    write(
        path, [("rx", float(i), 0.0, b"\x01" * 100) for i in range(200)], max_bytes=4096, backups=0
    )
    assert capture_files(path) == [path]
    assert path.stat().st_size <= 4096
    assert list(read_capture(path))[-1].now == 199.0


def test_a_record_bigger_than_max_bytes_gets_a_file_of_its_own(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    write(path, [("tick", 0.0, 0.0, b""), ("rx", 1.0, 0.0, b"\x01" * 10_000)], max_bytes=4096)
    assert [len(r.data) for r in read_capture(path)][-1] == 10_000


def test_records_are_flushed_by_record_time(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    w = CaptureWriter(path, flush_interval=1.0)
    size = path.stat().st_size
    w.record("tick", 10.0, 0.0)  # the first record is flushed
    after_first = path.stat().st_size
    assert after_first > size
    w.record("tick", 10.5, 0.0)
    assert path.stat().st_size == after_first  # buffered
    w.record("tick", 11.0, 0.0)
    assert path.stat().st_size > after_first  # a second of record time later
    w.record("tick", 11.1, 0.0)
    before = path.stat().st_size
    w.record("close", 11.2, 0.0)  # connection changes go out at once
    assert path.stat().st_size > before
    w.close()


def test_misuse_raises_io_trouble_does_not(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    w = CaptureWriter(path)
    with pytest.raises(ValueError, match="unknown"):
        w.record("bogus", 0.0, 0.0)
    with pytest.raises(ValueError, match="no data"):
        w.record("tick", 0.0, 0.0, b"x")
    with pytest.raises(ValueError, match="resume"):
        w.record("resume", 0.0, 0.0)
    with pytest.raises(TypeError):
        w.record("rx", 0.0, 0.0, "text")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_bytes"):
        CaptureWriter(tmp_path / "x", max_bytes=100)

    class Full:
        def write(self, data: bytes) -> int:
            raise OSError(errno.ENOSPC, "No space left on device")

        def flush(self) -> None:
            raise OSError(errno.ENOSPC, "No space left on device")

        def fileno(self) -> int:
            raise OSError(errno.EBADF, "closed")

        def close(self) -> None:
            pass

    real = w._file
    assert real is not None
    real.close()
    w._file = Full()  # type: ignore[assignment]
    w.record("tick", 1.0, 0.0)  # does not raise
    w.record("tick", 2.0, 0.0)
    stats = w.stats()
    assert stats.error is not None
    assert "No space" in stats.error
    assert stats.records_dropped == 2
    w.close()
    w.close()
    w.record("tick", 3.0, 0.0)
    assert w.stats().records_dropped == 3


def test_two_threads_may_record(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    w = CaptureWriter(path, max_bytes=16_384, backups=100)

    def worker(tag: int) -> None:
        for i in range(500):
            w.record("rx", float(i), float(tag), bytes([tag]) * (i % 40 + 1))

    threads = [threading.Thread(target=worker, args=(t,)) for t in (1, 2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    w.close()
    got = [r for f in capture_files(path) for r in read_capture(f) if r.kind is RecordKind.RX]
    for tag in (1, 2):
        mine = [r for r in got if r.wall == tag]
        assert [r.now for r in mine] == [float(i) for i in range(500)]
        assert all(r.data == bytes([tag]) * (int(r.now) % 40 + 1) for r in mine)


# --------------------------------------------------------------------------- record data


def test_engine_config_round_trips_every_setting() -> None:
    settings = EngineSettings(
        sensors={
            SensorKey(6, 2): SensorSettings(enabled=True, sample_rate=5, required=False),
            SensorKey(6, 1): SensorSettings(
                fluorometer=FluorometerCoefficients(offset=0.1, coefficient=3.3, serial_number=7)
            ),
        },
        default_sensor=SensorSettings(sample_rate=2, first_sample_timeout=2.5, stale_periods=3.0),
        min_send_interval=1.3,
        discovery_backoff=(0.7, 11.0),
        discovery_quiet=0.3,
        silence_timeout=4.1,
        solicit_window=3.3,
        reset_tolerance=1.1,
        metadata_refresh_interval=0.0,
        max_queued_requests=3,
        avoid_zero_crc_lsb=False,
        discovery_retries=1,
    )
    # Every field is set to something else than its default, so each is checked.
    default = EngineSettings()
    for f in dataclasses.fields(EngineSettings):
        assert getattr(settings, f.name) != getattr(default, f.name), f.name
    offset = 1_765_432_100.123_456_7 - 81_234.567_8
    config = decode_engine_config(
        encode_engine_config(settings, epoch_offset=offset, max_frame_size=512)
    )
    assert config.settings == settings
    assert _bits(config.epoch_offset) == _bits(offset)
    assert config.max_frame_size == 512
    assert decode_engine_config(encode_engine_config()).settings == EngineSettings()


def test_engine_config_refuses_what_it_cannot_know() -> None:
    with pytest.raises(ValueError, match="unknown EngineSettings"):
        decode_engine_config(b'{"settings":{"warp_drive":1},"epoch_offset":0,"max_frame_size":9}')
    with pytest.raises(ValueError, match="bad engine record"):
        decode_engine_config(b"\xff")


def test_calls_round_trip_and_only_engine_commands() -> None:
    assert decode_call(encode_call("calibrate", 11, 12.5)) == ("calibrate", (11, 12.5))
    assert decode_call(encode_call("request_metadata")) == ("request_metadata", ())
    with pytest.raises(ValueError, match="recordable"):
        encode_call("connection_lost", 1.0)
    with pytest.raises(ValueError, match="recordable"):
        decode_call(b'{"method":"__init__","args":[]}')
    with pytest.raises(TypeError):
        encode_call("calibrate", object())  # type: ignore[arg-type]


def test_every_kind_has_a_code() -> None:
    codes = [capture._CODE[k] for k in RecordKind]
    assert sorted(codes) == list(range(1, len(RecordKind) + 1))


def test_a_version_1_file_is_still_read(tmp_path: Path) -> None:
    path = tmp_path / "v1.capture"
    body = b"\x05" + struct.pack(">dd", 1.5, 2.5) + b"\x00"
    path.write_bytes(MAGIC + b"\x00\x01\x00\x00" + body + struct.pack(">I", zlib.crc32(body)))
    reader = read_capture(path)
    assert [r.now for r in reader] == [1.5]
    assert reader.version == 1
    assert reader.meta is None
    assert session_files(path) == ([path], [])


def test_every_file_of_a_rotated_capture_names_its_session_and_index(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    recs = [("rx", 0.01 * i, 0.0, b"\x01" * 100) for i in range(200)]
    w = write(path, recs, max_bytes=4096, backups=3)
    metas = []
    for f in capture_files(path):
        reader = read_capture(f)
        list(reader)
        assert reader.meta is not None
        metas.append(reader.meta)
    assert {m.session for m in metas} == {w.session}
    indexes = [m.file for m in metas]
    assert indexes == sorted(indexes)
    assert indexes[-1] == w.stats().rotations
    assert len(indexes) == 4


def test_files_of_an_earlier_session_are_told_apart(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    recs = [("rx", 0.01 * i, 0.0, b"\x01" * 100) for i in range(100)]
    old = write(path, recs, max_bytes=4096, backups=4)  # c.capture.<old>.0 and c.capture
    new = write(path, recs[:3], max_bytes=4096, backups=4)  # moves c.capture aside
    mine, others = session_files(path)
    assert mine == [path]
    assert len(others) >= 2
    for f in others:
        with read_capture(f) as reader:
            assert reader.meta is not None
            assert reader.meta.session == old.session
    with read_capture(path) as reader:
        assert reader.meta is not None
        assert reader.meta.session == new.session


def test_processing_settings_ride_in_the_header_bit_for_bit(tmp_path: Path) -> None:
    ps = ProcessingSettings(
        temperature_sources=(SensorKey(4), SensorKey(5)),
        latitude=41.123456789012345,
        longitude=-70.7,
        analyte_names={2: "rhodamine"},
        assumed_salinity=35.0,
        hampel_window=9,
        ranges={(4, "ph"): (5.5, 9.5), (1, "temperature"): None},
    )
    assert decode_processing(encode_processing(ps)) == ps
    path = tmp_path / "c.capture"
    write(path, [("tick", 1.0, 1.0, b"")], processing=ps)
    with read_capture(path) as reader:
        meta = reader.meta
    assert meta is not None
    assert meta.processing is not None
    assert decode_processing(meta.processing) == ps
    with pytest.raises(ValueError, match="processing"):
        decode_processing({"latitude": 91.0})


# --------------------------------------------------------------------------- files it does not own


def _not_a_capture(path: Path) -> Path:
    path.write_text("the user's own notes\n")
    return path


def test_rotation_never_renames_or_deletes_a_file_it_did_not_make(tmp_path: Path) -> None:
    """Issue 15.1: rotation shifted path.1 -> path.2 ... and deleted path.4, whoever made them."""
    path = tmp_path / "notes.txt"
    neighbours = [_not_a_capture(tmp_path / f"notes.txt.{n}") for n in (1, 2, 3, 4)]
    recs = [("rx", 0.01 * i, 0.0, b"\x01" * 100) for i in range(400)]
    w = write(path, recs, max_bytes=4096, backups=2)
    assert w.stats().rotations > 4
    for f in neighbours:
        assert f.read_text() == "the user's own notes\n"
    mine = [p for p in tmp_path.iterdir() if p not in neighbours]
    assert sorted(mine) == sorted(capture_files(path))
    assert len(mine) == 3  # path and its 2 backups: the oldest of this run were dropped


@pytest.mark.parametrize("kind", ["fifo", "symlink", "dangling symlink", "directory", "foreign"])
def test_a_path_that_is_not_an_earlier_capture_is_refused_and_left_alone(
    tmp_path: Path, kind: str
) -> None:
    import os
    import stat

    path = tmp_path / "c.capture"
    target = _not_a_capture(tmp_path / "target")
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "symlink":
        path.symlink_to(target)
    elif kind == "dangling symlink":
        path.symlink_to(tmp_path / "nowhere")
    elif kind == "directory":
        path.mkdir()
    else:
        _not_a_capture(path)
    before = os.lstat(path)
    with pytest.raises(FileExistsError, match=r"c\.capture"):
        CaptureWriter(path)
    after = os.lstat(path)
    assert (after.st_ino, stat.S_IFMT(after.st_mode)) == (
        before.st_ino,
        stat.S_IFMT(before.st_mode),
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.capture", "target"]
    assert target.read_text() == "the user's own notes\n"


def test_a_device_at_path_is_refused_and_left_a_device(tmp_path: Path) -> None:
    """`--record /dev/full` as root replaced the device with a regular file (issue 15.1)."""
    import os
    import stat

    path = tmp_path / "full"
    try:
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 7))  # a /dev/full of our own
    except PermissionError:
        pytest.skip("mknod needs root")
    with pytest.raises(FileExistsError, match="character device"):
        CaptureWriter(path)
    assert stat.S_ISCHR(os.lstat(path).st_mode)
    assert list(tmp_path.iterdir()) == [path]


def test_a_capture_being_written_is_not_moved_by_a_second_writer(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    with CaptureWriter(path) as first:
        first.record("tick", 1.0, 1.0)
        with pytest.raises(FileExistsError, match="another run"):
            CaptureWriter(path)
        first.record("tick", 2.0, 2.0)
    assert [r.now for r in read_capture(path)] == [1.0, 2.0]
    assert capture_files(path) == [path]


def test_a_file_swapped_in_at_path_stops_the_capture_untouched(tmp_path: Path) -> None:
    path = tmp_path / "c.capture"
    w = CaptureWriter(path, max_bytes=4096)
    w.record("tick", 0.0, 0.0)
    path.unlink()
    _not_a_capture(path)  # someone else's file now, while the writer still writes its own
    for i in range(300):
        w.record("rx", float(i), 0.0, b"\x01" * 100)
    w.close()
    assert path.read_text() == "the user's own notes\n"
    error = w.stats().error
    assert error is not None
    assert "replaced" in error


def test_every_file_of_a_rotated_capture_carries_the_runs_bot_and_session(tmp_path: Path) -> None:
    # The CLI's --record gives the writer the run's identity (specs/json.md §9).
    path = tmp_path / "c.capture"
    recs = [("rx", 0.01 * i, 0.0, b"\x01" * 100) for i in range(200)]
    write(path, recs, max_bytes=4096, backups=3, session="65f0a1b2c3d4e5f6", bot=3)
    metas = []
    for f in capture_files(path):
        with read_capture(f) as reader:
            list(reader)
            assert reader.meta is not None
            metas.append(reader.meta)
    assert len(metas) == 4
    assert {(m.bot, m.session) for m in metas} == {(3, "65f0a1b2c3d4e5f6")}
    # A writer given no bot writes null; a header from before identities has no key.
    write(tmp_path / "n.capture", [], session="65f0a1b2c3d4e5f6")
    with read_capture(tmp_path / "n.capture") as reader:
        assert reader.meta is not None
        assert reader.meta.bot is None
    old = b'{"file":0,"library_version":"0.1.0","processing":null,"session":"' + b"0" * 32 + b'"}'
    assert CaptureMeta.from_json(old).bot is None
    for bad in (b"-1", b"true", b'"3"'):
        with pytest.raises(ValueError, match="bot"):
            CaptureMeta.from_json(old[:-1] + b',"bot":' + bad + b"}")
