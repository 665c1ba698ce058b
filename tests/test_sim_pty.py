"""The simulated board on a real pty (jaiabot_sensors.sim.pty), opened with pyserial.

The boards here are created "powered on" 0.9 s ago, so that their first
request slot (1 s after boot, §4.4 #2) comes at once.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import serial

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.messages import Sensor, SensorData, SensorRequest
from jaiabot_sensors.sim import PtyBoard, SimConfig, SimulatedBoard
from jaiabot_sensors.wire import (
    Frame,
    FrameDecoder,
    MessageError,
    decode_sensor_data,
    encode_request,
)

pytestmark = pytest.mark.pty

EC = Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC")
AML = Sensor.Value("AML__SENSOR")
METADATA = encode_request(SensorRequest(time=1, request_metadata=True))


def _cfg_ec() -> bytes:
    req = SensorRequest(time=2)
    req.cfg.sensor = EC  # type: ignore[assignment]
    req.cfg.sample_freq = 10.0
    return encode_request(req)


def booted_board() -> SimulatedBoard:
    return SimulatedBoard(now=time.monotonic() - 0.9)


def open_port(path: str | Path) -> serial.Serial:
    return serial.Serial(str(path), 115200, timeout=0.05, exclusive=True)


def read_messages(port: serial.Serial, count: int, within: float = 3.0) -> list[SensorData]:
    decoder = FrameDecoder()
    out: list[SensorData] = []
    end = time.monotonic() + within
    while len(out) < count and time.monotonic() < end:
        for item in decoder.feed(port.read(512)):
            assert isinstance(item, Frame), item
            msg = decode_sensor_data(item.payload)
            assert not isinstance(msg, MessageError), msg
            out.append(msg)
    return out


def wait_for(condition: Callable[[], bool], within: float = 3.0) -> None:
    end = time.monotonic() + within
    while not condition() and time.monotonic() < end:
        time.sleep(0.01)
    assert condition(), "timed out"


def test_pyserial_gets_the_metadata_burst(tmp_path: Path) -> None:
    with PtyBoard(booted_board(), symlink=tmp_path / "bio-payload") as pty:
        assert pty.path.startswith("/dev/pts/")
        assert (tmp_path / "bio-payload").resolve() == Path(pty.path)
        with open_port(tmp_path / "bio-payload") as port:
            port.write(METADATA)
            msgs = read_messages(port, 8)
        assert [m.metadata.sensor for m in msgs] == [2, 3, 4, 5, 6, 6, 7, 8]
        assert pty.stats().requests_processed == 1
    assert not (tmp_path / "bio-payload").exists()  # removed at stop


def test_p2_board_without_aml_over_the_pty_announces_it_and_sends_only_the_text_and_ec() -> None:
    """§4.11/§4.12 through PtyBoard: a P2 board without an AML probe announces it,
    prints its SENSOR lines on START_EC, and streams the EC at 1 Hz, nothing for the AML."""
    fitted = tuple(k for k in SimConfig(profile="p2").fitted if k.sensor != AML)
    board = SimulatedBoard(SimConfig(profile="p2", sensors=fitted), now=time.monotonic() - 0.9)
    start = SensorRequest(time=3)
    start.calibration_type = 1  # type: ignore[assignment]  # START_EC_CALIBRATION
    with PtyBoard(board) as pty, open_port(pty.path) as port:
        port.write(encode_request(start))
        raw = bytearray()
        end = time.monotonic() + 5.0
        while time.monotonic() < end and raw.count(b"\x00") < 9:  # burst of 7 + 2 EC
            raw += port.read(512)
    text = b"".join(f"SENSOR: {i}\r\n".encode() for i in range(7))
    assert raw.startswith(text)
    msgs = []
    for item in FrameDecoder().feed(bytes(raw[len(text) :])):
        assert isinstance(item, Frame), item
        msg = decode_sensor_data(item.payload)
        assert not isinstance(msg, MessageError), msg
        msgs.append(msg)
    announced = [m.metadata.sensor for m in msgs if m.WhichOneof("data") == "metadata"]
    assert announced == [1, 2, 3, 4, 5, 6, 7]  # NONE first, the AML too
    assert {m.WhichOneof("data") for m in msgs} == {"metadata", "oem_ec"}
    assert SensorKey(AML) not in fitted


def test_unplug_fails_the_host_then_the_symlink_works_again(tmp_path: Path) -> None:
    link = tmp_path / "bio-payload"
    with PtyBoard(booted_board(), symlink=link) as pty:
        port = open_port(link)
        port.write(_cfg_ec())
        assert read_messages(port, 3)
        pty.unplug(0.3)
        # pyserial raises SerialException or a bare OSError (specs/libraries.md §3).
        with pytest.raises(OSError):  # noqa: PT011, PT012 - the failing read is in the loop
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                port.read(512)
        port.close()
        wait_for(lambda: pty.plugged and link.exists())
        assert link.resolve() == Path(pty.path)
        with open_port(link) as port:
            port.write(METADATA)
            msgs = read_messages(port, 8)
        # The board powered up afresh: its tick restarted and the cfg is gone.
        assert len(msgs) == 8
        assert all(m.WhichOneof("data") == "metadata" for m in msgs)
        assert msgs[0].time < 1100
        assert pty.stats().resets == 1


def test_reset_and_silence_are_forwarded(tmp_path: Path) -> None:
    with PtyBoard(booted_board()) as pty, open_port(pty.path) as port:
        port.write(_cfg_ec())
        assert read_messages(port, 3)
        pty.silence(0.4)
        time.sleep(0.05)
        port.reset_input_buffer()
        assert read_messages(port, 1, within=0.3) == []
        assert len(read_messages(port, 3, within=1.0)) == 3  # streaming resumes
        pty.reset()
        time.sleep(0.05)
        port.reset_input_buffer()
        assert read_messages(port, 1, within=0.4) == []  # a reset board only answers
        assert pty.stats().resets == 1
        assert pty.stats().frames_silenced > 0


class _Broken(SimulatedBoard):
    def receive_data(self, data: bytes, now: float) -> None:
        raise RuntimeError("boom")


def test_an_exception_in_the_thread_reaches_stop() -> None:
    pty = PtyBoard(_Broken(now=time.monotonic()))
    pty.start()
    with open_port(pty.path) as port:
        port.write(b"x")
        wait_for(lambda: pty.error is not None)
    assert isinstance(pty.error, RuntimeError)
    with pytest.raises(RuntimeError, match="ended"):
        pty.reset()
    with pytest.raises(RuntimeError, match="boom"):
        pty.stop()


def test_idle_board_costs_no_cpu() -> None:
    with PtyBoard(SimulatedBoard(now=time.monotonic())) as pty, open_port(pty.path):
        before = resource.getrusage(resource.RUSAGE_SELF)
        time.sleep(0.5)
        after = resource.getrusage(resource.RUSAGE_SELF)
    used = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert used < 0.05


_SIMULATE = (sys.executable, "-m", "jaiabot_sensors", "simulate")


def test_simulate_no_aml_announces_the_aml_and_never_sends_for_it() -> None:
    """``jaiabot-sensors simulate --no-aml`` (§4.12 "AML"): the AML is in every burst,
    its cfg is taken, and nothing ever comes for it; the EC still streams."""
    aml_cfg = SensorRequest(time=4)
    aml_cfg.cfg.sensor = AML  # type: ignore[assignment]
    aml_cfg.cfg.sample_freq = 10.0
    with subprocess.Popen(
        [*_SIMULATE, "--no-aml", "--duration", "30"], stdout=subprocess.PIPE, text=True
    ) as proc:
        try:
            assert proc.stdout is not None
            path = proc.stdout.readline().strip()
            with open_port(path) as port:
                for data in (METADATA, encode_request(aml_cfg), _cfg_ec()):
                    port.write(data)
                    time.sleep(1.1)
                msgs = read_messages(port, 30, within=10.0)
        finally:
            proc.terminate()
    kinds = [m.WhichOneof("data") for m in msgs]
    announced = [int(m.metadata.sensor) for m in msgs if m.WhichOneof("data") == "metadata"]
    assert announced.count(AML) == 1
    assert "oem_ec" in kinds
    assert "aml" not in kinds


def test_simulate_refuses_an_absent_sensor_the_profile_does_not_have() -> None:
    proc = subprocess.run(
        [*_SIMULATE, "--profile", "p2", "--absent", "TSYS01__SENSOR", "--duration", "0"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert "TSYS01__SENSOR/1 is not on a P2 board" in proc.stderr
