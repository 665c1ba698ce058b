"""The outbox (fleet/outbox.py, specs/outbox.md).

Order, acks, the bound, restarts, the lock, a full disk (a real one: a small
tmpfs), and a kill -9 in the middle of appending.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from jaiabot_sensors.fleet.outbox import (
    Outbox,
    OutboxError,
    OutboxLocked,
    OutboxRecord,
)
from jaiabot_sensors.fleet.topics import Kind


def rec(seq: int, kind: Kind = "reading", session: str = "s1", size: int = 100) -> OutboxRecord:
    payload = (f'{{"seq":{seq}}}'.encode()).ljust(size, b" ")
    return OutboxRecord(session, kind, seq, f"t/{kind}", payload)


def seqs(box: Outbox, kind: str | None = None) -> list[int]:
    return [r.seq for r in box.rows(0, 10**6) if kind is None or r.kind == kind]


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_rows_come_back_in_append_order_with_their_payloads(tmp_path: Path) -> None:
    with Outbox(tmp_path) as box:
        assert box.append([rec(1), rec(1, "science"), rec(2)]).journaled
        box.append([rec(3), rec(1, "health")])
        rows = box.rows(0, 100)
        assert [(r.kind, r.seq) for r in rows] == [
            ("reading", 1),
            ("science", 1),
            ("reading", 2),
            ("reading", 3),
            ("health", 1),
        ]
        assert rows[0].payload == rec(1).payload
        assert rows[0].topic == "t/reading"
        assert [r.id for r in rows] == sorted(r.id for r in rows)
        # A cursor: after an id, a limit, an upper end.
        assert [r.seq for r in box.rows(rows[1].id, 2)] == [2, 3]
        assert [r.seq for r in box.rows(0, 100, upto=rows[2].id)] == [1, 1, 2]
        assert box.last_id() == rows[-1].id


def test_ack_deletes_exactly_the_ranges_of_that_session_and_kind(tmp_path: Path) -> None:
    with Outbox(tmp_path) as box:
        box.append([rec(i) for i in range(1, 11)])
        box.append([rec(i, "science") for i in range(1, 4)])
        box.append([rec(i, session="s2") for i in range(1, 4)])
        assert box.ack("s1", "reading", [(2, 4), (7, 7)]) == 4
        assert seqs(box, "reading") == [1, 5, 6, 8, 9, 10, 1, 2, 3]
        assert seqs(box, "science") == [1, 2, 3]
        # An ack of rows already gone deletes nothing and is no error.
        assert box.ack("s1", "reading", [(2, 4)]) == 0
        assert box.backlog == 12
        st = box.stats()
        assert st.backlog == 12
        assert st.backlog_by_kind == {"reading": 9, "science": 3, "health": 0}
        assert st.backlog_bytes == 12 * 100


def test_the_bound_evicts_the_oldest_and_counts_them_with_their_ranges(tmp_path: Path) -> None:
    # 10 rows of 100 bytes fit in 1000 bytes; the 11th pushes out the oldest.
    mb = 1000 / (1024 * 1024)
    with Outbox(tmp_path, max_mb=mb) as box:
        box.append([rec(i) for i in range(1, 9)])
        box.append([rec(1, "science"), rec(2, "science")])
        assert box.stats().dropped == 0
        result = box.append([rec(9), rec(10), rec(11)])
        assert result.journaled
        assert result.evicted == 3
        assert seqs(box) == [4, 5, 6, 7, 8, 1, 2, 9, 10, 11]
        box.ack("s1", "reading", [(5, 6)])
        box.append([rec(i) for i in range(12, 17)])  # 8 + 5 rows: 3 go, 4, 7, 8
        st = box.stats()
        assert st.dropped == 6
        assert st.dropped_by_kind["reading"] == 6
        assert st.backlog_bytes <= 1000
        report = box.sessions("s1")["s1"]
        assert report.dropped_ranges["reading"] == [[1, 4], [7, 8]]
        assert report.dropped == {"reading": 6, "science": 0, "health": 0}
        assert report.last_seq == {"reading": 16, "science": 2, "health": 0}


def test_everything_survives_a_reopen_drops_and_last_seq_too(tmp_path: Path) -> None:
    mb = 500 / (1024 * 1024)
    with Outbox(tmp_path, max_mb=mb) as box:
        box.append([rec(i) for i in range(1, 8)])
        box.ack("s1", "reading", [(6, 6)])
    with Outbox(tmp_path, max_mb=mb) as box:
        assert seqs(box) == [3, 4, 5, 7]
        assert box.backlog == 4
        assert box.stats().backlog_bytes == 400
        report = box.sessions("s2")
        assert set(report) == {"s1", "s2"}
        assert report["s1"].dropped_ranges["reading"] == [[1, 2]]
        assert report["s1"].last_seq["reading"] == 7
        assert report["s1"].backlog["reading"] == 4
        assert report["s2"].last_seq == {"reading": 0, "science": 0, "health": 0}


def test_a_session_with_nothing_left_is_forgotten_at_the_next_open(tmp_path: Path) -> None:
    with Outbox(tmp_path) as box:
        box.append([rec(1), rec(1, session="s2")])
        box.ack("s1", "reading", [(1, 1)])
        assert set(box.sessions()) == {"s2"}
    with Outbox(tmp_path) as box:
        assert set(box.sessions("s3")) == {"s2", "s3"}


def test_a_second_owner_is_refused_in_this_process_and_in_another(tmp_path: Path) -> None:
    with Outbox(tmp_path):
        with pytest.raises(OutboxLocked):
            Outbox(tmp_path)
        code = (
            "import sys\nfrom jaiabot_sensors.fleet.outbox import Outbox, OutboxLocked\n"
            "try:\n    Outbox(sys.argv[1])\nexcept OutboxLocked:\n    sys.exit(7)\n"
        )
        done = subprocess.run(
            [sys.executable, "-c", code, str(tmp_path)], check=False, env=os.environ.copy()
        )
        assert done.returncode == 7
    with Outbox(tmp_path) as box:  # released on close
        assert box.backlog == 0


def test_an_unwritable_directory_and_a_newer_schema_are_typed_errors(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutboxError):
        Outbox(blocker / "outbox")
    import sqlite3

    (tmp_path / "new").mkdir()
    db = sqlite3.connect(tmp_path / "new" / "outbox.sqlite3")
    db.execute("PRAGMA user_version=99")
    db.close()
    with pytest.raises(OutboxError, match="schema 99"):
        Outbox(tmp_path / "new")
    Outbox(tmp_path / "new2").close()  # the lock of the refused one was released
    with pytest.raises(ValueError, match="sync"):
        Outbox(tmp_path / "x", sync="fast")  # type: ignore[arg-type]


@pytest.mark.parametrize("sync", ["normal", "full"])
def test_the_sync_setting_reaches_sqlite(tmp_path: Path, sync: str) -> None:
    with Outbox(tmp_path, sync=sync) as box:  # type: ignore[arg-type]
        level = box._writer.execute("PRAGMA synchronous").fetchone()[0]
        assert level == {"normal": 1, "full": 2}[sync]
        assert box._writer.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert box.stats().sync == sync


# ---------------------------------------------------------------------- a full disk


@contextlib.contextmanager
def small_disk(directory: Path) -> Iterator[str]:
    """A 512 KiB tmpfs at ``directory`` (as root); ``"max_page_count"`` where
    mounting is refused, and the test caps the database instead."""
    directory.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(directory)],
        capture_output=True,
        check=False,
    )
    if done.returncode != 0:
        yield "max_page_count"
        return
    try:
        yield "tmpfs"
    finally:
        subprocess.run(["umount", "-l", str(directory)], check=True)


def _fill(path: Path) -> None:
    with path.open("wb") as out:
        while True:
            out.write(b"\0" * 4096)
            out.flush()


def _fill_until_refused(box: Outbox) -> int:
    seq = 0
    for _ in range(10_000):
        batch = [rec(seq + i, size=2000) for i in range(1, 6)]
        if not box.append(batch).journaled:
            return seq
        seq += 5
    raise AssertionError("the disk never filled")


def test_a_full_disk_is_counted_never_raised_and_journaling_comes_back(
    tmp_path: Path, record_property: Callable[[str, object], None]
) -> None:
    clock = Clock()
    directory = tmp_path / "disk"
    with small_disk(directory) as how:
        record_property("disk_full_by", how)
        print(f"disk full by {how}")
        filler = directory / "filler"
        cap = None
        if how == "tmpfs":
            # Most of the space taken by someone else: the outbox fills it fast.
            filler.write_bytes(b"\0" * 300 * 1024)
        else:
            cap = 40
        with Outbox(directory, clock=clock, max_page_count=cap) as box:
            kept = _fill_until_refused(box)
            assert kept > 0
            st = box.stats()
            assert st.unjournaled == 5
            assert st.error is not None
            assert "disk full" in st.error
            assert seqs(box) == list(range(1, kept + 1))  # the refused batch left nothing
            # Within the back-off nothing is tried: counted at once.
            assert not box.append([rec(kept + 6)]).journaled
            assert box.unjournaled == 6
            # A delete needs room too: an ack on the full disk deletes
            # nothing, is counted, and is not raised (the publisher's thread).
            if how == "tmpfs":
                rest = directory / "rest"
                with pytest.raises(OSError, match="No space"):
                    _fill(rest)  # the last free blocks too
                assert box.ack("s1", "reading", [(1, kept)]) == 0
                assert box.stats().ack_failures == 1
                assert seqs(box) == list(range(1, kept + 1))
                rest.unlink()
            # Space comes back (someone deletes a file; the hub acks rows).
            if how == "tmpfs":
                filler.unlink()
            box.ack("s1", "reading", [(1, kept)])
            clock.now += 1.0
            result = box.append([rec(kept + 7, size=2000)])
            assert result.journaled
            st = box.stats()
            assert st.error is None
            assert st.unjournaled == 6
            assert seqs(box) == [kept + 7]


def test_the_back_off_doubles_while_the_disk_stays_full(tmp_path: Path) -> None:
    clock = Clock()
    with Outbox(tmp_path, clock=clock, max_page_count=30) as box:
        kept = _fill_until_refused(box)
        batch = [rec(kept + i, size=2000) for i in range(1, 6)]
        for wait in (1.0, 2.0, 4.0):
            clock.now += wait - 0.01
            assert not box.append(batch).journaled  # inside the back-off: not tried
            clock.now += 0.01
            assert not box.append(batch).journaled  # tried, refused again
        assert box.unjournaled == 5 * 7
        assert box._retry_delay == 16.0  # four refusals: 1 -> 2 -> 4 -> 8 -> 16 s


# ---------------------------------------------------------------------- kill -9


_WRITER = textwrap.dedent(
    """
    import sys
    from jaiabot_sensors.fleet.outbox import Outbox, OutboxRecord
    box = Outbox(sys.argv[1], sync="normal")
    seq = 0
    while True:
        batch = [OutboxRecord("s", "reading", seq + i, "t", b"x" * 300) for i in range(1, 21)]
        box.append(batch)
        seq += 20
        sys.stdout.write(f"{seq}\\n")
        sys.stdout.flush()
    """
)


def test_kill_9_mid_append_loses_no_committed_batch(tmp_path: Path) -> None:
    child = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(tmp_path)],
        stdout=subprocess.PIPE,
        env=os.environ.copy(),
    )
    assert child.stdout is not None
    committed = 0
    for line in child.stdout:
        committed = int(line)
        if committed >= 4000:
            break
    child.send_signal(signal.SIGKILL)
    child.wait()
    # What it reported before the signal, past the line read above.
    for line in child.stdout.read().splitlines():
        committed = int(line)
    child.stdout.close()
    with Outbox(tmp_path) as box:
        got = seqs(box)
    # Every batch reported committed is there, whole; at most the batch being
    # written when the signal came is there too (committed, not yet reported).
    assert got[:committed] == list(range(1, committed + 1))
    assert len(got) - committed in (0, 20)
    assert len(got) % 20 == 0


# ---------------------------------------------------------------------- what it says and reports


def _logged(caplog: pytest.LogCaptureFixture, event: str) -> list[dict[str, object]]:
    keys = ("directory", "error", "max_bytes", "evicted", "backlog_bytes")
    return [
        {k: r.__dict__[k] for k in keys if k in r.__dict__}
        for r in caplog.records
        if r.name == "jaiabot_sensors.fleet.outbox" and r.getMessage() == event
    ]


def test_a_bad_setting_is_refused_with_its_value(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"^sync must be 'normal' or 'full': 'fast'$"):
        Outbox(tmp_path, sync="fast")  # type: ignore[arg-type]
    for bad in (0, -1.0, float("nan")):
        with pytest.raises(ValueError, match=rf"^max_mb must be > 0: {bad!r}$"):
            Outbox(tmp_path, max_mb=bad)
    with Outbox(tmp_path, max_mb=2.5) as box:
        assert box.max_bytes == 2_621_440
        assert box.stats().max_bytes == 2_621_440
        assert box.sync == "normal"


def test_the_refusals_name_the_directory(tmp_path: Path) -> None:
    with Outbox(tmp_path), pytest.raises(OutboxLocked) as err:
        Outbox(tmp_path)
    assert str(err.value) == f"the outbox {tmp_path} is in use by another process"
    assert err.value.__suppress_context__
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutboxError, match=rf"^cannot open the outbox in {blocker}/outbox: "):
        Outbox(blocker / "outbox")
    import sqlite3

    (tmp_path / "new").mkdir()
    db = sqlite3.connect(tmp_path / "new" / "outbox.sqlite3")
    db.execute("PRAGMA user_version=2")
    db.close()
    with pytest.raises(OutboxError) as newer:
        Outbox(tmp_path / "new")
    assert str(newer.value) == (
        f"{tmp_path / 'new' / 'outbox.sqlite3'} has schema 2; this version reads 1"
    )
    # Not a database: SQLite's own error, typed and named.
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "outbox.sqlite3").write_bytes(b"not a database at all" * 100)
    with pytest.raises(OutboxError, match=rf"^cannot open the outbox in {tmp_path / 'junk'}: "):
        Outbox(tmp_path / "junk")
    # The refused opening released its lock: the directory opens once the file is gone.
    (tmp_path / "junk" / "outbox.sqlite3").unlink()
    Outbox(tmp_path / "junk").close()


def test_an_outbox_row_is_the_records_identity_topic_and_line() -> None:
    from jaiabot_sensors.fleet.outbox import outbox_record

    reading = {"event": "reading", "v": 2, "bot": 4, "session": "s", "seq": 3}
    reading |= {"sensor": "PH", "instance": 1}
    r = outbox_record(reading, '{"a":"é"}')
    assert r == OutboxRecord(
        "s", "reading", 3, "jaiabot-sensors/v1/bot/4/reading/PH/1", '{"a":"é"}'.encode()
    )
    science = {"event": "science", "v": 2, "bot": 4, "session": "s", "seq": 9, "sensor": "PH"}
    assert outbox_record(science, "{}") == OutboxRecord(
        "s", "science", 9, "jaiabot-sensors/v1/bot/4/science", b"{}"
    )


def test_an_append_says_what_it_did(tmp_path: Path) -> None:
    with Outbox(tmp_path) as box:
        empty = box.append([])
        assert empty.journaled
        assert empty.last_id is None
        assert empty.evicted == 0
        assert box.last_id() == 0
        first = box.append([rec(1), rec(2)])
        assert first.journaled
        assert first.last_id == box.last_id() == box.rows(0, 10)[-1].id
        assert first.evicted == 0
        assert box.append([rec(3)]).last_id == box.last_id()
        # A limit of rows, and an upper end below the first row.
        assert [r.seq for r in box.rows(0, 1)] == [1]
        assert box.rows(0, 10, upto=0) == []
        assert box.ack("s1", "reading", []) == 0
        ids = [r.id for r in box.rows(0, 10)]
        assert box.ack_rows("s1", "reading", [(2, 3), (1, 1)]) == [ids[1], ids[2], ids[0]]
        assert box.backlog == 0


def test_the_health_objects_carry_every_number_under_its_key(tmp_path: Path) -> None:
    from jaiabot_sensors.fleet.outbox import SessionReport

    wall = Clock()
    mb = 1000 / (1024 * 1024)
    with Outbox(tmp_path, max_mb=mb, wall=wall, sync="full") as box:
        st = box.stats()
        assert st.oldest_age is None
        box.append([rec(1), rec(2, size=50)])
        wall.now += 7.5
        box.append([rec(1, "health")])
        st = box.stats()
        assert st.oldest_age == 7.5
        wall.now -= 100  # a wall clock set back: no negative age
        assert box.stats().oldest_age == 0.0
        wall.now += 100
        assert st.to_json() == {
            "directory": str(tmp_path),
            "backlog": 3,
            "backlog_bytes": 250,
            "backlog_by_kind": {"reading": 2, "science": 0, "health": 1},
            "oldest_age": 7.5,
            "dropped": 0,
            "dropped_by_kind": {"reading": 0, "science": 0, "health": 0},
            "unjournaled": 0,
            "error": None,
            "max_bytes": 1000,
            "ack_failures": 0,
            "sync": "full",
            "evicting": False,
        }
        box.append([rec(i, "science") for i in range(1, 10)])  # 1150 bytes: 2 rows go
        report = box.sessions()["s1"]
        assert report.to_json() == {
            "last_seq": {"reading": 2, "science": 9, "health": 1},
            "backlog": {"reading": 0, "science": 9, "health": 1},
            "dropped": {"reading": 2, "science": 0, "health": 0},
            "dropped_ranges": {"reading": [[1, 2]], "science": [], "health": []},
        }
        st = box.stats()
        assert st.dropped == 2
        assert st.dropped_by_kind == {"reading": 2, "science": 0, "health": 0}
        assert st.evicting
        js = SessionReport({"a": 1}, {}, {}, {"a": [[1, 2]]}).to_json()
        assert js == {
            "last_seq": {"a": 1},
            "backlog": {},
            "dropped": {},
            "dropped_ranges": {"a": [[1, 2]]},
        }


def test_an_eviction_episode_is_logged_once_and_ends_under_nine_tenths(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level("INFO", logger="jaiabot_sensors.fleet.outbox")
    mb = 1000 / (1024 * 1024)
    with Outbox(tmp_path, max_mb=mb) as box:
        box.append([rec(i) for i in range(1, 11)])  # exactly the bound: nothing goes
        assert box.stats().dropped == 0
        assert box.append([rec(11)]).evicted == 1
        assert box.append([rec(12), rec(13)]).evicted == 2
        assert box.stats().evicting
        assert _logged(caplog, "outbox_full_evicting_oldest") == [
            {"directory": str(tmp_path), "max_bytes": 1000, "evicted": 1}
        ]
        box.ack("s1", "reading", [(4, 4)])
        box.append([rec(14, size=1)])  # 910 bytes: not under 900 yet
        assert box.stats().evicting
        box.ack("s1", "reading", [(5, 5)])
        box.append([rec(15, size=1)])  # 820 bytes
        assert not box.stats().evicting
        assert _logged(caplog, "outbox_below_bound") == [
            {"directory": str(tmp_path), "backlog_bytes": 820}
        ]
        assert box.sessions()["s1"].dropped_ranges["reading"] == [[1, 3]]


def test_drops_of_other_series_are_ranges_of_their_own(tmp_path: Path) -> None:
    mb = 300 / (1024 * 1024)
    with Outbox(tmp_path, max_mb=mb) as box:
        box.append([rec(1), rec(1, session="s2"), rec(5)])
        box.append([rec(6), rec(2, session="s2"), rec(7)])  # the first three go
        report = box.sessions()
        assert report["s1"].dropped_ranges["reading"] == [[1, 1], [5, 5]]
        assert report["s2"].dropped_ranges["reading"] == [[1, 1]]
        box.append([rec(8)])  # 6 goes: joins [5, 5]
        assert box.sessions()["s1"].dropped_ranges["reading"] == [[1, 1], [5, 6]]
        assert box.sessions()["s1"].dropped["reading"] == 3


def test_the_last_seq_is_the_highest_appended_even_unjournaled(tmp_path: Path) -> None:
    with Outbox(tmp_path) as box:
        box.append([rec(5), rec(3)])
        box.append([rec(2)])
        assert box.sessions()["s1"].last_seq["reading"] == 5
    with Outbox(tmp_path) as box:
        assert box.sessions()["s1"].last_seq["reading"] == 5
        box.append([rec(4)])
        assert box.sessions()["s1"].last_seq["reading"] == 5


def test_a_full_disk_is_logged_once_and_its_end_too(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level("INFO", logger="jaiabot_sensors.fleet.outbox")
    clock = Clock()
    with Outbox(tmp_path, clock=clock, max_page_count=30) as box:
        kept = _fill_until_refused(box)
        assert len(_logged(caplog, "outbox_write_failed")) == 1  # at the first refusal
        clock.now += 1.0
        assert not box.append([rec(kept + 1, size=2000) for _ in range(5)]).journaled
        warned = _logged(caplog, "outbox_write_failed")
        assert len(warned) == 1  # not again while the disk stays full
        assert warned[0]["directory"] == str(tmp_path)
        assert box.error == f"outbox not written (disk full?): {warned[0]['error']}"
        assert box.stats().error == box.error
        assert _logged(caplog, "outbox_journaling_again") == []
        box.ack("s1", "reading", [(1, kept)])
        clock.now += 2.0
        assert box.append([rec(kept + 2)]).journaled
        assert _logged(caplog, "outbox_journaling_again") == [{"directory": str(tmp_path)}]
        assert box._retry_delay == 1.0  # the back-off starts again from the first
        assert box.append([rec(kept + 3)]).journaled
        assert len(_logged(caplog, "outbox_journaling_again")) == 1


def test_what_counts_as_a_full_disk() -> None:
    import errno
    import sqlite3

    from jaiabot_sensors.fleet.outbox import _disk_full

    def coded(code: int | None, text: str = "x") -> sqlite3.Error:
        exc = sqlite3.OperationalError(text)
        if code is not None:
            exc.sqlite_errorcode = code
        return exc

    assert _disk_full(coded(13))
    assert _disk_full(coded(10))
    assert _disk_full(coded(10 | 3 << 8))  # SQLITE_IOERR_WRITE: an extended code
    assert not _disk_full(coded(5))  # SQLITE_BUSY
    assert not _disk_full(coded(13 << 8))
    assert _disk_full(coded(None, "database or disk is full"))
    assert _disk_full(coded(None, "disk I/O error"))
    assert not _disk_full(coded(None, "database is locked"))
    for e in (errno.ENOSPC, errno.EDQUOT, errno.EIO):
        assert _disk_full(OSError(e, "x"))
    assert not _disk_full(OSError(errno.EACCES, "x"))
    assert not _disk_full(ValueError("disk is full"))


def test_an_eviction_of_more_rows_than_one_read_holds(tmp_path: Path) -> None:
    # The oldest rows are read 512 at a time; 700 to go take two reads.
    mb = 1000 / (1024 * 1024)
    with Outbox(tmp_path, max_mb=mb) as box:
        box.append([OutboxRecord("s1", "reading", i, "t", b"x") for i in range(1, 1001)])
        result = box.append([OutboxRecord("s1", "science", 1, "t", b"y" * 700)])
        assert result.evicted == 700
        assert box.backlog == 301
        assert box.stats().backlog_bytes == 1000
        assert box.sessions()["s1"].dropped_ranges["reading"] == [[1, 700]]
        assert seqs(box, "reading") == list(range(701, 1001))


def test_the_last_seq_of_refused_batches_is_kept_in_memory(tmp_path: Path) -> None:
    clock = Clock()
    with Outbox(tmp_path, clock=clock, max_page_count=30) as box:
        kept = _fill_until_refused(box)
        refused = box.append([rec(kept + 20)])
        assert refused.journaled is False  # inside the back-off
        assert box.append([rec(kept + 6)]).journaled is False
        assert box.append([rec(1, session="s9")]).journaled is False
        assert box.sessions()["s1"].last_seq["reading"] == kept + 20
        assert box.sessions("s9")["s9"].last_seq == {"reading": 1, "science": 0, "health": 0}
        clock.now += 1.0
        assert box.append([rec(kept + 7, size=2000) for _ in range(5)]).journaled is False
        # SQLite's own words are kept.
        assert box.error is not None
        assert box.error.startswith("outbox not written (disk full?): ")
        assert "full" in box.error.removeprefix("outbox not written (disk full?): ")


class _Failing:
    """The outbox's reader connection, whose deletes fail with ``exc``."""

    def __init__(self, db: object, exc: BaseException) -> None:
        self.db = db
        self.exc = exc

    @property
    def in_transaction(self) -> bool:
        return bool(self.db.in_transaction)  # type: ignore[attr-defined]

    def execute(self, sql: str, *args: object) -> object:
        if sql.startswith("DELETE"):
            raise self.exc
        return self.db.execute(sql, *args)  # type: ignore[attr-defined]


def test_an_ack_that_fails_rolls_back_and_only_a_full_disk_is_counted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sqlite3

    caplog.set_level("INFO", logger="jaiabot_sensors.fleet.outbox")
    with Outbox(tmp_path) as box:
        box.append([rec(1), rec(2)])
        real = box._reader
        full = sqlite3.OperationalError("database or disk is full")
        monkeypatch.setattr(box, "_reader", _Failing(real, full))
        assert box.ack("s1", "reading", [(1, 2)]) == 0
        assert box.ack("s1", "reading", [(1, 2)]) == 0
        assert not real.in_transaction
        assert box.stats().ack_failures == 2
        assert _logged(caplog, "outbox_ack_failed") == [
            {"directory": str(tmp_path), "error": "database or disk is full"}
        ]
        # Anything else is raised, after the rollback.
        for exc in (sqlite3.DatabaseError("malformed"), KeyboardInterrupt()):
            monkeypatch.setattr(box, "_reader", _Failing(real, exc))
            with pytest.raises(type(exc)) as raised:
                box.ack("s1", "reading", [(1, 2)])
            assert raised.value is exc
            assert not real.in_transaction
        assert box.stats().ack_failures == 2
        monkeypatch.setattr(box, "_reader", real)
        assert box.ack("s1", "reading", [(1, 2)]) == 2
        assert box.backlog == 0
