"""`jaiabot-sensors hub` as a process (kill -9, signals, the lock); `hub status` text and JSON."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from broker import Mosquitto
from click.testing import CliRunner
from fleet_bot import SESSION, TestBot, record
from test_hub import archived, seqs_of

from jaiabot_sensors.cli import main
from jaiabot_sensors.fleet.archive import file_name
from jaiabot_sensors.fleet.hub import Message, Store
from jaiabot_sensors.fleet.ledger import StreamKey
from jaiabot_sensors.fleet.topics import record_topic, status_topic
from jaiabot_sensors.jsonform import dumps

SRC = Path(__file__).resolve().parents[1] / "src"


class HubProcess:
    """``python -m jaiabot_sensors -v hub ...`` with this checkout's code, its stderr in a file."""

    def __init__(self, broker: Mosquitto, archive: Path, log: Path, *extra: str) -> None:
        self.args = [
            sys.executable,
            "-m",
            "jaiabot_sensors",
            "-v",
            "hub",
            "--broker",
            broker.url,
            "--archive",
            str(archive),
            "--client-id",
            "test-hub",
            *extra,
        ]
        self.log = log
        self.process: subprocess.Popen[bytes] | None = None

    def start(self, max_file_bytes: int | None = None) -> HubProcess:
        """Start it; ``max_file_bytes``: no file of its can grow past this
        (RLIMIT_FSIZE: a write beyond fails with EFBIG, as on a full disk;
        Python ignores SIGXFSZ)."""
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
        }
        self.mark = self.log.stat().st_size if self.log.exists() else 0
        args = self.args
        if max_file_bytes is not None:
            # A small Python that sets the limit and becomes the hub (exec).
            args = [
                sys.executable,
                "-c",
                "import os, resource, sys; "
                f"resource.setrlimit(resource.RLIMIT_FSIZE, ({max_file_bytes}, "
                "resource.RLIM_INFINITY)); os.execv(sys.executable, sys.argv[1:])",
                *self.args,
            ]
        with self.log.open("ab") as err:
            self.process = subprocess.Popen(args, stderr=err, stdout=subprocess.DEVNULL, env=env)
        return self

    def stderr(self) -> str:
        return self.log.read_bytes()[self.mark :].decode(errors="replace")

    def wait_for(self, text: str, timeout: float = 20.0) -> None:
        end = time.monotonic() + timeout
        while text not in self.stderr():
            assert self.process is not None
            if self.process.poll() is not None:
                raise AssertionError(f"the hub exited {self.process.returncode}: {self.stderr()}")
            if time.monotonic() > end:
                raise TimeoutError(f"no {text!r} from the hub: {self.stderr()}")
            time.sleep(0.05)

    def kill(self) -> None:
        assert self.process is not None
        self.process.kill()
        self.process.wait(10)

    def stop(self, signum: int = signal.SIGTERM) -> int:
        assert self.process is not None
        self.process.send_signal(signum)
        return self.process.wait(20)


def test_kill_9_of_the_hub_loses_nothing_acked_and_a_restart_writes_nothing_twice(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    archive = tmp_path / "archive"
    hub = HubProcess(mosquitto, archive, tmp_path / "hub.log").start()
    hub.wait_for("hub_subscribed")
    n = 3000
    with TestBot(mosquitto.port, 1) as bot:
        sender = threading.Thread(target=bot.send, args=("reading", range(1, n + 1)))
        sender.start()
        try:
            end = time.monotonic() + 30
            while len(bot.acked("reading")) < 200 and time.monotonic() < end:
                time.sleep(0.005)
            hub.kill()  # mid-stream: batches written, acked, in flight
        finally:
            sender.join()
        acked = bot.acked("reading")
        assert len(acked) >= 200
        # Every record the hub acknowledged is in the archive.
        on_disk = seqs_of(archived(archive))
        assert all(s in set(on_disk) for lo, hi in acked.ranges() for s in range(lo, hi + 1))
        assert len(on_disk) == len(set(on_disk))
        # A crash inside a write leaves a torn line: the restart cuts it off.
        current = sorted((archive / "1").glob("reading-*.jsonl"))[-1]
        with current.open("ab") as f:
            f.write(b'{"event": "reading", "v": 1, "bot": 1, "sess')
        hub.start()
        hub.wait_for("hub_subscribed")
        assert "archive_torn_line_cut" in hub.stderr()
        bot.send_until_acked("reading", range(1, n + 1))
        assert hub.stop() == 0
    objs = archived(archive)
    assert seqs_of(objs) == list(range(1, n + 1))  # each once: no line twice


def test_a_full_disk_under_the_archive_acks_nothing_new_and_the_hub_goes_on(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    archive = tmp_path / "archive"
    hub = HubProcess(mosquitto, archive, tmp_path / "hub.log").start(max_file_bytes=512 * 1024)
    hub.wait_for("hub_subscribed")
    n = 1500  # about 1.2 MB of readings: far past the limit
    pad = "x" * 700
    with TestBot(mosquitto.port, 1) as bot:
        bot.send("reading", range(1, n + 1), pad=pad)
        hub.wait_for("archive_write_failed")
        acked = bot.acked("reading")
        assert 0 < len(acked) < n
        on_disk = seqs_of(archived(archive))  # whole lines only, each once
        assert len(on_disk) == len(set(on_disk))
        assert all(s in set(on_disk) for lo, hi in acked.ranges() for s in range(lo, hi + 1))
        assert hub.process is not None
        assert hub.process.poll() is None  # still running
        # Space again: the bot's re-sends go in.
        resource.prlimit(hub.process.pid, resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY,) * 2)
        bot.send_until_acked("reading", range(1, n + 1), pad=pad)
        assert hub.stop() == 0
    assert "archive_write_resumed" in hub.stderr()
    assert seqs_of(archived(archive)) == list(range(1, n + 1))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_stops_the_hub_with_exit_0(
    mosquitto: Mosquitto, tmp_path: Path, signum: int
) -> None:
    hub = HubProcess(mosquitto, tmp_path / "a", tmp_path / "hub.log").start()
    hub.wait_for("hub_subscribed")
    with TestBot(mosquitto.port, 2) as bot:
        bot.send_until_acked("reading", range(1, 6))
    assert hub.stop(signum) == 0
    assert "stopped: " in hub.stderr()
    assert seqs_of(archived(tmp_path / "a")) == [1, 2, 3, 4, 5]


def test_a_second_hub_on_the_same_archive_is_refused(mosquitto: Mosquitto, tmp_path: Path) -> None:
    hub = HubProcess(mosquitto, tmp_path / "a", tmp_path / "hub.log").start()
    hub.wait_for("hub_subscribed")
    try:
        second = HubProcess(mosquitto, tmp_path / "a", tmp_path / "second.log").start()
        assert second.process is not None
        assert second.process.wait(20) == 1
        assert "another hub" in second.stderr()
    finally:
        assert hub.stop() == 0


def test_the_hub_starts_before_its_broker_and_connects_when_it_comes(
    tmp_path: Path,
) -> None:
    broker = Mosquitto(tmp_path / "broker")
    hub = HubProcess(broker, tmp_path / "a", tmp_path / "hub.log").start()
    try:
        time.sleep(0.5)  # the hub runs, its connection refused
        broker.start()
        hub.wait_for("hub_subscribed")
        with TestBot(broker.port, 3) as bot:
            bot.send_until_acked("reading", [1])
        assert hub.stop() == 0
    finally:
        broker.kill()


# --------------------------------------------------------------------------- usage


def _invoke(*args: str) -> Any:
    return CliRunner().invoke(main, list(args))


def test_usage_errors_exit_2(tmp_path: Path) -> None:
    assert _invoke("hub").exit_code == 2
    assert _invoke("hub", "--archive", str(tmp_path)).exit_code == 2
    bad = _invoke("hub", "--broker", "tcp://h:1", "--archive", str(tmp_path))
    assert bad.exit_code == 2
    assert "mqtt://HOST[:PORT]" in bad.output
    mixed = _invoke("hub", "--archive", str(tmp_path), "status", "--archive", str(tmp_path))
    assert mixed.exit_code == 2
    assert _invoke("hub", "status").exit_code == 2


def test_status_of_no_archive_exits_2(tmp_path: Path) -> None:
    r = _invoke("hub", "status", "--archive", str(tmp_path / "nothing"))
    assert r.exit_code == 2
    assert "not a hub archive" in r.output
    r = _invoke("hub", "status", "--archive", str(tmp_path))  # a directory, no ledger
    assert r.exit_code == 2


# --------------------------------------------------------------------------- status


def _message(obj: dict[str, Any]) -> Message:
    topic = record_topic(obj["bot"], obj["event"], obj.get("sensor"), obj.get("instance"))
    return Message(topic, dumps(obj).encode())


@pytest.fixture
def archive(tmp_path: Path) -> Path:
    """An archive with gaps, a lost tail, drops and a second session."""
    store = Store(tmp_path / "a")
    store.open()
    store.accept([_message(record(1, "reading", s)) for s in [1, 2, 3, 4, 5, 8, 9, 10]])
    store.accept([_message(record(1, "science", s)) for s in [1, 2]])
    store.accept([_message(record(1, "reading", s, "65f0a1b2c3d4e5f7")) for s in [1, 2]])
    store.accept([_message(record(9, "health", 1))])
    status = {
        "event": "bot_status",
        "v": 1,
        "bot": 1,
        "session": SESSION,
        "time": 1.7e9,
        "sessions": {
            SESSION: {
                "last_seq": {"reading": 14, "science": 3, "health": 0},
                "backlog": {"reading": 4, "science": 1, "health": 0},
                "dropped": {"reading": 2, "science": 0, "health": 0},
                "dropped_ranges": {"reading": [[6, 7]], "science": [], "health": []},
            }
        },
        "unjournaled": 3,
        "outbox_error": "disk full",
    }
    store.accept([Message(status_topic(1), dumps(status).encode())])
    store.accept([Message("garbage/topic", b"x")])
    store.close()
    return tmp_path / "a"


def test_status_of_an_archive_given_by_a_relative_path(
    archive: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The README's quick start says `--archive ./archive`.
    monkeypatch.chdir(archive.parent)
    r = _invoke("hub", "status", "--archive", f"./{archive.name}", "--json")
    assert r.exit_code == 0, r.output
    assert [b["bot"] for b in json.loads(r.output)["bots"]] == [1, 9]


def test_status_json(archive: Path) -> None:
    r = _invoke("hub", "status", "--archive", str(archive), "--json")
    assert r.exit_code == 0, r.output
    (line,) = r.output.splitlines()
    obj = json.loads(line)
    assert obj["event"] == "hub_status"
    assert obj["v"] == 1
    assert obj["archive"] == str(archive)
    assert obj["rejected"] == {"topic": 1}
    assert [b["bot"] for b in obj["bots"]] == [1, 9]
    bot1 = obj["bots"][0]
    assert bot1["status"]["unjournaled"] == 3
    assert bot1["status"]["outbox_error"] == "disk full"
    first, second = bot1["sessions"]
    assert first["session"] == SESSION
    assert first["received"] == 8
    assert (first["first_seq"], first["last_seq"], first["reported_last_seq"]) == (1, 10, 14)
    assert first["missing"] == 6
    assert first["gaps"] == [[6, 7], [11, 14]]
    assert first["backlog"] == 4
    assert first["dropped"] == 2
    assert isinstance(first["last_seen"], float)
    science = first["kinds"]["science"]
    assert (science["received"], science["missing"], science["gaps"]) == (2, 1, [[3, 3]])
    assert science["backlog"] == 1
    # The second session is not in the bot's status: it holds none of it.
    assert second["session"] == "65f0a1b2c3d4e5f7"
    assert (second["received"], second["missing"], second["backlog"]) == (2, 0, 0)
    # A bot that never sent a status: its backlog is unknown.
    (only,) = obj["bots"][1]["sessions"]
    assert only["received"] == 0  # no readings: the top level is the readings'
    assert only["backlog"] is None
    assert only["kinds"]["health"]["received"] == 1


def test_status_text(archive: Path) -> None:
    r = _invoke("hub", "status", "--archive", str(archive))
    assert r.exit_code == 0, r.output
    text = r.output
    assert f"session {SESSION}" in text
    assert (
        "received 8, seq 1-10 (bot at 14), missing 6, gaps 6-7, 11-14, backlog 4, dropped 2" in text
    )
    assert "outbox error: disk full" in text
    assert "rejected messages: topic 1" in text
    assert "bot 9:" in text


def test_status_reads_an_archive_a_hub_is_writing(mosquitto: Mosquitto, tmp_path: Path) -> None:
    hub = HubProcess(mosquitto, tmp_path / "a", tmp_path / "hub.log").start()
    hub.wait_for("hub_subscribed")
    try:
        with TestBot(mosquitto.port, 4) as bot:
            bot.send_until_acked("reading", [1, 2, 3, 5])
        r = _invoke("hub", "status", "--archive", str(tmp_path / "a"), "--json")
        assert r.exit_code == 0, r.output
        (s,) = json.loads(r.output)["bots"][0]["sessions"]
        assert (s["received"], s["gaps"]) == (4, [[4, 4]])
    finally:
        assert hub.stop() == 0


def test_file_names_sort_by_kind_then_session_then_part() -> None:
    names = [
        file_name(StreamKey(1, "65f0a1b2c3d4e5f6", "reading"), 2),
        file_name(StreamKey(1, "65f0a1b2c3d4e5f6", "reading"), 10),
        file_name(StreamKey(1, "65f0a1b2c3d4e5f7", "reading"), 1),
    ]
    assert names[0] == "1/reading-65f0a1b2c3d4e5f6-0002.jsonl"
    assert sorted(names) == names


# --------------------------------------------------------------------------- the broker config


ROOT = Path(__file__).resolve().parents[1]


def test_the_recommended_broker_config_runs_a_broker_the_hub_uses(tmp_path: Path) -> None:
    conf = (ROOT / "specs" / "mosquitto-hub.conf").read_text()
    lines = [ln for ln in conf.splitlines() if ln and not ln.startswith("#")]
    assert lines == _spec_block("specs/fleet.md", "listener 1883")
    # Its own port and directory; every other line as written.
    broker = Mosquitto(
        tmp_path,
        extra=tuple(ln for ln in lines if not ln.startswith(("listener", "persistence_location"))),
    )
    broker.start()
    try:
        hub = HubProcess(broker, tmp_path / "a", tmp_path / "hub.log").start()
        hub.wait_for("hub_subscribed")
        with TestBot(broker.port, 1) as bot:
            bot.send_until_acked("reading", range(1, 11))
        assert hub.stop() == 0
    finally:
        broker.kill()
    assert "Unknown configuration" not in broker.log.read_text()


def _spec_block(path: str, first: str) -> list[str]:
    """The lines of the fenced block of ``path`` that starts with ``first``."""
    text = (ROOT / path).read_text()
    start = text.index("```\n" + first) + 4
    return text[start : text.index("```", start)].strip().splitlines()


def test_the_readme_quick_start_is_the_specs() -> None:
    def commands(path: str) -> list[str]:
        text = (ROOT / path).read_text()
        start = text.index("```sh\nmosquitto -c") + 6
        return text[start : text.index("```", start)].strip().splitlines()

    assert commands("README.md") == commands("specs/fleet.md")
    assert commands("README.md")[0] == "mosquitto -c specs/mosquitto-hub.conf"
