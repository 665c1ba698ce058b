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

With ``Scenario(kind="dive")`` the bot dives instead of drifting at the
surface: :func:`dive_depth` (surface 20 s, descend to 20 m at 0.5 m/s, hold
20 s, ascend at 0.5 m/s, repeat) through a stratified water column
(:func:`water_column`: a mixed layer over a thermocline at 10 m, a halocline
at 12 m, dissolved oxygen and pH falling with depth, a chlorophyll maximum at
9 m), so that casts, depth bins and profiles mean something. Spikes (a
fraction of the samples of every sensor) and flat-lined sensors (repeating
their last sample for a while) are options, for the QC tests.

Nothing here does I/O or reads a clock; the same seed and the same sequence
of calls give the same readings.
"""

from __future__ import annotations

import importlib
import math
import random
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal, NamedTuple

import gsw

from jaiabot_sensors import catalog
from jaiabot_sensors.catalog import SensorKey, SensorType

__all__ = [
    "CONSTANT_VALUES",
    "DIVE_CYCLE_S",
    "Environment",
    "ReadAt",
    "Scenario",
    "ValueModel",
    "WaterColumn",
    "dive_depth",
    "rtd_voltage",
    "water_column",
]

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


class ReadAt(NamedTuple):
    """The board's side of one read: what a value model may need besides the water.

    Attributes:
        connected: False for an input with nothing on it.
        bar30_zero: the Bar30's zero, its absolute reading at boot (mbar).
        boot_id: which boot of the board this is.
        ms_since_boot: the board's tick at the read.
    """

    connected: bool
    bar30_zero: float
    boot_id: int
    ms_since_boot: int


@dataclass(frozen=True, slots=True)
class ValueModel:
    """How one sensor type reads the water; a catalog entry's ``sim_model`` names one.

    Attributes:
        read: ``(environment, key, t, at) -> fields`` of one sample at
            simulation time ``t`` (s): the payload's numeric fields by name.
        constant: every sample's fields with ``SimConfig(constant_values=True)``.
        spike: ``(fields, sign) -> fields`` with a spike added (the QC
            scenarios), or None: the type is never spiked.
    """

    read: Callable[[Environment, SensorKey, float, ReadAt], dict[str, float]]
    constant: Mapping[str, float]
    spike: Callable[[dict[str, float], float], dict[str, float]] | None = None


_MODELS: dict[int, tuple[SensorType, ValueModel]] = {}


def model_for(entry: SensorType) -> ValueModel:
    """The value model the catalog entry names (``"module:attribute"``), imported once.

    Raises:
        ValueError: the entry names none.
    """
    held = _MODELS.get(entry.sensor)
    if held is not None and held[0] is entry:
        return held[1]
    if entry.sim_model is None:
        raise ValueError(f"{entry.name} has no simulator value model")
    module, _, name = entry.sim_model.partition(":")
    model: ValueModel = getattr(importlib.import_module(module), name)
    _MODELS[entry.sensor] = (entry, model)
    return model


class _Constants(Mapping[str, Mapping[str, float]]):
    """Payload field -> its model's constant sample, over the catalog (live)."""

    __slots__ = ()

    def __getitem__(self, payload: str) -> Mapping[str, float]:
        entry = catalog.by_field(payload)
        if entry is None or entry.sim_model is None:
            raise KeyError(payload)
        return model_for(entry).constant

    def __iter__(self) -> Iterator[str]:
        return iter([t.payload for t in catalog.types() if t.payload and t.sim_model])

    def __len__(self) -> int:
        return sum(1 for _ in self)


#: Every sample's content with ``SimConfig(constant_values=True)``, by payload field.
#: C-FLUOR's ``concentration`` is ``(concentration_voltage - offset) * coefficient``
#: with the coefficients of the last cfg (both 0 until a cfg sets them, §4.11).
CONSTANT_VALUES: Mapping[str, Mapping[str, float]] = _Constants()


@dataclass(frozen=True, slots=True)
class Scenario:
    """What the simulated water and sensors do.

    Attributes:
        kind: ``"drift"`` (at the surface, slowly varying water) or
            ``"dive"`` (:func:`dive_depth` through :func:`water_column`).
        spike_rate: fraction of each sensor's samples with a spike added
            (0..1): conductivity ±3000 µS/cm, temperature ±3 °C, DO ±3 mg/L,
            pH ±0.8, fluorescence +1 V; never the Bar30's pressure.
        flatline: sensors that repeat their last sample, exactly, from
            ``flatline_at`` for ``flatline_for`` seconds (simulation time).
        flatline_at: s.
        flatline_for: s.
    """

    kind: Literal["drift", "dive"] = "drift"
    spike_rate: float = 0.0
    flatline: frozenset[SensorKey] = frozenset()
    flatline_at: float = 60.0
    flatline_for: float = 40.0

    def __post_init__(self) -> None:
        if self.kind not in ("drift", "dive"):
            raise ValueError(f"scenario must be 'drift' or 'dive', got {self.kind!r}")
        if not 0.0 <= self.spike_rate <= 1.0:
            raise ValueError(f"spike_rate must be within 0..1, got {self.spike_rate}")
        if not (self.flatline_at >= 0 and self.flatline_for >= 0):
            raise ValueError("flatline_at and flatline_for must be >= 0")


#: The dive: seconds at the surface, the bottom depth (m), the vertical speed
#: (m/s), seconds held at the bottom; the depth at the surface (the sensors
#: sit below the hull).
_SURFACE_S = 20.0
_DIVE_DEPTH = 20.0
_DIVE_SPEED = 0.5
_HOLD_S = 20.0
_SURFACE_DEPTH = 0.3
_TRAVEL_S = (_DIVE_DEPTH - _SURFACE_DEPTH) / _DIVE_SPEED
#: One dive, surface to surface: 20 + 39.4 + 20 + 39.4 s.
DIVE_CYCLE_S = _SURFACE_S + 2 * _TRAVEL_S + _HOLD_S
_LATITUDE = 45.0  # the processing default; depth <-> pressure only


def dive_depth(t: float) -> float:
    """The sensors' depth (m, positive down) at simulation time ``t`` of a dive scenario."""
    phase = t % DIVE_CYCLE_S
    if phase < _SURFACE_S:
        return _SURFACE_DEPTH
    phase -= _SURFACE_S
    if phase < _TRAVEL_S:
        return _SURFACE_DEPTH + _DIVE_SPEED * phase
    phase -= _TRAVEL_S
    if phase < _HOLD_S:
        return _DIVE_DEPTH
    phase -= _HOLD_S
    return _DIVE_DEPTH - _DIVE_SPEED * phase


@dataclass(frozen=True, slots=True)
class WaterColumn:
    """The water at one depth: °C (ITS-90), PSU, mg/L, pH, C-FLUOR volts."""

    temperature: float
    salinity: float
    oxygen: float
    ph: float
    fluorescence: float


def _step(z: float, centre: float, width: float) -> float:
    """0 above ``centre``, 1 below, a logistic step ``width`` m wide."""
    return 1.0 / (1.0 + math.exp(-(z - centre) / width))


def water_column(z: float) -> WaterColumn:
    """The stratified column of the dive scenario at depth ``z`` (m).

    A mixed layer (18 °C, 33.0 PSU) over a thermocline centred at 10 m down to
    10 °C and a halocline at 12 m up to 34.5 PSU; oxygen falls from 8.5 to
    5.5 mg/L and pH from 8.10 to 7.95 across an oxycline at 11 m; a
    chlorophyll maximum at 9 m (C-FLUOR 0.4 V background, 2.0 V peak).
    """
    return WaterColumn(
        temperature=18.0 - 8.0 * _step(z, 10.0, 1.2),
        salinity=33.0 + 1.5 * _step(z, 12.0, 1.5),
        oxygen=8.5 - 3.0 * _step(z, 11.0, 2.0),
        ph=8.10 - 0.15 * _step(z, 11.0, 2.0),
        fluorescence=0.4 + 1.6 * math.exp(-(((z - 9.0) / 2.5) ** 2)),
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
        "_held",
        "_noise",
        "_oxygen",
        "_ph",
        "_pressure",
        "_salinity",
        "_scenario",
        "_spikes",
        "_temperature",
    )

    def __init__(
        self, seed: int, *, constant: bool = False, scenario: Scenario | None = None
    ) -> None:
        shape = random.Random(f"jaiabot-sim-environment-{seed}")
        self._noise = random.Random(f"jaiabot-sim-noise-{seed}")
        # Its own generator, so that spikes leave the noise of a run unchanged.
        self._spikes = random.Random(f"jaiabot-sim-spikes-{seed}")
        self._scenario = scenario if scenario is not None else Scenario()
        #: The last sample of each sensor, repeated while it is flat-lined.
        self._held: dict[SensorKey, dict[str, float]] = {}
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

    @property
    def scenario(self) -> Scenario:
        return self._scenario

    def _diving(self) -> bool:
        return self._scenario.kind == "dive" and not self._constant

    def water_temperature(self, t: float) -> float:
        if self._diving():
            return water_column(dive_depth(t)).temperature + 0.1 * self._temperature(t)
        return _T + self._temperature(t)

    def _salinity_at(self, t: float) -> float:
        if self._diving():
            return water_column(dive_depth(t)).salinity + 0.1 * self._salinity(t)
        return _S + self._salinity(t)

    def _conductivity_at(self, t: float, temp: float) -> float:
        """µS/cm of the water at ``t`` (without noise)."""
        salinity = self._salinity_at(t)
        if self._diving():
            p = self.sea_pressure(t)
            return float(gsw.C_from_SP(salinity, temp, p)) * 1000.0
        return _C * (1.0 + 0.021 * (temp - _T)) * (salinity / _S)

    def sea_pressure(self, t: float) -> float:
        """dbar below the surface at ``t`` (0 while drifting)."""
        if not self._diving():
            return 0.0
        return float(gsw.p_from_z(-dive_depth(t), _LATITUDE))

    def bar30_absolute(self, t: float) -> float:
        """Absolute pressure in mbar, as the MS5837 measures it (one reading)."""
        if self._constant:
            return 1013.25
        if self._diving():
            # Waves ride on the dive: a few mbar, as when drifting.
            return 1013.25 + 100.0 * self.sea_pressure(t) + self._pressure(t) + self._gauss(0.05)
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
        values = self._read(key, t, ReadAt(connected, bar30_zero, boot_id, ms_since_boot))
        if self._constant:
            return values
        sc = self._scenario
        if key in sc.flatline and sc.flatline_at <= t < sc.flatline_at + sc.flatline_for:
            held = self._held.get(key)
            if held is not None:
                return dict(held)
        if sc.spike_rate > 0.0 and self._spikes.random() < sc.spike_rate:
            values = self._spike(key, values)
        self._held[key] = values
        return dict(values)

    def _spike(self, key: SensorKey, values: dict[str, float]) -> dict[str, float]:
        sign = self._spikes.choice((-1.0, 1.0))
        entry = catalog.by_sensor(key.sensor)
        spike = None if entry is None else model_for(entry).spike
        return dict(values) if spike is None else spike(values, sign)

    def _read(self, key: SensorKey, t: float, at: ReadAt) -> dict[str, float]:
        entry = catalog.by_sensor(key.sensor)
        if entry is None:
            raise ValueError(f"no value model for sensor {key}")
        model = model_for(entry)
        # An ADC input converts whatever is on it, even with constant values
        # (an unconnected one reads 0 V, §6.2 #20): its model decides.
        if self._constant and not entry.adc:
            return dict(model.constant)
        return model.read(self, key, t, at)

    def _column(self, t: float) -> WaterColumn | None:
        return water_column(dive_depth(t)) if self._diving() else None

    def _fluor_volts(
        self, key: SensorKey, t: float, connected: bool, boot_id: int, ms_since_boot: int
    ) -> float:
        if not connected:
            return 0.0
        if self._constant:
            return _CFLUOR_CONSTANT["concentration_voltage"]
        # Sample and hold: one ADC conversion per 100 ms scan (§4.7).
        slot = ms_since_boot // _ADC_PERIOD_MS
        held = self._adc_hold.get(key.instance)
        if held is not None and held[0] == boot_id and held[1] == slot:
            counts = held[2]
        else:
            base = water_column(dive_depth(t)).fluorescence if self._diving() else 1.0
            volts = base + 0.4 * (key.instance - 1) + self._fluor[key.instance - 1](t)
            volts += self._gauss(0.004)
            counts = max(0, min(_ADC_FULL_SCALE - 1, round(volts / _CFLUOR_VOLTS_PER_COUNT)))
            self._adc_hold[key.instance] = (boot_id, slot, counts)
        return counts * _CFLUOR_VOLTS_PER_COUNT


# ---------------------------------------------------------------- the value models


def _read_ec(env: Environment, key: SensorKey, t: float, at: ReadAt) -> dict[str, float]:
    temp = env.water_temperature(t)
    salinity = env._salinity_at(t)
    cond = env._conductivity_at(t, temp) + env._gauss(5.0)
    return {
        # 32-bit registers in hundredths (§4.7).
        "conductivity_raw": round(cond, 2),
        "total_dissolved_solids": round(cond * _TDS_FACTOR, 2),
        "salinity": round(salinity + env._gauss(0.005), 2),
    }


def _probe(  # noqa: PLR0917 (the two Atlas probes differ in these only)
    env: Environment, name: str, offset: float, value: float, sigma: float, digits: int, t: float
) -> dict[str, float]:
    """An Atlas chip with its probe's RTD: the value, the RTD's °C and voltage (§4.1)."""
    t_probe = env.water_temperature(t) + offset + env._gauss(0.01)
    return {
        name: round(value + env._gauss(sigma), digits),
        "temperature": t_probe,
        "temperature_voltage": rtd_voltage(t_probe),
    }


def _read_ph(env: Environment, key: SensorKey, t: float, at: ReadAt) -> dict[str, float]:
    column = env._column(t)
    ph = (8.1 if column is None else column.ph) + env._ph(t)
    return _probe(env, "ph_raw", 0.05, ph, 0.002, 3, t)  # thousandths


def _read_do(env: Environment, key: SensorKey, t: float, at: ReadAt) -> dict[str, float]:
    column = env._column(t)
    oxygen = (7.5 if column is None else column.oxygen) + env._oxygen(t)
    return _probe(env, "do_raw", -0.05, oxygen, 0.01, 2, t)  # hundredths


def _read_bar30(env: Environment, key: SensorKey, t: float, at: ReadAt) -> dict[str, float]:
    temp = env.water_temperature(t)
    return {
        "pressure": env.bar30_absolute(t) - at.bar30_zero,
        "temperature": temp + 0.1 + env._gauss(0.01),
    }


def _read_c_fluor(env: Environment, key: SensorKey, t: float, at: ReadAt) -> dict[str, float]:
    volts = env._fluor_volts(key, t, at.connected, at.boot_id, at.ms_since_boot)
    return {"concentration_voltage": volts}


def _read_aml(env: Environment, key: SensorKey, t: float, at: ReadAt) -> dict[str, float]:
    temp = env.water_temperature(t)
    cond = env._conductivity_at(t, temp) / 1000.0
    return {
        "conductivity": round(cond + env._gauss(0.002), 3),
        "temperature": round(temp + env._gauss(0.002), 3),
    }


def _read_tsys01(env: Environment, key: SensorKey, t: float, at: ReadAt) -> dict[str, float]:
    return {"temperature": env.water_temperature(t) + env._gauss(0.003)}


def _spike_ec(values: dict[str, float], sign: float) -> dict[str, float]:
    c = max(0.0, round(values["conductivity_raw"] + sign * 3000.0, 2))
    return {**values, "conductivity_raw": c}


def _spike_do(values: dict[str, float], sign: float) -> dict[str, float]:
    return {**values, "do_raw": max(0.0, round(values["do_raw"] + sign * 3.0, 2))}


def _spike_ph(values: dict[str, float], sign: float) -> dict[str, float]:
    return {**values, "ph_raw": round(values["ph_raw"] + sign * 0.8, 3)}


def _spike_c_fluor(values: dict[str, float], sign: float) -> dict[str, float]:
    counts = round(values["concentration_voltage"] / _CFLUOR_VOLTS_PER_COUNT) + 819
    return {
        **values,
        "concentration_voltage": min(_ADC_FULL_SCALE - 1, counts) * _CFLUOR_VOLTS_PER_COUNT,
    }


def _spike_temperature(values: dict[str, float], sign: float) -> dict[str, float]:
    return {**values, "temperature": values["temperature"] + sign * 3.0}


_CFLUOR_CONSTANT = MappingProxyType(
    # 1024 ADC counts: exactly representable, so no quantisation surprise.
    {"concentration_voltage": 1024 * _CFLUOR_VOLTS_PER_COUNT}
)
_PROBE_CONSTANT = {"temperature": _T, "temperature_voltage": rtd_voltage(_T)}

OEM_EC_MODEL = ValueModel(
    _read_ec,
    MappingProxyType(
        {"conductivity_raw": _C, "total_dissolved_solids": _C * _TDS_FACTOR, "salinity": _S}
    ),
    _spike_ec,
)
OEM_PH_MODEL = ValueModel(_read_ph, MappingProxyType({"ph_raw": 8.1, **_PROBE_CONSTANT}), _spike_ph)
OEM_DO_MODEL = ValueModel(_read_do, MappingProxyType({"do_raw": 7.5, **_PROBE_CONSTANT}), _spike_do)
#: Never spiked: the pressure is what the casts are cut by.
BAR30_MODEL = ValueModel(_read_bar30, MappingProxyType({"pressure": 0.0, "temperature": _T}))
C_FLUOR_MODEL = ValueModel(_read_c_fluor, _CFLUOR_CONSTANT, _spike_c_fluor)
#: The AML CT prints mS/cm.
AML_MODEL = ValueModel(
    _read_aml,
    MappingProxyType({"conductivity": _C / 1000.0, "temperature": _T}),
    _spike_temperature,
)
TSYS01_MODEL = ValueModel(_read_tsys01, MappingProxyType({"temperature": _T}), _spike_temperature)
