"""The fleet path's scale and cost (specs/fleet.md): real boards on ptys, bots, Mosquitto, a hub.

    python bench/fleet.py ten-bots [--bots 10] [--seconds 60]
    python bench/fleet.py drain [--minutes 10]
    python bench/fleet.py cpu [--seconds 60]
    python bench/fleet.py faults [--only NAME]

``ten-bots``: N simulated bots at their full default rates into one hub;
prints readings printed, archived, duplicates and missing, the rate, and the
end-to-end latency (the reading's host receive time to the hub's ack, which
it sends once the line is fsynced) p50/p99 on a healthy link.

``drain``: one bot whose radio black-holes for M minutes while it streams
(``tests/netfault.py``), then comes back: the drain time of the backlog, its
ratio to real time (M minutes / drain), and the latency of the live readings
printed during the drain (not starved: p50/p99 beside the healthy ones).

``cpu``: two bots side by side in one run on the same machine, one
publishing (broker + hub up), one not: the CPU seconds of each bot process
over the same interval, and their ratio.

``faults``: every fault scenario of tests/fleet_faults.py (the five-minute
dropout too), one fleet each: the fault table (readings sent, in the archive,
duplicates, missing).

The end-to-end latency includes the run's batch window (0.2 s by default:
a reading waits up to that long in the reader, runtime.py) and the hub's
write batching; both ends share this machine's clock.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from _machine import ROOT

sys.path.insert(0, str(ROOT / "tests"))

import paho.mqtt.client as mqtt
from fleet_rig import Bot, Fleet
from paho.mqtt.enums import CallbackAPIVersion

from jaiabot_sensors.fleet.topics import PREFIX, Ack

Key = tuple[str, str, int]


class AckWatcher:
    """Subscribes to every bot's ack topic: when each record was acknowledged (monotonic s)."""

    def __init__(self, port: int) -> None:
        self.acked: dict[tuple[int, Key], float] = {}
        self._lock = threading.Lock()
        self._client = mqtt.Client(CallbackAPIVersion.VERSION2, protocol=mqtt.MQTTv5)
        self._client.on_message = self._on_message
        self._client.on_connect = self._on_connect
        self._client.connect("127.0.0.1", port)
        self._client.loop_start()

    def _on_connect(self, client: mqtt.Client, *args: object) -> None:
        client.subscribe(f"{PREFIX}/bot/+/ack", qos=0)

    def _on_message(self, client: mqtt.Client, userdata: object, msg: mqtt.MQTTMessage) -> None:
        now = time.time()
        bot = int(msg.topic.split("/")[3])
        with contextlib.suppress(ValueError):
            ack = Ack.decode(bytes(msg.payload))
            with self._lock:
                for lo, hi in ack.ranges:
                    for seq in range(lo, hi + 1):
                        self.acked.setdefault((bot, (ack.session, ack.kind, seq)), now)

    def when(self, bot: int, key: Key) -> float | None:
        with self._lock:
            return self.acked.get((bot, key))

    def close(self) -> None:
        self._client.loop_stop()
        self._client.disconnect()


def _latencies(bot: Bot, acks: AckWatcher, since: float = 0.0) -> list[float]:
    out = []
    with bot._lock:
        printed = list(bot.printed)
    for o in printed:
        if o.get("event") != "reading" or o.get("host_time") is None or o["host_time"] < since:
            continue
        t = acks.when(bot.bot_id, (o["session"], "reading", o["seq"]))
        if t is not None:
            out.append(t - o["host_time"])
    return out


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _report(f: Fleet, bots: list[Bot]) -> int:
    total = archived = dup = missing = 0
    for bot in bots:
        have = f.archived(bot.bot_id)
        want = {k for k in bot.printed_keys() if k[1] == "reading"}
        total += len(want)
        archived += len(want & set(have))
        dup += sum(n - 1 for k, n in have.items() if n > 1)
        status = f.sessions_status(bot.bot_id)
        missing += sum(status.get(s, {}).get("missing", 0) for s in bot.sessions())
    print(
        f"readings printed {total}, archived {archived}, duplicates {dup}, "
        f"missing (hub status) {missing}"
    )
    return 0 if archived == total and dup == 0 and missing == 0 else 1


def ten_bots(n: int, seconds: float) -> int:
    with tempfile.TemporaryDirectory() as tmp, contextlib.closing(Fleet(Path(tmp))) as f:
        f.start_hub()
        acks = AckWatcher(f.broker.port)
        bots = [f.add_bot(i + 1) for i in range(n)]
        for bot in bots:
            f.start_bot(bot)
        for bot in bots:
            f.wait_readings(bot, 10)
        start = time.time()
        time.sleep(seconds)
        in_window = sum(
            1
            for bot in bots
            for o in list(bot.printed)
            if o.get("event") == "reading" and start <= (o.get("host_time") or 0) < start + seconds
        )
        for bot in bots:
            f.wait_delivered(bot, 300)
        for bot in bots:
            f.stop_bot(bot)
        lat = [x for bot in bots for x in _latencies(bot, acks, since=start)]
        acks.close()
        print(f"{n} bots, {seconds:g} s: {in_window / seconds:.0f} readings/s in that window")
        code = _report(f, bots)
        print(
            f"end-to-end latency (host receive -> hub ack), healthy link: "
            f"p50 {_pct(lat, 0.5) * 1000:.0f} ms, p99 {_pct(lat, 0.99) * 1000:.0f} ms "
            f"({len(lat)} readings)"
        )
        return code


def drain(minutes: float) -> int:
    with tempfile.TemporaryDirectory() as tmp, contextlib.closing(Fleet(Path(tmp))) as f:
        f.start_hub()
        acks = AckWatcher(f.broker.port)
        bot = f.add_bot(1)
        f.start_bot(bot)
        f.wait_readings(bot, 10)
        time.sleep(20)
        healthy = _latencies(bot, acks)
        assert f.proxy is not None
        f.proxy.blackhole()
        time.sleep(minutes * 60)
        backlog = {k for k in bot.printed_keys() if acks.when(1, k) is None}
        restored = time.time()
        f.proxy.restore()
        t0 = time.monotonic()
        while any(acks.when(1, k) is None for k in backlog):
            if time.monotonic() - t0 > 1800:
                print("drain did not finish in 30 min")
                return 1
            time.sleep(0.1)
        took = time.monotonic() - t0
        live = _latencies(bot, acks, since=restored)
        live = [x for x in live if x < took + 5]
        f.wait_delivered(bot, 300)
        f.stop_bot(bot)
        acks.close()
        print(f"dropout {minutes:g} min: backlog {len(backlog)} records")
        print(f"drained in {took:.1f} s: {minutes * 60 / took:.1f}x real time")
        print(
            f"latency healthy p50 {_pct(healthy, 0.5) * 1000:.0f} ms p99 "
            f"{_pct(healthy, 0.99) * 1000:.0f} ms; live during the drain p50 "
            f"{_pct(live, 0.5) * 1000:.0f} ms p99 {_pct(live, 0.99) * 1000:.0f} ms "
            f"({len(live)} readings)"
        )
        return _report(f, [bot])


def cpu(seconds: float) -> int:
    with tempfile.TemporaryDirectory() as tmp, contextlib.closing(Fleet(Path(tmp))) as f:
        f.start_hub()
        on = f.add_bot(1)
        off = f.add_bot(2)
        f.start_bot(on)
        # The same run without --publish: the one difference.
        f.start_bot(off, publish=False)
        f.wait_readings(on, 10)
        f.wait_readings(off, 10)
        assert on.process is not None
        assert off.process is not None
        a0, b0 = _cpu_seconds(on.process.pid), _cpu_seconds(off.process.pid)
        time.sleep(seconds)
        a1, b1 = _cpu_seconds(on.process.pid), _cpu_seconds(off.process.pid)
        n_on, n_off = len(on.readings()), len(off.readings())
        f.stop_bot(on)
        f.stop_bot(off)
        a, b = a1 - a0, b1 - b0
        print(
            f"{seconds:g} s: bot CPU publishing {a:.2f} s ({a / seconds * 100:.1f} %), "
            f"not publishing {b:.2f} s ({b / seconds * 100:.1f} %): ratio {a / b:.2f}x "
            f"(readings {n_on} vs {n_off})"
        )
        return 0


def faults(only: str | None) -> int:
    from fleet_faults import SCENARIOS, run

    print("| fault | readings sent | in the archive | duplicates | missing |")
    print("|---|---|---|---|---|")
    bad = 0
    for name in SCENARIOS:
        if only is not None and only != name:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            outcome = run(Path(tmp), name)
        print(outcome.row(), flush=True)
        bad += not outcome.clean
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    t = sub.add_parser("ten-bots")
    t.add_argument("--bots", type=int, default=10)
    t.add_argument("--seconds", type=float, default=60.0)
    d = sub.add_parser("drain")
    d.add_argument("--minutes", type=float, default=10.0)
    c = sub.add_parser("cpu")
    c.add_argument("--seconds", type=float, default=60.0)
    fa = sub.add_parser("faults")
    fa.add_argument("--only", help="one scenario, by its name in the table")
    args = p.parse_args(argv)
    if args.what == "faults":
        return faults(args.only)
    if args.what == "ten-bots":
        return ten_bots(args.bots, args.seconds)
    if args.what == "drain":
        return drain(args.minutes)
    return cpu(args.seconds)


if __name__ == "__main__":
    raise SystemExit(main())
