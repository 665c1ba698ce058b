"""Frames per second through the wire layer, beside the floor measured in the same run.

    python bench/wire.py [--frames N] [--repeat R] [--chunk BYTES]

wire:  bytes -> FrameDecoder.feed -> decode_sensor_data -> validated SensorData
       (the stream fed in --chunk pieces, as a serial reader would)
floor: a bare loop over the same frames, already split at 0x00:
       cobs.decode + zlib.crc32 + SensorData.FromString

Both are the best of --repeat runs. The frames are ~40-byte oem_ec SensorData,
the board's commonest message (specs/reference.md §2.4). A benchmark, not
a test: nothing asserts on time.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
import zlib
from collections.abc import Callable

from cobs import cobs
from google.protobuf import __version__ as protobuf_version
from google.protobuf.internal import api_implementation

from jaiabot_sensors.messages import SensorData
from jaiabot_sensors.wire import Frame, FrameDecoder, decode_sensor_data, encode_sensor_data

#: The most frames a 115200-baud line carries (~11.5 kB/s of ~30-byte frames).
LINE_FRAMES_PER_S = 400


def make_frames(n: int) -> list[bytes]:
    """``n`` distinct oem_ec frames as the board sends them (values vary like real data)."""
    frames = []
    for i in range(n):
        msg = SensorData(time=100_000 + 100 * i)
        msg.oem_ec.conductivity_raw = 52_000.0 + (i % 997) * 0.01
        msg.oem_ec.total_dissolved_solids = 28_080.0 + (i % 991) * 0.01
        msg.oem_ec.salinity = 34.0 + (i % 983) * 0.001
        frames.append(encode_sensor_data(msg))
    return frames


def wire_layer(stream: bytes, chunk: int, expected: int) -> Callable[[], None]:
    def run() -> None:
        decoder = FrameDecoder()
        feed = decoder.feed
        ok = 0
        for start in range(0, len(stream), chunk):
            for item in feed(stream[start : start + chunk]):
                if isinstance(item, Frame):
                    msg = decode_sensor_data(item.payload)
                    if isinstance(msg, SensorData):
                        ok += 1
        if ok != expected:
            raise SystemExit(f"wire layer validated {ok} of {expected} frames")

    return run


def floor(bodies: list[bytes], expected: int) -> Callable[[], None]:
    def run() -> None:
        decode = cobs.decode
        crc = zlib.crc32
        parse = SensorData.FromString
        ok = 0
        for body in bodies:
            decoded = decode(body)
            payload = decoded[:-4]
            if crc(payload) == int.from_bytes(decoded[-4:], "big"):
                parse(payload)
                ok += 1
        if ok != expected:
            raise SystemExit(f"floor checked {ok} of {expected} frames")

    return run


def best_rates(runs: list[Callable[[], None]], frames: int, repeat: int) -> list[float]:
    """Frames per second of each run, best of ``repeat``.

    The runs take turns, so that a noisy neighbour on the machine slows them
    alike and the ratio stays meaningful.
    """
    best = [float("inf")] * len(runs)
    for _ in range(repeat):
        for i, run in enumerate(runs):
            start = time.perf_counter()
            run()
            best[i] = min(best[i], time.perf_counter() - start)
    return [frames / b for b in best]


def machine() -> str:
    return (
        f"{platform.platform()}; {platform.python_implementation()} {platform.python_version()}; "
        f"{os.cpu_count()} CPUs; cobs C extension: {cobs._using_extension}; "
        f"protobuf {protobuf_version} backend {api_implementation.Type()}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2_000)
    parser.add_argument("--repeat", type=int, default=60)
    parser.add_argument("--chunk", type=int, default=1024, help="bytes per feed() call")
    args = parser.parse_args(argv)

    frames = make_frames(args.frames)
    stream = b"".join(frames)
    bodies = [f[:-1] for f in frames]
    size = len(stream) / len(frames)

    wire_rate, floor_rate = best_rates(
        [wire_layer(stream, args.chunk, len(frames)), floor(bodies, len(frames))],
        len(frames),
        args.repeat,
    )
    ratio = wire_rate / floor_rate

    print(f"machine: {machine()}")
    print(
        f"frames:  {len(frames)} x {size:.1f} B on the wire, feed() chunk {args.chunk} B, "
        f"best of {args.repeat}"
    )
    print(f"wire:    {wire_rate:12,.0f} frames/s  ({1e6 / wire_rate:.2f} µs/frame)")
    print(f"floor:   {floor_rate:12,.0f} frames/s  ({1e6 / floor_rate:.2f} µs/frame)")
    print(f"ratio:   {ratio:.1%} of the floor's rate")
    print(
        f"line:    115200 baud carries at most ~{LINE_FRAMES_PER_S} frames/s: "
        f"the wire layer has {wire_rate / LINE_FRAMES_PER_S:,.0f}x that"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
