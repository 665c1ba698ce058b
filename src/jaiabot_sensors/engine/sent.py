"""What each kind of request changes once it has left for the board.

==========  ================================================================
request     once sent
==========  ================================================================
metadata    the solicit window opens; a repeat's answer is awaited
cfg         its sensor counts a cfg attempt, CONFIGURING from ANNOUNCED/FAILED
STOP        as a calibration command (below)
command     START_x: CALIBRATING, the target at 1 Hz, every other sensor
            STOPPED; STOP_CALIBRATION: every rate 10 Hz, every cfg again;
            ENTER_BOOTLOADER_MODE: BOOTLOADER, nothing more is sent
==========  ================================================================
"""

from __future__ import annotations

from jaiabot_sensors.events import HostState, SensorState
from jaiabot_sensors.messages import CalibrationType

from .commands import START_TARGETS, STOP
from .discovery import Discovery
from .host import Host
from .scheduler import Outgoing, Request, SendScheduler
from .sensors import Sensors
from .session import BoardSession

__all__ = ["AfterSend"]

S = SensorState

_BOARD_DEFAULT_PERIOD_MS = 100  # STOP_CALIBRATION puts every sensor at 10 Hz (§4.8)


class AfterSend:
    """Applies the module's table to a request that has just left."""

    def __init__(
        self,
        *,
        host: Host,
        sensors: Sensors,
        discovery: Discovery,
        scheduler: SendScheduler,
        session: BoardSession,
    ) -> None:
        self._host = host
        self._sensors = sensors
        self._discovery = discovery
        self._scheduler = scheduler
        self._session = session
        self._by_kind = {
            Request.STOP: self._command,
            Request.METADATA: self._metadata,
            Request.CFG: self._cfg,
            Request.COMMAND: self._command,
        }

    def __call__(self, item: Outgoing, now: float) -> None:
        self._by_kind[item.kind](item, now)

    def _metadata(self, item: Outgoing, now: float) -> None:
        self._discovery.metadata_sent(now, discovering=self._host.state is HostState.DISCOVERY)

    def _cfg(self, item: Outgoing, now: float) -> None:
        sensor = item.sensor
        assert sensor is not None
        sensor.cfg_attempts += 1
        sensor.cfgs_sent += 1
        sensor.cfg_sent_at = now
        sensor.period_ms = sensor.settings.period_ms
        if sensor.state in (S.ANNOUNCED, S.FAILED):
            self._sensors.fire(sensor, "send_cfg", now, "cfg sent")

    def _command(self, item: Outgoing, now: float) -> None:
        req = item.request
        if req.HasField("mcu_command"):
            self._host.fire("enter_bootloader", now, "ENTER_BOOTLOADER_MODE sent")
            self._scheduler.clear()
            return
        if not req.HasField("calibration_type"):
            return
        ctype = req.calibration_type
        # From now on the board announces NONE and every entry (§4.11).
        self._session.host_calibrated = True
        # Every calibration command is answered by a full metadata burst.
        self._discovery.solicit(now)
        target = START_TARGETS.get(ctype)
        # No cfg waits here to be cancelled: a command leaves only when no cfg
        # does (the scheduler's order).
        self._session.start_sent_at = now if target is not None else None
        name = CalibrationType.Name(ctype)
        if target is not None:
            self._host.fire("start_calibration", now, name)
            self._sensors.calibration_started(target, name, now)
        elif ctype == STOP:
            self._host.fire("stop_calibration", now, "STOP_CALIBRATION sent")
            self._sensors.reconfigure_all(
                now, "STOP_CALIBRATION reset every rate to 10 Hz", _BOARD_DEFAULT_PERIOD_MS
            )
