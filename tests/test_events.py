"""events.py: the JSON form of every event (specs/json.md) and the typed commands."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from jaiabot_sensors.events import (
    BoardReset,
    CalibrationCommand,
    CfgCommand,
    CommandSent,
    CompensationCommand,
    FrameRejected,
    HostState,
    HostStateChanged,
    McuCommandSent,
    MetadataRequest,
    ResetCause,
    Sample,
    SensorAnnounced,
    SensorInfo,
    SensorState,
    SensorStateChanged,
    StopCalibration,
    UnknownSensor,
    command_of,
)
from jaiabot_sensors.jsonform import JSON_VERSION, dumps
from jaiabot_sensors.messages import (
    CalibrationType,
    CompensationType,
    Configuration,
    Sensor,
    SensorData,
    SensorRequest,
)
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.wire import (
    FrameError,
    FrameErrorKind,
    MessageError,
    MessageErrorKind,
    encode_sensor_data,
)

EC = SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC"))
INFO = SensorInfo(EC, 5, False, 3)
SPECS = Path(__file__).resolve().parents[1] / "specs" / "json.md"

EVENTS: list[Any] = [
    HostStateChanged(1.5, HostState.IDLE, HostState.DISCOVERY, "port opened"),
    SensorStateChanged(2.0, EC, None, SensorState.ANNOUNCED, "announced"),
    SensorAnnounced(2.0, INFO, False, 1234),
    UnknownSensor(2.5, 42, "announced"),
    Sample(3.0, EC, 1300, SensorData(time=1300), INFO),
    FrameRejected(3.5, FrameError(FrameErrorKind.CRC_MISMATCH, 12, b"")),
    FrameRejected(3.5, MessageError(MessageErrorKind.DECODE, "bad")),
    BoardReset(4.0, ResetCause.TICK_BACKWARDS, 5000, 10),
    CommandSent(4.5, "request_metadata", 9, MetadataRequest()),
]


@pytest.mark.parametrize("event", EVENTS, ids=lambda e: type(e).__name__)
def test_every_event_has_a_versioned_json_form_documented_in_the_specs(event: Any) -> None:
    data = event.to_json()
    assert data["v"] == JSON_VERSION
    assert data["t"] == event.now
    headings = re.findall(r"^### 3\.\d+ (\w+)$", SPECS.read_text(encoding="utf-8"), re.M)
    assert data["event"] in headings


def test_the_json_lines_keep_the_bytes_they_had_with_the_version_key_added() -> None:
    assert dumps(EVENTS[0].to_json()) == (
        '{"event":"host_state","v":2,"t":1.5,"old":"idle","new":"discovery","reason":"port opened"}'
    )
    assert FrameRejected(0.0, FrameError(FrameErrorKind.COBS, 7, b"")).to_json()["detail"] == (
        "7 bytes"
    )
    assert EVENTS[6].to_json()["detail"] == "bad"
    assert dumps({"x": float("nan"), "y": [float("inf")]}) == '{"x":null,"y":[null]}'


def test_each_request_is_its_typed_command() -> None:
    start = CalibrationType.Value("START_EC_CALIBRATION")
    low = CalibrationType.Value("CALIBRATE_EC_LOW")
    comp = CompensationType.Value("SET_PH_TEMPERATURE_COMPENSATION")
    assert command_of(SensorRequest(request_metadata=True)) == MetadataRequest()
    assert command_of(SensorRequest(calibration_type="START_EC_CALIBRATION")) == CalibrationCommand(
        start, None
    )
    low_req = SensorRequest(calibration_type="CALIBRATE_EC_LOW", calibration_value=12880.0)
    assert command_of(low_req) == CalibrationCommand(low, 12880.0)
    assert command_of(low_req).name == "CALIBRATE_EC_LOW"  # type: ignore[union-attr]
    stop = SensorRequest(calibration_type="STOP_CALIBRATION")
    assert command_of(stop) == StopCalibration()
    assert command_of(
        SensorRequest(compensation_type="SET_PH_TEMPERATURE_COMPENSATION", compensation_value=18.5)
    ) == (CompensationCommand(comp, 18.5))
    boot = command_of(SensorRequest(mcu_command="ENTER_BOOTLOADER_MODE"))
    assert isinstance(boot, McuCommandSent)
    assert boot.name == "ENTER_BOOTLOADER_MODE"
    cfg = SensorRequest()
    cfg.cfg.CopyFrom(Configuration(sensor="TURNER__C_FLUOR", sample_freq=5.0))
    assert command_of(cfg) == CfgCommand(SensorKey(Sensor.Value("TURNER__C_FLUOR"), 1), 5.0)
    cfg.cfg.instance = 2  # type: ignore[assignment]
    assert command_of(cfg).key.instance == 2  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="asks nothing"):
        command_of(SensorRequest())


def test_every_key_of_the_health_line_is_documented() -> None:
    from jaiabot_sensors.engine import Engine
    from jaiabot_sensors.runtime import SensorLink

    engine = Engine()
    engine.connection_made(0.0)
    announce = SensorData(time=5)
    announce.metadata.sensor = EC.sensor  # type: ignore[assignment]
    announce.metadata.calibration.SetInParent()
    announce.metadata.payload_board_version = 5
    engine.receive_data(encode_sensor_data(announce), 0.1)
    link = SensorLink("/dev/null-not-opened")
    line = {**link.health().to_json(), **engine.health(0.2).to_json()}
    section = SPECS.read_text(encoding="utf-8").split("## 6. health", 1)[1].split("\n## 7.", 1)[0]
    documented = set(re.findall(r"`(\w+)`", section))
    assert set(line) - {"event", "v"} <= documented, set(line) - documented
    sensor = engine.health(0.2).sensors[0].to_json()
    assert set(sensor) <= documented, set(sensor) - documented
