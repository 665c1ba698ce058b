"""What the engine counts, and the health snapshot it gives of the link and each sensor."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.events import HostState, SensorState
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.wire import DecoderStats, FrameErrorKind, MessageErrorKind

from .sensor_record import SensorRecord

__all__ = ["Counters", "EngineHealth", "SensorHealth", "sensor_health"]

_log = get_logger("jaiabot_sensors.engine")


@dataclass(frozen=True, slots=True)
class SensorHealth:
    """One (sensor, instance) in a health snapshot."""

    key: SensorKey
    state: SensorState
    enabled: bool
    configured_rate: float
    #: The rate the board was last told to run (the configured one, 1 Hz for
    #: a calibration's target, 10 Hz after STOP_CALIBRATION until our cfg).
    expected_rate: float
    #: From the board's ticks, at the rate it really delivers (None unless STREAMING).
    achieved_rate: float | None
    last_sample_age: float | None
    samples: int
    samples_lost: int
    cfgs_sent: int
    init_failed: bool
    firmware_version: int | None
    calibration_confirmation: int | None
    required: bool = True
    #: Longest interval between two samples (s), the gaps of unplugs, stale
    #: spells and resets included (specs/protocol.md §4, "Rate and loss");
    #: None before two samples.
    longest_gap: float | None = None

    def to_json(self) -> dict[str, Any]:
        """One object of the health line's ``sensors`` (``specs/json.md`` §6)."""
        return {
            "sensor": self.key.name,
            "instance": self.key.instance,
            "state": self.state.value,
            "configured_rate": self.configured_rate,
            "achieved_rate": self.achieved_rate,
            "last_sample_age": self.last_sample_age,
            "samples": self.samples,
            "samples_lost": self.samples_lost,
            "required": self.required,
            "longest_gap": self.longest_gap,
        }


@dataclass(frozen=True, slots=True)
class EngineHealth:
    """The link and every sensor, as the engine sees them at ``now``."""

    now: float
    host_state: HostState
    state_age: float
    connected: bool
    board_version: int | None
    frames_ok: int
    frames_recovered: int
    frame_errors: dict[str, int]
    message_errors: dict[str, int]
    bytes_in: int
    bytes_dropped: int
    last_frame_age: float | None
    resets: int
    connections: int
    requests_sent: int
    commands_queued: int
    unannounced_samples: int
    disabled_samples: int
    unknown_sensors: int
    sensors: tuple[SensorHealth, ...]
    #: Announcements of sensor NONE (1), ignored (§4.11).
    none_announcements: int = 0
    #: Fields of a valid SensorData this schema does not know, by tag: ``"19"``
    #: for a top-level one (a payload under a tag the host lacks, §4.12),
    #: ``"oem_ec.9"`` for one inside a known payload.
    unknown_fields: dict[str, int] = dataclasses.field(default_factory=dict)
    #: STOP_CALIBRATIONs the engine sent itself to end a calibration an
    #: earlier session left running (§4.2, §6.2 #19).
    calibrations_ended: int = 0
    #: Samples under a ``SensorData`` payload field that no sensor type of
    #: the catalog claims, by field (also counted in ``unknown_sensors``).
    uncatalogued_payloads: dict[str, int] = dataclasses.field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The engine's keys of the health line (``specs/json.md`` §6); the
        link (``runtime.LinkHealth``) adds its own around them."""
        return {
            "host_state": self.host_state.value,
            "state_age": round(self.state_age, 3),
            "board_version": self.board_version,
            "frames_ok": self.frames_ok,
            "frame_errors": self.frame_errors,
            "message_errors": self.message_errors,
            "resets": self.resets,
            "none_announcements": self.none_announcements,
            "unknown_fields": self.unknown_fields,
            "uncatalogued_payloads": self.uncatalogued_payloads,
            "calibrations_ended": self.calibrations_ended,
            "sensors": [s.to_json() for s in self.sensors],
        }

    @property
    def frame_errors_total(self) -> int:
        return sum(n for k, n in self.frame_errors.items() if k != FrameErrorKind.EMPTY.value)


@dataclass(slots=True)
class Counters:
    """The engine's counts of what it saw and did, for :class:`EngineHealth`."""

    message_errors: dict[str, int] = dataclasses.field(
        default_factory=lambda: dict.fromkeys((k.value for k in MessageErrorKind), 0)
    )
    resets: int = 0
    connections: int = 0
    requests_sent: int = 0
    unannounced: int = 0
    disabled_samples: int = 0
    unknown_sensors: int = 0
    none_announcements: int = 0
    unknown_fields: dict[str, int] = dataclasses.field(default_factory=dict)
    calibrations_ended: int = 0
    uncatalogued_payloads: dict[str, int] = dataclasses.field(default_factory=dict)

    def unknown_field(self, tag: str) -> None:
        """Count a field this schema does not know; warn once per tag."""
        count = self.unknown_fields.get(tag, 0)
        if count == 0:
            _log.warning(
                "unknown_field",
                field=tag,
                detail="SensorData carries a field this host does not know; counted, not used",
            )
        self.unknown_fields[tag] = count + 1

    def snapshot(
        self,
        now: float,
        *,
        host_state: HostState,
        state_age: float,
        board_version: int | None,
        decoder: DecoderStats,
        last_frame_at: float | None,
        commands_queued: int,
        sensors: Iterable[SensorRecord],
    ) -> EngineHealth:
        """The health of the link at ``now``, these counts included."""
        return EngineHealth(
            now=now,
            host_state=host_state,
            state_age=state_age,
            connected=host_state is not HostState.IDLE,
            board_version=board_version,
            frames_ok=decoder.frames,
            frames_recovered=decoder.recovered,
            frame_errors={k.value: n for k, n in decoder.errors.items()},
            message_errors=dict(self.message_errors),
            bytes_in=decoder.bytes_in,
            bytes_dropped=decoder.bytes_dropped,
            last_frame_age=now - last_frame_at if last_frame_at is not None else None,
            resets=self.resets,
            connections=self.connections,
            requests_sent=self.requests_sent,
            commands_queued=commands_queued,
            unannounced_samples=self.unannounced,
            disabled_samples=self.disabled_samples,
            unknown_sensors=self.unknown_sensors,
            sensors=tuple(sensor_health(s, now) for s in sensors),
            none_announcements=self.none_announcements,
            unknown_fields=dict(self.unknown_fields),
            calibrations_ended=self.calibrations_ended,
            uncatalogued_payloads=dict(self.uncatalogued_payloads),
        )


def sensor_health(s: SensorRecord, now: float) -> SensorHealth:
    """One sensor's line of the health snapshot at ``now``."""
    info = s.info
    return SensorHealth(
        key=s.key,
        state=s.state,
        enabled=s.settings.enabled,
        configured_rate=float(s.settings.sample_rate),
        expected_rate=1000.0 / s.period_ms,
        achieved_rate=(
            1000.0 / s.ewma_period_ms
            if s.ewma_period_ms and s.state is SensorState.STREAMING
            else None
        ),
        last_sample_age=now - s.last_sample_at if s.last_sample_at is not None else None,
        samples=s.samples,
        samples_lost=s.samples_lost,
        cfgs_sent=s.cfgs_sent,
        init_failed=s.init_failed,
        firmware_version=info.payload_board_version,
        calibration_confirmation=info.calibration_confirmation,
        required=s.settings.required,
        longest_gap=s.longest_gap_ms / 1000.0 if s.longest_gap_ms is not None else None,
    )
