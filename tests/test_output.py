"""The --output file: whole rows only, and a write error never ends the run (issue 9.2)."""

from __future__ import annotations

import csv
import errno
import json
import logging
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from jaiabot_sensors.output import IDENTITY_COLUMNS, ReadingWriter
from jaiabot_sensors.processing import csv_header

REAL_WRITE = os.write


class FakeReading:
    """A reading with a row of every column, long enough that a batch is many kB."""

    def __init__(self, n: int) -> None:
        self.n = n

    def csv_row(self) -> dict[str, str]:
        return {name: f"{self.n}-{name}" for name in csv_header()}

    def to_json(self) -> dict[str, Any]:
        return {"event": "reading", "n": self.n, "pad": "x" * 200}


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def failing_write(after_bytes: int) -> Callable[[int, bytes], int]:
    """os.write that lets ``after_bytes`` through, then fails with ENOSPC, as a full disk does."""
    budget = [after_bytes]
    real = REAL_WRITE

    def write(fd: int, data: bytes) -> int:
        if budget[0] <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        n = real(fd, bytes(data[: budget[0]]))
        budget[0] -= n
        return n

    return write


def output_events(caplog: pytest.LogCaptureFixture, event: str) -> int:
    return sum(event in r.getMessage() for r in caplog.records)


def test_dev_full_drops_rows_reports_once_and_never_raises(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    link = tmp_path / "full.csv"
    link.symlink_to("/dev/full")  # every write: ENOSPC
    caplog.set_level(logging.INFO, logger="jaiabot_sensors")
    writer = ReadingWriter(link, flush_every=10)
    for n in range(35):
        writer.write(FakeReading(n))
    writer.close()
    stats = writer.stats()
    assert stats.rows == 0
    assert stats.rows_dropped == 35
    assert stats.errors == 4  # three full batches and the rest at close
    assert stats.last_error is not None
    assert stats.last_error.startswith("ENOSPC")
    assert output_events(caplog, "output_failed") == 1


def test_a_partial_write_is_cut_back_to_the_last_whole_row(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "readings.csv"
    writer = ReadingWriter(path, flush_every=10)
    for n in range(10):
        writer.write(FakeReading(n))  # header and 10 rows reach the file
    size = path.stat().st_size
    monkeypatch.setattr(os, "write", failing_write(2500))  # ~4.5 rows
    for n in range(10, 20):
        writer.write(FakeReading(n))
    monkeypatch.undo()
    text = path.read_bytes()
    assert text.endswith(b"\r\n")  # never ends mid-row
    rows = read_rows(path)
    assert [int(r["sensor"].split("-")[0]) for r in rows] == list(range(len(rows)))
    kept = len(rows) - 10
    assert 0 < kept < 10  # some of the batch reached the disk, the torn row did not
    assert len(text) > size
    stats = writer.stats()
    assert stats.rows == len(rows)
    assert stats.rows_dropped == 10 - kept
    assert stats.error is not None
    # Space again: writing resumes, with whole rows.
    for n in range(20, 30):
        writer.write(FakeReading(n))
    writer.close()
    rows = read_rows(path)
    columns = {*IDENTITY_COLUMNS, *csv_header()}  # the identity's, empty when none was given
    assert all(set(r) == columns and None not in r.values() for r in rows)
    assert [int(r["sensor"].split("-")[0]) for r in rows][-10:] == list(range(20, 30))
    assert writer.stats().rows == len(rows)
    assert writer.stats().error is None
    assert writer.stats().rows + writer.stats().rows_dropped == 30


def test_when_the_torn_row_cannot_be_cut_the_next_row_starts_on_a_fresh_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "readings.jsonl"
    writer = ReadingWriter(path, flush_every=5)

    def no_truncate(fd: int, length: int) -> None:
        raise OSError(errno.EINVAL, "Invalid argument")

    monkeypatch.setattr(os, "ftruncate", no_truncate)
    monkeypatch.setattr(os, "write", failing_write(600))  # 2 lines and a bit
    for n in range(5):
        writer.write(FakeReading(n))
    monkeypatch.setattr(os, "write", REAL_WRITE)
    for n in range(5, 10):
        writer.write(FakeReading(n))
    writer.close()
    lines = path.read_text().split("\n")
    assert lines[-1] == ""
    parsed = []
    torn = 0
    for line in lines[:-1]:
        try:
            parsed.append(json.loads(line)["n"])
        except json.JSONDecodeError:
            torn += 1
    assert torn == 1  # the one torn line stays apart ...
    assert parsed == [0, 1, 5, 6, 7, 8, 9]  # ... and every line after it is whole
    assert writer.stats().rows == 7


def test_a_removed_directory_is_reported_and_writing_resumes_when_it_is_back(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="jaiabot_sensors")
    folder = tmp_path / "card"
    folder.mkdir()
    path = folder / "readings.csv"
    writer = ReadingWriter(path, flush_every=5)
    for n in range(5):
        writer.write(FakeReading(n))
    shutil.rmtree(folder)  # the card is gone; the old fd would write into nothing
    for n in range(5, 15):
        writer.write(FakeReading(n))
    stats = writer.stats()
    assert stats.rows_dropped == 10
    assert stats.error is not None
    assert "ENOENT" in stats.error
    folder.mkdir()
    for n in range(15, 20):
        writer.write(FakeReading(n))
    writer.close()
    rows = read_rows(path)  # a new file, with its own header
    assert [int(r["sensor"].split("-")[0]) for r in rows] == list(range(15, 20))
    assert writer.stats().error is None
    assert output_events(caplog, "output_failed") == 1
    assert output_events(caplog, "output_resumed") == 1


def test_an_earlier_runs_torn_row_is_kept_apart(tmp_path: Path) -> None:
    path = tmp_path / "readings.jsonl"
    path.write_text('{"event":"reading","n":0}\n{"event":"read')  # killed mid-line
    with ReadingWriter(path, flush_every=1) as writer:
        writer.write(FakeReading(1))
    lines = path.read_text().splitlines()
    assert lines[1] == '{"event":"read'
    assert json.loads(lines[2])["n"] == 1


def test_appending_to_a_csv_writes_no_second_header(tmp_path: Path) -> None:
    path = tmp_path / "readings.csv"
    for run in range(2):
        with ReadingWriter(path) as writer:
            writer.write(FakeReading(run))
    rows = read_rows(path)
    assert [r["sensor"] for r in rows] == ["0-sensor", "1-sensor"]


def read_only_directory(tmp_path: Path) -> Path:
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        return ro
    if os.access("/sys", os.W_OK) and Path("/sys/kernel").is_dir():
        # root ignores mode bits; sysfs refuses new files even to root
        return Path("/sys")
    pytest.skip("no read-only directory for root here")  # pragma: no cover


@pytest.mark.parametrize("where", ["missing", "read-only", "a directory"])
def test_an_unwritable_path_raises_at_start(tmp_path: Path, where: str) -> None:
    path = {
        "missing": tmp_path / "nope" / "r.csv",
        "read-only": read_only_directory(tmp_path) / "r.csv",
        "a directory": tmp_path / "dir.csv",
    }[where]
    if where == "a directory":
        path.mkdir()
    with pytest.raises((FileNotFoundError, PermissionError, IsADirectoryError)):
        ReadingWriter(path)


# --------------------------------------------------------------------------- files it does not own


@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_another_programs_file_is_refused_and_left_alone(tmp_path: Path, suffix: str) -> None:
    """Issue 15.1: --output appended its rows to whatever file was at the path."""
    path = tmp_path / f"theirs{suffix}"
    path.write_text("name,age\nada,36\n")
    with pytest.raises(FileExistsError, match="appends only to a file of readings"):
        ReadingWriter(path)
    assert path.read_text() == "name,age\nada,36\n"


def test_a_named_pipe_is_refused_at_once_not_waited_on(tmp_path: Path) -> None:
    path = tmp_path / "pipe.csv"
    os.mkfifo(path)  # opening it to write would block until someone reads
    with pytest.raises(FileExistsError, match="named pipe"):
        ReadingWriter(path)


def test_a_second_run_on_one_output_is_refused_not_interleaved(tmp_path: Path) -> None:
    """Issue 15 (low): two runs on one --output interleaved a second CSV header."""
    path = tmp_path / "readings.csv"
    with ReadingWriter(path, flush_every=1) as first:
        with pytest.raises(FileExistsError, match="another run"):
            ReadingWriter(path, flush_every=1)
        first.write(FakeReading(0))
        first.write(FakeReading(1))
    with ReadingWriter(path, flush_every=1) as later:  # after it: appended, one header
        later.write(FakeReading(2))
    text = path.read_text()
    assert text.count("host_time,sensor,") == 1
    assert [r["sensor"] for r in read_rows(path)] == ["0-sensor", "1-sensor", "2-sensor"]


def test_a_csv_row_carries_the_readings_identity_in_its_first_columns(tmp_path: Path) -> None:
    path = tmp_path / "readings.csv"
    with ReadingWriter(path, flush_every=1) as writer:
        session = "65f0a1b2c3d4e5f6"
        writer.write(FakeReading(0), identity={"bot": 7, "session": session, "seq": 1})
        writer.write(FakeReading(1), identity={"bot": None, "session": session, "seq": 2})
    header = path.read_text().splitlines()[0].split(",")
    assert header[:3] == ["bot", "session", "seq"]
    rows = read_rows(path)
    assert [(r["bot"], r["session"], r["seq"]) for r in rows] == [
        ("7", "65f0a1b2c3d4e5f6", "1"),
        ("", "65f0a1b2c3d4e5f6", "2"),  # no bot id: empty, as JSON's null
    ]


def test_a_json_line_without_text_gets_the_identity_keys(tmp_path: Path) -> None:
    path = tmp_path / "readings.jsonl"
    with ReadingWriter(path, flush_every=1) as writer:
        writer.write(FakeReading(0), identity={"bot": 3, "session": "65f0a1b2c3d4e5f6", "seq": 9})
    (line,) = path.read_text().splitlines()
    obj = json.loads(line)
    assert (obj["n"], obj["bot"], obj["session"], obj["seq"]) == (0, 3, "65f0a1b2c3d4e5f6", 9)
