"""Recovery times over a real pty: start, a board reset, an unplug, under line faults.

Runs ``jaiabot-sensors simulate`` in a subprocess (its own CPU, its own pty,
a symlink standing in for /dev/bio-payload) with 2 % corrupted frames and
queue-full text on the line, a reset at --reset-at and an unplug at
--unplug-at, and a SensorLink in this process on the symlink. Prints:

- time from start to every sensor streaming (seven instances, pacing-bound);
- time from the reset to streaming again (BoardReset seen on the way);
- time from the unplug to streaming again;
- frames good and bad, resets and reconnects the link counted.

    python bench/recovery.py [--faults 0.02] [--reset-at 20] [--unplug-at 40]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from jaiabot_sensors.events import BoardReset, HostState, HostStateChanged
from jaiabot_sensors.runtime import SensorLink


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faults", type=float, default=0.02, help="corrupted-frame fraction")
    parser.add_argument("--garbage", type=float, default=0.01, help="queue-full text fraction")
    parser.add_argument("--reset-at", type=float, default=20.0)
    parser.add_argument("--unplug-at", type=float, default=40.0)
    parser.add_argument("--unplug-for", type=float, default=2.0)
    parser.add_argument("--duration", type=float, default=60.0)
    args = parser.parse_args(argv)

    link_path = Path(tempfile.mkdtemp()) / "bio-payload"
    sim = subprocess.Popen(
        [
            sys.executable, "-m", "jaiabot_sensors", "simulate",
            "--link", str(link_path),
            "--corrupt", str(args.faults),
            "--garbage", str(args.garbage),
            "--reset-at", str(args.reset_at),
            "--unplug-at", str(args.unplug_at),
            "--unplug-for", str(args.unplug_for),
            "--duration", str(args.duration + 5),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    assert sim.stdout is not None
    sim.stdout.readline()  # the device path: the simulator's clock starts here
    t0 = time.monotonic()
    log: list[tuple[float, Any]] = []
    link = SensorLink(
        str(link_path),
        on_item=lambda item: log.append((time.monotonic() - t0, item)),
        queue_size=0,
        reconnect_backoff=(0.2, 1.0),
    )
    with link:
        time.sleep(args.duration)
        health = link.health()
    sim.wait(timeout=30)

    def streaming_after(t: float) -> float | None:
        for at, item in log:
            if at >= t and isinstance(item, HostStateChanged) and item.new is HostState.STREAMING:
                return at
        return None

    first = streaming_after(0.0)
    resets = [at for at, item in log if isinstance(item, BoardReset)]
    after_reset = streaming_after(min((r for r in resets if r >= args.reset_at), default=1e9))
    after_unplug = streaming_after(args.unplug_at + args.unplug_for)
    e = health.engine
    cpus = os.cpu_count()
    print(f"machine: {platform.platform()}, python {platform.python_version()}, {cpus} CPUs")
    print(f"faults: {args.faults:.0%} corrupted frames, {args.garbage:.0%} queue-full text")
    print(f"start -> all streaming:         {first:.2f} s" if first else "never streamed")
    if after_reset is not None:
        seen = min(r for r in resets if r >= args.reset_at) - args.reset_at
        print(f"reset -> BoardReset seen:       {seen:.2f} s")
        print(f"reset -> streaming again:       {after_reset - args.reset_at:.2f} s")
    else:
        print("reset: not recovered")
    if after_unplug is not None:
        total = after_unplug - args.unplug_at
        print(
            f"unplug ({args.unplug_for:g} s) -> streaming again: {total:.2f} s "
            f"({total - args.unplug_for:.2f} s after the replug)"
        )
    else:
        print("unplug: not recovered")
    errors = {k: v for k, v in e.frame_errors.items() if v}
    print(
        f"frames good {e.frames_ok}, errors {e.frame_errors_total} {errors}, "
        f"recovered behind garbage {e.frames_recovered}, resets {e.resets}, "
        f"reconnects {health.reconnects}"
    )
    print("sensors:", ", ".join(f"{s.key}={s.state.value}" for s in e.sensors))
    ok = first is not None and after_reset is not None and after_unplug is not None
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
