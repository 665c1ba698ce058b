"""`export` and `plot` as file handlers: bounded memory, damaged captures, atomic writes.

Issue 15.10, 15.12 and the low items about export's messages and plot's legend.
"""

from __future__ import annotations

import csv
import gc
import tracemalloc
from pathlib import Path

import pytest
from click.testing import CliRunner
from science_dive import dive_readings, write_jsonl
from test_replay import RecordedSession

from jaiabot_sensors.capture import CaptureWriter
from jaiabot_sensors.cli import main
from jaiabot_sensors.science.source import load_records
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


def test_a_file_that_is_no_capture_is_named_as_such(tmp_path: Path) -> None:
    """Issue 15 (low): export of a non-capture said "no EC readings in it?"."""
    junk = tmp_path / "photo.jpg"
    junk.write_bytes(bytes(range(256)) * 40)
    result = CliRunner().invoke(main, ["export", str(junk), "-o", str(tmp_path / "x.csv")])
    assert result.exit_code == 1
    assert "not a capture" in result.stderr
    assert "EC readings" not in result.stderr
