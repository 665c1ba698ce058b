"""The dry run's judgement: every verdict on constructed health snapshots, and end to end."""

from __future__ import annotations

import dataclasses
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from jaiabot_sensors.dryrun import _judge, format_report, rate_bounds, run_dry
from jaiabot_sensors.engine import EngineHealth, SensorHealth
from jaiabot_sensors.events import HostState, SensorState
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.runtime import SensorLink
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.sim import PtyBoard, SimConfig, SimulatedBoard

EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
BAR30 = SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30"))
PH = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH"))
DO = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO"))
FLUOR1 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 1)
FLUOR2 = SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2)
AML = SensorKey(Sensor.Value("AML__SENSOR"))
TSYS01 = SensorKey(Sensor.Value("TSYS01__SENSOR"))

P2_KEYS = [EC, BAR30, PH, DO, FLUOR1]
P3_KEYS = [EC, BAR30, PH, DO, FLUOR1, TSYS01]


def sensor(key: SensorKey, **changes: Any) -> SensorHealth:
    """A healthy P2 stream: 10 Hz asked, 7.35 Hz delivered (§4.11)."""
    base = SensorHealth(
        key=key,
        state=SensorState.STREAMING,
        enabled=True,
        configured_rate=10.0,
        expected_rate=10.0,
        achieved_rate=7.35,
        last_sample_age=0.05,
        samples=300,
        samples_lost=0,
        cfgs_sent=1,
        init_failed=False,
        firmware_version=4,
        calibration_confirmation=None,
        required=True,
        longest_gap=0.169,
    )
    return dataclasses.replace(base, **changes)


def health(sensors: list[SensorHealth], **changes: Any) -> EngineHealth:
    base = EngineHealth(
        now=100.0,
        host_state=HostState.STREAMING,
        state_age=5.0,
        connected=True,
        board_version=4,
        frames_ok=2000,
        frames_recovered=0,
        frame_errors={"crc": 0, "cobs": 0},
        message_errors={"decode": 0},
        bytes_in=60_000,
        bytes_dropped=0,
        last_frame_age=0.01,
        resets=0,
        connections=1,
        requests_sent=7,
        commands_queued=0,
        unannounced_samples=0,
        disabled_samples=0,
        unknown_sensors=0,
        sensors=tuple(sensors),
    )
    return dataclasses.replace(base, **changes)


def healthy_p2(**changes: Any) -> list[SensorHealth]:
    return [sensor(k, **changes) for k in P2_KEYS]


def judge(h: EngineHealth) -> Any:
    return _judge(h, 9.0, 14.0)


def check_of(report: Any, key: SensorKey) -> Any:
    (c,) = [c for c in report.sensors if (c.sensor, c.instance) == (key.name, key.instance)]
    return c


# ----------------------------------------------------------------------------- the rate model


def test_rate_model_bounds_what_each_firmware_was_measured_to_deliver() -> None:
    p2 = [(k.sensor, 10.0) for k in P2_KEYS]
    b = rate_bounds(4, 10.0, p2)
    # the firmware's own code: 7.3-7.9 Hz (125-169 ms cycles, §4.11)
    assert b.low <= 1000 / 169 * 1.0 + 0.2
    assert b.low < 7.3
    assert 7.9 < b.high <= 10.0
    assert b.firmware == "P2"
    p3 = [(k.sensor, 10.0) for k in P3_KEYS]
    b3 = rate_bounds(5, 10.0, p3)
    assert b3.low < 9.8  # §4.12
    assert b3.high == pytest.approx(10.0)
    # more sensors, slower P2 loop; the asked rate bounds everything
    assert rate_bounds(4, 10.0, [*p2, (AML.sensor, 10.0)]).high < b.high
    assert rate_bounds(4, 1.0, [(k.sensor, 1.0) for k in P2_KEYS]).high == pytest.approx(1.0)
    # an unknown firmware is judged by the slowest known loop
    assert rate_bounds(None, 10.0, p3) == rate_bounds(4, 10.0, p3)
    assert rate_bounds(99, 10.0, p3).firmware == "P2"


def test_rate_model_uses_the_period_the_board_computes() -> None:
    # 3 Hz -> 333 ms (§4.3): a single stream may reach 1000/333 Hz, not 3.
    b = rate_bounds(5, 3.0, [(EC.sensor, 3.0)])
    assert b.high == pytest.approx(1000 / 333)


# ----------------------------------------------------------------------------- verdicts


def test_pass_a_healthy_p2_board_below_the_asked_rate() -> None:
    report = judge(health(healthy_p2()))
    assert report.passed, report.reason
    for c in report.sensors:
        assert c.expected_low is not None
        assert c.expected_low < 7.35 < c.expected_high
        assert c.passed


def test_pass_a_healthy_p3_board() -> None:
    sensors = [sensor(k, achieved_rate=9.85, firmware_version=5) for k in P3_KEYS]
    assert judge(health(sensors, board_version=5)).passed


def test_fail_the_board_never_answered() -> None:
    report = judge(health([], host_state=HostState.DISCOVERY, frames_ok=0))
    assert not report.passed
    assert not report.board_answered
    assert "did not answer" in report.reason


def test_fail_a_required_sensor_failed_or_not_streaming() -> None:
    for state, failed, why in [
        (SensorState.FAILED, True, "init_failed"),
        (SensorState.FAILED, False, "not streaming (failed)"),
        (SensorState.CONFIGURING, False, "not streaming (configuring)"),
        (SensorState.STALE, False, "not streaming (stale)"),
    ]:
        sensors = healthy_p2()
        sensors[1] = sensor(BAR30, state=state, init_failed=failed, achieved_rate=None)
        report = judge(health(sensors, host_state=HostState.CONFIGURING))
        assert not report.passed, state
        assert "BLUE_ROBOTICS__BAR30/1" in report.reason
        assert why in check_of(report, BAR30).reason


def test_fail_rate_too_low() -> None:
    # 2 Hz when 10 Hz was asked fails, on either firmware.
    for version in (4, 5):
        sensors = healthy_p2(firmware_version=version)
        sensors[0] = sensor(EC, achieved_rate=2.0)
        report = judge(health(sensors, board_version=version))
        assert not report.passed
        assert "rate too low" in check_of(report, EC).reason
    # Just below the floor less the margin fails, just above passes.
    floor = rate_bounds(4, 10.0, [(k.sensor, 10.0) for k in P2_KEYS]).low
    for rate, ok in ((floor * 0.89, False), (floor * 0.91, True)):
        sensors = healthy_p2()
        sensors[0] = sensor(EC, achieved_rate=rate)
        assert judge(health(sensors)).passed is ok, rate


def test_fail_unsteady_stream() -> None:
    sensors = healthy_p2()
    sensors[2] = sensor(PH, longest_gap=1.5)  # a stall of ten P2 cycles
    report = judge(health(sensors))
    assert not report.passed
    assert "unsteady" in check_of(report, PH).reason
    sensors[2] = sensor(PH, longest_gap=0.34)  # one lost frame: two cycles
    assert judge(health(sensors)).passed


def test_fail_no_rate_measured() -> None:
    sensors = healthy_p2()
    sensors[3] = sensor(DO, achieved_rate=None, samples=1)
    report = judge(health(sensors))
    assert not report.passed
    assert check_of(report, DO).reason == "no rate measured"


def test_fail_framing_error_rate_too_high() -> None:
    report = judge(health(healthy_p2(), frame_errors={"crc": 21, "cobs": 0}))
    assert not report.passed
    assert "21 framing errors" in report.reason
    assert judge(health(healthy_p2(), frame_errors={"crc": 20, "cobs": 0})).passed
    # empty frames (a 0x00 between frames) are no errors
    assert judge(health(healthy_p2(), frame_errors={"empty": 500})).passed


def test_fail_unknown_fields() -> None:
    report = judge(health(healthy_p2(), unknown_fields={"19": 40}))
    assert not report.passed
    assert "19 (40)" in report.reason
    assert report.unknown_fields == {"19": 40}


def test_optional_sensor_that_never_sent_passes_as_announced_no_data() -> None:
    aml = sensor(AML, state=SensorState.SILENT, required=False, samples=0, achieved_rate=None)
    report = judge(health([*healthy_p2(), aml]))
    assert report.passed, report.reason
    assert check_of(report, AML).reason == "announced, no data"
    assert "1 announced, no data" in report.reason
    # A required one that never sent fails.
    aml = sensor(AML, state=SensorState.FAILED, samples=0, achieved_rate=None)
    assert not judge(health([*healthy_p2(), aml])).passed
    # An optional one that streamed and then stopped is judged like any other.
    aml = sensor(AML, state=SensorState.STALE, required=False, achieved_rate=None)
    assert not judge(health([*healthy_p2(), aml])).passed


def test_disabled_sensor_passes_and_its_stream_counts_as_board_load() -> None:
    fl2 = sensor(FLUOR2, state=SensorState.DISABLED, enabled=False, achieved_rate=None)
    report = judge(health([*healthy_p2(), fl2]))
    assert report.passed
    assert check_of(report, FLUOR2).reason == "disabled in settings"
    # the board streams it (after STOP_CALIBRATION): the model expects less of the rest
    without = check_of(judge(health(healthy_p2())), EC).expected_high
    assert check_of(report, EC).expected_high < without


# ----------------------------------------------------------------------------- the report


def test_report_text_and_json_show_asked_expected_achieved_and_the_oddities() -> None:
    aml = sensor(AML, state=SensorState.SILENT, required=False, samples=0, achieved_rate=None)
    h = health(
        [*healthy_p2(), aml],
        none_announcements=14,
        unknown_fields={"oem_ec.9": 3},
        disabled_samples=9,
        calibrations_ended=1,
    )
    report = judge(h)
    text = format_report(report, "/dev/ttyUSB0")
    assert text.startswith("jaiabot-sensors dry run against /dev/ttyUSB0\n")
    header = next(line for line in text.splitlines() if "sensor" in line and "check" in line)
    assert header.split()[3:6] == ["asked", "expected", "achieved"]
    ec = next(line for line in text.splitlines() if "ATLAS_SCIENTIFIC__OEM_EC" in line)
    assert ec.split()[3:6] == ["10", "5.8-8.3", "7.35"]
    assert "announced, no data" in next(line for line in text.splitlines() if "AML" in line)
    assert "unknown fields:    oem_ec.9 x3" in text
    assert "expected rates:    P2 main loop" in text
    assert "announced 14x" in text
    assert "left calibrating" in text
    assert "9 (counted, not published)" in text
    assert text.endswith(f"FAIL: {report.reason}\n")
    doc = report.to_json()
    json.dumps(doc)
    assert doc["unknown_fields"] == {"oem_ec.9": 3}
    assert doc["none_announcements"] == 14
    (ec_json,) = [s for s in doc["sensors"] if s["sensor"] == EC.name]
    assert ec_json["configured_rate"] == 10.0
    assert ec_json["expected_rate"] == [
        pytest.approx(5.774, abs=0.01),
        pytest.approx(8.252, abs=0.01),
    ]
    assert ec_json["achieved_rate"] == 7.35


# ----------------------------------------------------------------------------- end to end


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "jaiabot_sensors", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def test_end_to_end_pass_human_report_against_the_simulated_board() -> None:
    proc = _cli("--dry-run", "--timeout", "40")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    # (the event lines before the report are not judged here)
    first = next(i for i, line in enumerate(lines) if line.startswith("jaiabot-sensors dry run"))
    lines = lines[first:]
    assert lines[0].startswith("jaiabot-sensors dry run against simulated board")
    assert lines[-1].startswith("PASS: ")
    ec = next(line for line in lines if "ATLAS_SCIENTIFIC__OEM_EC" in line)
    assert ec.rstrip().endswith("ok (streaming)")


def test_end_to_end_fail_a_port_where_nothing_answers() -> None:
    master, slave = os.openpty()
    try:
        proc = _cli("--port", os.ttyname(slave), "--dry-run", "--json", "--timeout", "3")
    finally:
        os.close(slave)
        os.close(master)
    assert proc.returncode != 0
    last = json.loads(proc.stdout.strip().splitlines()[-1])
    assert last["event"] == "dry_run"
    assert last["passed"] is False
    assert last["board_answered"] is False


def _prompted(seen: bytes) -> bool:
    return b"Run this step?" in seen or b"when ready" in seen


@pytest.mark.pty
def test_dry_run_passes_after_a_calibration_killed_at_its_prompt(tmp_path: Path) -> None:
    # `calibrate ec` killed with SIGKILL at a prompt leaves the board
    # calibrating: every sensor but EC STOPPED (issue 9.1). The next run ends
    # the calibration itself and streams every sensor.
    board = SimulatedBoard(SimConfig(profile="p3"), now=time.monotonic())
    with PtyBoard(board, symlink=tmp_path / "bio-payload") as pty:
        command = ["--port", str(pty.symlink), "calibrate", "ec"]
        # At a terminal, as a user runs it: with no terminal calibrate refuses
        # to take a hand step unconfirmed, before it sends anything.
        master, slave = os.openpty()
        with subprocess.Popen(
            [sys.executable, "-m", "jaiabot_sensors", *command],
            stdin=slave,
            stdout=slave,
            stderr=slave,  # all three on the terminal, as a user has them
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        ) as proc:
            os.close(slave)
            seen = b""
            deadline = time.monotonic() + 60
            try:
                # The first prompt after START: the board is calibrating.
                while not _prompted(seen) and time.monotonic() < deadline:
                    if not select.select([master], [], [], 0.5)[0]:
                        continue
                    try:
                        chunk = os.read(master, 4096)
                    except OSError:  # EIO: the child closed the terminal
                        break
                    if not chunk:
                        break
                    seen += chunk
            finally:
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=10)
                os.close(master)
        assert _prompted(seen), seen.decode(errors="replace")
        with SensorLink(str(pty.symlink)) as link:
            report = run_dry(link, timeout=60)
    assert report.passed, format_report(report, "pty")
    assert report.calibrations_ended == 1
    streaming = {(s.sensor, s.instance) for s in report.sensors if s.state == "streaming"}
    assert {(k.name, k.instance) for k in [*P3_KEYS, AML]} <= streaming


@pytest.mark.pty
def test_dry_run_passes_for_a_p3_board_without_an_aml(tmp_path: Path) -> None:
    # P3 always announces the AML; with no probe nothing is sent (§4.12).
    config = SimConfig(profile="p3", disconnected=frozenset({AML}))
    with (
        PtyBoard(SimulatedBoard(config, now=time.monotonic()), symlink=tmp_path / "bp") as pty,
        SensorLink(str(pty.symlink)) as link,
    ):
        report = run_dry(link, timeout=40)
    assert report.passed, format_report(report, "pty")
    aml = check_of(report, AML)
    assert aml.reason == "announced, no data"
    assert aml.samples == 0
    assert aml.state == "silent"


# ------------------------------------------------------------------ issue 8: the whole check
# against the faithful simulator (§4.11, §4.12), over real ptys, as a technician runs it.


def _json_report(stdout: str) -> dict[str, Any]:
    report: dict[str, Any] = json.loads(stdout.strip().splitlines()[-1])
    assert report["event"] == "dry_run"
    return report


@pytest.mark.pty
def test_builtin_dry_run_passes_on_both_firmwares_at_the_rates_they_deliver() -> None:
    # The two runs at once: each owns its simulated board and pty.
    procs = {
        profile: subprocess.Popen(
            [sys.executable, "-m", "jaiabot_sensors", "--dry-run", "--json", "--profile", profile],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for profile in ("p2", "p3")
    }
    out = {profile: proc.communicate(timeout=120) for profile, proc in procs.items()}
    for profile, proc in procs.items():
        assert proc.returncode == 0, out[profile]
    p2 = {(s["sensor"], s["instance"]): s for s in _json_report(out["p2"][0])["sensors"]}
    streaming = {k: s for k, s in p2.items() if s["state"] == "streaming"}
    # Five sensors asked for 10 Hz on P2's main loop: ≈ 7.3–7.9 Hz each (§4.11).
    assert {k[0] for k in streaming} == {Sensor.Name(k.sensor) for k in P2_KEYS}
    for s in streaming.values():
        assert s["configured_rate"] == 10
        assert 7.2 <= s["achieved_rate"] <= 8.0, s
        low, high = s["expected_rate"]
        assert low <= s["achieved_rate"] <= high, s
        assert s["passed"]
    assert p2[("AML__SENSOR", 1)]["reason"] == "announced, no data"
    p3 = _json_report(out["p3"][0])
    assert p3["board_version"] == 5
    for s in p3["sensors"]:
        if s["state"] == "streaming":
            assert 9.5 <= s["achieved_rate"] <= 10.05, s  # ≈ 9.8–9.9 Hz (§4.12)


@pytest.mark.pty
def test_dry_run_passes_on_a_board_after_a_completed_calibration(tmp_path: Path) -> None:
    # After `calibrate ec` (rc 0) every burst also announces NONE, and STOP
    # set every rate to 10 Hz (§4.11): a second dry run on the same board passes.
    board = SimulatedBoard(SimConfig(profile="p2"), now=time.monotonic())
    with PtyBoard(board, symlink=tmp_path / "bio-payload") as pty:
        calibration = _cli(
            "--port", str(pty.symlink), "calibrate", "ec", "--yes",
            "--value", "low=12880", "--value", "high=80000", "--ready", "dry",
        )  # fmt: skip
        assert calibration.returncode == 0, calibration.stdout + calibration.stderr[-2000:]
        dry = _cli("--port", str(pty.symlink), "--dry-run", "--json")
        assert pty.board.calibration_confirmation[EC.sensor] != 0
    assert dry.returncode == 0, dry.stdout[-3000:] + dry.stderr[-2000:]
    report = _json_report(dry.stdout)
    assert report["passed"]
    assert report["none_announcements"] > 0  # the board announced NONE; the host ignored it
    assert all(s["sensor"] != "NONE" for s in report["sensors"])


@pytest.mark.pty
def test_dry_run_fails_a_sensor_that_really_under_delivers(tmp_path: Path) -> None:
    # The AML probe prints 2 lines a second; the board sends AML only when a
    # line came in (§4.7): asked 10 Hz, it streams 2 Hz. Steady, but far below
    # what the firmware could deliver: the check fails it and only it.
    config = SimConfig(profile="p3", aml_line_rate=2.0)
    with PtyBoard(SimulatedBoard(config, now=time.monotonic()), symlink=tmp_path / "bp") as pty:
        proc = _cli("--port", str(pty.symlink), "--dry-run", "--json")
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-2000:]
    report = _json_report(proc.stdout)
    assert not report["passed"]
    failing = [s for s in report["sensors"] if not s["passed"]]
    assert [(s["sensor"], s["instance"]) for s in failing] == [("AML__SENSOR", 1)]
    (aml,) = failing
    assert aml["achieved_rate"] == pytest.approx(2.0, abs=0.3)
    assert aml["achieved_rate"] < aml["expected_rate"][0]
    assert "AML__SENSOR/1" in report["reason"]
