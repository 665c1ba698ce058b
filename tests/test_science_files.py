"""`export` and `plot` as file handlers: bounded memory, damaged captures, atomic writes.

Issue 15.10, 15.12 and the low items about export's messages and plot's legend.
"""

from __future__ import annotations

import gc
import tracemalloc
from pathlib import Path

from science_dive import dive_readings, write_jsonl

from jaiabot_sensors.science.source import load_records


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
