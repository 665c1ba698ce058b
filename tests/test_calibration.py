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


# --------------------------------------------------------------------------- defaults, plan


def test_every_default_is_the_datasheet_value_of_its_own_point() -> None:
    from jaiabot_sensors.calibration import CalibrationSettings, procedure

    def defaults(proc: object) -> dict[str, float]:
        steps = proc.steps  # type: ignore[attr-defined]
        return {s.name: s.value.default for s in steps if s.value is not None}

    assert defaults(PH) == {"mid": 7.0, "low": 4.0, "high": 10.0}
    assert defaults(procedure("ec")) == {"low": 12_880.0, "high": 80_000.0}
    k01 = procedure("ec", CalibrationSettings(ec_probe_k=0.1))
    assert defaults(k01) == {"low": 84.0, "high": 1_413.0}
    assert [s.name for s in k01.steps] == [s.name for s in EC.steps]  # dry first, then low, high
    # DO: atmospheric, then zero (CALIBRATE_DO_HIGH writes the atmospheric point, §4.8).
    assert [(s.name, DO.points[s.confirms]) for s in DO.steps if s.confirms is not None] == [
        ("high", "atmospheric"),
        ("low", "zero"),
    ]
    for proc in (PH, EC, k01):
        for step in proc.steps:
            if step.value is not None:  # each default is accepted at its own step
                assert validate_value(step, step.value.default) == step.value.default
    with pytest.raises(ValueError, match="ec_probe_k"):
        CalibrationSettings(ec_probe_k=10.0)


@pytest.mark.parametrize(
    ("name", "values", "key"),
    [
        ("ec", {"low": -5.0}, "low"),
        ("ec", {"low": 0.0}, "low"),
        ("ec", {"low": 80_000.0, "high": 12_880.0}, "high"),
        ("ec", {"low": 12_880.0, "high": 12_880.0}, "high"),
        ("ph", {"low": 7.0, "mid": 4.0, "high": 4.0}, "low"),
        ("ph", {"mid": 7.0, "high": 6.5}, "high"),
        ("ph", {"mid": 6.0, "low": 6.0}, "mid"),  # each alone in its window, not in order
        ("ph", {"mid": math.nan}, "mid"),
        ("do", {"high": 1.0}, "high"),
        ("ph", {"dry": 1.0}, "dry"),
    ],
)
def test_values_and_their_order_are_refused_naming_the_key(
    name: str, values: dict[str, float], key: str
) -> None:
    from jaiabot_sensors.calibration import ValueRefused, check_values, plan_calibration

    proc = PROCEDURES[name]
    with pytest.raises(ValueRefused) as err:
        check_values(proc, values)
    assert err.value.key == key
    with pytest.raises(ValueRefused):
        plan_calibration(proc, values, interactive=True, run_optional=True)


def test_check_values_accepts_a_rising_order_of_any_subset() -> None:
    from jaiabot_sensors.calibration import check_values

    assert check_values(PH, {"high": 10.0, "mid": 7.0, "low": 4.0}) == {
        "high": 10.0,
        "mid": 7.0,
        "low": 4.0,
    }
    assert check_values(PH, {"low": 4.01, "high": 9.18}) == {"low": 4.01, "high": 9.18}
    assert check_values(EC, {"high": 80_000}) == {"high": 80_000.0}


def test_a_step_done_by_hand_waits_for_the_technician_even_with_yes() -> None:
    from jaiabot_sensors.calibration import InputNeeded, plan_calibration

    plan = {p.step.name: p for p in plan_calibration(DO, {}, interactive=True, run_optional=True)}
    assert (plan["high"].run, plan["high"].confirm) == ("yes", True)
    assert (plan["low"].run, plan["low"].confirm) == ("yes", True)  # the zero point: in solution
    assert not plan["start"].confirm
    assert not plan["clear"].confirm
    # No terminal: the atmospheric and the zero point are not taken back to back in air.
    with pytest.raises(InputNeeded) as err:
        plan_calibration(DO, {}, interactive=False, run_optional=True)
    assert [s.name for s in err.value.steps] == ["high", "low"]
    with pytest.raises(InputNeeded) as err:
        plan_calibration(DO, {}, interactive=False, run_optional=False)
    assert [s.name for s in err.value.steps] == ["high"]  # the optional zero is skipped
    ready = plan_calibration(DO, {}, {"high", "low"}, interactive=False, run_optional=False)
    assert [(p.step.name, p.run, p.confirm) for p in ready][2:4] == [
        ("high", "yes", False),
        ("low", "yes", False),  # marked ready: it runs, optional or not
    ]
    # pH: a value given in advance is the technician's word; the others are asked.
    ph = {
        p.step.name: p
        for p in plan_calibration(PH, {"mid": 7.0}, interactive=True, run_optional=False)
    }
    assert (ph["mid"].value, ph["mid"].ask_value) == (7.0, False)
    assert (ph["low"].run, ph["low"].ask_value) == ("ask", True)
    with pytest.raises(InputNeeded) as err:
        plan_calibration(PH, {}, interactive=False, run_optional=True)
    assert [s.name for s in err.value.steps] == ["mid", "low", "high"]
    with pytest.raises(InputNeeded) as err:
        plan_calibration(EC, {"low": 12_880, "high": 80_000}, interactive=False, run_optional=True)
    assert [s.name for s in err.value.steps] == ["dry"]


def test_ready_names_only_a_step_done_by_hand_without_a_value() -> None:
    from jaiabot_sensors.calibration import ValueRefused, plan_calibration

    for name in ("low", "start", "nope"):
        with pytest.raises(ValueRefused) as err:
            plan_calibration(EC, {}, {name}, interactive=True, run_optional=True)
        assert err.value.key == name


def test_compensation_settings_configure_nothing() -> None:
    from jaiabot_sensors.calibration import compensation_settings
    from jaiabot_sensors.settings import (
        AML,
        SECOND_FLUOROMETER,
        EngineSettings,
        SensorKey,
        SensorSettings,
    )

    bar30 = SensorKey(Sensor.Value("BLUE_ROBOTICS__BAR30"))
    base = EngineSettings(sensors={bar30: SensorSettings(sample_rate=5)})
    s = compensation_settings(base)
    for key in (bar30, AML, SECOND_FLUOROMETER, SensorKey(Sensor.Value("TSYS01__SENSOR"))):
        assert not s.for_sensor(key).enabled
    assert (s.discovery_retries, s.metadata_refresh_interval) == (0, 0.0)
    assert s.min_send_interval == base.min_send_interval
