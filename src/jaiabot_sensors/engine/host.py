"""The host machine: the link's state, changed only by the host table's triggers."""

from __future__ import annotations

from collections.abc import Callable

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.events import Event, HostState, HostStateChanged
from jaiabot_sensors.machines import HostModel, fire, host_machine

from .commands import CommandRefused

__all__ = ["Host"]

_log = get_logger("jaiabot_sensors.engine")


class Host:
    """The host's state (:data:`jaiabot_sensors.machines.HOST_TRANSITIONS`) and its age."""

    def __init__(self, emit: Callable[[Event], None]) -> None:
        self._emit = emit
        self._model = HostModel()
        self._machine = host_machine(self._model)
        #: When the state last changed. None until the first change: the age
        #: of the initial IDLE is unknown (the engine is never told the time
        #: before its first input).
        self.since: float | None = None

    @property
    def state(self) -> HostState:
        return self._model.state

    def fire(self, trigger: str, now: float, reason: str) -> None:
        """Fire ``trigger``; a change is reported (event and log) with ``reason``."""
        old = self._model.state
        if fire(self._machine, "host", self._model, trigger):
            self.since = now
            self._emit(HostStateChanged(now, old, self._model.state, reason))
            _log.info("host_state", old=old.value, new=self._model.state.value, reason=reason)

    def require_talking(self, what: str) -> None:
        """Refuse ``what`` unless a board is there that may be sent to.

        Raises:
            CommandRefused: in IDLE (no port) or BOOTLOADER (nothing is sent, ever).
        """
        state = self._model.state
        if state in (HostState.IDLE, HostState.BOOTLOADER):
            raise CommandRefused(f"{what}: not allowed in host state {state.value}")
