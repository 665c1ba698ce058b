"""Calibration and compensation procedures: data, validation, requests, confirmation."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaiabot_sensors import wire
from jaiabot_sensors.calibration import (
    CALIBRATION_FIRMWARE_VERSIONS,
    COMPENSATIONS,
    PROCEDURES,
    CalibrationError,
    calibration_request,
    check_firmware,
    compensation_request,
    decode_confirmation,
    step_confirmed,
    validate_compensation,
    validate_value,
)
from jaiabot_sensors.messages import CalibrationType, CompensationType, Sensor, SensorRequest

EC, DO, PH = PROCEDURES["ec"], PROCEDURES["do"], PROCEDURES["ph"]


def test_procedures_use_numbering_c() -> None:
    # §1.1, numbering C (firmware 4 and 5): STOP = 15, START_DO = 6, START_PH = 10.
    numbers = {s.name: s.calibration_type for s in EC.steps}
    assert numbers == {"start": 1, "clear": 5, "dry": 2, "low": 3, "high": 4, "stop": 15}
    assert [(s.name, s.calibration_type) for s in DO.steps] == [
        ("start", 6),
        ("clear", 9),
        ("high", 8),
        ("low", 7),
        ("stop", 15),
    ]
    assert [(s.name, s.calibration_type) for s in PH.steps] == [
        ("start", 10),
        ("clear", 14),
        ("mid", 12),
        ("low", 11),
        ("high", 13),
        ("stop", 15),
    ]
    for proc in PROCEDURES.values():
        assert proc.steps[0].type_name.startswith("START_")
        assert proc.steps[-1].type_name == "STOP_CALIBRATION"
        assert proc.sensor in Sensor.values()
        for step in proc.steps:
            # The step names the CalibrationType it sends (DO high/low keep the
            # enum's names, whatever the chip calls them).
            if step.name not in ("start", "stop"):
                assert step.name.upper() in step.type_name
            assert step.prompt


def test_ec_procedure_order_and_values() -> None:
    assert [s.name for s in EC.steps] == ["start", "clear", "dry", "low", "high", "stop"]
    assert EC.step("clear").optional
    low = EC.step("low")
    assert low.value is not None
    assert low.value.unit == "µS/cm"
    assert low.value.scale == 100  # §4.8: value x 100 as uint32
    assert EC.step("dry").value is None
    assert EC.step("dry").fixed_value == 0.0
    with pytest.raises(KeyError):
        EC.step("mid")


def test_ph_mid_point_comes_first() -> None:
    names = [s.name for s in PH.steps]
    assert names.index("mid") < names.index("low") < names.index("high")
    mid = PH.step("mid")
    assert mid.value is not None
    assert (mid.value.unit, mid.value.scale) == ("pH", 1000)


def test_request_for_a_step_with_a_value() -> None:
    req = calibration_request(EC.step("low"), 12880.0, time_us=1_700_000_000_000_000)
    assert (req.time, req.calibration_type, req.calibration_value) == (
        1_700_000_000_000_000,
        CalibrationType.Value("CALIBRATE_EC_LOW"),
        12880.0,
    )
    assert not req.HasField("compensation_type")
    assert req.WhichOneof("request_data") is None
    assert len(wire.encode_request(req)) <= wire.MAX_REQUEST_FRAME


def test_request_without_a_value() -> None:
    req = calibration_request(EC.step("start"), time_us=1)
    assert req.calibration_type == 1
    assert not req.HasField("calibration_value")
    # §2.5: {time=1, calibration_type=1} on the wire.
    assert wire.encode_request(req, avoid_zero_crc_lsb=False).hex() == "0a0801a80101f799d6b600"
    dry = calibration_request(EC.step("dry"), time_us=1)
    assert dry.HasField("calibration_value")
    assert dry.calibration_value == 0.0


@pytest.mark.parametrize(
    ("step", "value", "match"),
    [
        (EC.step("low"), None, "needs a value in µS/cm"),
        (EC.step("low"), -5.0, "within"),
        (EC.step("low"), 0.0, "within"),
        (EC.step("low"), math.nan, "within"),
        (EC.step("high"), math.inf, "within"),
        (EC.step("high"), 1e9, "within"),
        (EC.step("dry"), 0.0, "takes no value"),
        (DO.step("high"), 1.0, "takes no value"),
        (PH.step("mid"), 14.5, "within"),
        (PH.step("mid"), True, "a number"),
        (EC.step("stop"), 3.0, "takes no value"),
    ],
)
def test_bad_values_are_refused(step: object, value: object, match: str) -> None:
    with pytest.raises(CalibrationError, match=match):
        calibration_request(step, value, time_us=0)  # type: ignore[arg-type]


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_any_float_is_validated_or_refused(value: float) -> None:
    for proc in PROCEDURES.values():
        for step in proc.steps:
            try:
                sent = validate_value(step, value)
            except CalibrationError:
                continue
            assert sent is not None
            assert step.value is not None
            assert math.isfinite(sent)
            assert 0 <= round(sent * step.value.scale) < 2**32  # fits the register


def test_firmware_gate() -> None:
    assert frozenset({4, 5}) == CALIBRATION_FIRMWARE_VERSIONS
    for version in (4, 5):
        check_firmware(version)
    with pytest.raises(CalibrationError, match="unknown"):
        check_firmware(None)
    for version in (0, 3, 6):
        with pytest.raises(CalibrationError, match=f"version {version}"):
            check_firmware(version)


def test_compensations_cover_every_type() -> None:
    assert {c.compensation_type for c in COMPENSATIONS.values()} == set(CompensationType.values())
    assert COMPENSATIONS["do_salinity"].unit == "µS/cm"
    assert COMPENSATIONS["do_pressure"].unit == "kPa"
    for c in COMPENSATIONS.values():
        assert c.sensor in Sensor.values()
        assert c.type_name.startswith("SET_")


def test_compensation_request() -> None:
    c = COMPENSATIONS["ph_temperature"]
    req = compensation_request(c, 18.5, time_us=42)
    assert (req.time, req.compensation_type, req.compensation_value) == (42, 5, 18.5)
    assert not req.HasField("calibration_type")
    assert isinstance(req, SensorRequest)


@pytest.mark.parametrize("value", [-0.01, -5.0, math.nan, math.inf, 5e7])
def test_compensation_values_the_board_cannot_take(value: float) -> None:
    # The board casts value x 100 to an unsigned 32-bit register (§4.8).
    with pytest.raises(CalibrationError):
        validate_compensation(COMPENSATIONS["ec_temperature"], value)


def test_compensation_zero_is_fine() -> None:
    assert validate_compensation(COMPENSATIONS["do_salinity"], 0) == 0.0


def test_decode_confirmation() -> None:
    c = decode_confirmation(EC, 0b1101)
    assert (c.points, c.unknown_bits, c.calibrated) == (("dry", "low", "high"), 0, True)
    assert decode_confirmation(PH, 0b111).points == ("low", "mid", "high")
    assert decode_confirmation(DO, 1).points == ("atmospheric",)
    empty = decode_confirmation(DO, 0)
    assert (empty.points, empty.calibrated) == ((), False)
    assert decode_confirmation(DO, 0b100).unknown_bits == 0b100


def test_step_confirmed() -> None:
    assert step_confirmed(EC.step("dry"), 0b0001) is True
    assert step_confirmed(EC.step("low"), 0b0001) is False
    assert step_confirmed(EC.step("high"), 0b1101) is True
    assert step_confirmed(PH.step("mid"), 0b010) is True
    assert step_confirmed(DO.step("low"), 0b01) is False
    assert step_confirmed(EC.step("clear"), 0) is True
    assert step_confirmed(EC.step("clear"), 1) is False
    assert step_confirmed(EC.step("start"), 5) is None
    assert step_confirmed(EC.step("stop"), 5) is None
    assert step_confirmed(EC.step("low"), None) is None
