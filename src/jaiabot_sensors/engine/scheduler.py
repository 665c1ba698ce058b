"""The send scheduler: what goes to the board next, and the board's pacing.

The board processes one request per second from a queue, and a second frame
in the same idle window is lost (§2.4, §4.4): one frame per
``min_send_interval``, the most urgent first. The order, highest first:

==========  ==========================================================  ==========
request     why it is wanted                                            order
==========  ==========================================================  ==========
STOP        a board left calibrating, or a START_x around a reset       1
metadata    discovery, a repeat, a sensor streaming unannounced         2
cfg         a sensor to (re)configure, in the order they were queued    3
metadata    the periodic refresh, or after a reset: after the cfgs      4
command     calibration, compensation, bootloader, as queued            5
==========  ==========================================================  ==========
"""

from __future__ import annotations

import enum
import math
from collections import OrderedDict, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.events import CommandSent, Event, FrameRejected, command_of
from jaiabot_sensors.messages import Configuration, SensorRequest
from jaiabot_sensors.settings import (
    C_FLUOR,
    EngineSettings,
    FluorometerCoefficients,
    SensorKey,
)
from jaiabot_sensors.wire import EncodeError, MessageError, MessageErrorKind, encode_request

from .commands import Command, CommandRefused
from .health import Counters
from .sensor_record import SensorRecord

__all__ = ["Outgoing", "Request", "SendScheduler", "cfg_request"]

_log = get_logger("jaiabot_sensors.engine")


class Request(enum.Enum):
    """The kinds of request the scheduler sends (see the module's table)."""

    STOP = "stop"
    METADATA = "metadata"
    CFG = "cfg"
    COMMAND = "command"


@dataclass(frozen=True, slots=True)
class Outgoing:
    """The request chosen to go next; ``sensor`` is the cfg's."""

    kind: Request
    request: SensorRequest
    what: str
    sensor: SensorRecord | None = None


class SendScheduler:
    """The requests that wait, their order, their pacing, and the bytes to write."""

    def __init__(
        self,
        settings: EngineSettings,
        sensors: Mapping[SensorKey, SensorRecord],
        counters: Counters,
        emit: Callable[[Event], None],
        epoch_offset: float,
    ) -> None:
        self._settings = settings
        self._sensors = sensors
        self._counters = counters
        self._emit = emit
        self._epoch_offset = epoch_offset
        #: Why a STOP_CALIBRATION must go before anything else; None if none must.
        self.stop_reason: str | None = None
        self.want_metadata = False
        #: A metadata request that may wait for the cfgs (periodic refresh, after
        #: a reset): data resumes first, the new sensor set is learnt after.
        self.want_refresh = False
        self._cfg_queue: OrderedDict[SensorKey, None] = OrderedDict()
        self._commands: deque[Command] = deque()
        self._last_send = -math.inf
        #: Bytes for the port, at most one frame.
        self.out = bytearray()

    def has_work(self) -> bool:
        return bool(
            self.stop_reason is not None
            or self.want_metadata
            or self._cfg_queue
            or self.want_refresh
            or self._commands
        )

    def due(self) -> float | None:
        """When the next request may go (the board's pacing), if one waits."""
        return self._last_send + self._settings.min_send_interval if self.has_work() else None

    @property
    def commands_queued(self) -> int:
        return len(self._commands)

    def cfg_queued(self, key: SensorKey) -> bool:
        return key in self._cfg_queue

    def queue_cfg(self, sensor: SensorRecord) -> None:
        self._cfg_queue[sensor.key] = None

    def cancel_cfg(self, sensor: SensorRecord) -> None:
        self._cfg_queue.pop(sensor.key, None)

    def queue_command(self, cmd: Command) -> None:
        """A caller's command, after those queued (the caller checked a board is there).

        Raises:
            CommandRefused: ``max_queued_requests`` wait already.
        """
        if len(self._commands) >= self._settings.max_queued_requests:
            raise CommandRefused(f"{cmd.what}: {len(self._commands)} commands already queued")
        self._commands.append(cmd)

    def command_first(self, cmd: Command) -> None:
        """A command ahead of everything else: nothing queued behind it would be read."""
        self._commands.appendleft(cmd)

    def clear_commands(self) -> None:
        self._commands.clear()

    def clear(self) -> None:
        """Nothing waits any more (the link went, the board was lost or erased)."""
        # (the metadata wishes need no clearing: what follows is IDLE or
        # BOOTLOADER, which send nothing, or a discovery, whose first request
        # clears them)
        self.stop_reason = None
        self._cfg_queue.clear()
        self._commands.clear()

    def pop_next(self) -> Outgoing | None:
        """Take the most urgent request (the module's table), or None if none waits.

        A cfg's sensor no longer waits for ours once it is taken, sent or
        refused (:class:`EncodeError`): samples at the board's rate count from
        now on.
        """
        if self.stop_reason is not None:
            what = f"calibration STOP_CALIBRATION ({self.stop_reason})"
            self.stop_reason = None
            return Outgoing(Request.STOP, SensorRequest(calibration_type="STOP_CALIBRATION"), what)
        if self.want_metadata or (self.want_refresh and not self._cfg_queue):
            self.want_metadata = self.want_refresh = False
            return Outgoing(
                Request.METADATA, SensorRequest(request_metadata=True), "request_metadata"
            )
        if self._cfg_queue:
            key, _ = self._cfg_queue.popitem(last=False)
            sensor = self._sensors[key]
            sensor.cfg_owed = False
            what = f"cfg {key} {sensor.settings.sample_rate} Hz"
            return Outgoing(Request.CFG, cfg_request(sensor), what, sensor)
        if self._commands:
            cmd = self._commands.popleft()
            return Outgoing(Request.COMMAND, cmd.request, cmd.what)
        return None

    def send(self, item: Outgoing, now: float) -> bool:
        """Frame ``item`` for the port at ``now``; False if it cannot be framed."""
        req = item.request
        req.time = max(0, int((now + self._epoch_offset) * 1_000_000))
        try:
            frame = encode_request(req, avoid_zero_crc_lsb=self._settings.avoid_zero_crc_lsb)
        except EncodeError as exc:
            # A settings value (e.g. a huge fluorometer string) made a frame the
            # board cannot take: report it, never send it.
            _log.error("request_not_sent", what=item.what, error=str(exc))
            self._emit(
                FrameRejected(now, MessageError(MessageErrorKind.DECODE, f"{item.what}: {exc}"))
            )
            return False
        self.out += frame
        self._last_send = now
        self._counters.requests_sent += 1
        self._emit(CommandSent(now, item.what, len(frame), command_of(req)))
        return True


def cfg_request(sensor: SensorRecord) -> SensorRequest:
    """The cfg request that configures ``sensor`` as its settings say."""
    cfg = Configuration(sensor=sensor.key.sensor)  # type: ignore[arg-type]
    cfg.sample_freq = float(sensor.settings.sample_rate)
    if sensor.key.sensor == C_FLUOR:
        # All three, in this order, always: P2 boards read them by
        # position, P3 boards by key (§4.6, §6.2 #14).
        coeffs = sensor.settings.fluorometer or FluorometerCoefficients()
        for k, v in coeffs.cfg_pairs():
            cfg.cfg.add(key=k, value=v)
    if sensor.key.instance != 1:
        # Only P3 boards know the field; omitted means instance 1 (§9.1 #5).
        cfg.instance = sensor.key.instance  # type: ignore[assignment]
    req = SensorRequest()
    req.cfg.CopyFrom(cfg)
    return req
