"""The serial layer under asyncio, measured: CPU and wake-ups of each candidate at full rate.

    python bench/aio_serial.py [--window 20] [--feed board|line]

The evidence for specs/libraries.md §13. A fresh simulated board in its own
process (``bench/_board.py``: a P3 board, every sensor at 10 Hz, seven
instances streamed, ~70 frames/s), or with ``--feed line`` a writer process
that fills the line at 115200 baud with no pause at all (11.5 kB/s, the
most the link can carry, specs/protocol.md §2.1). Each case runs an engine over
the pty for ``--window`` seconds once it streams, and reports the CPU of
this process (the board's is its own) and the reads per second (each read is
one wake-up of the loop or thread, one engine call):

- ``SensorLink``: the threaded runtime (batch window 0.2 s);
- ``AsyncSensorLink``: pyserial opens the port, ``loop.add_reader`` on its
  descriptor (batch window 0.2 s, and 0: one read per readiness);
- ``serialx`` and ``pyserial-asyncio-fast``: their asyncio transport feeding
  the same engine from ``data_received``, as their documentation shows it
  (one call per readiness), and with the batch window (``pause_reading``,
  then ``resume_reading`` 0.2 s later) where the transport supports it.

The last two are optional: a row is skipped when its package is not
installed (they are not dependencies of the project). A benchmark, not a
test: nothing asserts on time.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.metadata
import importlib.util
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

from _machine import ROOT, Board, machine

from jaiabot_sensors.aio import AsyncSensorLink
from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import Sample
from jaiabot_sensors.runtime import SensorLink

BATCH = 0.2
SETTLE = 25.0  # seconds for discovery and the cfgs (one frame a second, §4.4)

_LINE_FEEDER = """
import os, sys, time, tty
sys.path.insert(0, sys.argv[1])
from test_runtime_pty import feed_at_line_rate
import threading
master, slave = os.openpty()
tty.setraw(master)
print(os.ttyname(slave), flush=True)
stop = threading.Event()  # never set: the bench terminates this process
feed_at_line_rate(master, stop, time.monotonic())
"""


class _Feed:
    """The pty's other end, in its own process."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.board: Board | None = None
        self.proc: subprocess.Popen[str] | None = None
        if kind == "board":
            self.board = Board("--sensors", "all")
            self.path = self.board.path
        else:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", _LINE_FEEDER, str(ROOT / "tests")],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
                env={**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", "")},
            )
            assert self.proc.stdout is not None
            self.path = self.proc.stdout.readline().strip()

    def close(self) -> None:
        if self.board is not None:
            self.board.close()
        if self.proc is not None:
            # Its writes block once nobody reads the pty: it may never see its stdin close.
            self.proc.terminate()
            self.proc.wait(10)

    @property
    def settle(self) -> float:
        return SETTLE if self.kind == "board" else 2.0


class _Count:
    def __init__(self) -> None:
        self.samples = 0
        self.reads = 0

    def events(self, events: list[Any]) -> None:
        self.samples += sum(isinstance(e, Sample) for e in events)


def _row(
    name: str, start: tuple[float, float, int, int], end: tuple[float, float], count: _Count
) -> str:
    c0, w0, r0, s0 = start
    c1, w1 = end
    span = w1 - w0
    return (
        f"{name:38} CPU {100 * (c1 - c0) / span:5.2f} %   "
        f"reads {(count.reads - r0) / span:6.1f}/s   samples {(count.samples - s0) / span:6.1f}/s"
    )


def _counting_engine(link: Any, count: _Count) -> None:
    def wrap(engine: Engine) -> None:
        real = engine.receive_data

        def receive_data(data: bytes, now: float) -> list[Any]:
            count.reads += 1
            return real(data, now)

        engine.receive_data = receive_data  # type: ignore[method-assign]

    link.call(wrap)


def threaded(feed: _Feed, window: float) -> str:
    count = _Count()
    link = SensorLink(
        feed.path, queue_size=0, batch_window=BATCH, on_item=lambda i: count.events([i])
    )
    _counting_engine(link, count)
    with link:
        time.sleep(feed.settle)
        start = time.process_time(), time.monotonic(), count.reads, count.samples
        time.sleep(window)
        end = time.process_time(), time.monotonic()
    return _row(f"SensorLink (thread, {BATCH} s)", start, end, count)


def add_reader(feed: _Feed, window: float, batch: float) -> str:
    count = _Count()

    async def main() -> str:
        link = AsyncSensorLink(
            feed.path, queue_size=0, batch_window=batch, on_item=lambda i: count.events([i])
        )
        _counting_engine(link, count)
        async with link:
            await asyncio.sleep(feed.settle)
            start = time.process_time(), time.monotonic(), count.reads, count.samples
            await asyncio.sleep(window)
            end = time.process_time(), time.monotonic()
        return _row(f"AsyncSensorLink (add_reader, {batch} s)", start, end, count)

    return asyncio.run(main())


class _EngineProtocol(asyncio.Protocol):
    """A transport's protocol that drives an engine: the least a front end does."""

    def __init__(self, count: _Count, batch: float) -> None:
        self.engine = Engine()
        self.count = count
        self.batch = batch
        self.transport: Any = None
        self.timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport
        self._after(self.engine.connection_made(time.monotonic()))

    def data_received(self, data: bytes) -> None:
        self.count.reads += 1
        self._after(self.engine.receive_data(data, time.monotonic()))
        if self.batch:
            self.transport.pause_reading()
            asyncio.get_running_loop().call_later(self.batch, self.transport.resume_reading)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.timer is not None:
            self.timer.cancel()

    def _tick(self) -> None:
        self._after(self.engine.tick(time.monotonic()))

    def _after(self, events: list[Any]) -> None:
        self.count.events(events)
        out = self.engine.data_to_send()
        if out:
            self.transport.write(out)
        if self.timer is not None:
            self.timer.cancel()
        deadline = self.engine.next_deadline()
        loop = asyncio.get_running_loop()
        # the loop's clock is time.monotonic() on Linux, the engine's clock here
        self.timer = loop.call_at(
            deadline if deadline is not None else loop.time() + 1.0, self._tick
        )


Connect = Callable[[asyncio.AbstractEventLoop, Callable[[], asyncio.Protocol]], Any]


def _serialx_connect(module: Any, path: str) -> Connect:
    def connect(loop: asyncio.AbstractEventLoop, factory: Callable[[], asyncio.Protocol]) -> Any:
        return module.create_serial_connection(loop, factory, path, 115200)

    return connect


def _fast_connect(module: Any, path: str) -> Connect:
    def connect(loop: asyncio.AbstractEventLoop, factory: Callable[[], asyncio.Protocol]) -> Any:
        return module.create_serial_connection(loop, factory, path, baudrate=115200, exclusive=True)

    return connect


def _layer_case(
    window: float,
    label: str,
    module: Any,
    connector: Callable[[Any, str], Connect],
    batch: float,
) -> Callable[[_Feed], str]:
    def case(feed: _Feed) -> str:
        return transport(feed, window, label, connector(module, feed.path), batch)

    return case


def transport(
    feed: _Feed,
    window: float,
    name: str,
    connect: Connect,
    batch: float,
) -> str:
    count = _Count()

    async def main() -> str:
        loop = asyncio.get_running_loop()
        tr, _ = await connect(loop, lambda: _EngineProtocol(count, batch))
        try:
            await asyncio.sleep(feed.settle)
            start = time.process_time(), time.monotonic(), count.reads, count.samples
            await asyncio.sleep(window)
            end = time.process_time(), time.monotonic()
        finally:
            tr.close()
            await asyncio.sleep(0.1)
        return _row(f"{name} ({batch} s)", start, end, count)

    return asyncio.run(main())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--window", type=float, default=20.0, help="seconds measured per case")
    p.add_argument("--feed", choices=("board", "line"), default="board")
    args = p.parse_args(argv)
    print(machine())
    print(f"feed: {args.feed}; window {args.window:g} s per case; % of one core, this process")
    cases: list[tuple[str, Callable[[_Feed], str]]] = [
        ("thread", lambda f: threaded(f, args.window)),
        ("aio", lambda f: add_reader(f, args.window, BATCH)),
        ("aio0", lambda f: add_reader(f, args.window, 0.0)),
    ]
    # The two third-party layers are measured only where they are installed
    # (never in the project's environment: specs/libraries.md §13), so they are
    # imported by name and their connect calls made through Any.
    layers: list[tuple[str, str, str, Callable[[Any, str], Connect]]] = [
        ("serialx", "serialx", "serialx", _serialx_connect),
        (
            "serial_asyncio_fast",
            "pyserial-asyncio-fast",
            "fast",
            _fast_connect,
        ),
    ]
    for module_name, dist, tag, connector in layers:
        if importlib.util.find_spec(module_name) is None:
            print(f"{dist}: not installed, skipped")
            continue
        module = importlib.import_module(module_name)
        label = f"{dist} {importlib.metadata.version(dist)}"
        for batch in (0.0, BATCH):
            cases.append(
                (f"{tag}{batch}", _layer_case(args.window, label, module, connector, batch))
            )
    for _, case in cases:
        feed = _Feed(args.feed)
        try:
            print(case(feed), flush=True)
        finally:
            feed.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
