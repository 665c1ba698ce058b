"""QARTOD thresholds per variable, in ``ioos_qc``'s own configuration vocabulary.

A ``[qc.<variable>.qartod]`` table of the TOML configuration is what
``ioos_qc`` reads under ``<variable>: qartod:`` in its YAML/JSON configs, with
the same test names and argument names::

    [qc.salinity.qartod]
    gross_range_test = {fail_span = [0.0, 42.0], suspect_span = [2.0, 40.0]}
    spike_test = {suspect_threshold = 0.3, fail_threshold = 1.0}
    rate_of_change_test = {threshold = 1.0}
    flat_line_test = {tolerance = 0.0001, suspect_threshold = 10, fail_threshold = 30}

A table given for a variable is that variable's *whole* configuration, as
``ioos_qc`` would run it (a test left out is not run); variables without a
table keep :data:`DEFAULTS`. Thresholds are in the unit of the variable in
the merged science record (:mod:`jaiabot_sensors.record`):
conductivity µS/cm, temperature °C, pressure dbar, depth m, salinity PSU,
dissolved oxygen mg/L, pH, fluorescence in the C-FLUOR's concentration unit;
rates per second; the flat line thresholds are **seconds** (as in ``ioos_qc``,
which converts them to a sample count with the series' sampling interval).

Defaults (``fail_span`` is the sensor span, QARTOD's "sensor range", the
one range of the quantity in :data:`jaiabot_sensors.catalog.QUANTITIES`;
``suspect_span`` is the "user range", plausible water for a JaiaBot):

=================  ==================  ==============  =================================
variable           fail_span           suspect_span    source of the fail span
=================  ==================  ==============  =================================
conductivity       5 .. 200 000 µS/cm  100 .. 70 000   Atlas K 1.0 conductivity probe
temperature        -5 .. 50 °C         -2 .. 35        TSYS01 ±0.1 °C accuracy band
pressure           -10 .. 290 dbar     -1 .. 100       Bar30 (MS5837-30BA) 0-30 bar abs.
depth              -10 .. 290 m        -1 .. 100       the Bar30's span, as depth
salinity           0 .. 42 PSU         2 .. 40         PSS-78 (2-42), Hill ext. below 2
dissolved_oxygen   0 .. 100 mg/L       0 .. 20         Atlas DO 0.01-100+ mg/L
ph                 0 .. 14             6.5 .. 9        Atlas pH 0.001-14.000
fluorescence       0 .. 5              0 .. 4.95       Turner C-FLUOR 0-5 V output
=================  ==================  ==============  =================================

(fluorescence with the default coefficients, offset 0 and coefficient 1,
is the voltage; configure the spans in concentration units when the
coefficients are set.) Spike, rate of change and flat line defaults are set
from the noise and resolution of each sensor (§4.7 register resolution) and
a dive through a thermocline at 0.5 m/s; see ``specs/science.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from jaiabot_sensors import catalog
from jaiabot_sensors._text import shown
from jaiabot_sensors.binding import SettingsError, bind, quote_key

__all__ = [
    "DEFAULTS",
    "DEFAULT_INTERVAL",
    "VARIABLES",
    "FlatLine",
    "GrossRange",
    "QcSettings",
    "RateOfChange",
    "Spike",
    "VariableQc",
    "parse_qc",
]

#: The variables QARTOD runs on, in the merged record's order.
VARIABLES: tuple[str, ...] = (
    "conductivity",
    "temperature",
    "pressure",
    "depth",
    "salinity",
    "dissolved_oxygen",
    "ph",
    "fluorescence",
)


# Every threshold is range-checked where it is built, so that a library user
# gets the same errors as the configuration file: a negative threshold flags
# every sample (|x| > -1 always holds), a reversed span or a suspect range
# wider than the fail range is a typo, not a configuration. Each message
# starts with the argument's name (the binder appends it to the key).


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {shown(value)}")
    return float(value)


def _span(name: str, v: tuple[float, float]) -> tuple[float, float]:
    if not isinstance(v, tuple | list) or len(v) != 2:
        raise ValueError(f"{name} must be [low, high], got {shown(v)}")
    lo, hi = _finite(name, v[0]), _finite(name, v[1])
    if lo > hi:
        raise ValueError(f"{name} must be [low, high] with low <= high, got [{lo:g}, {hi:g}]")
    return (lo, hi)


def _threshold(name: str, value: float | None, *, zero: bool = False) -> None:
    if value is None:
        return
    v = _finite(name, value)
    if v < 0 or (v == 0 and not zero):
        raise ValueError(f"{name} must be {'>= 0' if zero else '> 0'}, got {v:g}")


def _ordered(suspect: str, s: float | None, fail: str, f: float | None) -> None:
    if s is not None and f is not None and s > f:
        raise ValueError(f"{suspect} ({s:g}) must not exceed {fail} ({f:g})")


@dataclass(frozen=True, slots=True)
class GrossRange:
    """``gross_range_test``: outside ``fail_span`` FAIL, outside ``suspect_span`` SUSPECT."""

    fail_span: tuple[float, float]
    suspect_span: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        f = _span("fail_span", self.fail_span)
        object.__setattr__(self, "fail_span", f)
        if self.suspect_span is not None:
            s = _span("suspect_span", self.suspect_span)
            object.__setattr__(self, "suspect_span", s)
            if s[0] < f[0] or s[1] > f[1]:
                raise ValueError(f"suspect_span {s} must fall within fail_span {f}")


@dataclass(frozen=True, slots=True)
class Spike:
    """``spike_test`` (method "average"): |x[n] - (x[n-1] + x[n+1]) / 2| above a threshold."""

    suspect_threshold: float | None = None
    fail_threshold: float | None = None

    def __post_init__(self) -> None:
        _threshold("suspect_threshold", self.suspect_threshold)
        _threshold("fail_threshold", self.fail_threshold)
        _ordered("suspect_threshold", self.suspect_threshold, "fail_threshold", self.fail_threshold)


@dataclass(frozen=True, slots=True)
class RateOfChange:
    """``rate_of_change_test``: |dx/dt| per second above ``threshold`` SUSPECT."""

    threshold: float
    fail_threshold: float | None = None

    def __post_init__(self) -> None:
        _threshold("threshold", self.threshold)
        _threshold("fail_threshold", self.fail_threshold)
        _ordered("threshold", self.threshold, "fail_threshold", self.fail_threshold)


@dataclass(frozen=True, slots=True)
class FlatLine:
    """``flat_line_test``: the range over the last N seconds below ``tolerance``."""

    suspect_threshold: float
    fail_threshold: float
    tolerance: float = 0.0

    def __post_init__(self) -> None:
        # Seconds, >= 0 (0 flags nothing); the tolerance is in the variable's unit.
        _threshold("suspect_threshold", self.suspect_threshold, zero=True)
        _threshold("fail_threshold", self.fail_threshold, zero=True)
        _threshold("tolerance", self.tolerance, zero=True)
        _ordered("suspect_threshold", self.suspect_threshold, "fail_threshold", self.fail_threshold)


@dataclass(frozen=True, slots=True)
class VariableQc:
    """The QARTOD tests of one variable; a test that is None is not run."""

    gross_range_test: GrossRange | None = None
    spike_test: Spike | None = None
    rate_of_change_test: RateOfChange | None = None
    flat_line_test: FlatLine | None = None

    def to_ioos(self) -> dict[str, dict[str, Any]]:
        """The ``ioos_qc`` ``qartod`` section these tests are (for its ``Config``)."""
        out: dict[str, dict[str, Any]] = {}
        if (g := self.gross_range_test) is not None:
            out["gross_range_test"] = {"fail_span": list(g.fail_span)}
            if g.suspect_span is not None:
                out["gross_range_test"]["suspect_span"] = list(g.suspect_span)
        if (s := self.spike_test) is not None:
            out["spike_test"] = {
                "suspect_threshold": s.suspect_threshold,
                "fail_threshold": s.fail_threshold,
            }
        if (r := self.rate_of_change_test) is not None:
            out["rate_of_change_test"] = {"threshold": r.threshold}
            if r.fail_threshold is not None:
                out["rate_of_change_test"]["fail_threshold"] = r.fail_threshold
        if (f := self.flat_line_test) is not None:
            out["flat_line_test"] = {
                "suspect_threshold": f.suspect_threshold,
                "fail_threshold": f.fail_threshold,
                "tolerance": f.tolerance,
            }
        return out


def _v(  # noqa: PLR0917 (a table of defaults, one row a call)
    quantity: str,
    suspect: tuple[float, float],
    spike: tuple[float, float],
    rate: float,
    tolerance: float,
    flat: tuple[float, float] = (10, 30),
) -> VariableQc:
    # The fail span is the quantity's one range (the catalog's, which the
    # drivers' out_of_range checks use too): QARTOD's "sensor range".
    fail = catalog.QUANTITIES[quantity].range
    if fail is None:
        raise ValueError(f"quantity {quantity!r} has no range for a QARTOD fail span")
    return VariableQc(
        GrossRange(fail, suspect),
        Spike(*spike),
        RateOfChange(rate),
        FlatLine(flat[0], flat[1], tolerance),
    )


#: The datasheet defaults (module docstring), by variable.
DEFAULTS: Mapping[str, VariableQc] = MappingProxyType(
    {
        # Register resolution 0.01 µS/cm (§4.7); ~1000 µS/cm per °C near 45 mS/cm.
        "conductivity": _v("conductivity", (100.0, 70000.0), (500.0, 2000.0), 2000.0, 0.005),
        # A 0.8 °C/m thermocline crossed at 0.5 m/s: 0.4 °C/s.
        "temperature": _v("temperature", (-2.0, 35.0), (0.5, 2.0), 1.0, 0.0005),
        # The bot descends at ~0.5 m/s; nothing it does exceeds 2 dbar/s.
        "pressure": _v("pressure", (-1.0, 100.0), (0.5, 2.0), 2.0, 0.0001, (30, 60)),
        "depth": _v("depth", (-1.0, 100.0), (0.5, 2.0), 2.0, 0.0001, (30, 60)),
        "salinity": _v("salinity", (2.0, 40.0), (0.3, 1.0), 1.0, 0.0001),
        # Register resolution 0.01 mg/L: a tolerance below it flags only repeats.
        "dissolved_oxygen": _v("dissolved_oxygen", (0.0, 20.0), (0.5, 2.0), 1.0, 0.005),
        # Register resolution 0.001.
        "ph": _v("ph", (6.5, 9.0), (0.1, 0.5), 0.2, 0.0005),
        # One ADC count is 5/4096 V = 1.2 mV. With the default coefficients
        # (offset 0, coefficient 1) the concentration is the voltage: its span.
        "fluorescence": _v("fluorescence_voltage", (0.0, 4.95), (0.2, 1.0), 1.0, 0.0005),
    }
)


#: s; the default sampling interval, 10 Hz (§3.4 default sample_freq).
DEFAULT_INTERVAL = 0.1


@dataclass(frozen=True, slots=True)
class QcSettings:
    """The QARTOD configuration of every variable.

    Attributes:
        variables: variable name -> its tests (:data:`VARIABLES` with
            :data:`DEFAULTS` unless configured).
        intervals: (sensor, instance) -> its sampling interval in seconds
            (1 / its configured ``sample_rate``), which the flat line test
            counts its thresholds in until the delivered spacing is known
            (:mod:`.reading_qc`); ``default_interval`` for one not listed.
        default_interval: seconds.
    """

    variables: Mapping[str, VariableQc] = field(default_factory=lambda: dict(DEFAULTS))
    intervals: Mapping[Any, float] = field(default_factory=dict)
    default_interval: float = DEFAULT_INTERVAL

    def get(self, variable: str) -> VariableQc | None:
        return self.variables.get(variable)

    def interval_for(self, key: object) -> float:
        return self.intervals.get(key, self.default_interval)


def parse_qc(
    table: Mapping[str, Any] | None,
    *,
    intervals: Mapping[Any, float] | None = None,
    default_interval: float = DEFAULT_INTERVAL,
) -> QcSettings:
    """The ``[qc]`` table of the configuration file as :class:`QcSettings`.

    Each ``[qc.<variable>.qartod]`` table is bound onto :class:`VariableQc`
    (:func:`jaiabot_sensors.binding.bind`: its test names and argument names
    are the dataclasses' fields). ``intervals`` and ``default_interval`` are
    the sensors' sampling intervals (from their configured rates), passed
    through.

    Raises:
        SettingsError: an unknown variable, test or argument, a missing
            argument, or a bad value (the error names the dotted key).
    """
    variables = dict(DEFAULTS)
    for name, sub in (table or {}).items():
        where = f"qc.{quote_key(name)}"
        if name not in VARIABLES:
            raise SettingsError(where, f"unknown variable; one of {', '.join(VARIABLES)}")
        if not isinstance(sub, dict) or set(sub) - {"qartod"}:
            raise SettingsError(where, "expected one table, [qc.<variable>.qartod]")
        tests = sub.get("qartod", {})
        if not isinstance(tests, dict):
            raise SettingsError(f"{where}.qartod", "expected a table of tests")
        spike = tests.get("spike_test")
        if isinstance(spike, dict) and spike.get("method") == "average":
            # ioos_qc's default method, the one implemented here.
            tests = {**tests, "spike_test": {k: v for k, v in spike.items() if k != "method"}}
        # Bound from nothing: a table given is the variable's whole configuration.
        variables[name] = bind(VariableQc, tests, key=f"{where}.qartod")
    return QcSettings(variables, dict(intervals or {}), default_interval)
