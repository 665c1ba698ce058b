"""The sensor catalog: what each sensor type of the BIO payload board is, written once.

One frozen :class:`SensorType` per type, in one registry. Everything else
derives from it: the engine maps a ``SensorData`` payload field to a sensor
(:func:`by_field`), the simulator knows which entries a board has and how
each one reads the water, the drivers take their units, range limits and
tick latency from it, the QARTOD of the readings and of the merged record
take their variables and their fail spans from it, and the settings take
their defaults (which instance is on, which type is optional, which carries
a water temperature) from it. No other module spells a payload field name
or a ``Sensor`` enum number (``tests/test_catalog.py`` reads the source to
hold that).

Ranges live in one table, :data:`QUANTITIES`: one range per physical
quantity, the span the sensor can measure ("sensor range" in QARTOD's
words). A driver flags a value outside it ``out_of_range`` and the QC
defaults fail it (``qc.config``); a unit other than the table's
(the Bar30's mbar, the AML's mS/cm) is the same range scaled, not a second
table.

Adding a sensor type is its payload message in the ``.proto`` (the wire
schema, a closed enum value and a oneof field: generated code, not written
here), one :class:`SensorType` passed to :func:`register`, and one driver
module named by the entry. Nothing here imports the simulator or the
drivers: an entry names them by import path, and they import this module.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import NamedTuple

from jaiabot_sensors._text import shown
from jaiabot_sensors.messages import Sensor, SensorData, SensorInstance

__all__ = [
    "AML",
    "BAR30",
    "C_FLUOR",
    "NONE",
    "OEM_DO",
    "OEM_EC",
    "OEM_PH",
    "PAYLOAD_FIELDS",
    "QUANTITIES",
    "TSYS01",
    "Field",
    "Quantity",
    "SensorKey",
    "SensorType",
    "by_field",
    "by_sensor",
    "generation",
    "key_of_payload",
    "register",
    "registered",
    "types",
    "unregister",
    "withdrawn",
]

#: Every field of the ``SensorData`` oneof that carries a sensor's samples.
PAYLOAD_FIELDS: frozenset[str] = frozenset(
    f.name for f in SensorData.DESCRIPTOR.oneofs_by_name["data"].fields if f.name != "metadata"
)

_INSTANCE_1: int = SensorInstance.Value("INSTANCE_1")


@dataclass(frozen=True, slots=True)
class Quantity:
    """A physical quantity: its unit and the span its sensors can measure.

    Attributes:
        unit: as the readings and the record state it.
        range: ``(low, high)`` in ``unit``; None: no fixed span (it depends
            on configuration, as a fluorometer's concentration does).
    """

    unit: str
    range: tuple[float, float] | None

    def scaled(self, unit: str, factor: float) -> Quantity:
        """The same quantity in another unit: ``factor`` of that unit per one of this one."""
        span = None if self.range is None else (self.range[0] * factor, self.range[1] * factor)
        return Quantity(unit, span)


_TEMPERATURE = Quantity("°C", (-5.0, 50.0))
_CONDUCTIVITY = Quantity("µS/cm", (5.0, 200_000.0))
_PRESSURE = Quantity("dbar", (-10.0, 290.0))
_FLUOR_VOLTAGE = Quantity("V", (0.0, 5.0))

#: One range per quantity. Sources: temperature, the TSYS01's ±0.1 °C accuracy
#: band (the widest water temperature a JaiaBot meets, for every thermometer);
#: conductivity, the Atlas K 1.0 probe (5-200 000 µS/cm); pressure and depth,
#: the Bar30's 0-30 bar absolute as sea pressure, with 10 dbar below zero for
#: a board booted under the surface (its datum is its first reading, §1.5);
#: salinity, PSS-78 (2-42, gsw extends it below 2); dissolved oxygen, the
#: Atlas DO (0.01-100 mg/L); pH, the Atlas pH; the ADC inputs 0-3.3 V and the
#: C-FLUOR's output 0-5 V (§4.1); sound in water over -2..40 °C, 0..42 PSU and
#: 0..3000 dbar; O2 solubility 5.5-14.7 mg/L over -2..40 °C.
QUANTITIES: Mapping[str, Quantity] = MappingProxyType(
    {
        "temperature": _TEMPERATURE,
        "conductivity": _CONDUCTIVITY,
        "conductivity_ms": _CONDUCTIVITY.scaled("mS/cm", 1e-3),
        "total_dissolved_solids": Quantity("ppm", (0.0, 200_000.0)),
        "salinity": Quantity("PSU", (0.0, 42.0)),
        # TEOS-10's, derived in the record only: no sensor measures them.
        "absolute_salinity": Quantity("g/kg", None),
        "density_anomaly": Quantity("kg/m³", None),
        "sound_speed": Quantity("m/s", (1375.0, 1700.0)),
        "pressure": _PRESSURE,
        "pressure_mbar": _PRESSURE.scaled("mbar", 100.0),
        "depth": Quantity("m", _PRESSURE.range),
        "dissolved_oxygen": Quantity("mg/L", (0.0, 100.0)),
        "oxygen_solubility": Quantity("mg/L", (0.0, 25.0)),
        "oxygen_saturation": Quantity("%", (0.0, 500.0)),
        "ph": Quantity("pH", (0.0, 14.0)),
        "adc_voltage": Quantity("V", (0.0, 3.3)),
        "fluorescence_voltage": _FLUOR_VOLTAGE,
        # (V x 5/3.3 - offset) x coefficient (§3.6): its span is the coefficients'.
        "fluorescence": Quantity("probe units", None),
    }
)


@dataclass(frozen=True, slots=True)
class Field:
    """One value field of a sensor type's reading.

    Attributes:
        name: the reading's field.
        quantity: its :data:`QUANTITIES` key (unit, range); None for a name.
        wire: the payload field it is read from as sent, or None when it is
            derived (or read by the driver's own rule).
        checked: range-checked and outlier-flagged (inputs echoed from
            other sensors are not: their own readings are).
    """

    name: str
    quantity: str | None = None
    wire: str | None = None
    checked: bool = True


class SensorKey(NamedTuple):
    """One sensor on the board: its ``Sensor`` enum value and its instance (1-based)."""

    sensor: int
    instance: int = _INSTANCE_1

    @property
    def name(self) -> str:
        """The ``Sensor`` enum name, e.g. ``"ATLAS_SCIENTIFIC__OEM_EC"``."""
        name = _SENSOR_NAMES.get(self.sensor)
        return name if name is not None else f"UNKNOWN_{self.sensor}"

    def __str__(self) -> str:
        return f"{self.name}/{self.instance}"

    @classmethod
    def parse(cls, text: str) -> SensorKey:
        """``"TURNER__C_FLUOR/2"`` or ``"TURNER__C_FLUOR"`` (instance 1) to a key.

        Raises:
            ValueError: for an unknown sensor name or a bad instance.
        """
        name, _, inst = text.partition("/")
        try:
            sensor = Sensor.Value(name)
        except ValueError:
            raise ValueError(f"unknown sensor {name!r}") from None
        instance = int(inst) if inst else 1
        if instance not in SensorInstance.values():
            raise ValueError(f"instance must be 1 or 2, got {instance}")
        return cls(sensor, instance)

    @classmethod
    def from_setting(cls, value: object, form: str) -> SensorKey:
        """A key as a settings document spells it (:mod:`jaiabot_sensors.binding`).

        The configuration file names a sensor (``"TURNER__C_FLUOR/2"``; only
        the C-FLUOR has a second instance); a capture writes ``[sensor,
        instance]``, the numbers the engine saw, known to this library or not.

        Raises:
            ValueError: anything else (the message says what was expected).
        """
        if form == "json":
            if (
                isinstance(value, list | tuple)
                and len(value) == 2
                and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            ):
                return cls(value[0], value[1])
            raise ValueError(f"expected [sensor, instance], got {shown(value)}")
        named = 'a sensor name such as "TSYS01__SENSOR" or "TURNER__C_FLUOR/2"'
        if not isinstance(value, str):
            raise ValueError(f"expected {named}, got {shown(value)}")
        try:
            parsed = cls.parse(value)
        except ValueError:
            raise ValueError(f"expected {named}, got {shown(value)}") from None
        if parsed.sensor == NONE.sensor:
            raise ValueError(f"expected {named}, got {shown(value)}")
        entry = by_sensor(parsed.sensor)
        if entry is not None and parsed.instance not in entry.instances:
            which = " or ".join(str(i) for i in entry.instances)
            raise ValueError(
                f"expected instance {which} (the instances of {entry.name}), got {shown(value)}"
            )
        return parsed

    def to_setting(self, form: str) -> object:
        """The inverse of :meth:`from_setting`."""
        if form == "json":
            return [self.sensor, self.instance]
        return self.name if self.instance == 1 else str(self)


# Sensor value -> enum name, read once: every reading's JSON and CSV row names
# its sensor, and the enum wrapper's Name() costs ~1.5 µs a call.
_SENSOR_NAMES: Mapping[int, str] = {v: Sensor.Name(v) for v in Sensor.values()}


@dataclass(frozen=True, slots=True)
class SensorType:
    """One sensor type of the board.

    Attributes:
        name: the ``Sensor`` enum name (``"vendor__product"``).
        payload: the ``SensorData`` oneof field that carries its samples
            (None: it has none, as NONE's entry).
        instances: the instances the firmware may announce (1-based).
        enabled: the instances configured and watched when the settings do
            not list them: the board announces both fluorometer channels
            whether a second is fitted or not (§6.2 #20).
        required: a type whose silence is a failure unless the settings say
            otherwise; the AML is announced fitted or not (§4.12).
        profiles: the firmware profiles whose ``Sensors[]`` array has it.
        keyed: its payload names its instance (P3's C-FLUOR, §4.6); the
            engine reads the instance from it.
        detectable: the firmware can tell whether it is fitted; one that
            cannot is announced initialised either way (§4.2, §4.5).
        adc: read through the board's ADC: the input is converted whether
            hardware is fitted or not (§4.1).
        carries: the water inputs its readings give other sensors
            (``"temperature"``, ``"pressure"``, ``"salinity"``).
        temperature_rank: where its temperature stands in the default
            precedence (lowest first); None: not a default source.
        conversions_ms: the firmware's ``HAL_Delay`` per conversion between
            the tick and the frame (§4.3, §4.11).
        tick_latency: seconds the sample's tick is older than the reading it
            took: each ``HAL_Delay(n)`` waits n + 1 ms.
        fields: the reading's value fields, in order.
        qc: (reading field, QC variable) pairs QARTOD runs on per reading.
        record: (record variable, reading field) pairs it gives the merged
            record (from its first instance).
        driver: the import path of its driver module (a ``DRIVER``).
        sim_model: ``"module:attribute"`` of its simulator value model.
    """

    name: str
    payload: str | None
    instances: tuple[int, ...] = (_INSTANCE_1,)
    enabled: tuple[int, ...] | None = None
    required: bool = True
    profiles: frozenset[str] = frozenset({"p2", "p3"})
    keyed: bool = False
    detectable: bool = True
    adc: bool = False
    carries: frozenset[str] = frozenset()
    temperature_rank: int | None = None
    conversions_ms: tuple[int, ...] = ()
    fields: tuple[Field, ...] = ()
    qc: tuple[tuple[str, str], ...] = ()
    record: tuple[tuple[str, str], ...] = ()
    driver: str | None = None
    sim_model: str | None = None
    sensor: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "sensor", Sensor.Value(self.name))
        if self.payload is not None and self.payload not in PAYLOAD_FIELDS:
            raise ValueError(f"{self.name}: {self.payload!r} is no SensorData payload field")
        for f in self.fields:
            if f.quantity is not None and f.quantity not in QUANTITIES:
                raise ValueError(f"{self.name}.{f.name}: unknown quantity {f.quantity!r}")

    @property
    def tick_latency(self) -> float:
        return sum(ms + 1 for ms in self.conversions_ms) / 1000.0

    def key(self, instance: int = _INSTANCE_1) -> SensorKey:
        return SensorKey(self.sensor, instance)

    def keys(self) -> tuple[SensorKey, ...]:
        return tuple(SensorKey(self.sensor, i) for i in self.instances)

    def enabled_by_default(self, instance: int) -> bool:
        return self.enabled is None or instance in self.enabled

    @property
    def units(self) -> Mapping[str, str]:
        """Reading field -> unit, for the fields that have one."""
        return {f.name: QUANTITIES[f.quantity].unit for f in self.fields if f.quantity is not None}

    @property
    def checked(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields if f.checked and f.quantity is not None)

    @property
    def ranges(self) -> Mapping[str, tuple[float, float]]:
        """Checked field -> ``(low, high)`` from :data:`QUANTITIES` (fields with a span)."""
        out = {}
        for f in self.fields:
            if f.checked and f.quantity is not None:
                span = QUANTITIES[f.quantity].range
                if span is not None:
                    out[f.name] = span
        return out

    @property
    def wire_fields(self) -> tuple[tuple[str, str], ...]:
        """(reading field, payload field) of the values passed through as sent."""
        return tuple((f.name, f.wire) for f in self.fields if f.wire is not None)

    def reading_facts(
        self,
    ) -> tuple[Mapping[str, str], tuple[str, ...], Mapping[str, tuple[float, float]], float]:
        """``UNITS, CHECKED, RANGES, TICK_LATENCY`` of its reading class."""
        return self.units, self.checked, self.ranges, self.tick_latency


_T = "temperature"
_TV = Field("temperature_voltage", "adc_voltage", wire="temperature_voltage")

#: The firmware's first array entry, with no hardware behind it (§4.2).
NONE = SensorType("NONE", None)

OEM_EC = SensorType(
    "ATLAS_SCIENTIFIC__OEM_EC",
    "oem_ec",
    carries=frozenset({"salinity"}),
    fields=(
        Field("conductivity_raw", "conductivity", wire="conductivity_raw"),
        Field("total_dissolved_solids", "total_dissolved_solids", wire="total_dissolved_solids"),
        # Field 5 or 4 (§6.2 #12): the driver's own rule.
        Field("salinity_raw", "salinity"),
        Field("conductivity", "conductivity"),  # specific conductance at 25 °C
        Field("salinity", "salinity"),
        Field("sound_speed", "sound_speed"),
        Field("input_temperature", "temperature", checked=False),
        Field("input_pressure", "pressure", checked=False),
        Field("temperature_source"),
    ),
    qc=(("conductivity_raw", "conductivity"), ("salinity", "salinity")),
    record=(("conductivity", "conductivity_raw"),),
    driver="jaiabot_sensors.processing.ec",
    sim_model="jaiabot_sensors.sim.values:OEM_EC_MODEL",
)

BAR30 = SensorType(
    "BLUE_ROBOTICS__BAR30",
    "bar30",
    carries=frozenset({"temperature", "pressure"}),
    # In the pressure housing: it lags the water most.
    temperature_rank=3,
    # MS5837: pressure, then temperature, HAL_Delay(20) each: 42 ms; §4.11
    # measured the tick ≈ 44 ms older than the frame, its transmission included.
    conversions_ms=(20, 20),
    fields=(
        Field("pressure_raw", "pressure_mbar", wire="pressure"),  # relative to the board's boot
        Field(_T, _T, wire=_T),
        Field("pressure", "pressure"),  # sea pressure, relative to the board's boot
        Field("depth", "depth"),  # positive down
    ),
    qc=(("pressure", "pressure"), ("depth", "depth"), (_T, _T)),
    record=(("pressure", "pressure"),),
    driver="jaiabot_sensors.processing.bar30",
    sim_model="jaiabot_sensors.sim.values:BAR30_MODEL",
)

OEM_PH = SensorType(
    "ATLAS_SCIENTIFIC__OEM_PH",
    "oem_ph",
    carries=frozenset({"temperature"}),
    temperature_rank=1,  # an RTD through a 12-bit divider (§4.1)
    fields=(
        Field("ph_raw", "ph", wire="ph_raw"),
        Field("ph", "ph"),  # referenced to 25 °C
        Field(_T, _T, wire=_T),
        _TV,
    ),
    qc=(("ph_raw", "ph"), (_T, _T)),
    record=(("ph", "ph_raw"),),
    driver="jaiabot_sensors.processing.ph",
    sim_model="jaiabot_sensors.sim.values:OEM_PH_MODEL",
)

OEM_DO = SensorType(
    "ATLAS_SCIENTIFIC__OEM_DO",
    "oem_do",
    carries=frozenset({"temperature"}),
    temperature_rank=2,
    fields=(
        Field("do_raw", "dissolved_oxygen", wire="do_raw"),
        Field("do_solubility", "oxygen_solubility"),
        Field("do_saturation_percent", "oxygen_saturation"),
        Field("do_normalized_solubility", "dissolved_oxygen"),
        Field(_T, _T, wire=_T),
        _TV,
        Field("input_salinity", "salinity", checked=False),
    ),
    qc=(("do_raw", "dissolved_oxygen"), (_T, _T)),
    record=(("dissolved_oxygen", "do_raw"), ("oxygen_saturation", "do_saturation_percent")),
    driver="jaiabot_sensors.processing.do",
    sim_model="jaiabot_sensors.sim.values:OEM_DO_MODEL",
)

C_FLUOR = SensorType(
    "TURNER__C_FLUOR",
    "c_fluor",
    instances=(1, 2),
    enabled=(1,),
    keyed=True,
    detectable=False,
    adc=True,
    fields=(
        Field("concentration", "fluorescence", wire="concentration"),
        Field("concentration_voltage", "fluorescence_voltage", wire="concentration_voltage"),
        Field("analyte_name"),
    ),
    qc=(("concentration", "fluorescence"),),
    record=(("fluorescence", "concentration"),),
    driver="jaiabot_sensors.processing.c_fluor",
    sim_model="jaiabot_sensors.sim.values:C_FLUOR_MODEL",
)

AML = SensorType(
    "AML__SENSOR",
    "aml",
    required=False,
    detectable=False,
    carries=frozenset({"temperature"}),
    fields=(
        Field("aml_sensor"),
        # The instrument's own unit, mS/cm ([I] §1.5): not the EC's µS/cm, so
        # it feeds no conductivity QC.
        Field("conductivity", "conductivity_ms", wire="conductivity"),
        Field(_T, _T, wire=_T),
    ),
    qc=((_T, _T),),
    driver="jaiabot_sensors.processing.aml",
    sim_model="jaiabot_sensors.sim.values:AML_MODEL",
)

TSYS01 = SensorType(
    "TSYS01__SENSOR",
    "tsys01",
    profiles=frozenset({"p3"}),
    carries=frozenset({"temperature"}),
    temperature_rank=0,  # the precision sensor (±0.1 °C class)
    # One conversion, HAL_Delay(10) (§4.3; from the P3 code, not measured on a
    # board as the Bar30's was).
    conversions_ms=(10,),
    fields=(Field(_T, _T, wire=_T),),
    qc=((_T, _T),),
    driver="jaiabot_sensors.processing.tsys01",
    sim_model="jaiabot_sensors.sim.values:TSYS01_MODEL",
)

# The registry. Mutated in place by register(), so that the read-only views
# below, which callers keep, always show every type.
_BY_SENSOR: dict[int, SensorType] = {}
_BY_FIELD: dict[str, SensorType] = {}
#: A key per payload field of a type that does not name its instance:
#: built once, a SensorKey per frame was a tenth of the engine's time.
_FIELD_KEYS: dict[str, SensorKey] = {}
#: The same for the types that do name it, by (payload field, instance).
_KEYED: dict[tuple[str, int], SensorKey] = {}
#: Bumped by every change of the registry, for the caches derived from it.
_generation = [0]


def register(entry: SensorType) -> None:
    """Add a sensor type.

    The registry is one per process and read without a lock by every link
    and its reader thread: register a type when its module is imported
    (tests use :func:`registered`), not while links run.

    Raises:
        ValueError: its enum value or payload field is another type's.
    """
    if entry.sensor in _BY_SENSOR:
        raise ValueError(f"{entry.name} is registered already")
    if entry.payload is not None:
        if entry.payload in _BY_FIELD:
            raise ValueError(f"payload {entry.payload!r} is {_BY_FIELD[entry.payload].name}'s")
        _BY_FIELD[entry.payload] = entry
        if not entry.keyed:
            _FIELD_KEYS[entry.payload] = entry.key()
    _BY_SENSOR[entry.sensor] = entry
    _generation[0] += 1


def unregister(entry: SensorType) -> None:
    """Remove a registered sensor type (:func:`registered` undoes with it)."""
    if _BY_SENSOR.get(entry.sensor) is not entry:
        raise ValueError(f"{entry.name} is not registered as given")
    del _BY_SENSOR[entry.sensor]
    if entry.payload is not None:
        del _BY_FIELD[entry.payload]
        _FIELD_KEYS.pop(entry.payload, None)
        for k in [k for k in _KEYED if k[0] == entry.payload]:
            del _KEYED[k]
    _generation[0] += 1


@contextmanager
def registered(entry: SensorType, *, replacing: SensorType | None = None) -> Iterator[SensorType]:
    """Register ``entry`` for a ``with`` block (in place of ``replacing``), then undo it."""
    if replacing is not None:
        unregister(replacing)
    try:
        register(entry)
        try:
            yield entry
        finally:
            unregister(entry)
    finally:
        if replacing is not None:
            register(replacing)


@contextmanager
def withdrawn(entry: SensorType) -> Iterator[None]:
    """Unregister ``entry`` for a ``with`` block, then register it again."""
    unregister(entry)
    try:
        yield
    finally:
        register(entry)


def types() -> tuple[SensorType, ...]:
    """Every registered type, in enum order (the firmware's array order, §4.2)."""
    return tuple(_BY_SENSOR[s] for s in sorted(_BY_SENSOR))


def generation() -> int:
    """A number that changes whenever a type is registered or unregistered."""
    return _generation[0]


def by_sensor(sensor: int) -> SensorType | None:
    return _BY_SENSOR.get(sensor)


def by_field(payload: str) -> SensorType | None:
    return _BY_FIELD.get(payload)


def key_of_payload(msg: SensorData, payload: str) -> SensorKey | None:
    """The key of the sensor a ``SensorData`` payload field is from, or None (not a sensor's).

    A type whose payload names its instance (C-FLUOR) gets it from there; an
    absent instance reads as INSTANCE_1.
    """
    key = _FIELD_KEYS.get(payload)
    if key is not None:
        return key
    entry = _BY_FIELD.get(payload)
    if entry is None:
        return None
    instance = getattr(msg, payload).instance
    key = _KEYED.get((payload, instance))
    if key is None:
        key = _KEYED[(payload, instance)] = SensorKey(entry.sensor, instance)
    return key


for _entry in (NONE, OEM_EC, BAR30, OEM_PH, OEM_DO, C_FLUOR, AML, TSYS01):
    register(_entry)
del _entry
