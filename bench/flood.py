"""Memory under a garbage flood: 10 MB of non-zero bytes, then valid frames.

    python bench/flood.py [--megabytes 10] [--chunk 4096] [--skip-pty] [--noise-megabytes 1]

Three cases, each reporting the resident set size (RSS) before and after,
the peak RSS (``ru_maxrss``) before and after, the most bytes the frame
decoder held at any point, and which valid frames came through:

- **engine**: the flood fed to a connected :class:`Engine` in ``--chunk``
  pieces (what a serial read returns; again in 64-byte pieces, which fill the
  decoder's buffer to its bound before it gives up), then three valid frames: one glued to
  the end of the flood (no 0x00 between: it is part of the oversize run),
  one after a 0x00, and one more;
- **pty**: the same bytes written on a pty to a :class:`SensorLink` (a writer
  thread in this process, a 4 KiB buffer reused, so the flood itself takes no
  memory);
- **noise**: ``--noise-megabytes`` of random bytes *with* zeros (a baud-rate
  mismatch looks like this): every 0x00 ends a bad frame and the decoder tries
  to recover a frame from its tail; the CPU cost per MB, with the cobs C
  extension, and with its pure-Python fallback (in a subprocess, as on a Pi
  where the extension did not build).

A benchmark, not a test: nothing asserts on time.
"""

from __future__ import annotations

import argparse
import os
import random
import select
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

from _machine import ROOT, machine, mib, rss_now, rss_peak, wait

FLOOD_BYTE = 0x41


def _frame(tick: int) -> bytes:
    from jaiabot_sensors.messages import SensorData
    from jaiabot_sensors.wire import encode_sensor_data

    msg = SensorData(time=tick)
    msg.bar30.pressure = 10.125
    msg.bar30.temperature = 12.5
    return encode_sensor_data(msg)


def _tail(first_tick: int) -> bytes:
    # Glued to the flood, then behind a delimiter, then one more.
    return _frame(first_tick) + b"\x00" + _frame(first_tick + 1) + _frame(first_tick + 2)


def _report(
    name: str, before: tuple[int, int], after: tuple[int, int], held: int, got: list[int]
) -> None:
    (r0, p0), (r1, p1) = before, after
    print(
        f"{name:6} RSS {mib(r0)} -> {mib(r1)}; peak RSS {mib(p0)} -> {mib(p1)} "
        f"(+{(p1 - p0) / 1024:.0f} KiB); decoder held at most {held} B"
    )
    glued, behind, more = ("delivered" if t in got else "LOST" for t in (101, 102, 103))
    if glued == "LOST":
        glued += " (part of the oversize run)"
    print(
        f"       frame glued to the flood: {glued}; frame after a 0x00: {behind}; "
        f"the next frame: {more}"
    )


def _kinds(errors: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in errors.items() if v)


def engine_case(total: int, chunk: int) -> None:
    from jaiabot_sensors.engine import Engine
    from jaiabot_sensors.events import Sample

    engine = Engine()
    engine.connection_made(0.0)
    block = bytes([FLOOD_BYTE]) * chunk
    got: list[int] = []
    held = 0
    r0, p0 = rss_now(), rss_peak()
    began = time.perf_counter()
    sent = 0
    now = 0.0
    while sent < total:
        now += 0.001
        engine.receive_data(block, now)
        sent += len(block)
        held = max(held, engine._decoder.stats().buffered)
    took = time.perf_counter() - began
    for event in engine.receive_data(_tail(101), now + 0.01):
        if isinstance(event, Sample):
            got.append(event.mcu_time_ms)
    r1, p1 = rss_now(), rss_peak()
    h = engine.health(now + 0.01)
    print(
        f"engine fed {sent / 1e6:.1f} MB in {chunk} B chunks in {took:.2f} s "
        f"({sent / 1e6 / took:.0f} MB/s); bytes dropped {h.bytes_dropped}, "
        f"frame errors {h.frame_errors_total} ({_kinds(h.frame_errors)})"
    )
    _report("engine", (r0, p0), (r1, p1), held, got)


def pty_case(total: int, chunk: int) -> None:
    from jaiabot_sensors.events import HostState, Sample
    from jaiabot_sensors.runtime import SensorLink

    master, slave = os.openpty()
    tty.setraw(master)
    got: list[int] = []
    link = SensorLink(
        os.ttyname(slave),
        queue_size=0,
        on_item=lambda item: got.append(item.mcu_time_ms) if isinstance(item, Sample) else None,
    )
    held = [0]
    stop = threading.Event()

    def drain_and_watch() -> None:
        while not stop.is_set():
            if select.select([master], [], [], 0.01)[0]:
                os.read(master, 4096)  # the link's requests
            held[0] = max(held[0], link.call(lambda e: e._decoder.stats().buffered))

    watcher = threading.Thread(target=drain_and_watch, daemon=True)
    block = bytes([FLOOD_BYTE]) * chunk
    with link:
        wait(lambda: link.host_state is HostState.DISCOVERY, 10, "the port to open")
        watcher.start()
        r0, p0 = rss_now(), rss_peak()
        began = time.perf_counter()
        sent = 0
        while sent < total:
            sent += os.write(master, block)
        os.write(master, _tail(101))
        wait(lambda: 103 in got, 60, "the frames after the flood")
        took = time.perf_counter() - began
        r1, p1 = rss_now(), rss_peak()
        health = link.health().engine
    stop.set()
    watcher.join(1)
    os.close(master)
    os.close(slave)
    print(
        f"pty    wrote {sent / 1e6:.1f} MB through the pty to SensorLink in {took:.2f} s "
        f"({sent / 1e6 / took:.0f} MB/s); link read {health.bytes_in} B, "
        f"dropped {health.bytes_dropped}"
    )
    _report("pty", (r0, p0), (r1, p1), held[0], got)


def noise_case(total: int) -> float:
    """Seconds of engine time per MB of random bytes (zeros included)."""
    from jaiabot_sensors.engine import Engine

    rng = random.Random(7)
    data = rng.randbytes(total)
    engine = Engine()
    engine.connection_made(0.0)
    began = time.process_time()
    for start in range(0, total, 4096):
        engine.receive_data(data[start : start + 4096], 0.001 * start / 4096)
    return (time.process_time() - began) / (total / 1e6)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--megabytes", type=float, default=10.0)
    parser.add_argument("--chunk", type=int, default=4096)
    parser.add_argument("--skip-pty", action="store_true")
    parser.add_argument("--noise-megabytes", type=float, default=1.0)
    parser.add_argument("--noise-only", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--pure-cobs", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.pure_cobs:
        # Before jaiabot_sensors.wire is imported: it binds cobs.decode at import.
        from cobs import cobs
        from cobs.cobs import _cobs_py

        cobs.decode, cobs.encode, cobs.DecodeError = (
            _cobs_py.decode,
            _cobs_py.encode,
            _cobs_py.DecodeError,
        )
        cobs._using_extension = False
    noise = int(args.noise_megabytes * 1e6)
    if args.noise_only:
        print(f"{noise_case(noise):.4f}")
        return 0
    total = int(args.megabytes * 1e6)
    print(machine())
    engine_case(total, args.chunk)
    if args.chunk > 64:
        engine_case(total, 64)  # small reads: the decoder buffers up to its bound first
    if not args.skip_pty:
        pty_case(total, args.chunk)
    if noise:
        c_ext = noise_case(noise)
        pure = subprocess.run(
            [
                sys.executable,
                str(Path(__file__)),
                "--noise-only",
                "--pure-cobs",
                "--noise-megabytes",
                str(args.noise_megabytes),
            ],
            capture_output=True,
            text=True,
            check=True,
            cwd=ROOT,
        ).stdout.strip()
        print(
            f"noise  {args.noise_megabytes:g} MB of random bytes (zeros included) through the "
            f"engine: {c_ext:.2f} s of CPU per MB with the cobs C extension, "
            f"{float(pure):.2f} s per MB "
            f"with its pure-Python fallback (the line brings at most 0.0115 MB/s at 115200 baud)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
