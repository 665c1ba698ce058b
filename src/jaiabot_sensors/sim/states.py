"""The firmware's per-sensor state machine, as one table.

Theory of operation (§4.2, §4.6, §4.8). The board keeps
one state per ``Sensor`` enum value in an array; this model keeps one per
(sensor, instance), which is observably the same: the P3 firmware has a single
C-FLUOR state but a period per instance, and an instance with period 0 is
silent (§4.3), exactly like an instance that was never configured here.

The state decides two things only: whether the sensor is *announced* in a
metadata burst (everything but UNINITIALIZED, §4.5) and whether it is
*streamed* (REQUESTED only). Boot assigns the initial state from the probe
result; after that only four triggers move a state, and every (state, trigger)
pair is in :data:`TRANSITIONS` (a missing key would be a bug, not a quirk):

* ``CFG``: a ``cfg`` for the sensor. Anything but STOPPED becomes REQUESTED,
  *including* FAILED (§4.2: "a later cfg still switches it to REQUESTED") and
  UNINITIALIZED: the firmware only tests for STOPPED, so a cfg for an absent
  sensor (or for NONE) makes it REQUESTED and announced.
* ``START_TARGET`` / ``START_OTHER``: START_x_CALIBRATION makes the target
  REQUESTED (at 1 Hz) and *every other* entry STOPPED (§4.8); a STOPPED sensor
  ignores cfgs until the calibration ends (§6.2 #19).
* ``STOP_CALIBRATION``: every entry, failed and absent ones too, becomes
  REQUESTED at 10 Hz; configured rates are lost (§4.8, §6.2 #18), except
  P3's C-FLUOR periods (§4.12).

The array has an entry for NONE (1), so START_x and STOP_CALIBRATION make NONE
announced from the first calibration command on (§4.11). REQUESTED is
necessary for streaming, not sufficient: NONE and an entry whose hardware is
absent never send a frame (§4.11 "those entries never stream"; this outranks
§4.7's empty sub-message, which is what a FAILED but fitted sensor sends),
nor does an AML without a probe (§4.12). The board decides that
(``SimulatedBoard._sends``), not this table.
"""

from __future__ import annotations

import enum
from types import MappingProxyType

__all__ = ["TRANSITIONS", "McuState", "Trigger"]


class McuState(enum.Enum):
    """A sensor's state on the board; the values are the firmware's (§4.2)."""

    #: Not found at boot (P3 TSYS01), or not fitted: not announced, not streamed.
    UNINITIALIZED = 0
    #: Init succeeded (C-FLUOR and AML always: the board cannot detect them).
    INITIALIZED = 1
    #: Streamed at its period.
    REQUESTED = 2
    #: Init returned an error: announced with ``init_failed``.
    FAILED = 3
    #: Another sensor is being calibrated: cfgs are ignored.
    STOPPED = 4


class Trigger(enum.Enum):
    """What moves a sensor's state after boot."""

    CFG = "cfg"
    START_TARGET = "start_target"
    START_OTHER = "start_other"
    STOP_CALIBRATION = "stop_calibration"


def _table() -> dict[tuple[McuState, Trigger], McuState]:
    table: dict[tuple[McuState, Trigger], McuState] = {}
    for state in McuState:
        # §4.6: "if not STOPPED" is the only test the firmware makes.
        table[state, Trigger.CFG] = (
            McuState.STOPPED if state is McuState.STOPPED else McuState.REQUESTED
        )
        table[state, Trigger.START_TARGET] = McuState.REQUESTED
        table[state, Trigger.START_OTHER] = McuState.STOPPED
        table[state, Trigger.STOP_CALIBRATION] = McuState.REQUESTED
    return table


#: (state, trigger) -> next state, total over both enums.
TRANSITIONS: MappingProxyType[tuple[McuState, Trigger], McuState] = MappingProxyType(_table())
