"""Records per second the hub archives, fsync batching included, through a real Mosquitto.

Starts a broker (tests/broker.py: its own port and files) with the given
config lines, a hub as a process (``python -m jaiabot_sensors hub``) on a
temporary archive, and ``--bots`` MQTT clients in this process, each
publishing ``--records`` readings (QoS 1, about 400 bytes each, the size of a
reading's JSON) as fast as its client lets it. Every record the hub has not
acknowledged after ``--resend-after`` s is published again, as a bot does
(specs/fleet.md §6). Prints the time from the first publish to the last ack,
the rate, the hub's batches (one fsync per file per batch), its CPU, the
time from each record's publish to its ack (p50, p99), and checks the
archive holds each record once. ``--rate`` paces each bot (80 readings/s is a
bot at full rate) instead of publishing all at once.

    python bench/hub_rate.py [--bots 10] [--records 3000] [--broker-config default|hub]
    python bench/hub_rate.py --rate 80 --records 2400     # ten bots at full rate, 30 s

``--broker-config hub`` uses specs/fleet.md §11's lines (in-flight and queue
limits raised); ``default`` is Mosquitto's defaults (20 in flight, 1000 queued).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import paho.mqtt.client as mqtt
from broker import Mosquitto
from paho.mqtt.enums import CallbackAPIVersion

from jaiabot_sensors.fleet.ledger import RangeSet
from jaiabot_sensors.fleet.topics import Ack, ack_topic, record_topic
from jaiabot_sensors.jsonform import JSON_VERSION, dumps

#: specs/fleet.md §11, the lines that matter for the rate.
HUB_CONFIG = ("max_inflight_messages 1000", "max_queued_messages 100000")
SESSION = "65f0a1b2c3d4e5f6"


def _payload(bot: int, seq: int) -> bytes:
    obj = {
        "event": "reading",
        "v": JSON_VERSION,
        "bot": bot,
        "session": SESSION,
        "seq": seq,
        "sensor": "ATLAS_SCIENTIFIC__OEM_EC",
        "instance": 1,
        "mcu_time_ms": 123456 + seq,
        "tick_latency_s": 0.012,
        "host_time": 1.7e9 + seq / 10,
        "firmware_version": 3,
        "calibration_confirmation": None,
        "values": {"conductivity": 41234.5, "tds": 22345.6, "salinity": 34.9, "sg": 1.025},
        "units": {"conductivity": "µS/cm", "tds": "ppm", "salinity": "PSU", "sg": ""},
        "flags": [],
        "qc": {"conductivity": {"gross_range": 1, "aggregate": 1}},
        "epoch": 1,
        "reboots": 0,
    }
    return dumps(obj).encode()


class Bot:
    def __init__(self, port: int, bot: int, n: int) -> None:
        self.bot, self.n = bot, n
        self.acked = RangeSet()
        #: seq -> monotonic time of its first publish, and of its first ack.
        self.sent_at: dict[int, float] = {}
        self.acked_at: dict[int, float] = {}
        self.done = threading.Event()
        self.lock = threading.Lock()
        c = mqtt.Client(
            CallbackAPIVersion.VERSION2, client_id=f"bench-bot-{bot}", protocol=mqtt.MQTTv5
        )
        c.max_inflight_messages_set(100)
        sub = threading.Event()
        c.on_subscribe = lambda *a: sub.set()
        c.on_message = self._on_ack
        c.connect("127.0.0.1", port)
        c.loop_start()
        c.subscribe(ack_topic(bot), qos=1)
        sub.wait(10)
        self.client = c

    def _on_ack(self, client: mqtt.Client, u: object, msg: mqtt.MQTTMessage) -> None:
        ack = Ack.decode(bytes(msg.payload))
        now = time.monotonic()
        with self.lock:
            for lo, hi in ack.ranges:
                for s in range(lo, hi + 1):
                    self.acked.add(s)
                    self.acked_at.setdefault(s, now)
            if len(self.acked) == self.n:
                self.done.set()

    def send(self, seqs: list[int], rate: float | None = None) -> None:
        """Publish ``seqs``, at ``rate`` per second when given (else at once)."""
        topic = record_topic(self.bot, "reading", "ATLAS_SCIENTIFIC__OEM_EC", 1)
        t0 = time.monotonic()
        for i, s in enumerate(seqs):
            if rate is not None:
                time.sleep(max(0.0, t0 + i / rate - time.monotonic()))
            self.sent_at.setdefault(s, time.monotonic())
            self.client.publish(topic, _payload(self.bot, s), qos=1)

    def missing(self) -> list[int]:
        with self.lock:
            return [s for s in range(1, self.n + 1) if s not in self.acked]


def _cpu_seconds(pid: int) -> float:
    """User + system CPU of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bots", type=int, default=10)
    parser.add_argument("--records", type=int, default=3000, help="per bot")
    parser.add_argument("--broker-config", choices=("default", "hub"), default="hub")
    parser.add_argument("--resend-after", type=float, default=30.0)
    parser.add_argument(
        "--rate", type=float, help="readings/s per bot (paced; default: all at once)"
    )
    args = parser.parse_args(argv)

    tmp = Path(tempfile.mkdtemp(prefix="hub-rate-"))
    extra = HUB_CONFIG if args.broker_config == "hub" else ()
    broker = Mosquitto(tmp / "broker", extra=extra).start()
    archive = tmp / "archive"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    err = (tmp / "hub.log").open("wb")
    hub = subprocess.Popen(
        [sys.executable, "-m", "jaiabot_sensors", "-v", "hub", "--broker", broker.url,
         "--archive", str(archive)],
        stderr=err, env=env,
    )  # fmt: skip
    try:
        while b"hub_subscribed" not in (tmp / "hub.log").read_bytes():
            time.sleep(0.05)
        bots = [Bot(broker.port, b, args.records) for b in range(1, args.bots + 1)]
        t0 = time.monotonic()
        senders = [
            threading.Thread(target=b.send, args=(list(range(1, args.records + 1)), args.rate))
            for b in bots
        ]
        for t in senders:
            t.start()
        for t in senders:
            t.join()
        resent = 0
        while not all(b.done.is_set() for b in bots):
            deadline = time.monotonic() + args.resend_after
            for b in bots:
                b.done.wait(max(0.0, deadline - time.monotonic()))
            for b in bots:
                todo = b.missing()
                resent += len(todo)
                b.send(todo)
        elapsed = time.monotonic() - t0
        for b in bots:
            b.client.loop_stop()
            b.client.disconnect()
        cpu = _cpu_seconds(hub.pid)
    finally:
        hub.terminate()
        hub.wait(30)
        err.close()
        broker.kill()
    total = args.bots * args.records
    lines = 0
    seen: set[tuple[int, int]] = set()
    for path in archive.glob("*/*.jsonl"):
        for line in path.read_bytes().splitlines():
            obj = json.loads(line)
            seen.add((obj["bot"], obj["seq"]))
            lines += 1
    stopped = [ln for ln in (tmp / "hub.log").read_text().splitlines() if "stopped:" in ln]
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(f"broker config: {args.broker_config} {list(extra)}")
    print(f"{args.bots} bots x {args.records} readings = {total} records, {resent} re-sent")
    print(f"first publish to last ack: {elapsed:.2f} s = {total / elapsed:.0f} records/s")
    print(f"archive: {lines} lines, {len(seen)} distinct, {total - len(seen)} missing")
    print(f"hub CPU: {cpu:.2f} s ({1000 * cpu / total:.2f} ms per record, start-up included)")
    waits = sorted(b.acked_at[s] - b.sent_at[s] for b in bots for s in b.acked_at)
    if waits:
        p50, p99 = waits[len(waits) // 2], waits[int(len(waits) * 0.99)]
        print(
            f"publish to ack: p50 {1000 * p50:.1f} ms, p99 {1000 * p99:.1f} ms, "
            f"max {1000 * waits[-1]:.1f} ms"
        )
    print(stopped[-1] if stopped else "(no hub summary)")
    return 0 if lines == len(seen) == total else 1


if __name__ == "__main__":
    raise SystemExit(main())
