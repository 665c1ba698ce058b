"""The command line against the simulated board over a real pty, as a user runs it."""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import logging
import os
import re
import select
import signal
import subprocess
import sys
import termios
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gsw
import pytest
from click.testing import CliRunner, Result
from test_processing_formulas import reference_do_solubility, reference_specific_conductance

from jaiabot_sensors._stop import stop_signals
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.sim import CONSTANT_VALUES, PtyBoard, SimConfig, SimulatedBoard

pytestmark = pytest.mark.pty

CONFIG = """
[sensors."TURNER__C_FLUOR/1"]
analyte_name = "chlorophyll"
[processing]
latitude = 41.5
longitude = -70.7
"""


def cli(*args: str, timeout: float = 90, stdin: str = "") -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "jaiabot_sensors", *args],
        input=stdin,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


@pytest.fixture
def in_process() -> Iterator[CliRunner]:
    """The CLI in this process: no interpreter start-up (seconds under load) for
    checks that need no signals or terminal; its logging setup undone after."""
    logger = logging.getLogger("jaiabot_sensors")
    saved = (logger.handlers[:], logger.level, logger.propagate)
    yield CliRunner()
    logger.handlers[:], logger.level, logger.propagate = saved


def run(runner: CliRunner, *args: str) -> tuple[int, str]:
    """Exit code and stdout + stderr of ``jaiabot-sensors ARGS`` run in this process."""
    from jaiabot_sensors.cli import main

    result = runner.invoke(main, list(args))
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    return result.exit_code, result.output


@pytest.fixture
def constant_board() -> Iterator[PtyBoard]:
    config = SimConfig(profile="p3", constant_values=True)
    with PtyBoard(SimulatedBoard(config, now=time.monotonic())) as board:
        yield board


def test_json_readings_carry_derived_values_equal_to_the_reference(
    constant_board: PtyBoard, tmp_path: Path
) -> None:
    cfg = tmp_path / "sensors.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "readings.csv"
    proc = cli(
        "--port", constant_board.path, "--json", "--duration", "20",
        "--config", str(cfg), "--output", str(out),
    )  # fmt: skip
    # 20 s: discovery and seven paced cfgs take ~9 s, the TSYS01 (the last)
    # streams after ~10 s, later on a loaded machine and up to --batch-window
    # (0.5 s) later still; the assertions need every sensor's reading.
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    readings = [r for r in lines if r["event"] == "reading"]
    latest = {(r["sensor"], r["instance"]): r for r in readings}
    assert set(latest) == {
        ("ATLAS_SCIENTIFIC__OEM_EC", 1),
        ("BLUE_ROBOTICS__BAR30", 1),
        ("ATLAS_SCIENTIFIC__OEM_PH", 1),
        ("ATLAS_SCIENTIFIC__OEM_DO", 1),
        ("TURNER__C_FLUOR", 1),
        ("AML__SENSOR", 1),
        ("TSYS01__SENSOR", 1),
    }
    for r in latest.values():
        assert {"mcu_time_ms", "host_time", "values", "units", "flags"} <= set(r)
        assert r["firmware_version"] == 5
    assert {"host_state", "sensor_state", "health"} <= {line["event"] for line in lines}
    # The merged record is opt-in for a live run ([science] live_record, off).
    assert "science" not in {line["event"] for line in lines}

    sent = CONSTANT_VALUES
    ec = latest[("ATLAS_SCIENTIFIC__OEM_EC", 1)]["values"]
    c = sent["oem_ec"]["conductivity_raw"]
    t = sent["tsys01"]["temperature"]
    p = sent["bar30"]["pressure"] / 100.0
    sp = float(gsw.SP_from_C(c / 1000.0, t, p))
    assert ec["salinity"] == pytest.approx(sp, rel=1e-9)
    assert ec["salinity_raw"] == sent["oem_ec"]["salinity"]
    assert ec["conductivity"] == pytest.approx(reference_specific_conductance(c, t), rel=1e-9)
    sa = gsw.SA_from_SP(sp, p, -70.7, 41.5)
    speed = float(gsw.sound_speed(sa, gsw.CT_from_t(sa, t, p), p))
    assert ec["sound_speed"] == pytest.approx(speed, rel=1e-9)
    do = latest[("ATLAS_SCIENTIFIC__OEM_DO", 1)]["values"]
    sol = reference_do_solubility(sent["oem_do"]["temperature"], sp)
    assert do["do_solubility"] == pytest.approx(sol, rel=1e-9)
    ph = latest[("ATLAS_SCIENTIFIC__OEM_PH", 1)]["values"]
    t_ph = sent["oem_ph"]["temperature"]
    assert ph["ph"] == pytest.approx(
        7 + (sent["oem_ph"]["ph_raw"] - 7) * 59.16 / (0.1984 * (t_ph + 273.15)), rel=1e-9
    )
    bar30 = latest[("BLUE_ROBOTICS__BAR30", 1)]["values"]
    assert bar30["depth"] == pytest.approx(-float(gsw.z_from_p(p, 41.5)), abs=1e-12)
    fluor = latest[("TURNER__C_FLUOR", 1)]["values"]
    assert fluor["analyte_name"] == "chlorophyll"

    with out.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(readings)
    assert {row["sensor"] for row in rows} == {k[0] for k in latest}
    # Each row carries its reading's identity: no --bot-id, so no bot (specs/json.md §9).
    assert [(row["bot"], row["session"], row["seq"]) for row in rows] == [
        ("", r["session"], str(r["seq"])) for r in readings
    ]
    assert {r["bot"] for r in readings} == {None}
    assert [r["seq"] for r in readings] == list(range(1, len(readings) + 1))


def test_calibrate_runs_every_step_and_surfaces_confirmations() -> None:
    board = SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())
    with PtyBoard(board) as pty:
        proc = cli(
            "--port", pty.path, "calibrate", "ec", "--yes", "--ready", "dry",
            "--value", "low=12880", "--value", "high=80000",
        )  # fmt: skip
        states = pty.board.sensor_states
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
    assert "points stored: dry, low, high): confirmed" in proc.stdout
    assert "calibration done" in proc.stdout
    # it ended with STOP_CALIBRATION: nothing is left stopped
    assert all(state.name != "STOPPED" for state in states.values())


def test_calibrate_refuses_a_board_whose_version_is_unknown() -> None:
    master, slave = os.openpty()  # a port nobody answers on
    try:
        proc = cli(
            "--port", os.ttyname(slave), "calibrate", "ph", "--value", "mid=7", "--timeout", "2"
        )  # fmt: skip
    finally:
        os.close(master)
        os.close(slave)
    assert proc.returncode == 1
    assert "firmware version is unknown" in proc.stderr


def test_bad_config_names_the_key(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[sensor_defaults]\nsample_rate = "fast"\n')
    proc = cli("--config", str(cfg), "--dry-run")
    assert proc.returncode == 2
    assert "sample_rate" in proc.stderr


def test_negative_compensation_is_a_usage_error() -> None:
    proc = cli("--port", "/dev/null", "compensate", "ec_temperature", "--", "-1")
    assert proc.returncode == 2
    assert "negative" in proc.stderr


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--port", "/dev/null", "--duration", "nan"], "--duration"),
        (["--port", "/dev/null", "--duration", "inf"], "--duration"),
        (["--port", "/dev/null", "--duration", "-1"], "--duration"),
        (["--dry-run", "--timeout", "-5"], "--timeout"),
        (["--port", "/dev/null", "--batch-window", "1.5"], "--batch-window"),
        (["--port", "/dev/null", "--batch-window", "-0.1"], "--batch-window"),
        (["--port", "/dev/null", "--batch-window", "nan"], "--batch-window"),
        (["--dry-run", "--timeout", "nan"], "--timeout"),
        (["--port", "/dev/null", "calibrate", "ec", "--timeout", "0"], "--timeout"),
        (
            ["--port", "/dev/null", "compensate", "ec_temperature", "20", "--timeout", "inf"],
            "--timeout",
        ),
    ],
)
def test_absurd_times_are_usage_errors(in_process: CliRunner, args: list[str], option: str) -> None:
    code, output = run(in_process, *args)
    assert code == 2, output
    assert option in output


@pytest.mark.parametrize(("args", "window"), [([], 0.5), (["--batch-window", "0"], 0.0)])
def test_the_run_hands_its_batch_window_to_the_link(
    in_process: CliRunner, monkeypatch: pytest.MonkeyPatch, args: list[str], window: float
) -> None:
    # The run prints for a person or a log: 0.5 s by default (the library's is
    # 0.2 s, for a supervisor), and what --batch-window says.
    from jaiabot_sensors import cli, runtime

    seen: list[float] = []

    class Link(runtime.SensorLink):
        def __init__(self, *a: Any, batch_window: float = runtime.BATCH_WINDOW, **k: Any) -> None:
            seen.append(batch_window)
            super().__init__(*a, batch_window=batch_window, **k)

    monkeypatch.setattr(cli, "SensorLink", Link)
    board = SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())
    with PtyBoard(board) as pty:
        code, output = run(in_process, "--port", pty.path, "--json", "--duration", "0.5", *args)
    assert code == 0, output
    assert seen == [window]
    assert runtime.BATCH_WINDOW == 0.2


def test_an_out_of_range_link_setting_is_a_usage_error_naming_the_key(
    in_process: CliRunner, tmp_path: Path
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[link]\nsilence_timeout = 0\n")
    code, output = run(in_process, "--config", str(cfg), "--dry-run")
    assert code == 2
    assert "link.silence_timeout" in output
    assert ">= 1.5 s" in output


#: A child CLI's environment: unbuffered, and SIGABRT prints every thread's
#: stack (``finish``), so that a hang in CI says where it hung.
CHILD_ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONFAULTHANDLER": "1"}


def popen_cli(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "jaiabot_sensors", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=CHILD_ENV,
    )


def finish(proc: subprocess.Popen[str], timeout: float) -> tuple[str, str]:
    """``proc``'s stdout and stderr once it exits; a failure if it has not within ``timeout``.

    A child started with :data:`CHILD_ENV` that hangs is sent SIGABRT, and the
    failure shows the stacks its fault handler printed.
    """
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        pytest.fail(f"{proc.args!r} did not exit within {timeout} s; its stderr:\n{err[-6000:]}")


def test_a_full_disk_on_output_is_survived_and_the_human_output_reads(
    constant_board: PtyBoard, tmp_path: Path
) -> None:
    full = tmp_path / "readings.csv"
    full.symlink_to("/dev/full")  # every write fails with ENOSPC
    # The human output of a run, at the same time on a board of its own (the waits overlap).
    board = SimulatedBoard(SimConfig(profile="p3", constant_values=True), now=time.monotonic())
    with PtyBoard(board) as other:
        # 20 s: every sensor streaming (~10 s, later under load) with margin.
        human = popen_cli("--port", other.path, "--duration", "20")
        proc = cli(
            "--port", constant_board.path, "--json", "--duration", "10", "--output", str(full)
        )
        human_out, human_err = finish(human, 120)
    check_the_human_run_output(human.returncode, human_out, human_err)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    readings = [r for r in lines if r["event"] == "reading"]
    # 50 rows a write: the JSON stream went on through several failed writes
    assert len(readings) > 100
    health = [r for r in lines if r["event"] == "health"]
    assert health[-1]["output_errors"] >= 2
    assert health[-1]["output_rows"] == 0
    assert health[-1]["output_error"].startswith("ENOSPC")
    assert proc.stderr.count("output_failed") == 1
    assert "reading(s) not written" in proc.stderr
    assert "Traceback" not in proc.stderr


def check_the_human_run_output(code: int, out: str, err: str) -> None:
    assert code == 0, err[-2000:]
    lines = out.splitlines()
    assert "host_state idle -> discovery (port open)" in lines
    assert any(line.startswith("host_state configuring -> streaming") for line in lines)
    assert any(
        line.startswith("sensor_state ATLAS_SCIENTIFIC__OEM_EC/1 configuring -> streaming")
        for line in lines
    )
    assert any(line.startswith("metadata sensor=TSYS01__SENSOR instance=1 ") for line in lines)
    tsys = [line for line in lines if line.startswith("reading TSYS01__SENSOR/1 t=")]
    assert tsys
    assert " temperature=" in tsys[-1]
    assert not any(line.startswith("{") for line in lines)  # not JSON


@pytest.mark.parametrize("where", ["missing directory", "a directory", "read-only directory"])
def test_an_unwritable_output_is_a_usage_error(
    in_process: CliRunner, tmp_path: Path, where: str
) -> None:
    if where == "missing directory":
        path = tmp_path / "nope" / "r.csv"
    elif where == "a directory":
        path = tmp_path / "r.csv"
        path.mkdir()
    else:
        from test_output import read_only_directory

        path = read_only_directory(tmp_path) / "r.csv"
    code, output = run(in_process, "--port", "/dev/null", "--duration", "1", "--output", str(path))
    assert code == 2, output
    assert "--output" in output


@pytest.mark.parametrize("option", ["--record", "--output"])
@pytest.mark.parametrize("what", ["foreign file", "symlink", "fifo"])
def test_a_path_the_run_did_not_make_is_refused_and_left_alone(
    in_process: CliRunner, tmp_path: Path, option: str, what: str
) -> None:
    """Issue 15.1: --record renamed whatever was at PATH (a device too) and deleted PATH.4."""
    path = tmp_path / ("notes.csv" if option == "--output" else "notes.txt")
    mine = tmp_path / "mine.txt"
    mine.write_text("the user's own notes\n")
    if what == "foreign file":
        path.write_text("the user's own notes\n")
    elif what == "symlink":
        path.symlink_to(mine)
    else:
        os.mkfifo(path)
    before = os.lstat(path)
    code, output = run(in_process, "--port", "/dev/null", "--duration", "1", option, str(path))
    assert code == 2, output
    assert option in output
    after = os.lstat(path)
    assert (after.st_ino, after.st_mode, after.st_size) == (
        before.st_ino,
        before.st_mode,
        before.st_size,
    )
    assert mine.read_text() == "the user's own notes\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["mine.txt", path.name])


# --------------------------------------------------------------------------- calibration exits


class Terminal:
    """The CLI as a user runs it: on a terminal of its own (a pty it has as its
    controlling tty, so that closing it is a real hangup)."""

    def __init__(self, *args: str) -> None:
        self.master, slave = os.openpty()

        def controlling_tty() -> None:
            fcntl.ioctl(0, termios.TIOCSCTTY, 0)

        self.proc = subprocess.Popen(
            [sys.executable, "-m", "jaiabot_sensors", *args],
            stdin=slave,
            stdout=slave,
            stderr=slave,
            start_new_session=True,
            preexec_fn=controlling_tty,  # noqa: PLW1509 - no threads yet in the child
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        os.close(slave)
        self.text = ""

    def read_until(self, needle: str, timeout: float = 90.0) -> str:
        end = time.monotonic() + timeout
        while needle not in self.text:
            if time.monotonic() > end:
                raise AssertionError(f"no {needle!r} in {self.text[-2000:]!r}")
            if not self._read(0.2) and self.proc.poll() is not None:
                raise AssertionError(f"exited before {needle!r}: {self.text[-2000:]!r}")
        return self.text

    def _read(self, timeout: float) -> bool:
        if self.master < 0:
            return False
        ready, _, _ = select.select([self.master], [], [], timeout)
        if not ready:
            return False
        try:
            data = os.read(self.master, 4096)
        except OSError:  # EIO: the CLI closed its side
            return False
        self.text += data.decode(errors="replace")
        return bool(data)

    def wait_until_reading_the_terminal(self, timeout: float = 90.0) -> None:
        """Return once the CLI's main thread sleeps in read() on its terminal (fd 0).

        A prompt on the screen is not yet a read: ``input()`` writes the prompt,
        then calls read(), with no check for signals in between. A signal that
        lands in that gap (the test's own wake-up on the prompt can preempt the
        CLI right there) runs its Python handler only after the read returns,
        that is never, at a prompt nobody answers. Signals and a hang-up are
        therefore sent only once the read is under way, as a person's would be.
        Read from ``/proc/PID/syscall`` (Linux); elsewhere, a short pause.
        """
        path = Path(f"/proc/{self.proc.pid}/syscall")
        if not path.exists():  # pragma: no cover - not Linux
            time.sleep(1.0)
            return
        end = time.monotonic() + timeout
        while True:
            fields = path.read_text().split()
            # "NR fd ...": the syscall and its first argument, "running" when on a CPU.
            if len(fields) > 1 and fields[0] in _READ_SYSCALLS and fields[1] == "0x0":
                return
            if time.monotonic() > end:
                raise AssertionError(f"not reading its terminal: {fields[:2]} {self.text[-500:]!r}")
            if self.proc.poll() is not None:
                raise AssertionError(f"exited at the prompt: {self.text[-2000:]!r}")
            time.sleep(0.02)

    def kill(self) -> None:
        """End the CLI and its terminal whatever state it is in (a failed test's cleanup)."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        if self.master >= 0:
            os.close(self.master)
            self.master = -1

    def hang_up(self) -> None:
        os.close(self.master)
        self.master = -1

    def wait(self, timeout: float = 90.0) -> int:
        end = time.monotonic() + timeout
        while self.proc.poll() is None:
            if time.monotonic() > end:
                self.proc.kill()
                raise AssertionError(f"did not exit: {self.text[-2000:]!r}")
            self._read(0.2)
        while self._read(0.05):
            pass
        if self.master >= 0:
            os.close(self.master)
            self.master = -1
        return self.proc.returncode


#: read(2)'s number on x86-64, on arm64 (and riscv), and on 32-bit arm and x86.
_READ_SYSCALLS = frozenset({"0", "63", "3"})


def test_a_host_stopped_for_5_s_sees_no_reset_and_reconfigures_nothing(
    constant_board: PtyBoard,
) -> None:
    # SIGSTOP of the host for 5 s, then SIGCONT: the board streamed on, its
    # frames waited in the pty, the host read them late and called it a reset
    # (tick_backwards, unsolicited_metadata) and sent every cfg again.
    proc = popen_cli("--port", constant_board.path, "--json", "--duration", "40")
    lines: list[str] = []
    assert proc.stdout is not None
    stdout = proc.stdout

    def read() -> None:
        lines.extend(stdout)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 60
        while not any('"new":"streaming"' in line and "host_state" in line for line in lines):
            assert time.monotonic() < end, "never streaming"
            assert proc.poll() is None, "exited before streaming"
            time.sleep(0.1)
        time.sleep(3.0)  # every sensor's cfg answered (they stream by then)
        stopped_at = len(lines)
        proc.send_signal(signal.SIGSTOP)
        time.sleep(5.0)
        proc.send_signal(signal.SIGCONT)
        time.sleep(6.0)
        proc.send_signal(signal.SIGTERM)
        _, err = finish(proc, 60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(10)
    assert proc.returncode == 0, err[-2000:]
    events = [json.loads(line) for line in lines[stopped_at:] if line.startswith("{")]
    kinds = [e["event"] for e in events]
    assert "board_reset" not in kinds, [e for e in events if e["event"] == "board_reset"]
    # until SIGTERM's "closed by host": no state change, no cfg sent again
    changes = [e for e in events if e["event"] in ("sensor_state", "host_state")]
    assert all(e["reason"] == "closed by host" for e in changes), changes
    assert not [e for e in events if e["event"] == "request" and e["what"].startswith("cfg")]
    health = [e for e in events if e["event"] == "health"][-1]
    assert health["resets"] == 0
    assert kinds.count("reading") > 100


def test_sighup_ends_a_run_like_sigterm(constant_board: PtyBoard, tmp_path: Path) -> None:
    # SIGHUP's default killed the run (exit 129) with the last readings printed
    # but not yet in --output, and no final health line. Now it stops the run
    # as SIGTERM does: every printed reading is in the file, health is last.
    out = tmp_path / "readings.jsonl"
    term = Terminal("--port", constant_board.path, "--json", "--output", str(out))
    try:
        # readings printed, some still in the writer's buffer (50 rows a write)
        end = time.monotonic() + 90
        while term.read_until('"event":"reading"').count('"event":"reading"') < 75:
            assert time.monotonic() < end, term.text[-2000:]
            term._read(0.2)
        term.proc.send_signal(signal.SIGHUP)
        code = term.wait()
    finally:
        term.kill()
    assert code == 0, term.text[-2000:]
    printed = [json.loads(line) for line in term.text.splitlines() if line.startswith("{")]
    readings = [p for p in printed if p["event"] == "reading"]
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    rows = [r for r in rows if r.get("event", "reading") == "reading"]
    assert len(readings) >= 75
    assert len(rows) == len(readings)
    assert [(r["sensor"], r["mcu_time_ms"]) for r in rows] == [
        (p["sensor"], p["mcu_time_ms"]) for p in readings
    ]
    # the final health line, after the last reading (then only the link's way down)
    kinds = [p["event"] for p in printed]
    last_health = len(kinds) - 1 - kinds[::-1].index("health")
    assert "reading" not in kinds[last_health:]
    assert "Traceback" not in term.text


def stopped(board: SimulatedBoard) -> list[str]:
    return [str(k) for k, state in board.sensor_states.items() if state.name == "STOPPED"]


#: Each way out of a calibration at a prompt, and the exit status it gives.
WAYS_OUT = {
    "SIGINT": 130,
    "SIGINT twice": 130,
    "SIGTERM": 143,
    "terminal closed": 129,
    "end of input": 1,
}


def test_every_way_out_of_calibrate_sends_stop_calibration() -> None:
    # All five at once, each with its own board and terminal: the waits overlap.
    with contextlib.ExitStack() as stack:
        runs = {}
        for how in WAYS_OUT:
            board = SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())
            pty = stack.enter_context(PtyBoard(board))
            runs[how] = (pty, Terminal("--port", pty.path, "calibrate", "ec"))
            # A failure below must not leave the CLIs running into later tests.
            stack.callback(runs[how][1].kill)
        for how, (pty, term) in runs.items():
            term.read_until("Run this step?")  # after START: the board is calibrating
            assert stopped(pty.board), how  # every sensor but EC (read here: a copy)
            term.wait_until_reading_the_terminal()
            if how == "SIGINT":
                term.proc.send_signal(signal.SIGINT)
            elif how == "SIGINT twice":
                term.proc.send_signal(signal.SIGINT)
                term.read_until("ending the calibration")
                term.proc.send_signal(signal.SIGINT)  # while STOP_CALIBRATION goes out
            elif how == "SIGTERM":
                term.proc.send_signal(signal.SIGTERM)
            elif how == "terminal closed":
                term.hang_up()  # the kernel sends SIGHUP; the CLI's output now fails (EIO)
            else:
                os.write(term.master, b"\x04")  # Ctrl-D: EOF at the prompt
        processed = {}
        for how, (pty, term) in runs.items():
            assert term.wait() == WAYS_OUT[how], (how, term.text[-2000:])
            processed[how] = pty.stats().requests_processed
    for how, (pty, term) in runs.items():
        assert stopped(pty.board) == [], how
        assert processed[how] >= 2, how  # START and STOP at least
        if how != "terminal closed":
            assert "STOP_CALIBRATION sent" in term.text, how
            assert "Traceback" not in term.text, how
            assert "Aborted!" not in term.text, how
    assert "ending the calibration first" in runs["SIGINT twice"][1].text


def test_an_error_during_calibrate_still_sends_stop_and_is_recorded(
    in_process: CliRunner, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from jaiabot_sensors import calibration
    from jaiabot_sensors.capture import decode_call, read_capture
    from jaiabot_sensors.cli import main
    from jaiabot_sensors.messages import CalibrationType

    def broken(*args: object) -> None:
        raise RuntimeError("decoder broke")

    monkeypatch.setattr(calibration, "decode_confirmation", broken)
    capture = tmp_path / "cal.capture"
    board = SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())
    with PtyBoard(board) as pty:
        args = ["--port", pty.path, "calibrate", "ec", "--yes", "--record", str(capture)]
        values = ["--ready", "dry", "--value", "low=12880", "--value", "high=80000"]
        result = in_process.invoke(main, args + values)
    assert result.exit_code == 1, result.output
    assert "calibration failed: decoder broke" in result.output
    assert "STOP_CALIBRATION sent" in result.output
    assert stopped(pty.board) == []
    # --record after the command is honoured: the capture holds both commands
    calls = [decode_call(r.data) for r in read_capture(capture) if r.kind.value == "call"]
    assert calls == [
        ("calibrate", (CalibrationType.Value("START_EC_CALIBRATION"), None)),
        ("calibrate", (CalibrationType.Value("STOP_CALIBRATION"), None)),
    ]


def calibration_requests(board: SimulatedBoard) -> list[tuple[str, float | None]]:
    """The calibration requests the board processed: (CalibrationType name, value)."""
    from jaiabot_sensors.messages import CalibrationType

    return [
        (
            CalibrationType.Name(r.calibration_type),
            r.calibration_value if r.HasField("calibration_value") else None,
        )
        for r in board.requests
        if r.HasField("calibration_type")
    ]


@pytest.mark.parametrize(
    ("args", "key"),
    [
        (["ec", "--value", "low=-5", "--yes"], "low"),
        (["ph", "--value", "low=7", "--value", "mid=4", "--value", "high=4"], "low"),
        (["ph", "--value", "mid=7", "--value", "high=6.5"], "high"),
        (["ec", "--ready", "dry", "--value", "low=80000", "--value", "high=12880"], "high"),
        (["ec", "--ready", "low", "--value", "low=12880", "--value", "high=80000"], "low"),
        # No terminal to confirm at: the atmospheric and zero points would be taken in air.
        (["do", "--yes"], "high"),
        (["ec", "--yes", "--value", "low=12880", "--value", "high=80000"], "dry"),
    ],
)
def test_a_refused_calibration_sends_the_board_nothing(
    in_process: CliRunner, args: list[str], key: str
) -> None:
    board = SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())
    with PtyBoard(board) as pty:
        code, output = run(in_process, "--port", pty.path, "calibrate", *args, "--timeout", "10")
    assert code == 2, output
    assert key in output
    assert "Traceback" not in output
    assert calibration_requests(pty.board) == []  # no START, no CLEAR, no DRY: nothing wiped
    assert set(pty.board.calibration_confirmation.values()) == {0}


_PROMPT = re.compile(r"\]: |Press Enter when ready: ")


def answer_prompts(term: Terminal, answers: int, board: SimulatedBoard) -> list[str]:
    """Press Enter at each of ``answers`` prompts (a value's or a confirmation's);
    the board's calibration requests as each prompt waited."""
    seen: list[str] = []
    done = 0
    for _ in range(answers):
        end = time.monotonic() + 90
        while (match := _PROMPT.search(term.text, done)) is None:
            if time.monotonic() > end or (not term._read(0.2) and term.proc.poll() is not None):
                raise AssertionError(f"no prompt: {term.text[-2000:]!r}")
        done = match.end()
        term.wait_until_reading_the_terminal()
        seen.append(repr(calibration_requests(board)))
        os.write(term.master, b"\n")
    return seen


def test_enter_at_each_prompt_stores_the_datasheet_value_of_each_point(tmp_path: Path) -> None:
    cfg = tmp_path / "k01.toml"
    cfg.write_text("[sensors.ATLAS_SCIENTIFIC__OEM_EC]\nprobe_k = 0.1\n")
    runs = {
        "ph": ["calibrate", "ph", "--yes"],  # mid, low, high: three values
        "ec": ["calibrate", "ec", "--yes", "--config", str(cfg)],  # dry, low, high
        "do": ["calibrate", "do", "--yes"],  # atmospheric, zero: two confirmations
    }
    with contextlib.ExitStack() as stack:
        terms = {}
        for name, args in runs.items():
            board = SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())
            pty = stack.enter_context(PtyBoard(board))
            terms[name] = (pty, Terminal("--port", pty.path, *args))
            stack.callback(terms[name][1].kill)
        waits = {}
        for name, (pty, term) in terms.items():
            waits[name] = answer_prompts(term, 2 if name == "do" else 3, pty.board)
        codes = {name: term.wait() for name, (_, term) in terms.items()}
    for name, (_, term) in terms.items():
        assert codes[name] == 0, (name, term.text[-2000:])
        assert "calibration done" in term.text, name
    sent = {name: calibration_requests(pty.board) for name, (pty, _) in terms.items()}
    assert sent["ph"] == [
        ("START_PH_CALIBRATION", None),
        ("CLEAR_PH_CALIBRATION", None),
        ("CALIBRATE_PH_MID", 7.0),
        ("CALIBRATE_PH_LOW", 4.0),
        ("CALIBRATE_PH_HIGH", 10.0),
        ("STOP_CALIBRATION", None),
    ]
    assert sent["ec"] == [  # a K 0.1 probe (the config): 84 and 1413 µS/cm
        ("START_EC_CALIBRATION", None),
        ("CLEAR_EC_CALIBRATION", None),
        ("CALIBRATE_EC_DRY", 0.0),
        ("CALIBRATE_EC_LOW", 84.0),
        ("CALIBRATE_EC_HIGH", 1413.0),
        ("STOP_CALIBRATION", None),
    ]
    assert sent["do"] == [
        ("START_DO_CALIBRATION", None),
        ("CLEAR_DO_CALIBRATION", None),
        ("CALIBRATE_DO_HIGH", None),
        ("CALIBRATE_DO_LOW", None),
        ("STOP_CALIBRATION", None),
    ]
    # With --yes, each point done by hand still waited: nothing of it had gone
    # out while its prompt waited (the zero point: not taken in air).
    assert "CALIBRATE_DO_HIGH" not in waits["do"][0]
    assert "CALIBRATE_DO_HIGH" in waits["do"][1]
    assert "CALIBRATE_DO_LOW" not in waits["do"][1]
    assert "CALIBRATE_EC_DRY" not in waits["ec"][0]


@pytest.mark.parametrize(
    "command", [["calibrate", "ph", "--value", "mid=7"], ["compensate", "ec_temperature", "20"]]
)
def test_calibrate_and_compensate_name_a_missing_port(
    in_process: CliRunner, tmp_path: Path, command: list[str]
) -> None:
    port = str(tmp_path / "no-such-port")
    started = time.monotonic()
    code, output = run(in_process, "--port", port, *command, "--timeout", "20")
    assert code == 1, output
    assert port in output
    assert "does not exist" in output
    assert "firmware version" not in output
    assert time.monotonic() - started < 10  # refused at once, not after --timeout


def test_compensate_sends_only_its_request_and_waits_a_slot(in_process: CliRunner) -> None:
    from jaiabot_sensors.messages import CompensationType

    ph = CompensationType.Value("SET_PH_TEMPERATURE_COMPENSATION")
    board = SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())
    with PtyBoard(board) as pty:
        started = time.monotonic()
        code, output = run(in_process, "--port", pty.path, "compensate", "ph_temperature", "18.5")
        took = time.monotonic() - started
        # The CLI has closed the port: the board has already taken the request.
        registers = pty.board.compensation
        requests = pty.board.requests
        states = pty.board.sensor_states
    assert code == 0, output
    assert output.rstrip().endswith("sent")
    assert registers == {ph: 1850}
    # The metadata request (for the firmware version), then the compensation: no cfg.
    assert [r.WhichOneof("request_data") or "compensation" for r in requests] == [
        "request_metadata",
        "compensation",
    ]
    assert all(state.name != "REQUESTED" for state in states.values())
    assert took < 6.0, took  # configuring every sensor first took 8-11 s


# --------------------------------------------------------------------------- replay


def readings_by_tick(lines: list[dict[str, object]]) -> dict[tuple[object, object], object]:
    return {(r["sensor"], r["mcu_time_ms"]): r["values"] for r in lines if r["event"] == "reading"}


def test_replay_uses_the_live_runs_settings_and_only_its_own_files(
    constant_board: PtyBoard, tmp_path: Path, in_process: CliRunner
) -> None:
    from jaiabot_sensors.cli import main

    def here(*args: str) -> Result:  # no terminal or signal needed: run it in this process
        return in_process.invoke(main, list(args))

    cfg = tmp_path / "site.toml"
    cfg.write_text(
        "[processing]\nlatitude = 80.0\nlongitude = 10.0\n[science]\nlive_record = true\n"
    )
    cap = tmp_path / "run.capture"
    port = constant_board.path
    live = here(
        "--port", port, "--json", "--duration", "8", "--config", str(cfg), "--record", str(cap)
    )
    assert live.exit_code == 0, live.stderr[-2000:]
    live_lines = [json.loads(line) for line in live.stdout.splitlines()]
    live_values = readings_by_tick(live_lines)
    assert live_values
    # live_record = true: one merged record for each EC reading; the first
    # ones held while the epoch settles (specs/time.md), then one after each.
    events = [line["event"] for line in live_lines]
    science = [i for i, e in enumerate(events) if e == "science"]
    ec = [
        i
        for i, line in enumerate(live_lines)
        if line["event"] == "reading" and line["sensor"] == "ATLAS_SCIENTIFIC__OEM_EC"
    ]
    assert science
    assert [live_lines[i]["mcu_time_ms"] for i in science] == [
        live_lines[i]["mcu_time_ms"] for i in ec
    ]
    held = next(n for n, i in enumerate(science) if events[i - 1] != "science" and n > 0)
    assert 1 < held < len(science)
    assert [i - 1 for i in science[held:]] == ec[held:]

    # Without --config: the capture's own processing settings, the same values.
    proc = here("replay", str(cap), "--json")
    assert proc.exit_code == 0, proc.stderr[-2000:]
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    summary = lines[-1]
    assert summary["event"] == "replay"
    assert summary["ok"] is True
    assert summary["processing_settings"] == "capture"
    replayed = readings_by_tick(lines)
    assert replayed == live_values  # the depth depends on the latitude: 80 N, not 45 N

    # --config after the command, with other processing settings: used, and flagged.
    other = tmp_path / "other.toml"
    other.write_text("[processing]\nlatitude = 0.0\n")
    proc = here("replay", str(cap), "--json", "--config", str(other))
    summary = json.loads(proc.stdout.splitlines()[-1])
    assert summary["processing_settings"] == "config"
    assert any("differ" in note for note in summary["notes"])
    assert "differ from the live run's" in proc.stderr

    # A later run recording to the same path moves this one aside, to the name
    # its own header gives it: replaying run.capture is that later run alone.
    from jaiabot_sensors.capture import read_capture

    with read_capture(cap) as first:
        assert first.meta is not None
        moved = tmp_path / f"run.capture.{first.meta.session}.0"
    again = here("--port", port, "--duration", "2", "--record", str(cap))
    assert again.exit_code == 0, again.output[-2000:]
    proc = here("replay", str(cap), "--json")
    summary = json.loads(proc.stdout.splitlines()[-1])
    assert summary["files"] == [str(cap)]
    assert summary["skipped"] == [str(moved)]
    assert "another session" in proc.stderr

    # The human form: the events as lines, and the verdict in the exit code.
    text = here("replay", str(moved))
    assert text.exit_code == 0, text.stderr[-2000:]
    assert "host_state idle -> discovery" in text.stdout
    assert "reading BLUE_ROBOTICS__BAR30/1 t=" in text.stdout


# --------------------------------------------------------------------------- port errors


@pytest.mark.parametrize(
    ("cause", "mode"),
    [
        ("typo", "--duration"),
        ("directory", "--duration"),
        ("not a tty", "--duration"),
        ("in use", "--duration"),
        ("in use", "--dry-run"),
    ],
)
def test_a_port_that_never_opens_is_named_and_fails_the_run(
    in_process: CliRunner, tmp_path: Path, cause: str, mode: str
) -> None:
    held = None
    master = slave = -1
    if cause == "typo":
        port, expected = str(tmp_path / "ttyUSBX"), "the port does not exist (check the path)"
    elif cause == "directory":
        port, expected = str(tmp_path), "the port is a directory, not a serial device"
    elif cause == "not a tty":
        (tmp_path / "file").write_text("")
        port, expected = str(tmp_path / "file"), "the port is not a serial device (not a tty)"
    else:
        import serial

        master, slave = os.openpty()
        port, expected = os.ttyname(slave), "the port is held by another program"
        held = serial.Serial(port, exclusive=True)  # another instance holds it
    try:
        args = ["--duration", "1.5"] if mode == "--duration" else ["--dry-run", "--timeout", "20"]
        code, output = run(in_process, "--port", port, *args)
    finally:
        if held is not None:
            held.close()
            os.close(master)
            os.close(slave)
    assert code == 1, output[-2000:]
    assert f"never connected: {port}: {expected}" in output
    assert output.count("cannot open the port") == 1  # told once, not per retry
    if mode == "--dry-run":
        assert "did not answer" not in output


# --------------------------------------------------------------------------- every command


def test_simulate_help_lists_its_faults(in_process: CliRunner) -> None:
    code, output = run(in_process, "simulate", "--help")
    assert code == 0
    for option in ("--profile", "--link", "--corrupt", "--unplug-at", "--duration"):
        assert option in output


#: Only a ceiling, should the test not get to signal it: the board must stop on SIGTERM.
SIM_ARGS = ("--duration", "600")


def test_simulate_serves_a_board_on_the_pty_it_prints(tmp_path: Path) -> None:
    import serial
    from test_sim_pty import METADATA, read_messages

    link = tmp_path / "bio-payload"
    sim = subprocess.Popen(
        [sys.executable, "-m", "jaiabot_sensors", "simulate", "--link", str(link), *SIM_ARGS],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=CHILD_ENV,
    )
    try:
        assert sim.stdout is not None
        assert sim.stdout.readline().strip() == str(link)
        with serial.Serial(str(link), 115200, timeout=0.05, exclusive=True) as port:
            port.write(METADATA)
            msgs = read_messages(port, 8, within=10.0)
        assert [m.metadata.sensor for m in msgs] == [2, 3, 4, 5, 6, 6, 7, 8]
    finally:
        sim.send_signal(signal.SIGTERM)  # a clean exit, long before --duration
        _, err = finish(sim, 30)
    assert sim.returncode == 0, err
    assert not link.exists()  # the symlink goes with the board


def test_simulate_absent_hardware_is_what_the_firmware_makes_of_it(tmp_path: Path) -> None:
    # §4.2: a missing TSYS01 goes unannounced, a missing Bar30 fails its init,
    # a missing Atlas chip stops the board before its main loop (a boot loop).
    import serial
    from test_sim_pty import METADATA, read_messages

    absent = {
        "bar30": ("BLUE_ROBOTICS__BAR30", "TSYS01__SENSOR"),
        "do": ("ATLAS_SCIENTIFIC__OEM_DO",),
    }
    sims = {}
    for name, sensors in absent.items():
        link = tmp_path / name
        args = [a for sensor in sensors for a in ("--absent", sensor)]
        sims[name] = (link, popen_cli("simulate", "--link", str(link), *args, *SIM_ARGS))
    got = {}
    try:
        for link, sim in sims.values():
            assert sim.stdout is not None
            assert sim.stdout.readline().strip() == str(link)
        for name, (link, _) in sims.items():
            with serial.Serial(str(link), 115200, timeout=0.05, exclusive=True) as port:
                port.write(METADATA)
                got[name] = read_messages(port, 7, within=4.0)
    finally:
        for _, sim in sims.values():
            sim.send_signal(signal.SIGTERM)
        errs = [finish(sim, 30)[1] for _, sim in sims.values()]
    assert [sim.returncode for _, sim in sims.values()] == [0, 0], errs
    announced = {(m.metadata.sensor, m.metadata.init_failed) for m in got["bar30"]}
    assert (Sensor.Value("BLUE_ROBOTICS__BAR30"), True) in announced
    assert Sensor.Value("TSYS01__SENSOR") not in {m.metadata.sensor for m in got["bar30"]}
    assert len(got["bar30"]) == 7  # EC, pH, DO, Bar30, C-FLUOR x2, AML
    assert got["do"] == []  # 4 s: the other board answered in about 1


def test_compensate_sends_the_register_value(tmp_path: Path) -> None:
    from jaiabot_sensors.capture import decode_call, read_capture
    from jaiabot_sensors.messages import CompensationType

    capture = tmp_path / "comp.capture"
    board = SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())
    with PtyBoard(board) as pty:
        proc = cli(
            "compensate", "ec_temperature", "21.5", "--port", pty.path, "--record", str(capture)
        )
        ec = CompensationType.Value("SET_EC_TEMPERATURE_COMPENSATION")
        end = time.monotonic() + 10  # the board takes a request a second (§4.4)
        while ec not in pty.board.compensation and time.monotonic() < end:
            time.sleep(0.05)
        registers = pty.board.compensation
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "SET_EC_TEMPERATURE_COMPENSATION 21.5 " in proc.stdout
    assert proc.stdout.rstrip().endswith("sent")
    assert registers[ec] == 2150  # value x 100 in the chip's register (§4.8)
    calls = [decode_call(r.data) for r in read_capture(capture) if r.kind.value == "call"]
    assert calls == [("compensate", (ec, 21.5))]  # --record is honoured


def test_calibrate_help_lists_each_chips_steps_keys_and_defaults(in_process: CliRunner) -> None:
    code, output = run(in_process, "calibrate", "--help")
    assert code == 0, output
    text = " ".join(output.split())
    for expected in (
        "ec, K 1.0 probe (probe_k = 1.0): start clear optional dry by hand: Enter at the "
        "terminal, or --ready dry low=VALUE µS/cm, default 12880 high=VALUE µS/cm, default 80000",
        "ec, K 0.1 probe (probe_k = 0.1): start clear optional dry",
        "low=VALUE µS/cm, default 84 high=VALUE µS/cm, default 1413 stop",
        "do: start clear optional high atmospheric point; by hand",
        "low zero point; by hand: Enter at the terminal, or --ready low; optional stop",
        "ph: start clear optional mid=VALUE pH, default 7 low=VALUE pH, default 4; optional "
        "high=VALUE pH, default 10; optional stop",
    ):
        assert expected in text, expected


def test_a_bad_value_step_lists_the_valid_ones(in_process: CliRunner) -> None:
    code, output = run(in_process, "--port", "/dev/null", "calibrate", "ec", "--value", "mid=7")
    assert code == 2
    assert "steps taking a value: low, high" in output


def test_the_human_dry_run_report() -> None:
    # Without and with -v at once (each on its own simulated board): the waits overlap.
    runs = [
        subprocess.Popen(
            [sys.executable, "-m", "jaiabot_sensors", "--dry-run", "--timeout", "40", *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=CHILD_ENV,
        )
        for extra in ([], ["-v"])
    ]
    (out, err), (verbose, _) = (finish(p, 120) for p in runs)
    assert runs[0].returncode == 0, out + err[-2000:]
    lines = out.splitlines()
    # just the report: its events need -v
    assert lines[0].startswith("jaiabot-sensors dry run against simulated board (p3) on /dev/pts/")
    assert lines[1].startswith("  board answered:    yes (payload_board_version 5)")
    assert re.fullmatch(r"  all streaming in:  \d+\.\d s", lines[2])
    assert re.fullmatch(r"  frames good:       \d+", lines[3])
    assert lines[4] == "  framing errors:    none"
    assert lines[5] == "  board resets:      0"
    assert lines[6] == "  expected rates:    P3 main loop (see jaiabot_sensors.dryrun)"
    header = ["sensor", "inst", "state", "asked", "expected", "achieved", "samples", "check"]
    assert lines[7].split() == header
    rows = lines[8:-1]
    assert len(rows) == 8  # every announced sensor, the second fluorometer too
    for row in rows:
        assert re.match(r"  [A-Z_0-9]+ +[12] +\w+ +10 ", row), row
    assert sum(" ok (" in row for row in rows) == 8
    ec = next(row for row in rows if row.startswith("  ATLAS_SCIENTIFIC__OEM_EC "))
    assert re.search(r" 10 +\d+\.\d-\d+\.\d +9\.\d\d +\d+  ok \(streaming\)$", ec), ec
    aml = next(row for row in rows if row.startswith("  AML__SENSOR "))
    assert aml.endswith("ok (announced, no data)"), aml
    assert lines[-1] == (
        "PASS: 6 sensor(s) streaming at what the board can deliver; 1 announced, no data"
    )
    assert "host_state idle -> discovery" in verbose
    assert "host_state idle -> discovery" not in out


COMPENSATE_PH = ("compensate", "ph_temperature", "20", "--timeout", "60")


def test_ctrl_c_while_the_command_loads_exits_130_quietly() -> None:
    """A Ctrl-C in the first second, while numpy/gsw/protobuf still load (issue 9.7)."""
    # The child signals itself when the CLI's imports reach numpy (an import
    # hook, not a timer: a timer thread starved on a loaded machine let the
    # command finish first), so the Ctrl-C lands inside the loading.
    code = (
        "import os, signal, sys, jaiabot_sensors._entry as e\n"
        "class Hook:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'numpy':\n"
        "            os.kill(os.getpid(), signal.SIGINT)\n"
        "        return None\n"
        "sys.meta_path.insert(0, Hook())\n"
        "sys.argv = ['jaiabot-sensors', '--version']\n"
        "e.main()\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    err = proc.stderr
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "interrupted while starting" in err


def test_the_package_loads_its_public_names_lazily() -> None:
    code = (
        "import sys, jaiabot_sensors as j; heavy = {'numpy', 'gsw', 'jaiabot_sensors.runtime'};"
        "print(sorted(heavy & set(sys.modules)));"
        "print(all(getattr(j, n) is not None for n in j.__all__))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.splitlines() == ["[]", "True"]


def test_ctrl_c_once_the_command_runs_exits_130_quietly() -> None:
    master, slave = os.openpty()  # a port nobody answers on
    tty = os.ttyname(slave)
    try:
        proc = popen_cli("--port", tty, *COMPENSATE_PH)
        fd_dir = Path(f"/proc/{proc.pid}/fd")
        end = time.monotonic() + 60
        while time.monotonic() < end:  # until the link has the port open: past the imports
            with contextlib.suppress(OSError):
                if any(os.path.realpath(fd) == tty for fd in fd_dir.iterdir()):
                    break
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = finish(proc, 90)  # a ceiling: a loaded machine is slow
    finally:
        os.close(master)
        os.close(slave)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "Aborted!" not in err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_ask_a_command_to_stop_and_the_handlers_come_back(
    signum: signal.Signals,
) -> None:

    before = signal.getsignal(signum)
    with stop_signals() as stop:
        assert not stop.requested
        signal.raise_signal(signum)
        assert stop.requested
        assert stop.signum == signum
    assert signal.getsignal(signum) is before


def test_the_stop_handler_calls_nothing_that_could_wait_for_a_lock() -> None:
    # The handler runs in the main thread between two bytecodes, maybe while
    # that thread holds a lock; ``threading.Event.set`` there waited for the
    # Event's lock, held by the same thread inside ``Event.wait``: forever
    # (a `simulate` that ignored SIGTERM in CI). The handler may call nothing.

    calls: list[str] = []

    def trace(frame: Any, event: str, arg: Any) -> None:
        if event == "call":
            calls.append(frame.f_code.co_qualname)

    with stop_signals():
        handler = signal.getsignal(signal.SIGTERM)
        assert callable(handler)
        sys.settrace(trace)
        try:
            handler(signal.SIGTERM, None)
        finally:
            sys.settrace(None)
    assert calls == ["stop_signals.<locals>.handler"]


def test_the_calibration_handler_once_quiet_writes_no_python_stream() -> None:
    # Once STOP_CALIBRATION goes out a signal is only noted, with one line on
    # stderr; written through sys.stderr it could be a reentrant write into
    # the stream the main thread is in the middle of (a RuntimeError there).
    from jaiabot_sensors import cli as cli_module

    calls: list[str] = []

    def trace(frame: Any, event: str, arg: Any) -> None:
        if event == "call":
            calls.append(frame.f_code.co_qualname)

    read, write = os.pipe()
    saved = os.dup(2)
    with cli_module._CalibrationSignals() as signals:
        signals.quiet()
        handler = signal.getsignal(signal.SIGTERM)
        assert callable(handler)
        os.dup2(write, 2)
        sys.settrace(trace)
        try:
            handler(signal.SIGTERM, None)
        finally:
            sys.settrace(None)
            os.dup2(saved, 2)
            os.close(saved)
            os.close(write)
    with os.fdopen(read, "rb") as pipe:
        assert pipe.read() == b"(ending the calibration first: sending STOP_CALIBRATION)\n"
    assert signals.caught == [signal.SIGTERM]
    assert calls == ["_CalibrationSignals._handler", "_say_from_handler"]


@pytest.mark.parametrize("suffix", [".jsonl", ".csv"])
def test_the_seq_runs_on_through_an_output_file_deleted_under_the_run(
    tmp_path: Path, suffix: str
) -> None:
    # A log rotator (or a person) removes the --output file: the writer makes
    # it again, and the session's series goes on in it (specs/json.md §9).
    from jaiabot_sensors.cli import _Printer
    from jaiabot_sensors.fleet.identity import Session
    from jaiabot_sensors.output import ReadingWriter
    from jaiabot_sensors.processing import Reading
    from jaiabot_sensors.settings import SensorKey

    ec = SensorKey.parse("ATLAS_SCIENTIFIC__OEM_EC")
    path = tmp_path / f"readings{suffix}"
    writer = ReadingWriter(path, flush_every=1)
    out = io.StringIO()
    printer = _Printer(True, out, writer=writer, session=Session(9, "65f0a1b2c3d4e5f6"))

    def seqs() -> list[int]:
        if suffix == ".csv":
            with path.open(newline="") as f:
                return [int(row["seq"]) for row in csv.DictReader(f)]
        return [json.loads(line)["seq"] for line in path.read_text().splitlines()]

    for tick in range(5):
        printer.emit(Reading(key=ec, mcu_time_ms=tick, host_time=0.0))
    assert seqs() == [1, 2, 3, 4, 5]
    path.unlink()
    for tick in range(5, 9):
        printer.emit(Reading(key=ec, mcu_time_ms=tick, host_time=0.0))
    writer.close()
    assert seqs() == [6, 7, 8, 9]
    printer.flush()
    printed = [json.loads(line) for line in out.getvalue().splitlines()]
    assert [(o["bot"], o["seq"]) for o in printed] == [(9, n) for n in range(1, 10)]
