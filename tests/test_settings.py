"""Settings: validation, and that every fluorometer cfg fits one frame to the board."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaiabot_sensors.engine.record import SensorRecord
from jaiabot_sensors.engine.scheduler import cfg_request
from jaiabot_sensors.events import SensorInfo
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.settings import (
    SECOND_FLUOROMETER,
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
    SensorSettings,
)
from jaiabot_sensors.wire import MAX_REQUEST_FRAME, encode_request

_FINITE = st.floats(min_value=-9.999e29, max_value=9.999e29)


@given(
    offset=_FINITE,
    coefficient=_FINITE,
    serial=st.integers(min_value=-(2**31), max_value=2**31 - 1),
    rate=st.integers(min_value=1, max_value=100),
)
def test_any_fluorometer_cfg_fits_a_frame_under_128_bytes(
    offset: float, coefficient: float, serial: int, rate: int
) -> None:
    coeffs = FluorometerCoefficients(offset, coefficient, serial)
    info = SensorInfo(SECOND_FLUOROMETER, None, False, None)
    sensor = SensorRecord(
        SECOND_FLUOROMETER, SensorSettings(sample_rate=rate, fluorometer=coeffs), info
    )
    req = cfg_request(sensor)
    req.time = 2**64 - 1  # the longest varint
    assert len(encode_request(req)) <= MAX_REQUEST_FRAME
    # ten significant digits survive the board's atof
    for (_, text), value in zip(coeffs.cfg_pairs()[:2], (offset, coefficient), strict=True):
        assert float(text) == pytest.approx(value, rel=1e-9, abs=0.0)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), 1e30, -1e31])
def test_absurd_fluorometer_coefficients_are_refused(value: float) -> None:
    with pytest.raises(ValueError, match="coefficient"):
        FluorometerCoefficients(coefficient=value)


@pytest.mark.parametrize("rate", [0, 101, 2.5, True])
def test_sample_rate_must_be_an_integer_hz_from_1_to_100(rate: object) -> None:
    with pytest.raises((ValueError, TypeError)):
        SensorSettings(sample_rate=rate)  # type: ignore[arg-type]


def test_pacing_below_one_second_is_refused() -> None:
    with pytest.raises(ValueError, match="1 s"):
        EngineSettings(min_send_interval=0.5)


def test_second_fluorometer_is_off_unless_listed() -> None:
    assert not EngineSettings().for_sensor(SECOND_FLUOROMETER).enabled
    other = EngineSettings(sensors={SensorKey(2): SensorSettings(sample_rate=5)})
    assert not other.for_sensor(SECOND_FLUOROMETER).enabled
    on = EngineSettings(sensors={SECOND_FLUOROMETER: SensorSettings()})
    assert on.for_sensor(SECOND_FLUOROMETER).enabled


def test_period_is_the_boards_integer_division() -> None:
    assert SensorSettings(sample_rate=3).period_ms == 333
    assert SensorSettings(sample_rate=7).period_ms == 142


def test_stale_timeout_follows_the_period_the_board_runs() -> None:
    ten_hz = SensorSettings(sample_rate=10)
    assert ten_hz.stale_timeout() == 1.0  # five 100 ms periods is below the 1 s floor
    assert ten_hz.stale_timeout(1000) == 5.0  # a calibration target at 1 Hz
    assert SensorSettings(sample_rate=1).stale_timeout() == 5.0


def test_a_key_names_its_sensor_and_an_unknown_one_by_value() -> None:
    assert SensorKey(Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC")).name == "ATLAS_SCIENTIFIC__OEM_EC"
    assert str(SensorKey(Sensor.Value("TURNER__C_FLUOR"), 2)) == "TURNER__C_FLUOR/2"
    assert SensorKey(Sensor.Value("NONE")).name == "NONE"
    # A value this schema lacks (a newer board's sensor type).
    assert SensorKey(99, 1).name == "UNKNOWN_99"
    assert str(SensorKey(99, 3)) == "UNKNOWN_99/3"
