"""A whole fleet on one machine, for the fault tests and the benches: simulated boards over
real ptys, bots (the ``jaiabot-sensors`` run), a real Mosquitto, a dropout proxy, a hub.

Every part is a real process (the broker, each board, each bot, the hub) so
that a fault is what it would be on a fleet: ``kill -9`` of any of them, a
radio dropout (:class:`~netfault.DropoutProxy` between the bots and the
broker), a full disk under a bot's outbox, a bot whose clock is hours off.
What a bot printed (its ``--json`` readings, read from its stdout as it ran)
is the ground truth the hub's archive is checked against: each printed
reading in the archive exactly once, and ``hub status`` with nothing missing.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from broker import Mosquitto, hub_config
from netfault import DropoutProxy

__all__ = ["Bot", "Fleet"]

#: A child's environment: unbuffered output, and SIGABRT prints its stacks.
CHILD_ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONFAULTHANDLER": "1"}

Key = tuple[str, str, int]  # (session, kind, seq)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "jaiabot_sensors", *args]


@dataclass
class Bot:
    """One bot: its board (a simulated one on a pty), its outbox, its runs."""

    bot_id: int
    link: Path
    outbox: Path
    config: Path
    sim: subprocess.Popen[str]
    process: subprocess.Popen[str] | None = None
    #: Every JSON object any of its runs printed, in order.
    printed: list[dict[str, Any]] = field(default_factory=list)
    stderr: list[str] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _readers: list[threading.Thread] = field(default_factory=list)

    def readings(self) -> set[tuple[str, int]]:
        """(session, seq) of every reading printed so far."""
        with self._lock:
            return {(o["session"], o["seq"]) for o in self.printed if o.get("event") == "reading"}

    def printed_keys(self) -> set[Key]:
        with self._lock:
            return {
                (o["session"], o["event"], o["seq"])
                for o in self.printed
                if o.get("event") in ("reading", "science") and "seq" in o
            }

    def sessions(self) -> list[str]:
        with self._lock:
            seen: dict[str, None] = {}
            for o in self.printed:
                if "session" in o:
                    seen.setdefault(o["session"], None)
            return list(seen)

    def _read(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        assert proc.stderr is not None
        err = proc.stderr

        def drain_err() -> None:
            for line in err:
                with self._lock:
                    if len(self.stderr) < 2000:
                        self.stderr.append(line)

        t = threading.Thread(target=drain_err, daemon=True)
        t.start()
        self._readers.append(t)
        for raw in proc.stdout:
            line = raw.strip()
            if not line.startswith("{"):
                continue
            with contextlib.suppress(ValueError):
                obj = json.loads(line)
                with self._lock:
                    self.printed.append(obj)


class Fleet:
    """The parts, started and stopped by the caller (see the module docstring).

    Args:
        root: a directory of the test's own.
        resend_after, status_every, health_every: the bots' ``[fleet]`` settings
            (short, so that a test sees a re-send within seconds).
        proxy: put a :class:`DropoutProxy` between the bots and the broker.
        autosave_interval: the broker's (mosquitto's default: a kill -9 loses
            everything it took since it started).
        recommended: the broker runs specs/fleet.md §11's config (in flight,
            queue for an absent hub); False: mosquitto's defaults.
    """

    def __init__(
        self,
        root: Path,
        *,
        resend_after: float = 3.0,
        status_every: float = 1.0,
        health_every: float = 2.0,
        proxy: bool = True,
        autosave_interval: int = 1800,
        recommended: bool = True,
    ) -> None:
        self.root = root
        self.broker = Mosquitto(
            root / "broker",
            autosave_interval=autosave_interval,
            extra=hub_config() if recommended else (),
        )
        self.broker.start()
        self.proxy = DropoutProxy(self.broker.port).start() if proxy else None
        self.archive = root / "archive"
        self.hub: subprocess.Popen[str] | None = None
        self.hub_log = root / "hub.log"
        self.bots: dict[int, Bot] = {}
        self._fleet_toml = (
            "[fleet]\n"
            f"resend_after = {resend_after}\n"
            f"status_every = {status_every}\n"
            f"health_every = {health_every}\n"
        )

    # ------------------------------------------------------------------ parts

    @property
    def bot_url(self) -> str:
        """Where the bots publish: through the proxy when there is one."""
        port = self.proxy.port if self.proxy is not None else self.broker.port
        return f"mqtt://127.0.0.1:{port}"

    def start_hub(self) -> None:
        log = self.hub_log.open("a")
        try:
            self.hub = subprocess.Popen(
                _cli("hub", "--broker", self.broker.url, "--archive", str(self.archive)),
                stdout=log,
                stderr=subprocess.STDOUT,
                text=True,
                env=CHILD_ENV,
            )
        finally:
            log.close()

    def kill_hub(self) -> None:
        if self.hub is not None:
            self.hub.kill()
            self.hub.wait(10)
            self.hub = None

    def stop_hub(self) -> int:
        hub, self.hub = self.hub, None
        if hub is None:
            return 0
        hub.send_signal(signal.SIGTERM)
        return hub.wait(30)

    def add_bot(self, bot_id: int, *, sim_args: tuple[str, ...] = ()) -> Bot:
        d = self.root / f"bot{bot_id}"
        d.mkdir(parents=True, exist_ok=True)
        link = d / "bio-payload"
        sim = subprocess.Popen(
            _cli("simulate", "--link", str(link), "--duration", "3600", *sim_args),
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=CHILD_ENV,
        )
        assert sim.stdout is not None
        assert sim.stdout.readline().strip() == str(link)
        config = d / "bot.toml"
        config.write_text(self._fleet_toml)
        bot = Bot(bot_id, link, d / "outbox", config, sim)
        self.bots[bot_id] = bot
        return bot

    def start_bot(
        self,
        bot: Bot,
        *,
        prefix: tuple[str, ...] = (),
        outbox: Path | None = None,
        publish: bool = True,
        env: dict[str, str] | None = None,
    ) -> None:
        """Start a run of ``bot`` (``prefix``: e.g. ``("faketime", "-f", "+5h")``;
        ``publish=False``: the same run without ``--publish``; ``env``: more
        environment variables)."""
        fleet = ("--publish", self.bot_url, "--outbox", str(outbox or bot.outbox))
        args = _cli(
            "--config",
            str(bot.config),
            "--port",
            str(bot.link),
            "--json",
            "--bot-id",
            str(bot.bot_id),
            *(fleet if publish else ()),
        )
        proc = subprocess.Popen(
            [*prefix, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**CHILD_ENV, **(env or {})},
        )
        bot.process = proc
        t = threading.Thread(target=bot._read, args=(proc,), daemon=True)
        t.start()
        bot._readers.append(t)

    def kill_bot(self, bot: Bot) -> None:
        proc, bot.process = bot.process, None
        if proc is not None:
            proc.kill()
            proc.wait(10)
            _join(bot, proc)

    def stop_bot(self, bot: Bot, timeout: float = 60.0) -> int:
        proc, bot.process = bot.process, None
        if proc is None:
            return 0
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout)
        _join(bot, proc)
        return code

    def close(self) -> None:
        for bot in self.bots.values():
            with contextlib.suppress(Exception):
                self.kill_bot(bot)
            bot.sim.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                bot.sim.wait(10)
            if bot.sim.poll() is None:
                bot.sim.kill()
                bot.sim.wait(10)
            if bot.sim.stdout is not None:
                bot.sim.stdout.close()
        self.kill_hub()
        if self.proxy is not None:
            with contextlib.suppress(Exception):
                self.proxy.close()
        self.broker.kill()

    # ------------------------------------------------------------------ checks

    def archived(self, bot_id: int) -> collections.Counter[Key]:
        """(session, kind, seq) → how many times the hub's archive holds it."""
        count: collections.Counter[Key] = collections.Counter()
        for path in sorted((self.archive / str(bot_id)).rglob("*.jsonl")):
            with path.open("rb") as f:
                for raw in f:
                    if not raw.endswith(b"\n"):
                        continue  # a line being written
                    obj = json.loads(raw)
                    if obj.get("bot") == bot_id:
                        count[(obj["session"], obj["event"], obj["seq"])] += 1
        return count

    def status(self) -> dict[str, Any]:
        out = subprocess.run(
            _cli("hub", "status", "--archive", str(self.archive), "--json"),
            capture_output=True,
            text=True,
            env=CHILD_ENV,
            timeout=60,
            check=True,
        )
        status: dict[str, Any] = json.loads(out.stdout)
        return status

    def sessions_status(self, bot_id: int) -> dict[str, dict[str, Any]]:
        for b in self.status().get("bots", []):
            if b["bot"] == bot_id:
                return {s["session"]: s for s in b["sessions"]}
        return {}

    def wait_delivered(self, bot: Bot, timeout: float) -> collections.Counter[Key]:
        """Wait until every reading and record ``bot`` printed is archived; the archive's count."""
        end = time.monotonic() + timeout
        while True:
            want = bot.printed_keys()
            have = self.archived(bot.bot_id)
            if want and want <= set(have):
                return have
            if time.monotonic() > end:
                lost = sorted(want - set(have))
                raise AssertionError(
                    f"bot {bot.bot_id}: {len(lost)} of {len(want)} printed records not archived "
                    f"after {timeout} s, e.g. {lost[:5]}; hub log tail: "
                    f"{self.hub_log.read_text()[-3000:] if self.hub_log.exists() else ''}; "
                    f"bot stderr tail: {''.join(bot.stderr[-30:])}"
                )
            time.sleep(0.5)

    def wait_readings(self, bot: Bot, n: int, timeout: float = 60.0) -> None:
        """Wait until ``bot``'s runs printed at least ``n`` readings."""
        end = time.monotonic() + timeout
        while len(bot.readings()) < n:
            if time.monotonic() > end:
                raise AssertionError(
                    f"bot {bot.bot_id} printed {len(bot.readings())} readings, not {n}; "
                    f"stderr: {''.join(bot.stderr[-30:])}"
                )
            if bot.process is not None and bot.process.poll() is not None:
                raise AssertionError(
                    f"bot {bot.bot_id} exited {bot.process.returncode}: {''.join(bot.stderr[-30:])}"
                )
            time.sleep(0.2)


def _join(bot: Bot, proc: subprocess.Popen[str]) -> None:
    """After ``proc`` exited: its output read to the end, its pipes closed."""
    for t in bot._readers:
        t.join(10)
    bot._readers.clear()
    for pipe in (proc.stdout, proc.stderr):
        if pipe is not None:
            pipe.close()


@contextlib.contextmanager
def fleet(root: Path, **kwargs: Any) -> Iterator[Fleet]:
    f = Fleet(root, **kwargs)
    try:
        yield f
    finally:
        f.close()
