"""Run a :class:`SimulatedBoard` on a real pseudo-terminal, for pyserial or any program.

One thread owns the pty master and the board: it waits in ``select`` for host
bytes, for a command, or for the board's next deadline (no busy polling),
feeds what the host wrote to ``board.receive_data(data, time.monotonic())``
and writes what ``board.data_to_send(now)`` returns. Other threads talk to it
only through a command queue, woken by a self-pipe.

pty facts this relies on (specs/libraries.md §3): the pair is put in raw mode right
after ``openpty``, before a byte is written, or the line discipline mangles
NUL and CR/LF; the slave fd stays open for the pty's whole life, because
reading the master while no slave fd is open raises EIO; and an unplug is
simulated by closing the master *from the owning thread*: closing it from
elsewhere while the thread sits in a read does not hang up the tty.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import os
import queue
import select
import threading
import time
import tty
from concurrent.futures import Future
from pathlib import Path
from typing import Literal

from jaiabot_sensors._context import Running
from jaiabot_sensors.sim.board import SimStats, SimulatedBoard

__all__ = ["PtyBoard"]

#: Bytes held for a host that does not read; beyond this they are lost, as
#: they would be in a USB-serial adapter's FIFO.
_MAX_PENDING = 64 * 1024
_READ_SIZE = 4096
_START_TIMEOUT = 5.0
_JOIN_TIMEOUT = 5.0
_STATS_TIMEOUT = 5.0


@dataclasses.dataclass(frozen=True, slots=True)
class _Command:
    kind: Literal["reset", "silence", "unplug", "stats", "stop"]
    duration: float = 0.0
    reply: Future[SimStats] | None = None


class PtyBoard(Running):
    """A simulated board behind a ``/dev/pts/N``, optionally behind a stable symlink.

    Use as a context manager, or call :meth:`start` and :meth:`stop`::

        with PtyBoard(SimulatedBoard(now=time.monotonic()), symlink=tmp / "bio-payload") as pty:
            port = serial.Serial(str(pty.symlink), 115200, timeout=1, exclusive=True)

    The board's clock is ``time.monotonic()``: create it with
    ``now=time.monotonic()`` (a board created at 0 first simulates the time
    between 0 and now, which costs little for an idle board but is pointless).
    """

    def __init__(self, board: SimulatedBoard, *, symlink: Path | None = None) -> None:
        """Wrap ``board``; nothing is opened until :meth:`start`.

        Args:
            board: the model; from :meth:`start` to :meth:`stop` only the
                pty thread touches it.
            symlink: a path kept pointing at the current pty (replaced
                atomically), removed while unplugged and at :meth:`stop`,
                like a udev symlink such as ``/dev/bio-payload``.
        """
        self._board = board
        self._symlink = symlink
        self._commands: queue.SimpleQueue[_Command] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._wake_r = -1
        self._wake_w = -1
        self._path: str | None = None
        self._plugged = False
        self._error: BaseException | None = None
        self._bytes_lost = 0
        # Owned by the thread:
        self._master = -1
        self._slave = -1
        self._pending = bytearray()
        self._unplugged_until: float | None = None
        self._stopping = False

    # ------------------------------------------------------------------ public API

    @property
    def board(self) -> SimulatedBoard:
        """The model. Do not call it from another thread while the pty runs."""
        return self._board

    @property
    def path(self) -> str:
        """The current ``/dev/pts/N`` (the last one while unplugged).

        Raises:
            RuntimeError: before :meth:`start`.
        """
        with self._lock:
            if self._path is None:
                raise RuntimeError("PtyBoard is not started")
            return self._path

    @property
    def symlink(self) -> Path | None:
        return self._symlink

    @property
    def plugged(self) -> bool:
        """False while a simulated unplug lasts (and before start, after stop)."""
        with self._lock:
            return self._plugged

    @property
    def error(self) -> BaseException | None:
        """The exception that ended the pty thread, if one did."""
        return self._error

    @property
    def bytes_lost(self) -> int:
        """Board output dropped because the host did not read it (see ``_MAX_PENDING``)."""
        return self._bytes_lost

    def start(self) -> None:
        """Open the pty and start serving it; returns once :attr:`path` is valid.

        Raises:
            RuntimeError: if already started.
            FileExistsError: if ``symlink`` exists and is not a symlink.
            Exception: whatever stopped the thread from opening the pty.
        """
        if self._thread is not None:
            raise RuntimeError("PtyBoard already started")
        if self._symlink is not None and self._symlink.exists() and not self._symlink.is_symlink():
            raise FileExistsError(f"{self._symlink} exists and is not a symlink")
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        self._thread = threading.Thread(target=self._run, name="PtyBoard", daemon=True)
        self._thread.start()
        if not self._ready.wait(_START_TIMEOUT):  # pragma: no cover - a hung openpty
            raise TimeoutError("the pty thread did not start")
        if self._error is not None:
            self.stop()

    def stop(self) -> None:
        """Close the pty, remove the symlink, end the thread.

        Raises:
            BaseException: the exception that ended the pty thread, if any.
            TimeoutError: if the thread does not end.
        """
        thread = self._thread
        if thread is not None and thread.is_alive():
            self._send(_Command("stop"))
            thread.join(_JOIN_TIMEOUT)
            if thread.is_alive():  # pragma: no cover
                raise TimeoutError("the pty thread did not stop")
        for fd in (self._wake_r, self._wake_w):
            if fd >= 0:
                os.close(fd)
        self._wake_r = self._wake_w = -1
        if self._error is not None:
            raise self._error

    def unplug(self, duration: float) -> None:
        """Pull the cable for ``duration`` seconds.

        The pty closes (the host's reads and writes fail), the symlink goes
        away; then a new pty appears (a new :attr:`path`), the symlink points
        at it, and the board boots afresh, as after a power cycle. Returns at
        once; watch :attr:`plugged`.
        """
        if duration < 0:
            raise ValueError("duration must be >= 0")
        self._send(_Command("unplug", duration))

    def reset(self) -> None:
        """Reset the board now (watchdog), in the pty thread."""
        self._send(_Command("reset"))

    def silence(self, duration: float) -> None:
        """The board transmits nothing for ``duration`` seconds from now."""
        if duration < 0:
            raise ValueError("duration must be >= 0")
        self._send(_Command("silence", duration))

    def stats(self) -> SimStats:
        """The board's counters, read in the pty thread (directly when it is not running).

        Raises:
            TimeoutError: if the thread does not answer.
        """
        if self._thread is None or not self._thread.is_alive():
            return self._board.stats
        reply: Future[SimStats] = Future()
        self._send(_Command("stats", reply=reply))
        return reply.result(_STATS_TIMEOUT)

    # ------------------------------------------------------------------ caller side

    def _send(self, command: _Command) -> None:
        if self._thread is None:
            raise RuntimeError("PtyBoard is not started")
        if self._wake_w < 0:
            raise RuntimeError("PtyBoard is stopped")
        if command.kind != "stop" and not self._thread.is_alive():
            raise RuntimeError("the pty thread has ended") from self._error
        self._commands.put(command)
        with contextlib.suppress(BlockingIOError, BrokenPipeError):
            os.write(self._wake_w, b"\x01")

    # ------------------------------------------------------------------ the pty thread

    def _run(self) -> None:
        try:
            self._open()
            self._ready.set()
            while not self._stopping:
                self._step()
        except BaseException as exc:  # stored, re-raised by stop(): never lost
            self._error = exc
        finally:
            self._close()
            self._remove_symlink()
            self._fail_pending_commands()
            self._ready.set()

    def _step(self) -> None:
        now = time.monotonic()
        self._do_commands(now)
        if self._stopping:
            return
        rlist = [self._wake_r]
        wlist: list[int] = []
        if self._unplugged_until is not None:
            if now >= self._unplugged_until:
                self._replug(now)
                return
            timeout: float | None = self._unplugged_until - now
        else:
            self._queue_output(self._board.data_to_send(now))
            self._flush()
            rlist.append(self._master)
            if self._pending:
                wlist.append(self._master)
            deadline = self._board.next_deadline()
            timeout = None if deadline == float("inf") else max(0.0, deadline - time.monotonic())
        readable, _, _ = select.select(rlist, wlist, [], timeout)
        if self._wake_r in readable:
            with contextlib.suppress(BlockingIOError):
                os.read(self._wake_r, _READ_SIZE)
        if self._unplugged_until is None and self._master in readable:
            data = self._read_master()
            if data:
                self._board.receive_data(data, time.monotonic())

    def _do_commands(self, now: float) -> None:
        while True:
            try:
                command = self._commands.get_nowait()
            except queue.Empty:
                return
            if command.kind == "stop":
                self._stopping = True
            elif command.kind == "stats":
                if command.reply is not None:
                    command.reply.set_result(self._board.stats)
            elif command.kind == "reset":
                self._board.reset(now)
            elif command.kind == "silence":
                self._board.silence(now, command.duration)
            elif command.kind == "unplug":
                if self._unplugged_until is None:
                    self._unplug(now, command.duration)
                else:
                    self._unplugged_until = max(self._unplugged_until, now + command.duration)

    def _read_master(self) -> bytes:
        try:
            return os.read(self._master, _READ_SIZE)
        except BlockingIOError:
            return b""
        except OSError as exc:
            # EIO means no slave fd is open; ours always is, so this is unexpected
            # but harmless: nothing was written.
            if exc.errno == errno.EIO:  # pragma: no cover
                return b""
            raise

    def _queue_output(self, data: bytes) -> None:
        if not data:
            return
        room = _MAX_PENDING - len(self._pending)
        if len(data) > room:
            self._bytes_lost += len(data) - max(room, 0)
            data = data[: max(room, 0)]
        self._pending += data

    def _flush(self) -> None:
        while self._pending:
            try:
                n = os.write(self._master, self._pending)
            except BlockingIOError:
                return
            del self._pending[:n]

    def _open(self) -> None:
        master, slave = os.openpty()
        try:
            # Raw at once: before this, the line discipline would echo and
            # translate bytes (specs/libraries.md §3).
            tty.setraw(master)
            os.set_blocking(master, False)
            path = os.ttyname(slave)
        except BaseException:
            os.close(master)
            os.close(slave)
            raise
        self._master, self._slave = master, slave
        with self._lock:
            self._path = path
            self._plugged = True
        self._point_symlink(path)

    def _close(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1
        self._pending.clear()
        with self._lock:
            self._plugged = False

    def _unplug(self, now: float, duration: float) -> None:
        # Whatever the board had in flight is lost with the cable.
        self._board.data_to_send(now)
        self._close()
        self._remove_symlink()
        self._unplugged_until = now + duration

    def _replug(self, now: float) -> None:
        # The board ran on unseen while unplugged; then it powers up afresh.
        self._board.data_to_send(now)
        self._board.reset(now)
        self._unplugged_until = None
        self._open()

    def _point_symlink(self, path: str) -> None:
        link = self._symlink
        if link is None:
            return
        tmp = link.with_name(f".{link.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(path)
        os.replace(tmp, link)

    def _remove_symlink(self) -> None:
        link = self._symlink
        if link is None or not link.is_symlink():
            return
        with self._lock:
            ours = self._path
        if ours is not None and os.readlink(link) == ours:
            link.unlink(missing_ok=True)

    def _fail_pending_commands(self) -> None:
        while True:
            try:
                command = self._commands.get_nowait()
            except queue.Empty:
                return
            if command.reply is not None:
                command.reply.set_exception(RuntimeError("the pty thread has ended"))
