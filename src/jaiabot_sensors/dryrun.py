"""The dry run: a protocol check a technician or CI can run, with a verdict.

It drives a :class:`~jaiabot_sensors.runtime.SensorLink` (against the
simulated board on a pty, or a real board) until every announced, enabled
sensor streams and then for a settle window in which rates are measured, and
returns a :class:`DryRunReport`. No printing here: the CLI renders the report.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from jaiabot_sensors.engine import SensorHealth
from jaiabot_sensors.events import HostState, SensorState
from jaiabot_sensors.runtime import LinkHealth, SensorLink

__all__ = ["DryRunReport", "SensorCheck", "run_dry"]


@dataclass(frozen=True, slots=True)
class SensorCheck:
    sensor: str
    instance: int
    state: str
    enabled: bool
    configured_rate: float
    achieved_rate: float | None
    samples: int
    samples_lost: int
    passed: bool
    reason: str

    def to_json(self) -> dict[str, object]:
        return {
            "sensor": self.sensor,
            "instance": self.instance,
            "state": self.state,
            "enabled": self.enabled,
            "configured_rate": self.configured_rate,
            "achieved_rate": (
                round(self.achieved_rate, 3) if self.achieved_rate is not None else None
            ),
            "samples": self.samples,
            "samples_lost": self.samples_lost,
            "passed": self.passed,
            "reason": self.reason,
        }


@dataclass(frozen=True, slots=True)
class DryRunReport:
    passed: bool
    reason: str
    board_answered: bool
    board_version: int | None
    time_to_streaming: float | None
    duration: float
    frames_ok: int
    frame_errors: dict[str, int]
    message_errors: dict[str, int]
    resets: int
    sensors: tuple[SensorCheck, ...]

    def to_json(self) -> dict[str, object]:
        return {
            "event": "dry_run",
            "passed": self.passed,
            "reason": self.reason,
            "board_answered": self.board_answered,
            "board_version": self.board_version,
            "time_to_streaming": (
                round(self.time_to_streaming, 3) if self.time_to_streaming is not None else None
            ),
            "duration": round(self.duration, 3),
            "frames_ok": self.frames_ok,
            "frame_errors": self.frame_errors,
            "message_errors": self.message_errors,
            "resets": self.resets,
            "sensors": [s.to_json() for s in self.sensors],
        }


def run_dry(
    link: SensorLink,
    *,
    timeout: float = 40.0,
    settle: float = 4.0,
    rate_tolerance: float = 0.25,
    max_error_rate: float = 0.01,
    on_poll: Callable[[], None] | None = None,
    poll_interval: float = 0.1,
) -> DryRunReport:
    """Watch a started link until it streams and has settled, or ``timeout``.

    Args:
        link: a started link.
        timeout: seconds to wait for every sensor to stream.
        settle: seconds of streaming over which rates are judged.
        rate_tolerance: allowed relative deviation of the achieved rate.
        max_error_rate: allowed framing errors per good frame.
        on_poll: called every ``poll_interval`` (e.g. to drain the queue).
    """
    start = time.monotonic()
    streaming_since: float | None = None
    first_streaming: float | None = None
    health = link.health()
    while True:
        now = time.monotonic()
        link.check()
        health = link.health()
        if health.engine.host_state is HostState.STREAMING:
            if streaming_since is None:
                streaming_since = now
                if first_streaming is None:
                    first_streaming = now - start
            if now - streaming_since >= settle:
                break
        else:
            streaming_since = None
        if now - start >= timeout + (settle if streaming_since is not None else 0.0):
            break
        if on_poll is not None:
            on_poll()
        time.sleep(poll_interval)
    return _judge(health, start, first_streaming, rate_tolerance, max_error_rate)


def _judge(
    health: LinkHealth,
    start: float,
    first_streaming: float | None,
    rate_tolerance: float,
    max_error_rate: float,
) -> DryRunReport:
    engine = health.engine
    checks: list[SensorCheck] = []
    for s in engine.sensors:
        if not s.enabled:
            checks.append(_check(s, True, "disabled in settings"))
        elif s.state is not SensorState.STREAMING:
            why = (
                "board reports init_failed" if s.init_failed else f"not streaming ({s.state.value})"
            )
            checks.append(_check(s, False, why))
        elif s.achieved_rate is None:
            checks.append(_check(s, False, "no rate measured"))
        elif abs(s.achieved_rate - s.configured_rate) > rate_tolerance * s.configured_rate:
            checks.append(
                _check(
                    s, False, f"rate {s.achieved_rate:.2f} Hz, configured {s.configured_rate:g} Hz"
                )
            )
        else:
            checks.append(_check(s, True, "streaming"))
    answered = bool(engine.sensors)
    errors = engine.frame_errors_total
    error_rate = errors / max(engine.frames_ok, 1)
    if not answered:
        passed, reason = False, "the board did not answer (no metadata)"
    elif not all(c.passed for c in checks):
        failing = ", ".join(f"{c.sensor}/{c.instance}" for c in checks if not c.passed)
        passed, reason = False, f"sensor check failed: {failing}"
    elif error_rate > max_error_rate:
        passed, reason = False, f"{errors} framing errors for {engine.frames_ok} frames"
    else:
        streaming = sum(1 for c in checks if c.enabled)
        passed, reason = True, f"{streaming} sensor(s) streaming at their rates"
    return DryRunReport(
        passed=passed,
        reason=reason,
        board_answered=answered,
        board_version=engine.board_version,
        time_to_streaming=first_streaming,
        duration=time.monotonic() - start,
        frames_ok=engine.frames_ok,
        frame_errors={k: v for k, v in engine.frame_errors.items() if v},
        message_errors={k: v for k, v in engine.message_errors.items() if v},
        resets=engine.resets,
        sensors=tuple(checks),
    )


def _check(s: SensorHealth, passed: bool, reason: str) -> SensorCheck:
    return SensorCheck(
        sensor=s.key.name,
        instance=s.key.instance,
        state=s.state.value,
        enabled=s.enabled,
        configured_rate=s.configured_rate,
        achieved_rate=s.achieved_rate,
        samples=s.samples,
        samples_lost=s.samples_lost,
        passed=passed,
        reason=reason,
    )
