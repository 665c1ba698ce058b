"""CPU at the link, side by side in one run: minimal host vs SensorLink vs the CLI.

    python bench/cpu_table.py [--window 10] [--rounds 3] [--settle 20]

Four hosts run **at the same time**, each in its own process against its
own simulated board process (``bench/_board.py``), and are measured over
the same window, so the machine's noise is shared:

- ``minimal host`` (``bench/minimal_host.py``): read, split on 0x00, COBS,
  CRC, parse, one JSON line per frame; no engine. Its board is primed first
  by a ``SensorLink`` that configures every sensor and then closes (the
  board streams on), since the minimal host sends nothing;
- ``SensorLink`` (``bench/_link_host.py``): the library with its defaults,
  a supervisor consuming ``items()``;
- ``CLI --json``: ``jaiabot-sensors --port PTY --json`` (engine,
  TEOS-10 processing, Hampel and QARTOD flags, JSON on stdout), with its
  default ``--batch-window`` (0.5 s);
- ``CLI, 0.2 s window``: the same with ``--batch-window 0.2``, the
  library's default.

Two cases: **load** (a P3 board, seven instances at 10 Hz, ~70 frames/s)
and **idle** (a board with nothing fitted: connected, silent). CPU is the
process's user + system time from /proc (10 ms ticks: ±0.1 % over 10 s),
as a percentage of one core. Stdout of each host is read here, to count
lines (and so check that every frame got through). Each round prints one
table; the ratios to the minimal host are from the same window.

A benchmark, not a test: nothing asserts on time.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

from _machine import ROOT, Board, machine, proc_cpu, wait

from jaiabot_sensors.runtime import SensorLink

HOSTS = ("minimal host", "SensorLink", "CLI --json", "CLI, 0.2 s window")


def _cli() -> list[str]:
    script = Path(sys.executable).with_name("jaiabot-sensors")
    return [str(script)] if script.exists() else [sys.executable, "-m", "jaiabot_sensors"]


def _prime(path: str) -> None:
    """Configure every sensor of the board at ``path`` with a SensorLink, then close."""
    link = SensorLink(path, queue_size=0)
    with link:
        wait(lambda: sum(1 for s in link.health().engine.sensors if s.samples) >= 7, 60, "priming")


class _Host:
    def __init__(self, name: str, cmd: list[str]) -> None:
        self.name = name
        self.lines = 0
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
        )
        threading.Thread(target=self._read, args=(self.proc.stdout,), daemon=True).start()

    def _read(self, out: IO[str]) -> None:
        for line in out:
            # The link host prints its own running totals once a second.
            if line.startswith('{"samples"'):
                self.lines = int(line.split(":")[1].split(",")[0])
            elif not self.name.startswith("CLI") or '"reading"' in line:
                self.lines += 1

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:  # pragma: no cover
            self.proc.kill()
            self.proc.wait()


def measure(idle: bool, window: float, settle: float) -> dict[str, tuple[float, float]]:
    """{host: (CPU % of one core, frames or readings per second)} over one window."""
    boards = [Board("--sensors", "none" if idle else "all") for _ in HOSTS]
    hosts: list[_Host] = []
    try:
        if not idle:
            _prime(boards[0].path)
        cmds = [
            [sys.executable, str(ROOT / "bench" / "minimal_host.py"), boards[0].path],
            [sys.executable, str(ROOT / "bench" / "_link_host.py"), boards[1].path],
            [*_cli(), "--port", boards[2].path, "--json"],
            [*_cli(), "--port", boards[3].path, "--json", "--batch-window", "0.2"],
        ]
        hosts = [_Host(name, cmd) for name, cmd in zip(HOSTS, cmds, strict=True)]
        time.sleep(settle)  # imports, discovery, cfgs (one per second), steady state
        c0 = [proc_cpu(h.proc.pid) for h in hosts]
        n0 = [h.lines for h in hosts]
        t0 = time.monotonic()
        time.sleep(window)
        c1 = [proc_cpu(h.proc.pid) for h in hosts]
        n1 = [h.lines for h in hosts]
        span = time.monotonic() - t0
    finally:
        for h in hosts:
            h.close()
        for b in boards:
            b.close()
    return {
        h.name: (100 * (c1[i] - c0[i]) / span, (n1[i] - n0[i]) / span) for i, h in enumerate(hosts)
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=10.0, help="seconds measured per case")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--settle", type=float, default=20.0, help="seconds before measuring")
    args = parser.parse_args(argv)
    print(machine())
    print(f"window {args.window:g} s, all four hosts at once; CPU % of one core")
    ratios: dict[str, list[float]] = {name: [] for name in HOSTS[1:]}
    for r in range(1, args.rounds + 1):
        load = measure(False, args.window, args.settle)
        idle = measure(True, args.window, min(args.settle, 8.0))
        print(f"\nround {r}")
        print(f"  {'host':18} {'idle':>7} {'load':>7} {'lines/s':>8} {'load / minimal':>15}")
        base = load[HOSTS[0]][0]
        for name in HOSTS:
            ratio = load[name][0] / base if base > 0 else float("nan")
            if name in ratios:
                ratios[name].append(ratio)
            print(
                f"  {name:18} {idle[name][0]:6.2f}% {load[name][0]:6.2f}% "
                f"{load[name][1]:8.1f} {ratio:14.2f}x",
                flush=True,
            )
    print("\nload / minimal host over the rounds:")
    for name, values in ratios.items():
        print(f"  {name:18} {min(values):.2f}x .. {max(values):.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
