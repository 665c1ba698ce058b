"""SensorLink's open failures: each cause classified, logged once, kept in health, retried."""

from __future__ import annotations

import errno
import logging
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial

from jaiabot_sensors.events import HostState
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.runtime import PortError, PortErrorKind, SensorLink, classify_open_error
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.sim import PtyBoard, SimConfig, SimulatedBoard

pytestmark = pytest.mark.pty

BAR30 = SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30"))


def wait_for(predicate: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


@pytest.fixture
def board(tmp_path: Path) -> Iterator[PtyBoard]:
    config = SimConfig(profile="p3", sensors=(BAR30,))
    with PtyBoard(SimulatedBoard(config, now=time.monotonic()), symlink=tmp_path / "bio") as b:
        yield b


def failing(path: str, caplog: pytest.LogCaptureFixture) -> PortError:
    """Run a link on ``path`` until it has failed three times; its port_error."""
    with (
        caplog.at_level(logging.WARNING, logger="jaiabot_sensors.runtime"),
        SensorLink(path, reconnect_backoff=(0.05, 0.05)) as link,
    ):
        assert wait_for(lambda: link.health().open_failures >= 3, 10)
        h = link.health()
        assert link.host_state is HostState.IDLE
        assert link.alive  # the library keeps retrying
    assert not h.connected
    assert h.last_open_error is not None
    assert h.port_error is not None
    warnings = [r for r in caplog.records if r.getMessage() == "port_open_failed"]
    assert len(warnings) == 1, "one warning per cause, not one per retry"
    return h.port_error


def test_a_missing_path_is_a_permanent_not_found(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    error = failing(str(tmp_path / "ttyTYPO"), caplog)
    assert error.kind is PortErrorKind.NOT_FOUND
    assert error.errno == errno.ENOENT
    assert error.permanent
    assert "does not exist" in error.message
    assert "ttyTYPO" in error.message


def test_a_directory_is_a_permanent_error(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    error = failing(str(tmp_path), caplog)
    assert error.kind is PortErrorKind.IS_DIRECTORY
    assert error.errno == errno.EISDIR
    assert error.permanent
    assert "directory" in error.message


def test_a_regular_file_is_not_a_tty(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    plain = tmp_path / "capture.bin"
    plain.write_bytes(b"\x00" * 10)
    error = failing(str(plain), caplog)
    assert error.kind is PortErrorKind.NOT_A_TTY
    assert error.errno == errno.ENOTTY  # from the termios error pyserial wraps
    assert error.permanent
    assert "not a tty" in error.message


@pytest.mark.skipif(os.geteuid() == 0, reason="root opens a chmod 000 file: no EACCES to see")
def test_a_port_without_permission_is_a_permanent_error(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:  # pragma: no cover - CI runs as root
    closed = tmp_path / "ttyLOCKED"
    closed.write_bytes(b"")
    closed.chmod(0)
    error = failing(str(closed), caplog)
    assert error.kind is PortErrorKind.PERMISSION
    assert error.permanent


def test_eacces_as_pyserial_raises_it_is_classified_as_permission() -> None:
    # As root (the test machines) a chmod 000 file opens, so this is the
    # exception pyserial 3.5 raises for EACCES (serialposix.py: open()).
    exc = serial.SerialException(
        errno.EACCES, "could not open port /dev/ttyACM0: [Errno 13] Permission denied"
    )
    error = classify_open_error(exc, "/dev/ttyACM0", connected_before=False)
    assert error.kind is PortErrorKind.PERMISSION
    assert error.errno == errno.EACCES
    assert error.permanent
    assert "permission" in error.message


@pytest.mark.parametrize(
    ("number", "kind"),
    [(errno.EBUSY, PortErrorKind.BUSY), (errno.EIO, PortErrorKind.IO)],
)
def test_busy_and_io_errors_are_transient(number: int, kind: PortErrorKind) -> None:
    exc = serial.SerialException(number, f"could not open port /dev/x: [Errno {number}]")
    error = classify_open_error(exc, "/dev/x", connected_before=False)
    assert error.kind is kind
    assert not error.permanent


def test_a_port_held_by_another_link_is_locked(
    board: PtyBoard, caplog: pytest.LogCaptureFixture
) -> None:
    with SensorLink(board.path) as first:
        assert wait_for(lambda: first.health().connected, 10)
        error = failing(board.path, caplog)
        assert first.health().connected  # the holder is not disturbed
    assert error.kind is PortErrorKind.LOCKED
    assert error.errno == errno.EAGAIN
    assert error.permanent
    assert "another program" in error.message


def test_a_device_that_vanished_after_connecting_is_transient(board: PtyBoard) -> None:
    assert board.symlink is not None
    with SensorLink(str(board.symlink), reconnect_backoff=(0.05, 0.2)) as link:
        assert wait_for(lambda: link.health().connected, 10)
        board.unplug(3.0)  # the symlink disappears, as a udev link does
        assert wait_for(lambda: link.health().port_error is not None, 5)
        error = link.health().port_error
        assert error is not None
        assert error.kind is PortErrorKind.VANISHED
        assert not error.permanent
        # It comes back, and the error is cleared.
        assert wait_for(lambda: link.health().connected, 15)
        h = link.health()
    assert h.port_error is None
    assert h.last_open_error is None
    assert h.reconnects == 1


def test_a_permanent_error_is_retried_at_the_longest_backoff(tmp_path: Path) -> None:
    # Counting attempts, not timing them: with backoff (0.01, 1.0) a
    # transient cause would try ~7 times in the first second, a permanent one
    # once or twice.
    with SensorLink(str(tmp_path / "missing"), reconnect_backoff=(0.01, 1.0)) as link:
        assert wait_for(lambda: link.health().open_failures >= 1, 5)
        time.sleep(0.5)
        failures = link.health().open_failures
    assert failures <= 2


def test_a_port_lost_at_its_first_write_is_retried(
    board: PtyBoard, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The device opens, then vanishes before the metadata request is written:
    # the open closes it again (port lost). The reader must retry, not die.
    real_write = SensorLink._write
    failed: list[bool] = []

    def first_write_fails(self: SensorLink, port: serial.Serial, out: bytes) -> bool:
        if not failed:
            failed.append(True)
            return False
        return real_write(self, port, out)

    monkeypatch.setattr(SensorLink, "_write", first_write_fails)
    with SensorLink(board.path, reconnect_backoff=(0.05, 0.2)) as link:
        assert wait_for(lambda: link.health().engine.host_state is HostState.STREAMING, 30)
        h = link.health()
        link.check()  # the reader is alive: nothing to raise
    assert failed == [True]
    assert h.reader_alive
    assert h.reconnects == 1
    assert h.engine.connections == 2


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"port": None}, TypeError, "port"),
        ({"port": ""}, ValueError, "port"),
        ({"port": "/dev/x\0y"}, ValueError, "port"),
        ({"baudrate": 1_000_000_000_000}, ValueError, "baudrate"),  # OverflowError in the reader
        ({"baudrate": 0}, ValueError, "baudrate"),
        ({"baudrate": 115200.0}, TypeError, "baudrate"),
        ({"baudrate": True}, TypeError, "baudrate"),
        ({"reconnect_backoff": (0, 0)}, ValueError, "reconnect_backoff"),  # a busy loop
        ({"reconnect_backoff": (5.0, 1.0)}, ValueError, "reconnect_backoff"),
        ({"reconnect_backoff": (0.5, float("nan"))}, TypeError, "reconnect_backoff"),
        ({"reconnect_backoff": (0.5,)}, TypeError, "reconnect_backoff"),
        ({"reconnect_backoff": None}, TypeError, "reconnect_backoff"),
    ],
)
def test_bad_link_arguments_are_refused_before_anything_runs(
    kwargs: dict[str, object], error: type[Exception], match: str
) -> None:
    # Issue 15.4/15.10: SensorLink(None) and a baud rate beyond a C int killed
    # the reader thread at its first open; reconnect_backoff=(0, 0) retried a
    # missing port at 100 % CPU.
    args: dict[str, object] = {"port": "/dev/bio-payload", **kwargs}
    with pytest.raises(error, match=match):
        SensorLink(**args)  # type: ignore[arg-type]
