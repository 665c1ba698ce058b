"""What the simulated sensors read: plausible, slowly varying, seeded.

The water is one shared environment (temperature, salinity, pressure, a
fluorescence signal) that drifts slowly as a sum of long sinusoids with seeded
phases; each sensor reads it through its own scaling and a little seeded noise,
quantised the way the board's registers and ADC quantise it (§4.7). The
environment runs on simulation time, not board time: a board reset does not
change the sea, only the Bar30 zero (§1.5: pressure is relative to the first
reading after boot).

With ``constant=True`` every reading is :data:`CONSTANT_VALUES`, exactly, for
end-to-end checks of derived values (salinity, specific conductance, ...).

Nothing here does I/O or reads a clock; the same seed and the same sequence
of calls give the same readings.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from types import MappingProxyType

from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.settings import SensorKey

__all__ = ["CONSTANT_VALUES", "PAYLOAD_FIELD", "Environment", "rtd_voltage"]

_EC = Sensor.Value("ATLAS_SCIENTIFIC__OEM_EC")
_BAR30 = Sensor.Value("BLUE_ROBOTICS__BAR30")
_PH = Sensor.Value("ATLAS_SCIENTIFIC__OEM_PH")
_DO = Sensor.Value("ATLAS_SCIENTIFIC__OEM_DO")
_C_FLUOR = Sensor.Value("TURNER__C_FLUOR")
_AML = Sensor.Value("AML__SENSOR")
_TSYS01 = Sensor.Value("TSYS01__SENSOR")

#: The ``SensorData`` oneof field that carries each sensor's samples (§1.1).
PAYLOAD_FIELD: Mapping[int, str] = MappingProxyType(
    {
        _EC: "oem_ec",
        _BAR30: "bar30",
        _PH: "oem_ph",
        _DO: "oem_do",
        _C_FLUOR: "c_fluor",
        _AML: "aml",
        _TSYS01: "tsys01",
    }
)

# PT1000 (IEC 60751 Callendar-Van Dusen, T >= 0 °C) under a 10 kΩ resistor at
# 3.3 V, the pH and DO temperature inputs (§4.1; the divider's orientation is
# not documented, the RTD is taken as the lower leg).
_RTD_R0 = 1000.0
_RTD_A = 3.9083e-3
_RTD_B = -5.775e-7
_DIVIDER_R = 10_000.0
_VREF = 3.3


def rtd_voltage(temperature: float) -> float:
    """The divider voltage the board's ADC sees for a PT1000 at ``temperature`` °C."""
    r = _RTD_R0 * (1.0 + _RTD_A * temperature + _RTD_B * temperature * temperature)
    return _VREF * r / (r + _DIVIDER_R)


# The C-FLUOR input: 12-bit ADC, V = raw * 3.3 / 4096, scaled by 5 / 3.3 to the
# probe's 0-5 V range (§4.1), so the voltage the board reports is raw * 5 / 4096.
_ADC_FULL_SCALE = 4096
_CFLUOR_VOLTS_PER_COUNT = 5.0 / _ADC_FULL_SCALE
#: The board's ADC scans at 10 Hz (TIM6 trigger, §4.1): C-FLUOR values only change every 100 ms.
_ADC_PERIOD_MS = 100

_T = 18.0
#: µS/cm at 18 °C; PSS-78 (gsw.SP_from_C(45.0, 18.0, 0.0)) gives 34.23, the chip's salinity.
_C = 45000.0
_S = 34.23
#: Atlas OEM EC default TDS conversion factor.
_TDS_FACTOR = 0.54

#: Every sample's content with ``SimConfig(constant_values=True)``, by payload field.
#: C-FLUOR's ``concentration`` is ``(concentration_voltage - offset) * coefficient``
#: with the coefficients of the last cfg (both 0 until a cfg sets them, §4.11).
CONSTANT_VALUES: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "oem_ec": MappingProxyType(
            {"conductivity_raw": _C, "total_dissolved_solids": _C * _TDS_FACTOR, "salinity": _S}
        ),
        "oem_ph": MappingProxyType(
            {"ph_raw": 8.1, "temperature": _T, "temperature_voltage": rtd_voltage(_T)}
        ),
        "oem_do": MappingProxyType(
            {"do_raw": 7.5, "temperature": _T, "temperature_voltage": rtd_voltage(_T)}
        ),
        "bar30": MappingProxyType({"pressure": 0.0, "temperature": _T}),
        # 1024 ADC counts: exactly representable, so no quantisation surprise.
        "c_fluor": MappingProxyType({"concentration_voltage": 1024 * _CFLUOR_VOLTS_PER_COUNT}),
        # The AML CT prints mS/cm.
        "aml": MappingProxyType({"conductivity": _C / 1000.0, "temperature": _T}),
        "tsys01": MappingProxyType({"temperature": _T}),
    }
)


class _Drift:
    """A smooth, seeded, zero-mean wander: a sum of three long sinusoids."""

    __slots__ = ("_terms",)

    def __init__(self, rng: random.Random, amplitude: float, shortest_period: float) -> None:
        self._terms = tuple(
            (
                amplitude * rng.uniform(0.3, 1.0) / 3.0,
                2.0 * math.pi / (shortest_period * rng.uniform(1.0, 8.0)),
                rng.uniform(0.0, 2.0 * math.pi),
            )
            for _ in range(3)
        )

    def __call__(self, t: float) -> float:
        return sum(a * math.sin(w * t + phi) for a, w, phi in self._terms)


class Environment:
    """The sea the simulated sensors sit in, and how each of them reads it."""

    __slots__ = (
        "_adc_hold",
        "_constant",
        "_fluor",
        "_noise",
        "_oxygen",
        "_ph",
        "_pressure",
        "_salinity",
        "_temperature",
    )

    def __init__(self, seed: int, *, constant: bool = False) -> None:
        shape = random.Random(f"jaiabot-sim-environment-{seed}")
        self._noise = random.Random(f"jaiabot-sim-noise-{seed}")
        self._constant = constant
        self._temperature = _Drift(shape, 0.6, 120.0)
        self._salinity = _Drift(shape, 0.15, 200.0)
        self._ph = _Drift(shape, 0.03, 150.0)
        self._oxygen = _Drift(shape, 0.2, 180.0)
        # A few mbar: waves and a slowly changing depth near the surface.
        self._pressure = _Drift(shape, 4.0, 20.0)
        self._fluor = (_Drift(shape, 0.3, 90.0), _Drift(shape, 0.3, 90.0))
        #: C-FLUOR sample-and-hold per instance: (board boot id, ADC slot, counts).
        self._adc_hold: dict[int, tuple[int, int, int]] = {}

    def _gauss(self, sigma: float) -> float:
        return self._noise.gauss(0.0, sigma)

    def water_temperature(self, t: float) -> float:
        return _T + self._temperature(t)

    def bar30_absolute(self, t: float) -> float:
        """Absolute pressure in mbar, as the MS5837 measures it (one reading)."""
        if self._constant:
            return 1013.25
        return 1013.25 + self._pressure(t) + self._gauss(0.05)

    def read(
        self,
        key: SensorKey,
        t: float,
        *,
        connected: bool,
        bar30_zero: float,
        boot_id: int,
        ms_since_boot: int,
    ) -> dict[str, float]:
        """One sample's fields for ``key`` at simulation time ``t`` (seconds).

        ``connected`` False is an input with nothing on it: C-FLUOR then reads
        a floating input near 0 V (the board cannot tell, §6.2 #20).
        Returns the payload's double fields, by field name; ``c_fluor`` gives
        only the voltage (the board applies the coefficients) and ``aml`` not
        its ``sensor`` enum (always CONDUCTIVITY, set by the board).
        """
        field = PAYLOAD_FIELD[key.sensor]
        if key.sensor == _C_FLUOR:
            volts = self._fluor_volts(key, t, connected, boot_id, ms_since_boot)
            return {"concentration_voltage": volts}
        if self._constant:
            return dict(CONSTANT_VALUES[field])
        temp = self.water_temperature(t)
        if key.sensor == _EC:
            salinity = _S + self._salinity(t)
            cond = _C * (1.0 + 0.021 * (temp - _T)) * (salinity / _S) + self._gauss(5.0)
            return {
                # 32-bit registers in hundredths (§4.7).
                "conductivity_raw": round(cond, 2),
                "total_dissolved_solids": round(cond * _TDS_FACTOR, 2),
                "salinity": round(salinity + self._gauss(0.005), 2),
            }
        if key.sensor == _PH:
            t_probe = temp + 0.05 + self._gauss(0.01)
            return {
                "ph_raw": round(8.1 + self._ph(t) + self._gauss(0.002), 3),  # thousandths
                "temperature": t_probe,
                "temperature_voltage": rtd_voltage(t_probe),
            }
        if key.sensor == _DO:
            t_probe = temp - 0.05 + self._gauss(0.01)
            return {
                "do_raw": round(7.5 + self._oxygen(t) + self._gauss(0.01), 2),  # hundredths
                "temperature": t_probe,
                "temperature_voltage": rtd_voltage(t_probe),
            }
        if key.sensor == _BAR30:
            return {
                "pressure": self.bar30_absolute(t) - bar30_zero,
                "temperature": temp + 0.1 + self._gauss(0.01),
            }
        if key.sensor == _AML:
            salinity = _S + self._salinity(t)
            cond = _C * (1.0 + 0.021 * (temp - _T)) * (salinity / _S) / 1000.0
            return {
                "conductivity": round(cond + self._gauss(0.002), 3),
                "temperature": round(temp + self._gauss(0.002), 3),
            }
        if key.sensor == _TSYS01:
            return {"temperature": temp + self._gauss(0.003)}
        raise ValueError(f"no value model for sensor {key}")  # pragma: no cover

    def _fluor_volts(
        self, key: SensorKey, t: float, connected: bool, boot_id: int, ms_since_boot: int
    ) -> float:
        if not connected:
            return 0.0
        if self._constant:
            return CONSTANT_VALUES["c_fluor"]["concentration_voltage"]
        # Sample and hold: one ADC conversion per 100 ms scan (§4.7).
        slot = ms_since_boot // _ADC_PERIOD_MS
        held = self._adc_hold.get(key.instance)
        if held is not None and held[0] == boot_id and held[1] == slot:
            counts = held[2]
        else:
            volts = 1.0 + 0.4 * (key.instance - 1) + self._fluor[key.instance - 1](t)
            volts += self._gauss(0.004)
            counts = max(0, min(_ADC_FULL_SCALE - 1, round(volts / _CFLUOR_VOLTS_PER_COUNT)))
            self._adc_hold[key.instance] = (boot_id, slot, counts)
        return counts * _CFLUOR_VOLTS_PER_COUNT
