"""Calibration and compensation of the Atlas OEM EC, DO and pH chips (pure part).

The procedures are data: ordered steps, each naming the ``CalibrationType``
it sends (numbering C, the only one of firmware versions 4 and 5, §1.1),
whether it takes a value and in what unit, and what to tell the technician.
Functions here validate a step's value, build the ``SensorRequest`` (the
caller sets ``time``), and read the confirmation register that the board's
metadata burst carries after every calibration command (§3.5, §4.8). Nothing
here sends anything; the engine's command path and the ``calibrate`` CLI do.

What the board does with each request (§4.8): START_x stops every other
sensor and streams x at 1 Hz; each calibrate call writes the chip's
registers, waits 1 s, reads the confirmation register, then sends a full
metadata burst; STOP sets *every* sensor to 10 Hz, so the host must re-send
each cfg afterwards (§6.2 #18). A compensation writes ``value x 100`` cast to
an unsigned 32-bit register and gets no reply: a negative value cannot be
represented (§4.8).

The confirmation registers are bit fields ([I]: the Atlas OEM datasheets as
the RIOT OS ``ec_oem``/``do_oem``/``ph_oem`` drivers document them; not yet
checked on a board): EC bit 0 dry, 1 single point, 2 dual-point low, 3
dual-point high; DO bit 0 atmospheric, 1 zero; pH bit 0 low, 1 mid, 2 high.

A run is planned before anything is sent (:func:`plan_calibration`): every
value given in advance is checked, alone and in order (EC low < high, pH low
< mid < high), and every step that needs the technician (a probe dried in
air, put in a standard or a buffer, in zero-oxygen solution) either waits
for their confirmation at a terminal or has it given in advance. A bad or
missing input is refused then, not after START has stopped every other
sensor and CLEAR or DRY has wiped the chip's stored calibration. The
procedures, their defaults and these rules are in ``specs/protocol.md`` §5.1.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from jaiabot_sensors import catalog
from jaiabot_sensors.messages import CalibrationType, CompensationType, Sensor, SensorRequest
from jaiabot_sensors.settings import EngineSettings

__all__ = [
    "CALIBRATION_FIRMWARE_VERSIONS",
    "COMPENSATIONS",
    "EC_PROBES",
    "PROCEDURES",
    "CalibrationError",
    "CalibrationProcedure",
    "CalibrationSettings",
    "CalibrationStep",
    "Compensation",
    "Confirmation",
    "EcProbe",
    "InputNeeded",
    "PlannedStep",
    "ValueRefused",
    "ValueSpec",
    "calibration_request",
    "check_firmware",
    "check_values",
    "compensation_request",
    "compensation_settings",
    "decode_confirmation",
    "describe_procedure",
    "plan_calibration",
    "procedure",
    "step_confirmed",
    "validate_compensation",
    "validate_value",
]

#: ``payload_board_version`` values whose firmware uses CalibrationType
#: numbering C (P2 = 4, P3 = 5, §0.1, §4.10). Any other board, or one whose
#: version is unknown, may run a different calibration for the same number
#: (§6.2 #11): refuse.
CALIBRATION_FIRMWARE_VERSIONS: frozenset[int] = frozenset({4, 5})

#: The board casts ``value x scale`` to an unsigned 32-bit register (§4.8).
_UINT32_MAX = 2**32 - 1


class CalibrationError(ValueError):
    """A calibration or compensation request the board must not be sent."""


class ValueRefused(CalibrationError):
    """A value given for a step is refused: alone, or in order with the others.

    Attributes:
        key: the step whose value is refused (``"low"``, ``"mid"``...).
    """

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(message)


class InputNeeded(CalibrationError):
    """A step needs the technician, there is no terminal to ask at, and the
    input was not given in advance.

    Attributes:
        steps: the steps that need it, in procedure order: a step with a
            ``value`` needs that value, one without needs the technician's
            word that the probe is ready.
    """

    def __init__(self, steps: tuple[CalibrationStep, ...]) -> None:
        self.steps = steps
        needs = ", ".join(
            f"{s.name}=VALUE" if s.value is not None else f"ready {s.name}" for s in steps
        )
        super().__init__(
            f"no terminal to confirm at, and no input given in advance for: {needs} "
            "(each needs the probe made ready by hand first)"
        )


@dataclass(frozen=True, slots=True)
class ValueSpec:
    """The value a step takes.

    Attributes:
        unit: its unit, as the technician types it.
        scale: the board sends ``value x scale`` to the chip as uint32 (§4.8).
        low: smallest accepted value (inclusive).
        high: largest accepted value (inclusive).
        default: the datasheet's standard for this point, offered at the prompt.
    """

    unit: str
    scale: int
    low: float
    high: float
    default: float


@dataclass(frozen=True, slots=True)
class CalibrationStep:
    """One step of a procedure.

    Attributes:
        name: ``"start"``, ``"clear"``, ``"dry"``, ``"low"``, ``"mid"``,
            ``"high"`` or ``"stop"``.
        calibration_type: the ``CalibrationType`` value it sends (numbering C).
        prompt: what the technician does before it is sent.
        value: the value the technician gives, or None when the step takes none.
        fixed_value: sent as ``calibration_value`` without asking (EC dry: 0).
        optional: the procedure is complete without it.
        confirms: the confirmation bit set once it succeeded; None when the
            register does not tell (start, stop, clear: see ``clears``).
        clears: the register reads 0 once it succeeded.
        setup: the technician acts before it is sent (dries the probe, puts
            it in a standard, a buffer or zero-oxygen solution): it waits for
            their confirmation, or for its input given in advance.
    """

    name: str
    calibration_type: int
    prompt: str
    value: ValueSpec | None = None
    fixed_value: float | None = None
    optional: bool = False
    confirms: int | None = None
    clears: bool = False
    setup: bool = False

    @property
    def type_name(self) -> str:
        """The ``CalibrationType`` name."""
        return CalibrationType.Name(self.calibration_type)


@dataclass(frozen=True, slots=True)
class CalibrationProcedure:
    """One chip's calibration, in the order the technician runs it.

    Attributes:
        name: ``"ec"``, ``"do"`` or ``"ph"``.
        sensor: the ``Sensor`` value of the chip.
        steps: the steps, in order; the first is start, the last stop.
        points: the meaning of each confirmation bit, by bit number.
        increasing: steps whose values must rise strictly in this order
            (EC low < high, pH low < mid < high); any of them may be absent.
    """

    name: str
    sensor: int
    steps: tuple[CalibrationStep, ...]
    points: Mapping[int, str]
    increasing: tuple[str, ...] = ()

    def step(self, name: str) -> CalibrationStep:
        """The step called ``name``.

        Raises:
            KeyError: there is none.
        """
        for s in self.steps:
            if s.name == name:
                return s
        raise KeyError(f"{self.name} calibration has no step {name!r}")


def _c(name: str) -> int:
    return CalibrationType.Value(name)


_START_NOTE = (
    "The board stops every other sensor and streams this one at 1 Hz until the "
    "calibration is stopped."
)
_STOP = CalibrationStep(
    "stop",
    _c("STOP_CALIBRATION"),
    "End the calibration. The board then streams every sensor at 10 Hz; the host "
    "re-sends each sensor's configured rate.",
)


@dataclass(frozen=True, slots=True)
class EcProbe:
    """An Atlas conductivity probe, by its cell constant K (Atlas datasheets).

    Attributes:
        k: the cell constant, 1/cm.
        span: the conductivity range it measures, µS/cm.
        low: the dual-point calibration's low standard, µS/cm.
        high: its high standard, µS/cm.
    """

    k: float
    span: tuple[float, float]
    low: float
    high: float


#: The probes whose dual-point standards are known, by K (the config's
#: ``[sensors.ATLAS_SCIENTIFIC__OEM_EC] probe_k``): K 1.0 measures 5-200 000
#: µS/cm and is calibrated at 12 880 and 80 000; K 0.1 measures 0.07-50 000 and
#: is calibrated at 84 and 1 413.
EC_PROBES: Mapping[float, EcProbe] = MappingProxyType(
    {
        1.0: EcProbe(1.0, (5.0, 200_000.0), 12_880.0, 80_000.0),
        0.1: EcProbe(0.1, (0.07, 50_000.0), 84.0, 1_413.0),
    }
)


def _ec_procedure(probe: EcProbe) -> CalibrationProcedure:
    lo, hi = probe.span

    def solution(default: float) -> ValueSpec:
        # The board sends value x 100 as uint32 (§4.8); any value in the span fits.
        return ValueSpec("µS/cm", 100, lo, hi, default)

    return CalibrationProcedure(
        "ec",
        catalog.OEM_EC.sensor,
        (
            CalibrationStep(
                "start", _c("START_EC_CALIBRATION"), f"Start EC calibration. {_START_NOTE}"
            ),
            CalibrationStep(
                "clear",
                _c("CLEAR_EC_CALIBRATION"),
                "Clear the stored EC calibration (optional: the dry step clears it too).",
                optional=True,
                clears=True,
            ),
            CalibrationStep(
                "dry",
                _c("CALIBRATE_EC_DRY"),
                "Rinse the probe, dry it completely and hold it in air. Continue once the "
                "readings have settled.",
                fixed_value=0.0,  # the documented procedure sends 0 (§3.5); the board writes 0
                confirms=0,
                setup=True,
            ),
            CalibrationStep(
                "low",
                _c("CALIBRATE_EC_LOW"),
                f"Put the probe in the low-point standard ({probe.low:,.0f} µS/cm for a "
                f"K {probe.k:g} probe) and wait for the readings to settle. Enter the "
                "standard's conductivity at its present temperature (from the bottle's "
                "table), in µS/cm.",
                value=solution(probe.low),
                confirms=2,
                setup=True,
            ),
            CalibrationStep(
                "high",
                _c("CALIBRATE_EC_HIGH"),
                f"Rinse, then put the probe in the high-point standard ({probe.high:,.0f} "
                f"µS/cm for a K {probe.k:g} probe) and wait for the readings to settle. Enter "
                "its conductivity at its present temperature, in µS/cm. Repeat low and high "
                "if needed; the readings should then be within 2 % of each standard.",
                value=solution(probe.high),
                confirms=3,
                setup=True,
            ),
            _STOP,
        ),
        MappingProxyType({0: "dry", 1: "single", 2: "low", 3: "high"}),
        increasing=("low", "high"),
    )


_EC_BY_K: Mapping[float, CalibrationProcedure] = MappingProxyType(
    {k: _ec_procedure(p) for k, p in EC_PROBES.items()}
)
EC = _EC_BY_K[1.0]

# pH buffers: the board sends value x 1000 as uint32 (§4.8). Each point has a
# window around its datasheet buffer that holds the usual ones (low 1.68, 4.00,
# 4.01; mid 6.86, 7.00, 7.01; high 9.18, 10.00, 10.01, 12.45): a value outside
# is the wrong bottle or a typo, not a buffer.
_PH_LOW = ValueSpec("pH", 1000, 1.0, 6.0, 4.0)
_PH_MID = ValueSpec("pH", 1000, 6.0, 8.0, 7.0)
_PH_HIGH = ValueSpec("pH", 1000, 8.0, 13.0, 10.0)

DO = CalibrationProcedure(
    "do",
    catalog.OEM_DO.sensor,
    (
        CalibrationStep(
            "start", _c("START_DO_CALIBRATION"), f"Start DO calibration. {_START_NOTE}"
        ),
        CalibrationStep(
            "clear",
            _c("CLEAR_DO_CALIBRATION"),
            "Clear the stored DO calibration (optional).",
            optional=True,
            clears=True,
        ),
        # CALIBRATE_DO_HIGH writes 2 (atmospheric) and CALIBRATE_DO_LOW 3 (zero)
        # to the chip (§4.8); atmospheric first, zero optional after it.
        CalibrationStep(
            "high",
            _c("CALIBRATE_DO_HIGH"),
            "Atmospheric point: hold the probe in air, membrane dry and out of the sun, "
            "until the readings have settled.",
            confirms=0,
            setup=True,
        ),
        CalibrationStep(
            "low",
            _c("CALIBRATE_DO_LOW"),
            "Zero point (optional): put the probe in zero-oxygen solution, stir out "
            "bubbles, and wait until the readings have settled near 0.",
            optional=True,
            confirms=1,
            setup=True,
        ),
        _STOP,
    ),
    MappingProxyType({0: "atmospheric", 1: "zero"}),
)

PH = CalibrationProcedure(
    "ph",
    catalog.OEM_PH.sensor,
    (
        CalibrationStep(
            "start", _c("START_PH_CALIBRATION"), f"Start pH calibration. {_START_NOTE}"
        ),
        CalibrationStep(
            "clear",
            _c("CLEAR_PH_CALIBRATION"),
            "Clear the stored pH calibration (optional: the mid point clears it too).",
            optional=True,
            clears=True,
        ),
        # The mid point comes first: calibrating it clears the low and high
        # points (Atlas pH OEM datasheet, as the RIOT ph_oem driver notes).
        CalibrationStep(
            "mid",
            _c("CALIBRATE_PH_MID"),
            "Put the probe in the mid-point buffer (usually pH 7.00) and wait for the "
            "readings to settle. Enter the buffer's pH at its present temperature.",
            value=_PH_MID,
            confirms=1,
            setup=True,
        ),
        CalibrationStep(
            "low",
            _c("CALIBRATE_PH_LOW"),
            "Rinse, then put the probe in the low-point buffer (usually pH 4.00). Enter "
            "its pH at its present temperature.",
            value=_PH_LOW,
            optional=True,
            confirms=0,
            setup=True,
        ),
        CalibrationStep(
            "high",
            _c("CALIBRATE_PH_HIGH"),
            "Rinse, then put the probe in the high-point buffer (usually pH 10.00). Enter "
            "its pH at its present temperature.",
            value=_PH_HIGH,
            optional=True,
            confirms=2,
            setup=True,
        ),
        _STOP,
    ),
    MappingProxyType({0: "low", 1: "mid", 2: "high"}),
    increasing=("low", "mid", "high"),
)

#: The procedures by name, EC for a K 1.0 probe (see :func:`procedure`).
PROCEDURES: Mapping[str, CalibrationProcedure] = MappingProxyType({"ec": EC, "do": DO, "ph": PH})


@dataclass(frozen=True, slots=True)
class CalibrationSettings:
    """What the calibration needs to know of the fitted probes.

    Attributes:
        ec_probe_k: the EC probe's cell constant K, one of :data:`EC_PROBES`
            (0.1 or 1.0): it picks the EC standards and the accepted range
            (the config's ``[sensors.ATLAS_SCIENTIFIC__OEM_EC] probe_k``).
    """

    ec_probe_k: float = 1.0

    def __post_init__(self) -> None:
        k = self.ec_probe_k
        if isinstance(k, bool) or not isinstance(k, int | float) or float(k) not in EC_PROBES:
            known = " or ".join(f"{v:g}" for v in sorted(EC_PROBES))
            raise ValueError(f"ec_probe_k must be {known} (an Atlas K {known} probe), got {k!r}")


def procedure(name: str, settings: CalibrationSettings | None = None) -> CalibrationProcedure:
    """The procedure ``"ec"``, ``"do"`` or ``"ph"`` for the probes ``settings`` describe.

    Raises:
        KeyError: an unknown name.
    """
    if name == "ec":
        k = (settings or CalibrationSettings()).ec_probe_k
        return _EC_BY_K[float(k)]
    return PROCEDURES[name]


@dataclass(frozen=True, slots=True)
class Compensation:
    """One compensation register of a chip (§4.8).

    Attributes:
        name: short name, e.g. ``"ec_temperature"``.
        compensation_type: the ``CompensationType`` value.
        sensor: the chip's ``Sensor`` value.
        quantity: what the chip compensates for.
        unit: the unit of the value.
        high: largest value the register takes (``value x 100`` as uint32).
    """

    name: str
    compensation_type: int
    sensor: int
    quantity: str
    unit: str
    high: float = _UINT32_MAX / 100

    @property
    def type_name(self) -> str:
        return CompensationType.Name(self.compensation_type)


def _comp(name: str, type_name: str, sensor: str, quantity: str, unit: str) -> Compensation:
    return Compensation(
        name, CompensationType.Value(type_name), Sensor.Value(sensor), quantity, unit
    )


#: The compensations by name.
COMPENSATIONS: Mapping[str, Compensation] = MappingProxyType(
    {
        c.name: c
        for c in (
            _comp(
                "ec_temperature",
                "SET_EC_TEMPERATURE_COMPENSATION",
                "ATLAS_SCIENTIFIC__OEM_EC",
                "water temperature",
                "°C",
            ),
            # The DO chip takes the water's *conductivity* for its salinity
            # correction (µS/cm, §1.1, §4.8), not a practical salinity.
            _comp(
                "do_salinity",
                "SET_DO_SALINITY_COMPENSATION",
                "ATLAS_SCIENTIFIC__OEM_DO",
                "water conductivity",
                "µS/cm",
            ),
            _comp(
                "do_pressure",
                "SET_DO_PRESSURE_COMPENSATION",
                "ATLAS_SCIENTIFIC__OEM_DO",
                "air pressure",
                "kPa",
            ),
            _comp(
                "do_temperature",
                "SET_DO_TEMPERATURE_COMPENSATION",
                "ATLAS_SCIENTIFIC__OEM_DO",
                "water temperature",
                "°C",
            ),
            _comp(
                "ph_temperature",
                "SET_PH_TEMPERATURE_COMPENSATION",
                "ATLAS_SCIENTIFIC__OEM_PH",
                "water temperature",
                "°C",
            ),
        )
    }
)


# --------------------------------------------------------------------------- checks and requests


def check_firmware(version: int | None) -> None:
    """Refuse a board whose calibration numbering is not known to be C.

    Raises:
        CalibrationError: ``version`` is None (no announcement seen) or not
            one of :data:`CALIBRATION_FIRMWARE_VERSIONS`.
    """
    if version is None:
        raise CalibrationError(
            "the board's firmware version is unknown (no announcement seen): calibration "
            "numbers changed between firmware releases, so nothing is sent (§6.2 #11)"
        )
    if version not in CALIBRATION_FIRMWARE_VERSIONS:
        known = ", ".join(map(str, sorted(CALIBRATION_FIRMWARE_VERSIONS)))
        raise CalibrationError(
            f"firmware version {version} is not one whose calibration numbering is known "
            f"({known}); nothing is sent (§6.2 #11)"
        )


def validate_value(step: CalibrationStep, value: float | None) -> float | None:
    """The ``calibration_value`` to send for ``step`` given the technician's ``value``.

    Raises:
        CalibrationError: a value is required and missing, given where the
            step takes none, not finite, or outside the step's range.
    """
    spec = step.value
    if spec is None:
        if value is not None:
            raise CalibrationError(f"{step.type_name} takes no value, got {value!r}")
        return step.fixed_value
    if value is None:
        raise CalibrationError(f"{step.type_name} needs a value in {spec.unit}")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CalibrationError(f"{step.type_name}: the value must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or not spec.low <= v <= spec.high:
        raise CalibrationError(
            f"{step.type_name}: the value must be within {spec.low:g}..{spec.high:g} "
            f"{spec.unit}, got {value!r}"
        )
    if round(v * spec.scale) > _UINT32_MAX:  # pragma: no cover - ranges stay below
        raise CalibrationError(f"{step.type_name}: {value!r} does not fit the chip's register")
    return v


def check_values(procedure: CalibrationProcedure, values: Mapping[str, float]) -> dict[str, float]:
    """The values of ``values`` (step name -> value), each checked alone and all in order.

    Each must name a step that takes a value and lie in its range; those of
    the procedure's ``increasing`` steps must rise strictly in that order
    (EC low < high; pH low < mid < high), whichever of them are present.

    Raises:
        ValueRefused: naming the first refused key.
    """
    checked: dict[str, float] = {}
    for name, value in values.items():
        try:
            step = procedure.step(name)
        except KeyError:
            raise ValueRefused(name, f"{procedure.name} calibration has no step {name!r}") from None
        if step.value is None:
            raise ValueRefused(name, f"step {name!r} takes no value")
        try:
            v = validate_value(step, value)
        except CalibrationError as exc:
            raise ValueRefused(name, f"{name}: {exc}") from None
        assert v is not None  # a step with a value spec
        checked[name] = v
    present = [n for n in procedure.increasing if n in checked]
    for below, above in itertools.pairwise(present):
        if not checked[below] < checked[above]:
            order = " < ".join(procedure.increasing)
            raise ValueRefused(
                above,
                f"{procedure.name} {below}={checked[below]:g} must be below "
                f"{above}={checked[above]:g} ({procedure.name} points: {order})",
            )
    return checked


@dataclass(frozen=True, slots=True)
class PlannedStep:
    """One step of a planned run (:func:`plan_calibration`).

    Attributes:
        step: the step.
        run: ``"yes"``, ``"ask"`` (an optional step: ask the technician
            whether to run it) or ``"skip"``.
        value: the value given in advance, checked; None if it is asked for
            (``ask_value``) or the step takes none.
        ask_value: the value is asked for at the terminal (the prompt is the
            technician's word that the probe is in the standard).
        confirm: wait for the technician's confirmation at the terminal
            before the step is sent (the probe dried, in air, in zero-oxygen
            solution).
    """

    step: CalibrationStep
    run: str
    value: float | None = None
    ask_value: bool = False
    confirm: bool = False


def plan_calibration(
    procedure: CalibrationProcedure,
    values: Mapping[str, float],
    ready: frozenset[str] | set[str] = frozenset(),
    *,
    interactive: bool,
    run_optional: bool,
) -> tuple[PlannedStep, ...]:
    """Plan a run before anything is sent.

    Args:
        procedure: the procedure.
        values: values given in advance, by step name (checked by
            :func:`check_values`): the technician's word that the probe is
            in that standard or buffer.
        ready: steps that take no value whose set-up (probe dried, in air,
            in zero-oxygen solution) the technician confirmed in advance.
        interactive: a terminal is there to ask at.
        run_optional: run the optional steps without asking (``--yes``).
            A step given a value or marked ready runs anyway.

    A step that needs the technician (``setup``) waits for them at the
    terminal, whatever ``run_optional`` says, unless its input was given in
    advance; without a terminal that input is required.

    Raises:
        ValueRefused: a value, or their order, is refused; or ``ready`` names
            a step that takes a value or needs no set-up.
        InputNeeded: no terminal, and a step that will run needs input not
            given.
    """
    checked = check_values(procedure, values)
    for name in ready:
        try:
            step = procedure.step(name)
        except KeyError:
            raise ValueRefused(name, f"{procedure.name} calibration has no step {name!r}") from None
        if step.value is not None:
            raise ValueRefused(name, f"step {name!r} takes a value: give {name}=VALUE instead")
        if not step.setup:
            raise ValueRefused(name, f"step {name!r} needs no set-up by hand")
    planned: list[PlannedStep] = []
    missing: list[CalibrationStep] = []
    for step in procedure.steps:
        given = step.name in checked or step.name in ready
        if not step.optional or run_optional or given:
            run = "yes"
        elif interactive:
            run = "ask"
        else:
            run = "skip"
        needs_hand = step.setup and not given
        if run != "skip" and needs_hand and not interactive:
            missing.append(step)
        planned.append(
            PlannedStep(
                step,
                run,
                value=checked.get(step.name),
                ask_value=step.value is not None and step.name not in checked,
                confirm=needs_hand and step.value is None,
            )
        )
    if missing:
        raise InputNeeded(tuple(missing))
    return tuple(planned)


def describe_procedure(procedure: CalibrationProcedure) -> tuple[str, ...]:
    """One line per step, in order: its key, what it takes, its default (``--help``)."""
    lines = []
    for step in procedure.steps:
        notes = []
        if step.confirms is not None and procedure.points[step.confirms] != step.name:
            notes.append(f"{procedure.points[step.confirms]} point")
        if step.value is not None:
            key = f"{step.name}=VALUE"
            notes.append(f"{step.value.unit}, default {step.value.default:g}")
        else:
            key = step.name
            if step.setup:
                notes.append(f"by hand: Enter at the terminal, or --ready {step.name}")
        if step.optional:
            notes.append("optional")
        lines.append(f"{key:<12} {'; '.join(notes)}".rstrip())
    return tuple(lines)


def calibration_request(
    step: CalibrationStep, value: float | None = None, *, time_us: int
) -> SensorRequest:
    """The ``SensorRequest`` for one step (``time`` = ``time_us``, µs since the epoch).

    Raises:
        CalibrationError: as :func:`validate_value`.
    """
    send = validate_value(step, value)
    req = SensorRequest(time=time_us, calibration_type=step.calibration_type)  # type: ignore[arg-type]
    if send is not None:
        req.calibration_value = send
    return req


def validate_compensation(compensation: Compensation, value: float) -> float:
    """The ``compensation_value`` to send.

    Raises:
        CalibrationError: not a finite number, negative (the board casts
            ``value x 100`` to an unsigned register, §4.8), or too large for it.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CalibrationError(f"{compensation.type_name}: the value must be a number")
    v = float(value)
    if not math.isfinite(v):
        raise CalibrationError(f"{compensation.type_name}: the value must be finite, got {value!r}")
    if v < 0.0:
        raise CalibrationError(
            f"{compensation.type_name}: {value!r} {compensation.unit} is negative, which the "
            "board cannot represent (it casts value x 100 to an unsigned register, §4.8)"
        )
    if v > compensation.high:
        raise CalibrationError(
            f"{compensation.type_name}: {value!r} {compensation.unit} does not fit the "
            f"chip's register (at most {compensation.high:g})"
        )
    return v


def compensation_request(
    compensation: Compensation, value: float, *, time_us: int
) -> SensorRequest:
    """The ``SensorRequest`` setting one compensation register. The board sends no reply.

    Raises:
        CalibrationError: as :func:`validate_compensation`.
    """
    v = validate_compensation(compensation, value)
    return SensorRequest(
        time=time_us,
        compensation_type=compensation.compensation_type,  # type: ignore[arg-type]
        compensation_value=v,
    )


def compensation_settings(settings: EngineSettings) -> EngineSettings:
    """The link settings of a ``compensate`` run: learn the firmware version, send
    the one request, configure nothing.

    Every sensor is disabled, so discovery queues no cfg ahead of the
    compensation (cfgs go first, ``specs/protocol.md`` §3) and leaves the
    board's sensors as they were; discovery is not repeated for a sensor
    listed in ``settings`` and not heard, and no metadata refresh is due.
    """
    off = dataclasses.replace(settings.default_sensor, enabled=False)
    return dataclasses.replace(
        settings,
        sensors={k: dataclasses.replace(v, enabled=False) for k, v in settings.sensors.items()},
        default_sensor=off,
        discovery_retries=0,
        metadata_refresh_interval=0.0,
    )


# --------------------------------------------------------------------------- confirmation


@dataclass(frozen=True, slots=True)
class Confirmation:
    """A decoded confirmation register.

    Attributes:
        value: the raw register value.
        points: the calibration points it says are stored, in bit order.
        unknown_bits: bits set that the procedure does not name (0 normally).
    """

    value: int
    points: tuple[str, ...]
    unknown_bits: int

    @property
    def calibrated(self) -> bool:
        """True if any calibration point is stored."""
        return bool(self.points)


def decode_confirmation(procedure: CalibrationProcedure, value: int) -> Confirmation:
    """Decode ``calibration.confirmation`` of the procedure's chip."""
    points = tuple(name for bit, name in sorted(procedure.points.items()) if value >> bit & 1)
    known = sum(1 << bit for bit in procedure.points)
    return Confirmation(value, points, value & ~known)


def step_confirmed(step: CalibrationStep, confirmation: int | None) -> bool | None:
    """Does the confirmation read after ``step`` show that it took effect?

    True or False for a calibrate step (its bit is set) and for clear (the
    register reads 0); None when the register says nothing about the step
    (start, stop) or no confirmation was received.
    """
    if confirmation is None:
        return None
    if step.clears:
        return confirmation == 0
    if step.confirms is None:
        return None
    return bool(confirmation >> step.confirms & 1)
