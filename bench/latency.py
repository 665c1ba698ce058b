"""Latency from the last byte of a frame written on a pty to the reading's callback.

    python bench/latency.py [--frames 3000] [--interval 0.005] [--warmup 100] [--batch-window S]

This process owns both ends: it opens a pty (raw, as the simulated board
does), runs a :class:`SensorLink` on the slave, and writes ``bar30`` frames
on the master, one ``os.write`` each, every ``--interval`` seconds. The clock
is read just *before* each write (a reader woken before the writer's next
instruction cannot make a latency negative; the figure so includes the write
syscall, a few µs), and again in the link's ``on_item`` when the
:class:`Sample` carrying that frame's tick arrives, on the same
``perf_counter``. Both sides run in one process, so the figures include their
sharing of the GIL, as a supervisor's would.

The samples are of a sensor the link was never told about: the engine passes
those on at once (``Sample`` with ``info=None``), through the same decode and
dispatch as any other, without the discovery dance. The link's requests are
read off the master and dropped.

The floor is measured the same way in the same run: the same frames written
the same way on a second pty, read by a bare thread (``select`` + ``os.read``
on the raw slave, split at 0x00). The difference is what the link adds
(pyserial, the engine's decode, dispatch); the floor's tail is the kernel's
and the machine's (a pty's bytes reach the slave through a kernel work queue).

``--batch-window`` is the link's (default: the library's, 0.2 s): the
reader pauses that long after a read with data, so a frame waits up to that
long (half on average) to be read with the ones after it; ``0`` reads each
frame as it arrives (the latency before batching, at more CPU).

A benchmark, not a test: nothing asserts on time.
"""

from __future__ import annotations

import argparse
import os
import select
import statistics
import sys
import threading
import time
import tty

from _machine import machine, wait

from jaiabot_sensors.events import HostState, Sample
from jaiabot_sensors.messages import SensorData
from jaiabot_sensors.runtime import BATCH_WINDOW, SensorLink
from jaiabot_sensors.wire import encode_sensor_data


def _frame(tick: int) -> bytes:
    msg = SensorData(time=tick)
    msg.bar30.pressure = 10.0 + (tick % 1000) * 0.001
    msg.bar30.temperature = 12.5
    return encode_sensor_data(msg)


def _drain(fd: int, stop: threading.Event) -> None:
    while not stop.is_set():
        if select.select([fd], [], [], 0.05)[0]:
            try:
                os.read(fd, 4096)
            except OSError:
                return


def _write(fd: int, frames: int, interval: float, make: object, sent: dict[int, int]) -> None:
    """Write ``frames`` frames on ``fd``, paced; ``sent[tick]`` = clock just before each write."""
    start = time.monotonic()
    next_at = start
    for i in range(frames):
        # The tick follows real time, as the board's does (no reset alarms).
        tick = max(int((time.monotonic() - start) * 1000) + 1000, i + 1000)
        while tick in sent:
            tick += 1
        frame = make(tick)  # type: ignore[operator]
        t = time.perf_counter_ns()
        os.write(fd, frame)
        sent[tick] = t
        next_at += interval
        delay = next_at - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def floor(frames: int, interval: float) -> list[float]:
    """Latencies (µs) of a bare reader thread on a raw pty, frames as in the link case."""
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    received: list[int] = []
    stop = threading.Event()

    def read() -> None:
        buf = b""
        while not stop.is_set():
            if select.select([slave], [], [], 0.05)[0]:
                buf += os.read(slave, 4096)
                while b"\x00" in buf:
                    _, buf = buf.split(b"\x00", 1)
                    received.append(time.perf_counter_ns())

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    sent: dict[int, int] = {}
    _write(master, frames, interval, _frame, sent)
    time.sleep(0.5)
    stop.set()
    reader.join(1)
    os.close(master)
    os.close(slave)
    return [(r - s) / 1000 for s, r in zip([sent[t] for t in sorted(sent)], received, strict=False)]


def percentile(values: list[float], p: float) -> float:
    ordered = sorted(values)
    k = (len(ordered) - 1) * p / 100
    lo = int(k)
    hi = min(lo + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--interval", type=float, default=0.005, help="seconds between frames")
    parser.add_argument("--warmup", type=int, default=100, help="first frames not counted")
    parser.add_argument(
        "--batch-window", type=float, default=BATCH_WINDOW, help="SensorLink(batch_window=...)"
    )
    args = parser.parse_args(argv)

    master, slave = os.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    received: dict[int, int] = {}
    perf = time.perf_counter_ns

    def on_item(item: object) -> None:
        if isinstance(item, Sample):
            received[item.mcu_time_ms] = perf()

    stop = threading.Event()
    drainer = threading.Thread(target=_drain, args=(master, stop), daemon=True)
    drainer.start()
    sent: dict[int, int] = {}
    link = SensorLink(path, queue_size=0, on_item=on_item, batch_window=args.batch_window)
    try:
        with link:
            wait(lambda: link.host_state is HostState.DISCOVERY, 10, "the port to open")
            _write(master, args.frames, args.interval, _frame, sent)
            wait(lambda: len(received) >= len(sent), 5, "the last samples")
    except SystemExit:
        pass
    finally:
        stop.set()
        drainer.join(1)
        os.close(master)
        os.close(slave)
    ticks = sorted(sent)[args.warmup :]
    lat = [(received[t] - sent[t]) / 1000 for t in ticks if t in received]
    lost = sum(1 for t in ticks if t not in received)
    bare = floor(args.frames, args.interval)[args.warmup :]
    print(machine())
    size = len(_frame(1000))
    print(
        f"frames: {len(ticks)} counted (+{args.warmup} warm-up) of {size} B, one every "
        f"{args.interval * 1000:g} ms ({1 / args.interval:.0f} frames/s); {lost} not delivered; "
        f"batch_window {args.batch_window:g} s"
    )
    for name, values in (
        ("link  (write -> on_item(Sample))", lat),
        ("floor (write -> bare read)", bare),
    ):
        if values:
            print(
                f"{name}: p50 {percentile(values, 50):.0f} µs, "
                f"p90 {percentile(values, 90):.0f} µs, p99 {percentile(values, 99):.0f} µs, "
                f"max {max(values):.0f} µs, "
                f"mean {statistics.fmean(values):.0f} µs"
            )
    return 0 if lat and not lost else 1


if __name__ == "__main__":
    sys.exit(main())
