"""A real Eclipse Mosquitto broker for the tests: started, killed and restarted by them.

Each :class:`Mosquitto` runs its own ``mosquitto`` process on a free loopback
port, with a temporary config and persistence directory, never the system
service. :meth:`Mosquitto.kill` is a ``kill -9`` (the broker keeps only what its
last autosave wrote, specs/fleet.md §6); :meth:`Mosquitto.start` again brings
it back on the same port with the same persistence file, as a restarted
service would.

No test is skipped for want of a broker: a machine without ``mosquitto`` fails
loudly, naming the package (the README's test command installs it).
"""

from __future__ import annotations

import contextlib
import getpass
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

__all__ = ["HUB_CONFIG", "Mosquitto", "free_port", "hub_config", "wait_listening"]


#: The broker config specs/fleet.md §11 recommends for a hub.
HUB_CONFIG = Path(__file__).resolve().parent.parent / "specs" / "mosquitto-hub.conf"


def hub_config() -> tuple[str, ...]:
    """The recommended config's lines that a test broker can take as they are: all but
    where it listens and keeps its files, and its autosave interval (the test's own)."""
    own = ("listener", "persistence", "autosave_interval", "allow_anonymous")
    lines = (ln.strip() for ln in HUB_CONFIG.read_text().splitlines())
    return tuple(ln for ln in lines if ln and not ln.startswith("#") and not ln.startswith(own))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def wait_listening(port: int, timeout: float = 10.0, host: str = "127.0.0.1") -> None:
    """Return once something accepts TCP connections on ``host:port``."""
    end = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return
        except OSError:
            if time.monotonic() > end:
                raise TimeoutError(f"nothing listens on {host}:{port} after {timeout} s") from None
            time.sleep(0.02)


class Mosquitto:
    """One broker process on ``127.0.0.1:port`` with its files under ``directory``.

    Args:
        directory: where the config, the persistence file and the log go.
        autosave_interval: seconds between persistence snapshots (mosquitto's
            default is 1800: a kill -9 loses everything since the last one).
        extra: more config lines.
    """

    def __init__(
        self, directory: Path, *, autosave_interval: int = 1800, extra: tuple[str, ...] = ()
    ) -> None:
        exe = shutil.which("mosquitto") or (
            "/usr/sbin/mosquitto" if os.path.exists("/usr/sbin/mosquitto") else None
        )
        if exe is None:
            raise RuntimeError(
                "mosquitto not found: install the Debian package `mosquitto` "
                "(the README's test command does: apt-get install -y mosquitto)"
            )
        self.exe = exe
        self.directory = directory
        self.directory.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.config = directory / "mosquitto.conf"
        self.log = directory / "mosquitto.log"
        lines = [
            f"listener {self.port} 127.0.0.1",
            "allow_anonymous true",
            "persistence true",
            f"persistence_location {directory}/",
            f"autosave_interval {autosave_interval}",
            # As root mosquitto drops to user "mosquitto", who cannot write
            # the test's directory; as anyone else it ignores this line.
            f"user {getpass.getuser()}",
            "log_dest stderr",
            "log_type error",
            "log_type warning",
            "log_type notice",
            *extra,
        ]
        self.config.write_text("\n".join(lines) + "\n")
        self.process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def start(self, timeout: float = 10.0) -> Mosquitto:
        """Start (or restart) the broker and wait until it accepts connections."""
        if self.process is not None and self.process.poll() is None:
            raise RuntimeError("the broker is already running")
        log = self.log.open("ab")
        try:
            self.process = subprocess.Popen(
                [self.exe, "-c", str(self.config)],
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        finally:
            log.close()
        try:
            wait_listening(self.port, timeout)
        except TimeoutError:
            self.kill()
            raise RuntimeError(f"mosquitto did not start: {self.log.read_text()[-2000:]}") from None
        return self

    def kill(self) -> None:
        """``kill -9`` the broker (no final save) and reap it."""
        p = self.process
        if p is None:
            return
        with contextlib.suppress(ProcessLookupError):
            p.send_signal(signal.SIGKILL)
        p.wait(10)
        self.process = None

    def stop(self) -> None:
        """A clean stop (SIGTERM: mosquitto saves its state first)."""
        p = self.process
        if p is None:
            return
        with contextlib.suppress(ProcessLookupError):
            p.terminate()
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)
        self.process = None

    def __enter__(self) -> Mosquitto:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.kill()
