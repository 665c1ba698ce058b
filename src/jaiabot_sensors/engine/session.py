"""One board session, and the diagnosis "the board was left calibrating".

A board session runs from the port opening, or from a reset the engine saw,
to the next of either. What happened in it decides whether a required
sensor's unanswered cfg means that an earlier session's calibration still
runs on the board (:meth:`BoardSession.left_calibrating`).
"""

from __future__ import annotations

from jaiabot_sensors import catalog

from .sensor_record import SensorRecord

__all__ = ["BoardSession"]

_TSYS01 = catalog.TSYS01.sensor


class BoardSession:
    """What the host knows of the board since its session began."""

    def __init__(self) -> None:
        #: A calibration command of ours left (from then on the board
        #: announces NONE and every entry, §4.11).
        self.host_calibrated = False
        #: The board announced NONE: someone's calibration command ran since it booted.
        self.board_calibrated = False
        #: It booted while we watched: no calibration command but ours reached it since.
        self.rebooted = False
        #: Data came under a tag this schema lacks (the board streams).
        self.streams_unknown = False
        #: When a START_x left, if the latest calibration command was one.
        self.start_sent_at: float | None = None

    def begin(self, *, rebooted: bool) -> None:
        """A board we know nothing about yet: the port opened, or it rebooted.

        ``rebooted``: it booted while we watched, so no calibration command
        but ours can have reached it since.
        """
        self.host_calibrated = False
        self.board_calibrated = False
        self.rebooted = rebooted
        self.streams_unknown = False

    def left_calibrating(self, sensor: SensorRecord, *, required: bool) -> str | None:
        """A cfg went unanswered: why the board is probably still calibrating, or None.

        A board left in calibration by an earlier session (a killed
        ``calibrate``) keeps every sensor but the target STOPPED and ignores
        their cfgs until STOP_CALIBRATION (§4.2, §4.8), and neither side says
        so. A healthy board answers every cfg of an announced sensor with data,
        even an empty sub-message when the read fails (§4.7), so a required
        (``required``: as configured) sensor's unanswered cfg, in a board
        session that began with the port opening (a board seen rebooting has
        every sensor INITIALIZED) and in which we sent no calibration command,
        is the sign. One lost cfg is not enough: a STOP costs every configured
        rate (10 Hz until each cfg is re-sent, one a second). So the sign must
        be corroborated:

        * NONE announced: a calibration command ran since the board booted.
          A sensor the board then leaves silent is STOPPED, unless it is a
          TSYS01, which may simply be absent: after any calibration command,
          ended or not, the board announces its absent hardware too, and
          that never answers (§4.11). Every other type answers when fitted,
          and says so when not (§4.2, §4.5: a Bar30 init_failed, an Atlas
          chip's absence stops the board, a C-FLUOR is read whatever is on
          its input; the AML is optional).
        * Without NONE (its frame may have been lost), the same sensor's
          second unanswered cfg (its first, if it has only one).

        Data under a tag this schema lacks rules it out: a board left
        calibrating streams only its target, an Atlas chip on a known tag, so
        the unanswered sensor is probably the one whose payload comes on that
        tag (§4.12). Once our STOP is sent, ``host_calibrated`` holds: once
        per board session.
        """
        if (
            not required
            or self.host_calibrated  # ours, or the STOP this sent: once per session
            or self.rebooted  # seen booting: nothing but ours since
            or self.streams_unknown  # data on an unknown tag: not calibrating
        ):
            return None
        if self.board_calibrated:
            if sensor.key.sensor == _TSYS01:
                return None
            return "NONE announced and a cfg unanswered"
        if sensor.cfg_attempts < min(2, sensor.settings.max_cfg_attempts):
            return None
        return f"{sensor.cfg_attempts} cfgs unanswered"
