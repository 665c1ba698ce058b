"""`export` and `plot` as file handlers: bounded memory, damaged captures, atomic writes.

Issue 15.10, 15.12 and the low items about export's messages and plot's legend.
"""

from __future__ import annotations

import csv
import errno
import gc
import json
import os
import stat
import tracemalloc
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from science_dive import dive_readings, write_jsonl
from test_replay import RecordedSession

from jaiabot_sensors.capture import CaptureWriter
from jaiabot_sensors.cli import main
from jaiabot_sensors.products.series import Series, build_series
from jaiabot_sensors.products.source import load_records
from jaiabot_sensors.sim import Scenario, SimConfig, SimulatedBoard


@pytest.fixture(scope="module")
def dive_capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 62 s dive recorded as the runtime records it (the simulated P3 board)."""
    path = tmp_path_factory.mktemp("dive") / "dive.jsc"
    board = SimulatedBoard(SimConfig(profile="p3", scenario=Scenario(kind="dive")), now=81_230.0)
    with CaptureWriter(path) as rec:
        session = RecordedSession(board, rec)
        session.open()
        session.run(62.0)
        session.close()
    return path


def csv_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))[1:]  # the units row


def test_loading_keeps_columns_not_records(tmp_path: Path) -> None:
    """Issue 15.12: every merged record was kept as an object (1.2 GB for a 6 h capture)."""
    jsonl = write_jsonl(dive_readings(), tmp_path / "dive.jsonl")
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        loaded = load_records(jsonl)
        gc.collect()
        kept = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    n = len(loaded.records)
    assert n > 1000
    # About 300 bytes a record in compact columns (a record object: about 4 kB).
    assert kept / n < 800, f"{kept / n:.0f} bytes a record"


def test_a_flipped_byte_mid_capture_costs_one_record_not_the_rest(
    dive_capture: Path, tmp_path: Path
) -> None:
    """Issue 15.10: one flipped bit lost everything after it (274 -> 149) and exited 0."""
    whole = tmp_path / "whole.csv"
    result = CliRunner().invoke(main, ["export", str(dive_capture), "-o", str(whole)])
    assert result.exit_code == 0, result.output
    assert "damaged" not in result.output
    n = len(csv_rows(whole))
    assert n > 400
    damaged = tmp_path / "damaged.jsc"
    raw = bytearray(dive_capture.read_bytes())
    raw[len(raw) // 2] ^= 0x10
    damaged.write_bytes(bytes(raw))

    out = tmp_path / "out.csv"
    result = CliRunner().invoke(main, ["export", str(damaged), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "1 damaged record(s) skipped" in result.stderr
    assert "1 damaged skipped" in result.stdout
    assert len(csv_rows(out)) >= n - 2  # one rx read lost: a reading or two, not half the dive

    strict = tmp_path / "strict.csv"
    result = CliRunner().invoke(main, ["export", "--strict", str(damaged), "-o", str(strict)])
    assert result.exit_code == 1
    assert "--strict: nothing written" in result.stderr
    assert not strict.exists()


def test_a_sample_the_processor_raises_on_is_reported_and_the_export_still_made(
    dive_capture: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A driver bug: the live link counts and skips the sample; export went down with it."""
    from jaiabot_sensors.events import Sample
    from jaiabot_sensors.processing import Processor, Reading

    process = Processor.process

    def buggy(self: Processor, sample: Sample, host_time: float) -> Reading:
        if str(sample.key) == "TSYS01__SENSOR/1":
            raise ValueError("driver bug")
        return process(self, sample, host_time)

    monkeypatch.setattr(Processor, "process", buggy)
    out = tmp_path / "dive.csv"
    result = CliRunner().invoke(main, ["export", str(dive_capture), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output
    said = [line for line in result.stderr.splitlines() if "not processed" in line]
    assert len(said) == 1
    assert said[0].startswith(f"{dive_capture}: TSYS01__SENSOR/1: ")
    assert said[0].endswith(" sample(s) not processed (ValueError: driver bug)")
    rows = csv_rows(out)
    assert len(rows) > 400
    # The record took its temperature from the other sensors, never the TSYS01.
    assert "TSYS01__SENSOR/1" not in {r["temperature_source"] for r in rows}
    assert any(r["temperature"] for r in rows)


def test_a_file_that_is_no_capture_is_named_as_such(tmp_path: Path) -> None:
    """Issue 15 (low): export of a non-capture said "no EC readings in it?"."""
    junk = tmp_path / "photo.jpg"
    junk.write_bytes(bytes(range(256)) * 40)
    result = CliRunner().invoke(main, ["export", str(junk), "-o", str(tmp_path / "x.csv")])
    assert result.exit_code == 1
    assert "not a capture" in result.stderr
    assert "EC readings" not in result.stderr


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("", "it is empty"),
        ("1\n[2]\n", "no line is a JSON object"),
        ('{"lat": 41.5}\n{"lat": 41.6}\n', "none of its 2 JSON objects is an event"),
    ],
)
@pytest.mark.parametrize("command", ["export", "plot"])
def test_a_jsonl_of_no_readings_is_named_as_such(
    tmp_path: Path, command: str, text: str, why: str
) -> None:
    """Issue 15 (low): such a file got "no EC readings in it?" (or "no line is a JSON object")."""
    if command == "plot":
        pytest.importorskip("matplotlib")
    src = tmp_path / "positions.jsonl"
    src.write_text(text)
    out = tmp_path / ("x.csv" if command == "export" else "x.png")
    result = CliRunner().invoke(main, [command, str(src), "-o", str(out)])
    assert result.exit_code == 1
    said = " ".join(result.stderr.split())
    assert "not a capture (it does not start with the capture magic)" in said
    assert f"nor JSON Lines of readings: {why}" in said
    assert "EC" not in said
    assert not out.exists()


def test_an_output_of_events_but_no_reading_says_so(tmp_path: Path) -> None:
    src = tmp_path / "session.jsonl"
    src.write_text('{"event": "health", "ok": true}\n{"event": "board_reset"}\n')
    result = CliRunner().invoke(main, ["export", str(src), "-o", str(tmp_path / "x.csv")])
    assert result.exit_code == 1
    assert "no merged records: the jsonl holds 2 events but no reading" in result.stderr
    assert "not a capture" not in result.stderr


def test_an_output_of_readings_but_no_ec_says_a_record_is_made_at_each(tmp_path: Path) -> None:
    dive = write_jsonl(dive_readings(), tmp_path / "dive.jsonl")
    src = tmp_path / "no-ec.jsonl"
    src.write_text(
        "".join(line for line in dive.read_text().splitlines(True) if "OEM_EC" not in line)
    )
    result = CliRunner().invoke(main, ["export", str(src), "-o", str(tmp_path / "x.csv")])
    assert result.exit_code == 1
    assert "no merged records: the jsonl holds no EC (conductivity) readings" in result.stderr


# --------------------------------------------------------------------------- atomic writes


class _FullDiskWriter:
    """A csv writer on a disk that fills after a few rows: ENOSPC."""

    def __init__(self, f: object, rows: int = 5) -> None:
        self._real = REAL_CSV_WRITER(f)  # type: ignore[arg-type]
        self._left = rows

    def writerow(self, row: object) -> object:
        if self._left <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        self._left -= 1
        return self._real.writerow(row)  # type: ignore[arg-type]


REAL_CSV_WRITER = csv.writer


def _keep_only(path: Path, before: bytes) -> None:
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary file left


def test_a_csv_export_that_fails_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 15.10: export over a file on a full disk destroyed the old one."""
    (tmp_path / "in").mkdir()
    jsonl = write_jsonl(dive_readings(), tmp_path / "in" / "dive.jsonl")
    out = tmp_path / "out" / "dive.csv"
    out.parent.mkdir()
    out.write_text("the export of yesterday\n")
    monkeypatch.setattr(csv, "writer", _FullDiskWriter)
    result = CliRunner().invoke(main, ["export", str(jsonl), "-o", str(out)])
    assert result.exit_code == 1
    assert "no space left on device (ENOSPC)" in result.stderr
    _keep_only(out, b"the export of yesterday\n")


def test_a_netcdf_export_on_a_full_disk_says_so_and_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 15.10: ENOSPC on .nc was "Permission denied" (here: netCDF4's "HDF error")."""
    xr = pytest.importorskip("xarray")
    pytest.importorskip("netCDF4")
    (tmp_path / "in").mkdir()
    jsonl = write_jsonl(dive_readings(), tmp_path / "in" / "dive.jsonl")
    out = tmp_path / "out" / "dive.nc"
    out.parent.mkdir()
    out.write_bytes(b"CDF yesterday")

    def full_disk(self: object, path: object, **kw: object) -> None:
        Path(str(path)).write_bytes(b"\x89HDF half")  # what it got out before the disk filled
        raise RuntimeError("NetCDF: HDF error")

    real_statvfs = os.statvfs

    def no_space(p: object) -> os.statvfs_result:
        st = real_statvfs(p)  # type: ignore[arg-type]
        return os.statvfs_result((st.f_bsize, st.f_frsize, st.f_blocks, 0, 0, *st[5:]))

    monkeypatch.setattr(xr.Dataset, "to_netcdf", full_disk)
    monkeypatch.setattr(os, "statvfs", no_space)
    result = CliRunner().invoke(main, ["export", str(jsonl), "-o", str(out)])
    assert result.exit_code == 1, result.output
    assert "no space left on device (ENOSPC)" in result.stderr
    assert "Permission denied" not in result.stderr
    _keep_only(out, b"CDF yesterday")


def test_an_export_replaces_the_old_file_whole(tmp_path: Path) -> None:
    jsonl = write_jsonl(dive_readings(), tmp_path / "dive.jsonl")
    out = tmp_path / "dive.csv"
    out.write_text("old\n")
    result = CliRunner().invoke(main, ["export", str(jsonl), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_text().startswith("time,")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dive.csv", "dive.jsonl"]


@pytest.mark.parametrize(
    ("what", "said"),
    [
        ("fifo", "is a pipe (FIFO)"),
        ("symlink", "is a symbolic link"),
        ("directory", "is a directory"),  # click's dir_okay=False says it first
        ("device", "is a device"),
    ],
)
def test_an_output_that_is_not_a_regular_file_is_refused(
    tmp_path: Path, what: str, said: str
) -> None:
    """Issue 15.10: -o at a device, a FIFO, a link or a directory is refused, left as it was."""
    jsonl = write_jsonl(dive_readings(), tmp_path / "dive.jsonl")
    mine = tmp_path / "mine.txt"
    mine.write_text("mine\n")

    def make(target: Path) -> None:
        if what == "fifo":
            os.mkfifo(target)
        elif what == "symlink":
            target.symlink_to(mine)
        elif what == "directory":
            target.mkdir()
        else:  # a null device of its own (root only): replacing it would harm nothing
            try:
                os.mknod(target, 0o600 | stat.S_IFCHR, os.makedev(1, 3))
            except PermissionError:
                pytest.skip("mknod needs root")

    for command, name in (("export", "dive.csv"), ("plot", "dive.png")):
        target = tmp_path / name
        make(target)
        before = os.lstat(target)
        result = CliRunner().invoke(main, [command, str(jsonl), "-o", str(target)])
        assert result.exit_code == 2, result.output
        assert "--output" in result.output
        assert said in " ".join(result.output.split())
        after = os.lstat(target)
        assert (after.st_ino, after.st_mode, after.st_rdev) == (
            before.st_ino,
            before.st_mode,
            before.st_rdev,
        )
    assert mine.read_text() == "mine\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "dive.csv",
        "dive.jsonl",
        "dive.png",
        "mine.txt",
    ]


def test_a_replaced_export_keeps_the_old_files_permissions(tmp_path: Path) -> None:
    """open("w") kept the mode of the file it truncated; the rename must too."""
    jsonl = write_jsonl(dive_readings(), tmp_path / "dive.jsonl")
    out = tmp_path / "dive.csv"
    out.write_text("old\n")
    out.chmod(0o600)
    umask = os.umask(0o022)  # a new file would be 0o644
    try:
        result = CliRunner().invoke(main, ["export", str(jsonl), "-o", str(out)])
    finally:
        os.umask(umask)
    assert result.exit_code == 0, result.output
    assert out.read_text().startswith("time,")
    assert oct(out.stat().st_mode & 0o777) == oct(0o600)


def test_a_plot_that_fails_keeps_the_old_plot(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 15.10: savefig over the old plot lost it when the disk filled."""
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    (tmp_path / "in").mkdir()
    jsonl = write_jsonl(dive_readings(), tmp_path / "in" / "dive.jsonl")
    out = tmp_path / "out" / "dive.png"
    out.parent.mkdir()
    out.write_bytes(b"\x89PNG yesterday")

    def full_disk(self: object, fname: object, **kw: object) -> None:
        Path(str(fname)).write_bytes(b"\x89PNG half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", full_disk)
    result = CliRunner().invoke(main, ["plot", str(jsonl), "-o", str(out)])
    assert result.exit_code == 1, result.output
    assert "no space left on device (ENOSPC); nothing was replaced" in result.stderr
    _keep_only(out, b"\x89PNG yesterday")


def test_a_full_disk_found_only_at_fsync_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Delayed allocation: write() succeeds, the disk says full at fsync."""
    (tmp_path / "in").mkdir()
    jsonl = write_jsonl(dive_readings(), tmp_path / "in" / "dive.jsonl")
    out = tmp_path / "out" / "dive.csv"
    out.parent.mkdir()
    out.write_text("the export of yesterday\n")
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        if os.path.isdir(f"/proc/self/fd/{fd}"):
            real_fsync(fd)
            return
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", fsync)
    result = CliRunner().invoke(main, ["export", str(jsonl), "-o", str(out)])
    assert result.exit_code == 1, result.output
    assert "no space left on device (ENOSPC)" in result.stderr
    _keep_only(out, b"the export of yesterday\n")


# --------------------------------------------------------------------------- plot legend, notes


@pytest.fixture(scope="module")
def dive_series(tmp_path_factory: pytest.TempPathFactory) -> Series:
    pytest.importorskip("matplotlib")
    path = write_jsonl(dive_readings(), tmp_path_factory.mktemp("plot") / "dive.jsonl")
    return build_series(load_records(path).records)


def _with_casts(series: Series, n: int, *, ph: bool = True) -> Series:
    """``series`` with ``n`` made-up casts of 20 bins each, descent and ascent in turn."""
    import dataclasses

    from jaiabot_sensors.products.casts import ASCENT, DESCENT, BinAverage

    bins = [
        BinAverage(
            cast=c,
            direction=DESCENT if c % 2 else ASCENT,
            depth=0.25 + 0.5 * k,
            count=3,
            values={
                "temperature": 18.0 - k / 4 + c / 100,
                "salinity": 33.0 + k / 20,
                "dissolved_oxygen": 8.0 - k / 10,
                "ph": 8.1 if ph else None,
                "fluorescence": 0.5 + k / 10,
            },
        )
        for c in range(1, n + 1)
        for k in range(20)
    ]
    return dataclasses.replace(series, bins=bins)


def _legend_texts(ax: Any) -> list[str]:
    legend = ax.get_legend()
    return [] if legend is None else [t.get_text() for t in legend.get_texts()]


def _notes(ax: Any) -> list[str]:
    from jaiabot_sensors.products.plot import NOTE_GID

    return [t.get_text() for t in ax.texts if t.get_gid() == NOTE_GID]


def test_a_plot_of_364_casts_has_a_bounded_legend_and_a_cast_colourbar(
    dive_series: Series,
) -> None:
    """Issue 15 (low): `plot` of 364 casts overflowed its legend (one entry a cast)."""
    from jaiabot_sensors.products.plot import (
        LEGEND_CASTS,
        PROFILE_VARIABLES,
        TIME_SERIES_VARIABLES,
        plot_series,
    )

    n_t, n_p = len(TIME_SERIES_VARIABLES), len(PROFILE_VARIABLES)
    fig = plot_series(_with_casts(dive_series, 364))
    axes = fig.get_axes()
    profiles = axes[n_t : n_t + n_p]
    for ax in profiles:
        assert len(ax.get_lines()) == 364  # every cast drawn
        assert _notes(ax) == []
    texts = [t for ax in profiles for t in _legend_texts(ax)]
    assert len(texts) <= 2, texts  # the line styles, not the casts
    assert any("1–364" in t for t in texts)
    assert "Cast number" in [ax.get_xlabel() for ax in axes[n_t + n_p + 1 :]]  # its colourbar
    assert "364 casts" in profiles[0].get_title(loc="left")

    # Up to LEGEND_CASTS casts, each has its entry; no cast colourbar.
    fig = plot_series(_with_casts(dive_series, LEGEND_CASTS))
    axes = fig.get_axes()
    assert _legend_texts(axes[n_t]) == [
        f"cast {c} {'↓' if c % 2 else '↑'}" for c in range(1, LEGEND_CASTS + 1)
    ]
    assert "Cast number" not in [ax.get_xlabel() for ax in axes]


def test_an_empty_profile_panel_says_why(dive_series: Series) -> None:
    """Issue 15 (low): an empty profile panel had no note."""
    import dataclasses

    from jaiabot_sensors.products.plot import PROFILE_VARIABLES, TIME_SERIES_VARIABLES, plot_series

    n_t, n_p = len(TIME_SERIES_VARIABLES), len(PROFILE_VARIABLES)
    no_casts = dataclasses.replace(dive_series, bins=[])
    profiles = plot_series(no_casts).get_axes()[n_t : n_t + n_p]
    assert [_notes(ax) for ax in profiles] == [["no casts: no descent or ascent found"]] * n_p

    no_ph = _with_casts(dive_series, 3, ph=False)
    profiles = plot_series(no_ph).get_axes()[n_t : n_t + n_p]
    assert {name: _notes(ax) for name, ax in zip(PROFILE_VARIABLES, profiles, strict=True)} == {
        "temperature": [],
        "salinity": [],
        "dissolved_oxygen": [],
        "ph": ["no pH in the 3 cast(s)"],
        "fluorescence": [],
    }

    # Nothing to draw in a time-series panel or the T-S diagram: said too.
    blank: Any = [None] * len(dive_series)
    values = {**dive_series.values, "ph": blank, "absolute_salinity": blank}
    axes = plot_series(dataclasses.replace(dive_series, values=values)).get_axes()
    assert _notes(axes[TIME_SERIES_VARIABLES.index("ph")]) == ["no pH readings"]
    assert _notes(axes[n_t + n_p]) == ["no records with salinity and temperature"]
    assert [_notes(ax) for ax in axes[: n_t + n_p] if _notes(ax)] == [["no pH readings"]]


def _reading_line(run: str, epoch: int, reboots: int, sensor: str, tick: int, host: float,
                  values: dict[str, Any], version: int = 1) -> str:  # fmt: skip
    # Version 1 names the program's run "run"; 2 names it "session" (specs/json.md §9).
    label = {"run": run} if version == 1 else {"bot": None, "session": run, "seq": tick}
    obj = {"event": "reading", "v": version, "sensor": sensor, "instance": 1,
           "mcu_time_ms": tick, "host_time": host, "values": values, **label,
           "epoch": epoch, "reboots": reboots}  # fmt: skip
    return json.dumps(obj)


def _runs_jsonl(path: Path, runs: list[tuple[str, int, int, float]],
                versions: tuple[int, ...] | None = None) -> None:  # fmt: skip
    lines, t = [], 1_700_000_000.0
    versions = versions if versions is not None else (1,) * len(runs)
    for (run, epoch, reboots, pressure), v in zip(runs, versions, strict=True):
        for i in range(30):
            bar30 = {"pressure": pressure, "temperature": 10.0}
            ec = {"conductivity": 40000.0}
            lines.append(_reading_line(run, epoch, reboots, "BLUE_ROBOTICS__BAR30", 1000 + i * 100,
                                       t, bar30, v))  # fmt: skip
            lines.append(_reading_line(run, epoch, reboots, "ATLAS_SCIENTIFIC__OEM_EC",
                                       1005 + i * 100, t + 0.005, ec, v))  # fmt: skip
            t += 0.1
        t += 5.0
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    "versions",
    [(1, 1, 1), (2, 2, 2), (1, 1, 2)],
    ids=["v1 run", "v2 session", "v1 then v2"],
)
def test_a_run_appended_to_a_jsonl_file_starts_with_no_datum_of_the_run_before(
    tmp_path: Path, versions: tuple[int, int, int]
) -> None:
    # Run "a": a board reset at 20 dbar moves the datum (its next epoch is
    # suspect). Run "b", appended to the same --output file, is a new program
    # start: its live run and its capture knew no datum, nor may its export.
    # A version-1 file labels the run "run", version 2 "session": both are read.
    jsonl = tmp_path / "two-runs.jsonl"
    _runs_jsonl(jsonl, [("a", 1, 0, 20.0), ("a", 2, 1, 0.0), ("b", 1, 0, 0.0)], versions)
    flags = build_series(load_records(jsonl).records).flags["pressure"]["aggregate"]
    assert len(flags) == 90
    assert set(flags[30:60]) == {3}  # after the reset at 20 dbar
    assert set(flags[60:]) == {1}  # the next run: nothing carried over


#: A reading line with raw JSON text for its tick, host time and pressure.
_ODD_LINE = (
    '{"event": "reading", "sensor": "BLUE_ROBOTICS__BAR30", "instance": 1, "mcu_time_ms": %s, '
    '"host_time": %s, "values": {"pressure": %s}, "run": "a", "epoch": 1, "reboots": 0}'
)
_HUGE = "1" + "0" * 400


@pytest.mark.parametrize(
    ("tick", "host", "pressure"),
    [("1e999", "1700000100.0", "1.0"), ("Infinity", "1700000100.0", "1.0"),
     ("-5", "1700000100.0", "1.0"), ("4294967296", "1700000100.0", "1.0"),
     ("99000", _HUGE, "1.0"), ("99000", "1700000100.0", _HUGE)],
)  # fmt: skip
def test_a_reading_line_with_numbers_out_of_range_is_skipped_or_emptied_not_a_traceback(
    tmp_path: Path, tick: str, host: str, pressure: str
) -> None:
    # Each of these raised OverflowError out of export (or, for the ticks
    # beyond 32 bits, was taken as a record).
    jsonl = tmp_path / "odd.jsonl"
    _runs_jsonl(jsonl, [("a", 1, 0, 0.5)])
    ec = _reading_line("a", 1, 0, "ATLAS_SCIENTIFIC__OEM_EC", 99005, 1700000100.005,
                       {"conductivity": 40000.0})  # fmt: skip
    # the odd line, then an EC reading that makes a record of what came before
    jsonl.write_text(jsonl.read_text() + _ODD_LINE % (tick, host, pressure) + "\n" + ec + "\n")
    loaded = load_records(jsonl)
    assert loaded.readings + loaded.skipped_lines == 62
    if pressure == _HUGE:
        assert loaded.readings == 62  # kept, its pressure no value
    else:
        assert loaded.skipped_lines == 1
    result = CliRunner().invoke(main, ["export", str(jsonl), "-o", str(tmp_path / "x.csv")])
    assert result.exit_code == 0, result.output
    assert "records" in result.output


def test_a_line_of_a_later_json_version_is_skipped_not_misread(tmp_path: Path) -> None:
    # specs/json.md §1: a later version may mean something else by a key.
    jsonl = tmp_path / "runs.jsonl"
    _runs_jsonl(jsonl, [("a", 1, 0, 0.5)])
    lines = jsonl.read_text().splitlines()
    later = [json.dumps({**json.loads(line), "v": 99}) for line in lines]
    jsonl.write_text("\n".join(lines + later) + "\n")
    loaded = load_records(jsonl)
    assert loaded.skipped_lines == len(later)
    assert loaded.readings == len(lines)
