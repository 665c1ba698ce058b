"""Settings the protocol engine runs with: per-sensor rates, timeouts, cfg extras.

Plain frozen values with defaults that work with no configuration file
(``jaiabot_sensors.config`` reads them from TOML). The defaults follow the
original host (10 Hz, §1.8, §3.4) where that was sound,
and are tighter where it was not (its 20 s cfg resend, §6.2 #17).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

from jaiabot_sensors import catalog
from jaiabot_sensors.binding import setting
from jaiabot_sensors.catalog import SensorKey

__all__ = [
    "DEFAULT_SAMPLE_RATE",
    "EngineSettings",
    "FluorometerCoefficients",
    "SensorKey",
    "SensorSettings",
]

#: Hz; the board's default and the original host's (§1.8).
DEFAULT_SAMPLE_RATE = 10

C_FLUOR = catalog.C_FLUOR.sensor


#: Bound on a fluorometer offset or coefficient: physically absurd beyond, and
#: it keeps the ten-digit text a finite number (see cfg_pairs).
_MAX_COEFFICIENT = 1e30


@dataclass(frozen=True, slots=True)
class FluorometerCoefficients:
    """What the board needs to turn a C-FLUOR voltage into a concentration.

    The board computes ``(V * 5/3.3 - offset) * coefficient`` (§3.6). The
    three are always sent together, in this order, because P2 boards read
    them by position and P3 boards by key (§4.6, §6.2 #14).
    """

    offset: float = setting(0.0, doc="subtracted by the board", unit="V", limits="|x| < 1e30")
    coefficient: float = setting(1.0, doc="probe units per volt", limits="|x| < 1e30")
    serial_number: int = setting(0, doc="the probe's serial number", limits="an int32")

    def __post_init__(self) -> None:
        for name in ("offset", "coefficient"):
            value = getattr(self, name)
            if not (math.isfinite(value) and abs(value) < _MAX_COEFFICIENT):
                raise ValueError(f"fluorometer {name} must be finite and below 1e30, got {value}")
        if not -(2**31) <= self.serial_number < 2**31:
            raise ValueError("fluorometer serial_number must fit an int32")

    def cfg_pairs(self) -> tuple[tuple[str, str], ...]:
        """The cfg key/value strings, in the order the board expects.

        Ten significant digits: more than the board's ``atof`` into a float
        keeps (about 7), unlike the original's ``%f``, which turned 0.0000123
        into "0.000012" (§6.2 #14); and at most 16 characters each, so that the
        cfg of the second channel with all three stays a frame under 128 bytes
        (a full ``repr`` can reach 135, §2.4).
        """
        return (
            ("offset", format(float(self.offset), ".10g")),
            ("coefficient", format(float(self.coefficient), ".10g")),
            ("serial_number", str(int(self.serial_number))),
        )


#: Seconds; the floor of ``EngineSettings.silence_timeout`` (see its check).
_MIN_SILENCE = 1.5
#: Seconds; the floor of ``EngineSettings.solicit_window``.
_MIN_SOLICIT_WINDOW = 1.0


def _finite(name: str, value: object) -> None:
    """Raise unless ``value`` is a finite real number (NaN and inf pass no ``<``)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value}")


def _positive(name: str, value: float) -> None:
    _finite(name, value)
    if not value > 0:
        raise ValueError(f"{name} must be > 0 s, got {value}")


def _integer(name: str, value: object, least: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    if value < least:
        raise ValueError(f"{name} must be >= {least}, got {value}")


@dataclass(frozen=True, slots=True)
class SensorSettings:
    """How one (sensor, instance) is configured and watched.

    Attributes:
        enabled: configure and watch it when announced. The board always
            announces both fluorometer channels and the AML (it cannot detect
            them, §6.2 #20), so the second fluorometer is off by default.
        sample_rate: integer Hz >= 1; the board truncates to an integer and
            divides 1000 by it (§4.3, §6.2 #9).
        first_sample_timeout: seconds after a cfg is sent before it is
            re-sent if no sample came.
        max_cfg_attempts: cfg sends without a sample before the sensor is
            reported failed; it is then retried every ``failed_retry_interval``.
        stale_periods: missed sample periods after which a streaming sensor
            is reported stale (and its cfg re-sent).
        fluorometer: C-FLUOR only: the coefficients sent with its cfg.
        required: a sensor that never streams is a failure (FAILED after
            ``max_cfg_attempts`` cfgs; the dry run fails). An optional one that
            sends nothing after its first cfg is "announced, no data"
            (``SILENT``): nothing waits for it and its cfg is re-sent at most
            ``max_cfg_attempts`` times. The AML is optional unless its own
            settings say otherwise: the board announces it whether a probe is
            fitted or not (§4.12), and the original host judged it only after
            its first reading (§3.3). A sensor first announced after a
            calibration command (ours, or one the board's NONE announcement
            tells of) is optional too: the firmware then announces absent
            hardware (§4.11).
    """

    enabled: bool = setting(True, doc="configure and watch it when announced")
    sample_rate: int = setting(
        DEFAULT_SAMPLE_RATE, doc="integer rate", unit="Hz", limits="1..100, §4.3, §6.2 #9"
    )
    first_sample_timeout: float = setting(
        3.0, doc="after a cfg, before it is re-sent", unit="s", limits="> 0"
    )
    max_cfg_attempts: int = setting(4, doc="unanswered cfgs before it is failed", limits=">= 1")
    failed_retry_interval: float = setting(
        60.0, doc="between retries of a failed sensor", unit="s", limits="> 0"
    )
    stale_periods: float = setting(5.0, doc="missed periods before it is stale", limits=">= 1")
    min_stale_timeout: float = setting(
        1.0, doc="the shortest stale timeout", unit="s", limits="> 0"
    )
    # The file sets it in a C-FLUOR's own table only ([sensors."TURNER__C_FLUOR/2".fluorometer]).
    fluorometer: FluorometerCoefficients | None = setting(
        None, doc="C-FLUOR: the coefficients sent in its cfg", table=False
    )
    required: bool = setting(True, doc="never streaming is a failure (AML: false, §4.12)")

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise TypeError(f"enabled must be true or false, got {self.enabled!r}")
        if not isinstance(self.required, bool):
            raise TypeError(f"required must be true or false, got {self.required!r}")
        if isinstance(self.sample_rate, bool) or not isinstance(self.sample_rate, int):
            raise TypeError(f"sample_rate must be an integer (Hz), got {self.sample_rate!r}")
        if not 1 <= self.sample_rate <= 100:
            raise ValueError(f"sample_rate must be 1..100 Hz, got {self.sample_rate}")
        _positive("first_sample_timeout", self.first_sample_timeout)
        _positive("failed_retry_interval", self.failed_retry_interval)
        _positive("min_stale_timeout", self.min_stale_timeout)
        _integer("max_cfg_attempts", self.max_cfg_attempts, 1)
        _finite("stale_periods", self.stale_periods)
        if self.stale_periods < 1:
            raise ValueError(f"stale_periods must be >= 1, got {self.stale_periods}")

    @property
    def period_ms(self) -> int:
        """The period the board will use: ``int(1000 / int(hz))`` ms (§4.3)."""
        return 1000 // self.sample_rate

    def stale_timeout(self, period_ms: int | None = None) -> float:
        """Seconds without a sample after which a streaming sensor is stale.

        ``period_ms`` is the period the board runs the sensor at now (1 s
        while it is a calibration's target); None means the configured one.
        """
        period = self.period_ms if period_ms is None else period_ms
        return max(self.min_stale_timeout, self.stale_periods * period / 1000.0)


#: Off unless listed in ``EngineSettings.sensors``: the board always announces
#: a second fluorometer channel, which reads a valid 0 when nothing is fitted.
SECOND_FLUOROMETER = catalog.C_FLUOR.key(2)

#: Optional unless listed in ``EngineSettings.sensors``: the board announces
#: the AML whether a probe is fitted or not, and then never sends (§4.12).
AML = catalog.AML.key()


@dataclass(frozen=True, slots=True)
class EngineSettings:
    """Link-level timing and the per-sensor settings.

    Attributes:
        sensors: settings per (sensor, instance); a key not listed gets
            ``default_sensor`` (the second fluorometer: disabled).
        min_send_interval: seconds between two frames to the board. The board
            processes one request per second and loses a frame that shares an
            idle window with another (§2.4, §4.4), so 1.1 s.
        discovery_backoff: first and maximum interval between metadata
            requests while the board does not answer.
        discovery_quiet: seconds after the last announcement before discovery
            is over (the board sends no count).
        silence_timeout: no valid frame for this long while sensors should be
            streaming: back to discovery.
        solicit_window: seconds after a metadata request or calibration
            command during which announcements count as answers; metadata of a
            known sensor outside it means the board restarted.
        reset_tolerance: seconds by which the board's boot time, estimated
            from each frame as ``now - tick``, may move later before it counts
            as a reset (a backwards tick moves it by the tick's fall).
        metadata_refresh_interval: seconds between metadata requests once
            discovery is over, to notice sensors that appear or recover; 0 off.
        max_queued_requests: bound on the outgoing command queue.
        avoid_zero_crc_lsb: nudge ``time`` so that old boards lose no request
            (see :func:`jaiabot_sensors.wire.encode_request`).
        discovery_retries: metadata requests sent again, at once (paced),
            when discovery ends without a sensor it should have heard (one
            known before an unplug or silence, or listed in ``sensors``), or
            with a frame lost to corruption during the burst; 0 off.
    """

    # The file's [sensors.<name>] and [sensor_defaults] tables, not keys of [link].
    sensors: Mapping[SensorKey, SensorSettings] = setting(
        default_factory=dict, doc="[sensors.<name>] tables", table=False
    )
    default_sensor: SensorSettings = setting(
        default_factory=SensorSettings, doc="the [sensor_defaults] table", table=False
    )
    min_send_interval: float = setting(
        1.1, doc="between frames to the board", unit="s", limits=">= 1, §4.4"
    )
    discovery_backoff: tuple[float, float] = setting(
        (1.0, 30.0), doc="first and longest metadata retry", unit="s", limits="0 < first <= max"
    )
    discovery_quiet: float = setting(
        0.5, doc="after the last announcement: discovery over", unit="s", limits="> 0"
    )
    silence_timeout: float = setting(
        5.0,
        doc="without a valid frame: back to discovery",
        unit="s",
        limits=">= 1.5 and >= min_send_interval + 0.4",
    )
    solicit_window: float = setting(
        4.0, doc="after a request, announcements answer it", unit="s", limits=">= 1"
    )
    reset_tolerance: float = setting(
        2.0, doc="the board's estimated boot time may move", unit="s", limits="> 0"
    )
    metadata_refresh_interval: float = setting(
        60.0,
        doc="between metadata requests once streaming",
        unit="s",
        limits="0 off, else >= solicit_window",
    )
    max_queued_requests: int = setting(30, doc="bound on the outgoing command queue", limits=">= 1")
    avoid_zero_crc_lsb: bool = setting(True, doc="nudge `time` for old boards' decoder (§6.2 #1)")
    discovery_retries: int = setting(
        2, doc="metadata asked again when a sensor is missed", limits="0..10"
    )

    def __post_init__(self) -> None:
        if (
            isinstance(self.discovery_retries, bool)
            or not isinstance(self.discovery_retries, int)
            or not 0 <= self.discovery_retries <= 10
        ):
            raise ValueError(f"discovery_retries must be 0..10, got {self.discovery_retries!r}")
        _finite("min_send_interval", self.min_send_interval)
        if self.min_send_interval < 1.0:
            raise ValueError(
                "min_send_interval below 1 s overruns the board's request queue, "
                f"got {self.min_send_interval}"
            )
        first, cap = self.discovery_backoff
        _finite("discovery_backoff", first)
        _finite("discovery_backoff", cap)
        if not 0 < first <= cap:
            raise ValueError("discovery_backoff must be (first, max) with 0 < first <= max")
        _positive("discovery_quiet", self.discovery_quiet)
        _positive("reset_tolerance", self.reset_tolerance)
        _finite("silence_timeout", self.silence_timeout)
        # The slowest stream the board sends is 1 Hz (sample_rate 1, or a
        # calibration's target, §4.8), and a request is answered within a
        # paced send plus the board's 1 s request cycle (§4.4): silence
        # shorter than that is a false alarm that sends a healthy link back
        # to discovery every few seconds.
        least = max(_MIN_SILENCE, self.min_send_interval + 0.4)
        if self.silence_timeout < least:
            raise ValueError(
                f"silence_timeout must be >= {least:g} s (1.5 periods of a 1 Hz stream, "
                f"above min_send_interval), got {self.silence_timeout}"
            )
        _finite("solicit_window", self.solicit_window)
        if self.solicit_window < _MIN_SOLICIT_WINDOW:
            raise ValueError(
                "solicit_window must be >= 1 s (the board answers a request within its "
                f"1 s request cycle, §4.4), got {self.solicit_window}"
            )
        refresh = self.metadata_refresh_interval
        _finite("metadata_refresh_interval", refresh)
        if refresh != 0 and refresh < self.solicit_window:
            raise ValueError(
                "metadata_refresh_interval must be 0 (off) or >= solicit_window "
                f"({self.solicit_window:g} s: one refresh's answers before the next), "
                f"got {refresh}"
            )
        _integer("max_queued_requests", self.max_queued_requests, 1)
        if not isinstance(self.avoid_zero_crc_lsb, bool):
            raise TypeError(
                f"avoid_zero_crc_lsb must be true or false, got {self.avoid_zero_crc_lsb!r}"
            )

    def for_sensor(self, key: SensorKey) -> SensorSettings:
        """The settings of one (sensor, instance).

        A key not in ``sensors`` gets ``default_sensor``, except the second
        fluorometer, which is then disabled (§6.2 #20), and the AML, which is
        then optional (§4.12).
        """
        settings = self.sensors.get(key)
        if settings is not None:
            return settings
        # The catalog says which instances are on and which types optional.
        entry = catalog.by_sensor(key.sensor)
        if entry is not None:
            if not entry.enabled_by_default(key.instance):
                return replace(self.default_sensor, enabled=False)
            if not entry.required:
                return replace(self.default_sensor, required=False)
        return self.default_sensor
