"""Faults that lose nothing (specs/fleet.md §6): a whole fleet path — a simulated board over
a real pty, the bot's run with its outbox, a real Mosquitto, a dropout proxy, the hub — and
one fault each. After each, every reading and merged record the bot printed is in the hub's
archive exactly once, and ``hub status`` counts nothing missing in any of the bot's sessions.

The five-minute dropout and the ten-minute one of the drain bench are in
``bench/fleet_drain.py``: too long for the suite.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fleet_rig import Bot, Fleet, fleet

pytestmark = pytest.mark.pty

#: Readings a bot prints before a fault (about 2.5 s of a board at its default rates).
BEFORE = 200


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Fleet]:
    with fleet(tmp_path) as f:
        f.start_hub()
        yield f


def _settle_and_check(f: Fleet, bot: Bot, *, timeout: float = 120.0) -> None:
    """Everything printed so far arrives while the bot runs; then a clean stop, and
    everything it printed is archived exactly once with nothing missing."""
    f.wait_delivered(bot, timeout)
    assert f.stop_bot(bot) == 0, "".join(bot.stderr[-30:])
    have = f.wait_delivered(bot, timeout)
    duplicates = {k: n for k, n in have.items() if n > 1}
    assert not duplicates
    assert set(have) >= bot.printed_keys()
    status = f.sessions_status(bot.bot_id)
    for session in bot.sessions():
        assert session in status, f"hub status lacks session {session}: {status}"
        assert status[session]["missing"] == 0, status[session]
        assert status[session]["gaps"] == [], status[session]


def test_a_radio_dropout_of_60_s_loses_nothing(rig: Fleet) -> None:
    bot = rig.add_bot(1)
    rig.start_bot(bot)
    rig.wait_readings(bot, BEFORE)
    assert rig.proxy is not None
    rig.proxy.blackhole()
    at = len(bot.readings())
    time.sleep(60)
    assert len(bot.readings()) > at + 1000  # the bot streamed on through the dropout
    rig.proxy.restore()
    _settle_and_check(rig, bot)


def test_kill_9_of_the_bot_loses_nothing(rig: Fleet) -> None:
    bot = rig.add_bot(2)
    rig.start_bot(bot)
    rig.wait_readings(bot, BEFORE)
    assert rig.proxy is not None
    rig.proxy.blackhole()  # so that its outbox holds a backlog when it dies
    time.sleep(3)
    rig.kill_bot(bot)
    rig.proxy.restore()
    first = bot.sessions()
    rig.start_bot(bot)  # the same outbox: the killed run's records go out with the new ones
    rig.wait_readings(bot, len(bot.readings()) + BEFORE)
    assert len(bot.sessions()) == len(first) + 1
    _settle_and_check(rig, bot)


def test_kill_9_of_the_broker_loses_nothing(rig: Fleet) -> None:
    bot = rig.add_bot(3)
    rig.start_bot(bot)
    rig.wait_readings(bot, BEFORE)
    rig.broker.kill()
    time.sleep(5)
    rig.broker.start()
    rig.wait_readings(bot, len(bot.readings()) + BEFORE)
    _settle_and_check(rig, bot)


def test_kill_9_of_the_hub_loses_nothing(rig: Fleet) -> None:
    bot = rig.add_bot(4)
    rig.start_bot(bot)
    rig.wait_readings(bot, BEFORE)
    rig.kill_hub()
    time.sleep(8)
    rig.start_hub()
    rig.wait_readings(bot, len(bot.readings()) + BEFORE)
    _settle_and_check(rig, bot)


def test_a_bot_clock_hours_off_the_hubs_loses_nothing(rig: Fleet) -> None:
    faketime = shutil.which("faketime")
    assert faketime is not None, "faketime not installed (scripts/system-deps installs it)"
    bot = rig.add_bot(5)
    # The bot's wall clock 5 h ahead of the hub's; its monotonic clock left alone.
    os.environ["FAKETIME_DONT_FAKE_MONOTONIC"] = "1"
    try:
        rig.start_bot(bot, prefix=(faketime, "-f", "+5h"))
    finally:
        del os.environ["FAKETIME_DONT_FAKE_MONOTONIC"]
    rig.wait_readings(bot, BEFORE)
    host_times = [o["host_time"] for o in bot.printed if o.get("event") == "reading"]
    assert min(host_times) > time.time() + 4 * 3600  # the fault is in place
    rig.kill_hub()  # and the hub restarts meanwhile, its clock the true one
    rig.start_hub()
    rig.wait_readings(bot, len(bot.readings()) + BEFORE)
    _settle_and_check(rig, bot)


def _tmpfs(path: Path, size: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
        capture_output=True,
        check=False,
    )
    return done.returncode == 0


def test_a_full_disk_under_the_outbox_is_reported_and_loses_nothing(
    rig: Fleet, tmp_path: Path
) -> None:
    disk = tmp_path / "small-disk"
    if not _tmpfs(disk, "2m"):
        pytest.fail("mounting a 2 MB tmpfs failed: this test needs root (CI runs as root)")
    try:
        bot = rig.add_bot(6)
        rig.start_bot(bot, outbox=disk / "outbox")
        rig.wait_readings(bot, BEFORE)
        # Fill the disk: the outbox cannot grow; the link and the hub go on.
        filler = disk / "filler"
        with filler.open("wb") as f, contextlib.suppress(OSError):
            while True:
                f.write(b"\0" * 65536)
        time.sleep(5)
        health = [o for o in bot.printed if o.get("event") == "health"]
        assert any((h.get("outbox") or {}).get("error") for h in health[-3:]), health[-1:]
        filler.unlink()  # space again: journaling resumes
        rig.wait_readings(bot, len(bot.readings()) + BEFORE)
        _settle_and_check(rig, bot)
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)
