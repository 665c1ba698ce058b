"""Frames per second from bytes to processed readings, beside the wire floor.

Usage::

    python bench/pipeline.py [--cycles N] [--repeat R] [--chunk BYTES]

A "cycle" is one sample of each of the eight sensor instances a P3 board
streams (EC, Bar30, pH, DO, C-FLUOR x2, AML, TSYS01), with values that vary
like real water so that the Hampel windows and gsw see realistic numbers.
The frames are encoded once, up front; then, in the same run:

* **floor**: per frame, the bare minimum any host must do: ``cobs.decode``,
  ``zlib.crc32``, ``SensorData.ParseFromString`` (frames already split);
* **pipeline**: the byte stream fed in chunks through ``wire.FrameDecoder``,
  ``wire.decode_sensor_data``, a ``Sample`` built from the oneof (as the
  engine keys it), and ``Processor.process``;
* **samples**: the same without ``Processor.process``, to split the time.

The pipeline runs pinned to one CPU where the OS allows it. Target: >= 100 000
frames/s on one core; the 115200-baud line carries at most about 400 frames/s.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import random
import time
import zlib
from collections.abc import Callable, Iterator

import gsw
import numpy
from cobs import cobs

from jaiabot_sensors import wire
from jaiabot_sensors.events import Sample, SensorInfo
from jaiabot_sensors.messages import AML, Sensor, SensorData, SensorInstance
from jaiabot_sensors.processing import ProcessingSettings, Processor
from jaiabot_sensors.settings import SensorKey

C_FLUOR = Sensor.Value("TURNER__C_FLUOR")
FIELD_SENSORS = {
    "oem_ec": Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"),
    "bar30": Sensor.Value("BLUE_ROBOTICS__BAR30"),
    "oem_ph": Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH"),
    "oem_do": Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO"),
    "c_fluor": C_FLUOR,
    "aml": Sensor.Value("AML__SENSOR"),
    "tsys01": Sensor.Value("TSYS01__SENSOR"),
}
#: Board seconds per cycle: every sensor at 10 Hz.
CYCLE_S = 0.1


def make_stream(cycles: int, seed: int = 1) -> tuple[bytes, list[bytes]]:
    """The encoded frames of ``cycles`` cycles: one stream, and the bodies."""
    rng = random.Random(seed)
    frames: list[bytes] = []
    for i in range(cycles):
        tick = 1000 + i * 100
        t = 15.0 + 2.0 * math.sin(i / 500.0) + rng.gauss(0.0, 0.01)
        p_mbar = 500.0 + 400.0 * math.sin(i / 300.0) + rng.gauss(0.0, 0.5)
        c = 42000.0 + 500.0 * math.sin(i / 700.0) + rng.gauss(0.0, 5.0)
        if rng.random() < 0.001:
            c *= 1.5  # an occasional spike for the Hampel flagger
        msgs = [SensorData(time=tick + k) for k in range(8)]
        m = msgs[0].oem_ec
        m.conductivity_raw, m.total_dissolved_solids, m.salinity = c, c * 0.5, 33.9
        msgs[1].bar30.pressure, msgs[1].bar30.temperature = p_mbar, t + 0.3
        m2 = msgs[2].oem_ph
        m2.ph_raw, m2.temperature, m2.temperature_voltage = 8.05 + rng.gauss(0, 0.002), t, 1.21
        m3 = msgs[3].oem_do
        m3.do_raw, m3.temperature, m3.temperature_voltage = 7.9 + rng.gauss(0, 0.01), t, 1.21
        for k, inst in ((4, SensorInstance.INSTANCE_1), (5, SensorInstance.INSTANCE_2)):
            f = msgs[k].c_fluor
            f.concentration, f.concentration_voltage = 2.0 + rng.gauss(0, 0.05), 0.4
            f.instance = inst
        a = msgs[6].aml
        a.sensor, a.conductivity, a.temperature = AML.CONDUCTIVITY, c / 1000.0, t + 0.01
        msgs[7].tsys01.temperature = t + rng.gauss(0, 0.001)
        frames.extend(wire.encode_sensor_data(msg) for msg in msgs)
    return b"".join(frames), [f[:-1] for f in frames]


def _chunks(data: bytes, size: int) -> Iterator[bytes]:
    for i in range(0, len(data), size):
        yield data[i : i + size]


def floor(bodies: list[bytes]) -> int:
    """cobs.decode + zlib.crc32 + ParseFromString per frame; returns frames parsed."""
    n = 0
    decode = cobs.decode
    crc32 = zlib.crc32
    for body in bodies:
        decoded = decode(body)
        payload = decoded[:-4]
        if crc32(payload) == int.from_bytes(decoded[-4:], "big"):
            SensorData().ParseFromString(payload)
            n += 1
    return n


def pipeline(data: bytes, chunk: int, settings: ProcessingSettings | None) -> int:
    """Bytes -> readings; returns readings made (samples, with ``settings`` None).

    The block marked below is the one to replace with the engine
    (``engine.receive_data(chunk, now)`` and its ``Sample`` events) once it
    is wired in; the rest stays.
    """
    processor = Processor(settings) if settings is not None else None
    infos: dict[SensorKey, SensorInfo] = {}
    decoder = wire.FrameDecoder()
    host_time = 1.7e9
    dt = CYCLE_S / 8
    n = 0
    for part in _chunks(data, chunk):
        # --- bytes -> Sample (to be replaced by the engine) ---------------
        for item in decoder.feed(part):
            if not isinstance(item, wire.Frame):
                continue
            msg = wire.decode_sensor_data(item.payload)
            if not isinstance(msg, SensorData):
                continue
            field = msg.WhichOneof("data")
            sensor = FIELD_SENSORS.get(field or "")
            if sensor is None:
                continue
            key = SensorKey(sensor, msg.c_fluor.instance if sensor == C_FLUOR else 1)
            info = infos.get(key)
            if info is None:
                info = infos[key] = SensorInfo(key, 5, False, None)
            host_time += dt
            sample = Sample(host_time, key, msg.time & 0xFFFF_FFFF, msg, info)
            # --- Sample -> Reading -------------------------------------------
            if processor is not None:
                processor.process(sample, host_time)
            n += 1
    return n


def _best(fn: Callable[[], int], repeat: int) -> tuple[float, float, int]:
    """Best wall time, best CPU time of this process, and fn's count."""
    wall = cpu = math.inf
    n = 0
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        n = fn()
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - w0)
    return wall, cpu, n


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith(("model name", "Model")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=12_500, help="cycles of 8 frames (default 12500)")
    ap.add_argument("--repeat", type=int, default=5, help="best of N runs (default 5)")
    ap.add_argument("--chunk", type=int, default=1024, help="bytes per feed (default 1024)")
    args = ap.parse_args()

    pinned = "no"
    if hasattr(os, "sched_setaffinity"):
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        pinned = f"CPU {core}"

    data, bodies = make_stream(args.cycles)
    settings = ProcessingSettings(latitude=41.5, longitude=-70.7)
    floor_s, floor_cpu, floor_n = _best(lambda: floor(bodies), args.repeat)
    pipe_s, pipe_cpu, pipe_n = _best(lambda: pipeline(data, args.chunk, settings), args.repeat)
    wire_s, wire_cpu, wire_n = _best(lambda: pipeline(data, args.chunk, None), args.repeat)
    assert floor_n == pipe_n == wire_n == len(bodies), (floor_n, pipe_n, wire_n, len(bodies))

    pipe_fps = pipe_n / pipe_s
    cobs_c = (
        "C extension"
        if "_cobs_ext" in type(cobs.decode).__name__ or not hasattr(cobs.decode, "__code__")
        else "pure Python"
    )
    print(f"machine : {_cpu()}, {platform.machine()}, {os.cpu_count()} CPUs, pinned: {pinned}")
    print(
        f"python  : {platform.python_implementation()} {platform.python_version()}; "
        f"gsw {gsw.__version__}, numpy {numpy.__version__}, cobs {cobs_c}"
    )
    print(
        f"frames  : {len(bodies)} ({args.cycles} cycles x 8 sensor instances), "
        f"{len(data)} bytes, chunks of {args.chunk} B, best of {args.repeat}"
    )
    try:
        one, five, fifteen = os.getloadavg()
        load = f"load average {one:.2f} {five:.2f} {fifteen:.2f}"
    except OSError:
        load = "load average unknown"
    print(f"system  : {load} (other processes share the CPUs: compare the ratio)")
    for name, wall, cpu, n in (
        ("floor", floor_s, floor_cpu, floor_n),
        ("samples", wire_s, wire_cpu, wire_n),
        ("pipeline", pipe_s, pipe_cpu, pipe_n),
    ):
        print(
            f"{name:8s}: {n / wall:12,.0f} frames/s wall ({1e6 * wall / n:5.2f} µs/frame), "
            f"{n / cpu:12,.0f} frames/s CPU ({1e6 * cpu / n:5.2f} µs/frame)"
        )
    print(f"ratio   : pipeline takes {pipe_s / floor_s:.1f}x the floor's time per frame (wall)")
    share = (pipe_s - wire_s) / pipe_s
    print(f"split   : Processor.process is {share:.0%} of the pipeline's time (pipeline - samples)")
    verdict = "meets" if pipe_fps >= 100_000 else "MISSES"
    print(f"target  : >= 100,000 frames/s on one core (wall): {verdict}")


if __name__ == "__main__":
    main()
