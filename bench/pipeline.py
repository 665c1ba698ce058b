"""Frames per second from bytes to processed readings, beside the wire floor.

Usage::

    python bench/pipeline.py [--cycles N] [--repeat R] [--chunk BYTES]

A "cycle" is one sample of each of the eight sensor instances a P3 board
streams (EC, Bar30, pH, DO, C-FLUOR x2, AML, TSYS01), with values that vary
like real water so that the Hampel windows and gsw see realistic numbers.
The frames are encoded and cut into ``--chunk``-byte reads up front, each
read stamped with the time its last byte left the board (every sensor at
10 Hz, so the engine's timers see a healthy stream: nothing goes stale, the
periodic metadata request goes out once a minute). Then, in the same run:

* **floor**: per frame, the bare minimum any host must do: ``cobs.decode``,
  ``zlib.crc32``, ``SensorData.ParseFromString`` (frames already split);
* **wire**: the reads through ``wire.FrameDecoder`` and
  ``wire.decode_sensor_data`` alone (what the engine builds on);
* **engine**: the reads through ``Engine.receive_data`` (framing, decoding,
  tick and rate bookkeeping, timers, send scheduler) to ``Sample`` events,
  with ``data_to_send`` drained after each read as the runtime does;
* **pipeline**: the same, and each ``Sample`` through ``Processor.process``
  with the read's wall time, as the runtime does: bytes to readings.

Before each timed engine run (untimed), the engine is brought to where a
running host is: the port opens, the board announces every sensor (metadata
bursts, firmware version 5), the engine's cfgs go out one per 1.1 s while
the first cycles stream, until every sensor and the host are STREAMING.

The process is pinned to one CPU where the OS allows it. The bar is a plain
pipeline well above the line: 115200 baud carries at most about 400 frames/s
(issue 10); the last line prints the headroom. A benchmark, not a test:
nothing asserts on time.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import random
import time
import zlib
from collections import Counter
from collections.abc import Callable

import gsw
import numpy
from _machine import cpu_model
from cobs import cobs

from jaiabot_sensors import wire
from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import HostState, Sample, SensorState
from jaiabot_sensors.messages import AML, Metadata, Sensor, SensorData, SensorInstance
from jaiabot_sensors.processing import ProcessingSettings, Processor
from jaiabot_sensors.settings import EngineSettings, SensorKey, SensorSettings

#: The most frames a 115200-baud line carries (~11.5 kB/s of ~30-byte frames).
LINE_FRAMES_PER_S = 400

C_FLUOR = Sensor.Value("TURNER__C_FLUOR")
#: The eight instances, in the board's announcement order (§2.5).
KEYS = (
    SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC")),
    SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30")),
    SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH")),
    SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO")),
    SensorKey(C_FLUOR, 1),
    SensorKey(C_FLUOR, 2),
    SensorKey(Sensor.Value("AML__SENSOR")),
    SensorKey(Sensor.Value("TSYS01__SENSOR")),
)
#: Board seconds per cycle: every sensor at 10 Hz.
CYCLE_S = 0.1
#: Untimed cycles that bring the engine to STREAMING (8 cfgs, 1.1 s apart).
WARMUP_CYCLES = 150
#: Where the board's tick (ms since boot) puts the first cycle.
FIRST_TICK = 1000
#: The host's wall clock when the port opened (readings' ``host_time``).
WALL0 = 1.7e9
#: Engine settings with the second fluorometer on (it is off by default, §6.2 #20).
ENGINE_SETTINGS = EngineSettings(sensors={KEYS[5]: SensorSettings()})

Feed = list[tuple[bytes, float]]


def make_cycles(start: int, cycles: int, seed: int = 1) -> list[bytes]:
    """The encoded frames of cycles ``start`` .. ``start + cycles - 1``."""
    rng = random.Random(seed + start)
    frames: list[bytes] = []
    for i in range(start, start + cycles):
        tick = FIRST_TICK + i * 100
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
    return frames


def announcements(tick: int) -> bytes:
    """The metadata burst that answers the engine's first request."""
    out = b""
    for k, key in enumerate(KEYS):
        msg = SensorData(time=tick + k)
        md: Metadata = msg.metadata
        md.sensor = key.sensor  # type: ignore[assignment]
        md.instance = key.instance  # type: ignore[assignment]
        md.calibration.SetInParent()
        md.payload_board_version = 5
        out += wire.encode_sensor_data(msg)
    return out


def make_feed(frames: list[bytes], chunk: int) -> Feed:
    """The frames as reads of ``chunk`` bytes, each at the time its last byte arrived.

    A frame leaves the board at its tick (ms since boot, which here is host
    time 0), so a read is stamped with the tick of the frame its last byte
    belongs to, plus 2 ms of latency.
    """
    data = b"".join(frames)
    ends: list[int] = []
    at: list[float] = []
    pos = 0
    for frame in frames:
        pos += len(frame)
        ends.append(pos)
        payload = wire.decode_frame_body(frame[:-1])
        assert isinstance(payload, bytes), payload
        at.append(SensorData.FromString(payload).time / 1000.0)
    feed: Feed = []
    j = 0
    for start in range(0, len(data), chunk):
        end = min(start + chunk, len(data))
        while ends[j] < end:
            j += 1
        feed.append((data[start:end], at[j] + 0.002))
    return feed


def streaming_engine(warmup: Feed) -> Engine:
    """An engine that has announced, configured and streamed every sensor."""
    engine = Engine(ENGINE_SETTINGS)
    engine.connection_made(0.0)
    engine.data_to_send()  # the metadata request
    engine.receive_data(announcements(FIRST_TICK // 2), 0.55)
    for part, now in warmup:
        engine.receive_data(part, now)
        engine.data_to_send()
    states = {engine.sensor_state(key) for key in KEYS}
    if engine.host_state is not HostState.STREAMING or states != {SensorState.STREAMING}:
        raise SystemExit(f"warm-up did not reach STREAMING: {engine.host_state}, {states}")
    return engine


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


def wire_only(feed: Feed) -> int:
    """Reads -> FrameDecoder -> decode_sensor_data; returns messages decoded."""
    decoder = wire.FrameDecoder()
    decode = wire.decode_sensor_data
    n = 0
    for part, _ in feed:
        for item in decoder.feed(part):
            if isinstance(item, wire.Frame) and isinstance(decode(item.payload), SensorData):
                n += 1
    return n


def engine_only(engine: Engine, feed: Feed) -> int:
    """Reads -> Engine.receive_data; returns Sample events."""
    receive, send = engine.receive_data, engine.data_to_send
    n = 0
    for part, now in feed:
        for event in receive(part, now):
            if isinstance(event, Sample):
                n += 1
        send()
    return n


def pipeline(engine: Engine, feed: Feed, processor: Processor) -> int:
    """Reads -> Engine.receive_data -> Processor.process; returns readings made."""
    receive, send, process = engine.receive_data, engine.data_to_send, processor.process
    n = 0
    for part, now in feed:
        wall = WALL0 + now
        for event in receive(part, now):
            if isinstance(event, Sample):
                process(event, wall)
                n += 1
        send()
    return n


def _best(
    fn: Callable[[], int], repeat: int, setup: Callable[[], None] = lambda: None
) -> tuple[float, float, int]:
    """Best wall time, best CPU time of this process, and fn's count."""
    wall = cpu = math.inf
    n = 0
    for _ in range(repeat):
        setup()
        w0, c0 = time.perf_counter(), time.process_time()
        n = fn()
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - w0)
    return wall, cpu, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=12_500, help="cycles of 8 frames (default 12500)")
    ap.add_argument("--repeat", type=int, default=5, help="best of N runs (default 5)")
    ap.add_argument("--chunk", type=int, default=1024, help="bytes per read (default 1024)")
    args = ap.parse_args()

    pinned = "no"
    if hasattr(os, "sched_setaffinity"):
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        pinned = f"CPU {core}"

    warmup = make_feed(make_cycles(0, WARMUP_CYCLES), args.chunk)
    frames = make_cycles(WARMUP_CYCLES, args.cycles)
    feed = make_feed(frames, args.chunk)
    bodies = [f[:-1] for f in frames]
    settings = ProcessingSettings(latitude=41.5, longitude=-70.7)

    # One untimed pass to show the timed stream is the steady state: nothing
    # but samples and the periodic metadata request.
    engine = streaming_engine(warmup)
    kinds: Counter[str] = Counter()
    for part, now in feed:
        kinds.update(type(e).__name__ for e in engine.receive_data(part, now))
        engine.data_to_send()

    state: dict[str, Engine] = {}

    def fresh() -> None:
        state["engine"] = streaming_engine(warmup)

    floor_s, floor_cpu, floor_n = _best(lambda: floor(bodies), args.repeat)
    wire_s, wire_cpu, wire_n = _best(lambda: wire_only(feed), args.repeat)
    eng_s, eng_cpu, eng_n = _best(lambda: engine_only(state["engine"], feed), args.repeat, fresh)
    pipe_s, pipe_cpu, pipe_n = _best(
        lambda: pipeline(state["engine"], feed, Processor(settings)), args.repeat, fresh
    )
    counts = (floor_n, wire_n, eng_n, pipe_n)
    assert set(counts) == {len(bodies)}, (counts, len(bodies))

    cobs_c = (
        "C extension"
        if "_cobs_ext" in type(cobs.decode).__name__ or not hasattr(cobs.decode, "__code__")
        else "pure Python"
    )
    print(f"machine : {cpu_model()}, {platform.machine()}, {os.cpu_count()} CPUs, pinned: {pinned}")
    print(
        f"python  : {platform.python_implementation()} {platform.python_version()}; "
        f"gsw {gsw.__version__}, numpy {numpy.__version__}, cobs {cobs_c}"
    )
    print(
        f"frames  : {len(bodies)} ({args.cycles} cycles x 8 sensor instances), "
        f"{sum(map(len, frames))} bytes in {len(feed)} reads of {args.chunk} B, "
        f"{args.cycles * CYCLE_S:.0f} s of board time, best of {args.repeat}"
    )
    print(f"events  : {dict(sorted(kinds.items()))} (one untimed engine pass)")
    try:
        one, five, fifteen = os.getloadavg()
        load = f"load average {one:.2f} {five:.2f} {fifteen:.2f}"
    except OSError:
        load = "load average unknown"
    print(f"system  : {load} (other processes share the CPUs: compare the ratios)")
    for name, wall, cpu, n in (
        ("floor", floor_s, floor_cpu, floor_n),
        ("wire", wire_s, wire_cpu, wire_n),
        ("engine", eng_s, eng_cpu, eng_n),
        ("pipeline", pipe_s, pipe_cpu, pipe_n),
    ):
        print(
            f"{name:8s}: {n / wall:12,.0f} frames/s wall ({1e6 * wall / n:5.2f} µs/frame), "
            f"{n / cpu:12,.0f} frames/s CPU ({1e6 * cpu / n:5.2f} µs/frame)"
        )
    print(
        f"ratio   : per frame, wire {wire_s / floor_s:.1f}x, engine {eng_s / floor_s:.1f}x, "
        f"pipeline {pipe_s / floor_s:.1f}x the floor's time (wall)"
    )
    print(
        f"split   : of the pipeline's time, wire {wire_s / pipe_s:.0%}, engine on top "
        f"{(eng_s - wire_s) / pipe_s:.0%}, Processor.process {(pipe_s - eng_s) / pipe_s:.0%}"
    )
    print(
        f"line    : 115200 baud carries at most ~{LINE_FRAMES_PER_S} frames/s: the pipeline "
        f"has {pipe_n / pipe_s / LINE_FRAMES_PER_S:,.0f}x that (wall; a Pi 4 is 3-6x slower)"
    )


if __name__ == "__main__":
    main()
