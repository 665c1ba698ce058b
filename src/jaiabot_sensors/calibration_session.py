"""A calibration or a compensation driven through a running :class:`SensorLink`.

:mod:`jaiabot_sensors.calibration` says what a procedure is and checks its
values; this module runs one against a board: it waits for the firmware
version, sends each planned step, waits until the request has left and for
the announcement that answers it, reads the confirmation register, and never
leaves the board calibrating (``end``, §4.8: every other sensor is STOPPED
until STOP_CALIBRATION). A front end drives it with callbacks (what to say,
whether to run an optional step, a value, the technician's "ready"); the
``calibrate`` command's are click prompts at a terminal.

A request is recognised by its typed command (:class:`CommandSent.command`),
never by the text that describes it.
"""

from __future__ import annotations

import contextlib
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from jaiabot_sensors import calibration as cal
from jaiabot_sensors.engine.commands import STOP
from jaiabot_sensors.events import (
    CalibrationCommand,
    Command,
    CommandSent,
    CompensationCommand,
    SensorAnnounced,
    StopCalibration,
)

if TYPE_CHECKING:
    from jaiabot_sensors.runtime import SensorLink

__all__ = [
    "CalibrationPrompts",
    "CalibrationSession",
    "PortNeverOpened",
    "send_compensation",
    "wait_for_version",
]


class PortNeverOpened(Exception):
    """The port could not be opened; ``problem`` says why (the runtime's classification)."""

    def __init__(self, problem: str) -> None:
        super().__init__(problem)
        self.problem = problem


def wait_for_version(link: SensorLink, timeout: float) -> int | None:
    """The board's firmware version, None if none was announced in ``timeout``.

    Raises:
        PortNeverOpened: the port cannot be opened: at once for a cause that
            cannot clear by itself (no such port, not a tty...), after
            ``timeout`` for any other.
    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        link.check()
        with contextlib.suppress(queue.Empty):
            item = link.get(timeout=0.1)
            if isinstance(item, SensorAnnounced) and item.info.payload_board_version is not None:
                return item.info.payload_board_version
        h = link.health()
        if h.engine.connections == 0 and h.port_error is not None and h.port_error.permanent:
            raise PortNeverOpened(h.port_error.message)
    h = link.health()
    if h.engine.connections == 0:
        problem = h.port_error.message if h.port_error else f"{link.port} never opened"
        raise PortNeverOpened(problem)
    return None


def _asks_calibration(command: Command, calibration_type: int) -> bool:
    if isinstance(command, StopCalibration):
        return calibration_type == STOP
    return isinstance(command, CalibrationCommand) and command.calibration_type == calibration_type


def _await(
    link: SensorLink,
    sent: Callable[[Command], bool] | None,
    sensor: int | None,
    timeout: float,
) -> tuple[bool, SensorAnnounced | None]:
    """Wait until a request ``sent`` accepts has left (None: it already has),
    then, unless ``sensor`` is None, for that sensor's announcement in the
    metadata burst that answers it. Returns (left, the announcement)."""
    end = time.monotonic() + timeout
    left = sent is None
    while time.monotonic() < end:
        link.check()
        try:
            item = link.get(timeout=0.1)
        except queue.Empty:
            continue
        if not left and isinstance(item, CommandSent):
            if sent is not None and sent(item.command):
                left = True
                if sensor is None:
                    return True, None
        elif left and isinstance(item, SensorAnnounced) and item.info.key.sensor == sensor:
            return True, item
    return left, None


def send_compensation(
    link: SensorLink, compensation: cal.Compensation, value: float, *, timeout: float, slot: float
) -> bool:
    """Queue a compensation and wait until it left (False if it did not in
    ``timeout``), then one request ``slot`` (s): the board takes one queued
    request per slot (``specs/protocol.md`` §3), so the port must stay open
    that long for the board to take it."""
    kind = compensation.compensation_type
    link.compensate(kind, value)
    left, _ = _await(
        link,
        lambda c: isinstance(c, CompensationCommand) and c.compensation_type == kind,
        None,
        timeout,
    )
    if left:
        time.sleep(slot)
    return left


@dataclass(frozen=True, slots=True)
class CalibrationPrompts:
    """How a session talks to the technician.

    Attributes:
        say: one line of progress; ``err`` for a problem.
        confirm: ask whether to run an optional step (True: run it).
        value: ask for a step's value: (label with its unit, default).
        ready: wait until the technician says the probe is ready.
    """

    say: Callable[[str, bool], None]
    confirm: Callable[[str], bool]
    value: Callable[[str, float], float]
    ready: Callable[[], object]


class CalibrationSession:
    """One planned calibration run on a link (:func:`calibration.plan_calibration`).

    :meth:`run` sends the steps in order; whatever ends it (the last step, an
    exception from a prompt or a signal, the link failing), :meth:`end` then
    sends STOP_CALIBRATION if START went out and STOP did not. ``failures``
    counts the steps that did not leave or were not confirmed.
    """

    def __init__(
        self,
        link: SensorLink,
        procedure: cal.CalibrationProcedure,
        plan: tuple[cal.PlannedStep, ...],
        given: dict[str, float],
        *,
        timeout: float,
        prompts: CalibrationPrompts,
    ) -> None:
        self.link = link
        self.procedure = procedure
        self.plan = plan
        self.given = given
        self.timeout = timeout
        self.prompts = prompts
        #: START went out: from here on every way out sends STOP.
        self.started = False
        #: STOP went out.
        self.stopped = False
        self.failures = 0

    @property
    def needs_stop(self) -> bool:
        """The board may be left calibrating: START left, STOP did not."""
        return self.started and not self.stopped

    def run(self) -> None:
        """Every planned step, in order (exceptions from the prompts pass through)."""
        known = dict(self.given)  # every value so far: one entered is checked in order with them
        say = self.prompts.say
        for n, planned in enumerate(self.plan, 1):
            step = planned.step
            say(f"\n[{n}/{len(self.plan)}] {step.name}: {step.prompt}", False)
            if planned.run == "skip":
                say("  skipped (optional: --yes runs it)", False)
                continue
            if planned.run == "ask" and not self.prompts.confirm("Run this step?"):
                continue
            value = planned.value
            if planned.ask_value:
                value = known[step.name] = self._ask_value(step, known)
            elif planned.confirm:
                self.prompts.ready()
            if step.fixed_value is not None:
                value = step.fixed_value
            self._send(step, value)

    def end(self) -> bool:
        """Send STOP_CALIBRATION if the board may be left calibrating and wait
        until it is on the wire (then briefly for the board's answer).

        Returns whether STOP went out (True at once when none was needed).
        Never raises: a link that is gone is reported through ``say``.
        """
        if not self.needs_stop:
            return self.stopped or not self.started
        stop = self.procedure.step("stop")
        try:
            self.link.check()
            self.link.calibrate(stop.calibration_type)
            left, _ = _await(self.link, _is_stop, None, self.timeout)
            if left:
                _await(self.link, None, self.procedure.sensor, min(self.timeout, 3.0))
        except Exception as exc:
            self.prompts.say(f"STOP_CALIBRATION: {exc}", True)
            return False
        self.stopped = left
        return left

    def _ask_value(self, step: cal.CalibrationStep, known: dict[str, float]) -> float:
        spec = step.value
        assert spec is not None  # ask_value: the step takes one
        while True:
            raw = self.prompts.value(f"value ({spec.unit})", spec.default)
            try:
                return cal.check_values(self.procedure, {**known, step.name: raw})[step.name]
            except cal.CalibrationError as exc:
                self.prompts.say(str(exc), True)

    def _send(self, step: cal.CalibrationStep, value: float | None) -> None:
        say = self.prompts.say
        if step.name == "start":
            self.started = True  # from here on, every way out sends STOP
        self.link.calibrate(step.calibration_type, value)
        kind = step.calibration_type
        left, answer = _await(
            self.link, lambda c: _asks_calibration(c, kind), self.procedure.sensor, self.timeout
        )
        if step.name == "stop":
            self.stopped = left
        if not left:
            say("  the request did not leave in time", True)
            self.failures += 1
            return
        conf = answer.info.calibration_confirmation if answer else None
        if conf is None:
            say("  no confirmation received", False)
            if step.confirms is not None or step.clears:
                self.failures += 1
            return
        decoded = cal.decode_confirmation(self.procedure, conf)
        verdict = cal.step_confirmed(step, conf)
        points = ", ".join(decoded.points) or "none"
        mark = {True: "confirmed", False: "NOT confirmed", None: "ok"}[verdict]
        say(f"  confirmation {conf} (points stored: {points}): {mark}", False)
        if verdict is False:
            self.failures += 1


def _is_stop(command: Command) -> bool:
    return isinstance(command, StopCalibration)
