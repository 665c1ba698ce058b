"""CPU of the link over a real pty: idle (a connected, silent board) and at the real load.

    python bench/link_cpu.py [--window 10] [--skip-cli] [--skip-capture]

The simulated board runs in its own process (``bench/_board.py``), so its
CPU is measured apart (from /proc) and not counted. Each case gets a fresh
board and is measured over ``--window`` seconds once it is steady:

- **idle**: a board with nothing fitted. The host is connected and hears
  nothing: what remains is the reader's wake-ups (its 0.1 s read timeout)
  and discovery's backed-off metadata requests.
- **load**: a P3 board, every sensor at 10 Hz; the default settings
  stream seven instances (the second fluorometer is off), ~70 frames/s.

For each, three figures, as a percentage of one core:

- ``SensorLink`` in this process: its reader thread's CPU time
  (``pthread_getcpuclockid``) and the whole process's (``time.process_time``;
  the main thread only sleeps);
- ``load+capture``: the same, with a :class:`CaptureWriter` recording, and the
  capture's growth in bytes per second;
- ``jaiabot-sensors --port PTY --json`` as a subprocess: the whole CLI run
  (engine, processing, JSON on stdout), from /proc.

A benchmark, not a test: nothing asserts on time.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

from _machine import Board, machine, proc_cpu, wait

from jaiabot_sensors.capture import CaptureWriter
from jaiabot_sensors.events import HostState, Sample
from jaiabot_sensors.runtime import SensorLink

LOAD_INSTANCES = 7
READER_THREAD = "jaiabot-sensors-reader"


def _reader_clock() -> int:
    for t in threading.enumerate():
        if t.name == READER_THREAD and t.ident is not None:
            return time.pthread_getcpuclockid(t.ident)
    raise SystemExit("no reader thread")


def library(idle: bool, window: float, capture: Path | None = None) -> dict[str, Any]:
    """One SensorLink in this process against a fresh board process."""
    counts: Counter[tuple[int, int]] = Counter()

    def on_item(item: object) -> None:
        if isinstance(item, Sample):
            counts[item.key] += 1

    with Board("--sensors", "none" if idle else "all") as board:
        recorder = CaptureWriter(capture) if capture is not None else None
        link = SensorLink(board.path, queue_size=0, on_item=on_item, recorder=recorder)
        with link:
            if idle:
                wait(lambda: link.host_state is HostState.DISCOVERY, 10, "the port to open")
                time.sleep(2.0)
            else:
                wait(lambda: len(counts) >= LOAD_INSTANCES, 40, "seven streaming instances")
                time.sleep(1.0)
            clock = _reader_clock()
            size0 = capture.stat().st_size if capture is not None else 0
            n0 = sum(counts.values())
            w0, p0, r0, b0 = (
                time.monotonic(),
                time.process_time(),
                time.clock_gettime(clock),
                board.cpu(),
            )
            time.sleep(window)
            w1, p1, r1, b1 = (
                time.monotonic(),
                time.process_time(),
                time.clock_gettime(clock),
                board.cpu(),
            )
            n1 = sum(counts.values())
            if recorder is not None:
                recorder.flush()
            size1 = capture.stat().st_size if capture is not None else 0
        span = w1 - w0
        return {
            "reader": 100 * (r1 - r0) / span,
            "process": 100 * (p1 - p0) / span,
            "board": 100 * (b1 - b0) / span,
            "samples_per_s": (n1 - n0) / span,
            "instances": len(counts),
            "capture_bytes_per_s": (size1 - size0) / span if capture is not None else None,
        }


def _cli_command() -> list[str]:
    script = Path(sys.executable).with_name("jaiabot-sensors")
    if script.exists():
        return [str(script)]
    found = shutil.which("jaiabot-sensors")
    return [found] if found else [sys.executable, "-m", "jaiabot_sensors"]


def cli(idle: bool, window: float) -> dict[str, Any]:
    """``jaiabot-sensors --port PTY --json`` in a subprocess against a fresh board process."""
    counts: Counter[tuple[str, int]] = Counter()
    lines = [0]
    with Board("--sensors", "none" if idle else "all") as board:
        proc = subprocess.Popen(
            [*_cli_command(), "--port", board.path, "--json"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )

        def read() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines[0] += 1
                if '"reading"' in line:
                    d = json.loads(line)
                    counts[(d["sensor"], d["instance"])] += 1

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        try:
            if idle:
                time.sleep(4.0)  # start-up (imports) and the first metadata requests
            else:
                wait(lambda: len(counts) >= LOAD_INSTANCES, 40, "seven instances in the CLI")
                time.sleep(1.0)
            n0 = sum(counts.values())
            w0, c0, b0 = time.monotonic(), proc_cpu(proc.pid), board.cpu()
            time.sleep(window)
            w1, c1, b1 = time.monotonic(), proc_cpu(proc.pid), board.cpu()
            n1 = sum(counts.values())
        finally:
            proc.terminate()
            proc.wait(10)
        span = w1 - w0
        return {
            "process": 100 * (c1 - c0) / span,
            "board": 100 * (b1 - b0) / span,
            "samples_per_s": (n1 - n0) / span,
            "instances": len(counts),
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=10.0, help="seconds measured per case")
    parser.add_argument("--skip-cli", action="store_true")
    parser.add_argument("--skip-capture", action="store_true")
    parser.add_argument("--only", choices=("idle", "load"), help="one case only")
    args = parser.parse_args(argv)
    print(machine())
    print(f"window: {args.window:g} s per case, after start-up; % of one core")
    cases = [("idle", True), ("load", False)]
    if args.only:
        cases = [c for c in cases if c[0] == args.only]
    rows: list[tuple[str, dict[str, Any]]] = [(n, library(idle, args.window)) for n, idle in cases]
    if not args.skip_capture and args.only != "idle":
        with tempfile.TemporaryDirectory() as tmp:
            rows.append(("load+capture", library(False, args.window, Path(tmp) / "c.capture")))
    for name, r in rows:
        extra = (
            f", capture grows {r['capture_bytes_per_s'] / 1000:.1f} kB/s"
            if r["capture_bytes_per_s"] is not None
            else ""
        )
        print(
            f"SensorLink {name:13} reader thread {r['reader']:5.2f} %   "
            f"process {r['process']:5.2f} %   ({r['samples_per_s']:5.1f} samples/s "
            f"from {r['instances']} instances; "
            f"board process {r['board']:5.2f} %{extra})"
        )
    if not args.skip_cli:
        for name, idle in cases:
            r = cli(idle, args.window)
            print(
                f"CLI --port --json {name:6} process {r['process']:5.2f} %"
                f"   ({r['samples_per_s']:5.1f} readings/s from {r['instances']} instances; "
                f"board process {r['board']:5.2f} %)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
