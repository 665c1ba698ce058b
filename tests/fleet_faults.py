"""The fleet fault scenarios (specs/fleet.md §6), shared by tests/test_fleet_faults.py and
``bench/fleet.py faults`` (which prints the fault table, the five-minute dropout included).

Each scenario starts a bot against the rig's hub, lets it print
:data:`BEFORE` readings, injects its fault while the bot streams, and
returns; :func:`settle` then waits for the archive to hold everything the
bot printed, stops the bot cleanly, and counts.
"""

from __future__ import annotations

import contextlib
import glob
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fleet_rig import Bot, Fleet

__all__ = ["BEFORE", "SCENARIOS", "NoSmallDisk", "Outcome", "settle"]


class NoSmallDisk(Exception):
    """This machine refuses to mount a small tmpfs (not root, or no mount rights in a
    container): the full-disk scenario cannot be set up here."""


#: Readings a bot prints before a fault (about 2.5 s of a board at its default rates).
BEFORE = 200


@dataclass(frozen=True)
class Outcome:
    """What one scenario delivered: records the bot printed (readings and merged
    records), how many of them the archive holds, the extra copies, and what
    ``hub status`` counts missing over the bot's sessions."""

    fault: str
    printed: int
    readings: int
    archived: int
    readings_archived: int
    duplicates: int
    missing: int
    gaps: int
    sessions: int

    @property
    def clean(self) -> bool:
        return (
            self.archived == self.printed
            and self.duplicates == 0
            and self.missing == 0
            and self.gaps == 0
        )

    def row(self) -> str:
        return (
            f"| {self.fault} | {self.readings} | {self.readings_archived} | "
            f"{self.duplicates} | {self.missing} |"
        )


def settle(f: Fleet, bot: Bot, fault: str, *, timeout: float = 180.0) -> Outcome:
    """Wait for what the bot printed to be archived while it runs, stop it cleanly,
    wait again for its last records, and count (see :class:`Outcome`)."""
    f.wait_delivered(bot, timeout)
    code = f.stop_bot(bot)
    if code != 0:
        raise AssertionError(f"the bot exited {code}: {''.join(bot.stderr[-30:])}")
    have = f.wait_delivered(bot, timeout)
    printed = bot.printed_keys()
    status = f.sessions_status(bot.bot_id)
    missing = gaps = 0
    for session in bot.sessions():
        if session not in status:
            raise AssertionError(f"hub status lacks session {session}: {status}")
        missing += status[session]["missing"]
        gaps += len(status[session]["gaps"])
    return Outcome(
        fault=fault,
        printed=len(printed),
        readings=sum(1 for k in printed if k[1] == "reading"),
        archived=len(printed & set(have)),
        readings_archived=sum(1 for k in printed & set(have) if k[1] == "reading"),
        duplicates=sum(n - 1 for n in have.values() if n > 1),
        missing=missing,
        gaps=gaps,
        sessions=len(bot.sessions()),
    )


def dropout(seconds: float) -> Callable[[Fleet, Bot], None]:
    def fault(f: Fleet, bot: Bot) -> None:
        assert f.proxy is not None
        f.proxy.blackhole()
        at = len(bot.readings())
        time.sleep(seconds)
        # The bot streamed on through the dropout (and printed it all).
        if len(bot.readings()) < at + seconds * 10:
            raise AssertionError(f"the bot printed {len(bot.readings()) - at} in the dropout")
        f.proxy.restore()

    return fault


def kill_bot(f: Fleet, bot: Bot) -> None:
    assert f.proxy is not None
    f.proxy.blackhole()  # so that its outbox holds a backlog when it dies
    time.sleep(3)
    f.kill_bot(bot)
    f.proxy.restore()
    f.start_bot(bot)  # the same outbox: the killed run's records go out with the new ones
    f.wait_readings(bot, len(bot.readings()) + BEFORE)


def kill_broker(f: Fleet, bot: Bot) -> None:
    f.broker.kill()
    time.sleep(5)
    f.broker.start()
    f.wait_readings(bot, len(bot.readings()) + BEFORE)


def kill_hub(f: Fleet, bot: Bot) -> None:
    f.kill_hub()
    time.sleep(8)
    f.start_hub()
    f.wait_readings(bot, len(bot.readings()) + BEFORE)


def _tmpfs(path: Path, size: str) -> None:
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise NoSmallDisk(f"mount -t tmpfs refused: {done.stderr.strip()}")


def run(root: Path, name: str) -> Outcome:
    """Run scenario ``name`` (a key of :data:`SCENARIOS`) in a fleet of its own under ``root``."""
    from fleet_rig import fleet

    with fleet(root) as f:
        f.start_hub()
        bot = f.add_bot(1)
        if name == "disk full":
            return _disk_full(f, bot, root / "small-disk")
        if name == "bot clock 5 h ahead":
            # libfaketime preloaded into the bot itself (the `faketime` wrapper
            # forks and would not pass the bot its SIGTERM): its wall clock
            # 5 h ahead of the hub's, its monotonic clock left alone.
            libs = sorted(glob.glob("/usr/lib/*/faketime/libfaketimeMT.so.1"))
            assert libs, "libfaketime missing (scripts/system-deps installs faketime)"
            f.start_bot(
                bot,
                env={
                    "LD_PRELOAD": libs[0],
                    "FAKETIME": "+5h",
                    "FAKETIME_DONT_FAKE_MONOTONIC": "1",
                },
            )
            f.wait_readings(bot, BEFORE)
            times = [o["host_time"] for o in bot.printed if o.get("event") == "reading"]
            assert min(times) > time.time() + 4 * 3600  # the fault is in place
            kill_hub(f, bot)  # and the hub restarts meanwhile, on the true clock
            return settle(f, bot, name)
        f.start_bot(bot)
        f.wait_readings(bot, BEFORE)
        SCENARIOS[name](f, bot)
        return settle(f, bot, name)


def _disk_full(f: Fleet, bot: Bot, disk: Path) -> Outcome:
    _tmpfs(disk, "2m")
    try:
        f.start_bot(bot, outbox=disk / "outbox")
        f.wait_readings(bot, BEFORE)
        filler = disk / "filler"
        # ENOSPC at a write, or at the close that flushes the last one.
        with contextlib.suppress(OSError), filler.open("wb") as out:
            while True:
                out.write(b"\0" * 65536)
        time.sleep(6)
        health = [o for o in bot.printed if o.get("event") == "health"]
        if not any((h.get("outbox") or {}).get("error") for h in health[-3:]):
            raise AssertionError(f"no outbox error in health: {health[-1:]}")
        filler.unlink()  # space again: journaling resumes
        f.wait_readings(bot, len(bot.readings()) + BEFORE)
        return settle(f, bot, "disk full")
    finally:
        with contextlib.suppress(Exception):
            f.kill_bot(bot)
        subprocess.run(["umount", "-l", str(disk)], check=False)


SCENARIOS: dict[str, Callable[[Fleet, Bot], None]] = {
    "radio dropout 60 s": dropout(60),
    "radio dropout 5 min": dropout(300),
    "kill -9 bot": kill_bot,
    "kill -9 broker": kill_broker,
    "kill -9 hub": kill_hub,
    "disk full": lambda f, bot: None,  # run() sets it up: the outbox needs its own disk
    "bot clock 5 h ahead": lambda f, bot: None,  # run() starts the bot under faketime
}
