"""What the outbox costs per reading: an append in batches like the CLI's, NORMAL vs FULL.

    python bench/outbox_cost.py [--readings N] [--batches 1,4,16] [--dir DIR]

The CLI journals each batch the link hands it in one transaction
(specs/outbox.md §2): at full rate (about 80 readings/s per bot) and the
link's 0.2 s batch window, a batch holds about 16 readings; a slow sensor set
gives batches of 1 to 4. Each reading is a real reading's JSON line (about
900 bytes: an OEM EC reading with its values, units, flags, QC and identity).

For each ``synchronous`` level (specs/outbox.md §3) and batch size: N readings
appended into a fresh outbox in ``--dir`` (default: a temporary directory on
the disk of the current directory, not a tmpfs, so fsync means something),
then acknowledged in ranges of 100 as the hub would. Printed: µs per reading
to append and to ack, and the FULL/NORMAL ratio. One run each; a benchmark,
not a test: nothing asserts on time.
"""

from __future__ import annotations

import argparse
import platform
import sqlite3
import tempfile
import time
from pathlib import Path

from jaiabot_sensors.fleet.outbox import Outbox, OutboxRecord
from jaiabot_sensors.fleet.topics import record_topic
from jaiabot_sensors.jsonform import JSON_VERSION, dumps

SESSION = "676b8a1000c0ffee"


def reading(seq: int) -> bytes:
    """A reading's JSON line as the CLI prints it (specs/json.md §4), values varying."""
    c = 44765.62 + seq % 97
    obj = {
        "event": "reading",
        "v": JSON_VERSION,
        "sensor": "ATLAS_SCIENTIFIC__OEM_EC",
        "instance": 1,
        "mcu_time_ms": 3005 + 100 * seq,
        "tick_latency_s": 0.0,
        "host_time": 1798201144.031764 + 0.1 * seq,
        "firmware_version": 5,
        "calibration_confirmation": 0,
        "values": {
            "conductivity_raw": c,
            "total_dissolved_solids": c * 0.54,
            "salinity_raw": 34.23,
            "conductivity": c,
            "salinity": 34.2,
            "sound_speed": 1507.3,
            "input_temperature": 12.5,
            "input_pressure": 3.1,
            "temperature_source": "ATLAS_SCIENTIFIC__OEM_RTD/1",
        },
        "units": {
            "conductivity_raw": "µS/cm",
            "total_dissolved_solids": "ppm",
            "salinity_raw": "PSU",
            "conductivity": "µS/cm",
            "salinity": "PSU",
            "sound_speed": "m/s",
            "input_temperature": "°C",
            "input_pressure": "dbar",
        },
        "flags": [],
        "qc": {
            "conductivity_raw": {
                "gross_range_test": 1,
                "spike_test": 1,
                "rate_of_change_test": 1,
                "flat_line_test": 1,
                "aggregate": 1,
            },
            "salinity": {
                "gross_range_test": 1,
                "spike_test": 1,
                "rate_of_change_test": 1,
                "flat_line_test": 1,
                "aggregate": 1,
            },
        },
        "bot": 3,
        "session": SESSION,
        "seq": seq,
        "epoch": 1,
        "reboots": 0,
    }
    return dumps(obj).encode()


def one(directory: Path, sync: str, batch: int, n: int) -> tuple[float, float, int]:
    topic = record_topic(3, "reading", "ATLAS_SCIENTIFIC__OEM_EC", 1)
    payloads = [reading(s) for s in range(1, n + 1)]
    with Outbox(directory, sync=sync) as box:  # type: ignore[arg-type]
        t0 = time.perf_counter()
        for i in range(0, n, batch):
            box.append(
                [
                    OutboxRecord(SESSION, "reading", s + 1, topic, payloads[s])
                    for s in range(i, min(i + batch, n))
                ]
            )
        t1 = time.perf_counter()
        for lo in range(1, n + 1, 100):
            box.ack(SESSION, "reading", [(lo, min(lo + 99, n))])
        t2 = time.perf_counter()
        assert box.backlog == 0
    size = sum(len(p) for p in payloads) // n
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6, size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--readings", type=int, default=5000)
    ap.add_argument("--batches", default="1,4,16")
    ap.add_argument("--dir", type=Path, default=None)
    args = ap.parse_args()
    batches = [int(b) for b in args.batches.split(",")]
    base = args.dir or Path.cwd()
    print(
        f"python {platform.python_version()}, sqlite {sqlite3.sqlite_version}, "
        f"{platform.machine()}, {args.readings} readings per case, outbox under {base}"
    )
    print(f"{'batch':>5} {'sync':>6} {'append µs/reading':>18} {'ack µs/reading':>15}")
    results: dict[tuple[int, str], float] = {}
    for batch in batches:
        for sync in ("normal", "full"):
            with tempfile.TemporaryDirectory(dir=base) as d:
                append_us, ack_us, size = one(Path(d), sync, batch, args.readings)
            results[(batch, sync)] = append_us
            print(f"{batch:>5} {sync:>6} {append_us:>18.1f} {ack_us:>15.1f}")
    ratios = "  ".join(
        f"batch {b}: {results[(b, 'full')] / results[(b, 'normal')]:.1f}x" for b in batches
    )
    print(f"reading size {size} bytes; FULL/NORMAL append ratio: {ratios}")


if __name__ == "__main__":
    main()
