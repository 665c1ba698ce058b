"""``jaiabot-sensors --publish``: the run over a real pty into a real Mosquitto (specs/outbox.md).

Every record the run prints (readings, health snapshots; merged records when
asked for) reaches an acking subscriber exactly by (session, kind, seq), and
the outbox ends empty; with the broker down the same records are printed and
kept, and the next run sends them, oldest first, beside its own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from broker import Mosquitto
from test_publisher import TestHub, wait_for

from jaiabot_sensors.fleet.outbox import Outbox
from jaiabot_sensors.sim import PtyBoard, SimConfig, SimulatedBoard

pytestmark = pytest.mark.pty

BOT = 3
Key = tuple[str, str, int]


@pytest.fixture
def board() -> Iterator[PtyBoard]:
    with PtyBoard(SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())) as pty:
        yield pty


@pytest.fixture
def config(tmp_path: Path) -> Path:
    path = tmp_path / "bot.toml"
    path.write_text("[fleet]\nhealth_every = 1.0\nstatus_every = 1.0\n")
    return path


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "jaiabot_sensors", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def publish_run(
    board: PtyBoard, config: Path, url: str, outbox: Path, duration: float
) -> list[dict[str, Any]]:
    done = run_cli(
        "--config", str(config), "--port", board.path, "--json", "--duration", str(duration),
        "--publish", url, "--bot-id", str(BOT), "--outbox", str(outbox),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return [json.loads(line) for line in done.stdout.splitlines()]


def printed_keys(objs: list[dict[str, Any]]) -> list[Key]:
    return [
        (o["session"], o["event"], o["seq"])
        for o in objs
        if o["event"] in ("reading", "science", "health")
    ]


def outbox_keys(directory: Path) -> set[Key]:
    with Outbox(directory) as box:
        return {(r.session, r.kind, r.seq) for r in box.rows(0, 10**6)}


def test_every_printed_record_reaches_the_hub_and_the_outbox_ends_empty(
    board: PtyBoard, config: Path, mosquitto: Mosquitto, tmp_path: Path
) -> None:
    hub = TestHub(mosquitto.url)
    try:
        objs = publish_run(board, config, mosquitto.url, tmp_path / "outbox", 10)
        printed = printed_keys(objs)
        kinds = {k for _, k, _ in printed}
        assert kinds == {"reading", "health"}
        assert len(printed) == len(set(printed))
        wait_for(lambda: set(printed) <= hub.keys(), why="every printed record at the hub")
        assert hub.keys() == set(printed)  # nothing the run did not print
        assert outbox_keys(tmp_path / "outbox") == set()
        health = [o for o in objs if o["event"] == "health"]
        last = health[-1]
        assert last["bot"] == BOT
        assert last["publisher"]["connected"] is True
        assert last["publisher"]["client_id"] == f"jaiabot-sensors-bot-{BOT}"
        assert last["outbox"]["unjournaled"] == 0
        assert last["outbox"]["error"] is None
        assert len(health) >= 5  # every health_every (1 s) of a 10 s run
    finally:
        hub.close()


def test_a_run_with_the_broker_down_keeps_its_records_and_the_next_run_sends_them(
    board: PtyBoard, config: Path, tmp_path: Path
) -> None:
    broker = Mosquitto(tmp_path / "broker")  # not started: the first run finds no one
    outbox = tmp_path / "outbox"
    first = printed_keys(publish_run(board, config, broker.url, outbox, 5))
    assert any(k == "reading" for _, k, _ in first)
    assert outbox_keys(outbox) == set(first)  # printed, and every one kept
    broker.start()
    hub = TestHub(broker.url)
    try:
        second = printed_keys(publish_run(board, config, broker.url, outbox, 6))
        wait_for(lambda: set(first + second) <= hub.keys(), why="both runs at the hub")
        assert hub.keys() == set(first + second)
        old_session = first[0][0]
        with hub.lock:
            arrived = [seq for s, k, seq in hub.received if s == old_session and k == "reading"]
        firsts = list(dict.fromkeys(arrived))
        assert firsts == sorted(firsts)  # the backlog went oldest first
        assert outbox_keys(outbox) == set()
    finally:
        hub.close()
        broker.kill()


def test_an_outbox_in_use_or_unwritable_is_a_usage_error(
    board: PtyBoard, tmp_path: Path, mosquitto: Mosquitto
) -> None:
    held = tmp_path / "held"
    with Outbox(held):
        done = run_cli(
            "--port", board.path, "--json", "--duration", "1",
            "--publish", mosquitto.url, "--bot-id", "1", "--outbox", str(held),
        )  # fmt: skip
    assert done.returncode == 2
    assert "in use by another run" in done.stderr
    assert done.stdout == ""
    blocker = tmp_path / "file"
    blocker.write_text("")
    done = run_cli(
        "--port", board.path, "--json", "--duration", "1",
        "--publish", mosquitto.url, "--bot-id", "1", "--outbox", str(blocker / "outbox"),
    )  # fmt: skip
    assert done.returncode == 2
    assert "--outbox" in done.stderr
    assert done.stdout == ""
