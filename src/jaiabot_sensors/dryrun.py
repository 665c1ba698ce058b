"""The dry run: a protocol check a technician or CI can run, with a verdict.

It drives a :class:`~jaiabot_sensors.runtime.SensorLink` (against the
simulated board on a pty, or a real board) until every announced, enabled
sensor streams and then for a settle window in which rates are measured, and
returns a :class:`DryRunReport`. No printing here: :func:`format_report`
renders the report as text, the CLI writes it.

What the board can deliver
==========================

The asked rate is an upper bound, not a promise (§4.11): the firmware's main
loop reads and sends every due sensor in one pass, and each next sample is
scheduled from the start of the pass that read it. So a stream is judged
against a model of that loop (:class:`FirmwareTiming`, one per firmware
version), which bounds the rate each sensor can reach from the asked period
and the set of sensors streaming:

- A pass that reads sensor *i* costs ``pass_i = loop delay + read time_i +
  frame time_i``: the loop's ``HAL_Delay`` (10 ms on P2, 2 ms on P3; a
  ``HAL_Delay(n)`` lasts up to n + 1 ms), the Bar30's two 20 ms conversions,
  and on P2 the blocking transmit at 115200 baud plus its 10 ms delay (P3
  transmits by interrupt: a frame costs the loop nothing unless it waits for
  the one before it).
- Best case (*high*), every sensor due in the same pass: the cycle is the
  longest of the asked period and one pass that reads them all.
- Worst case (*low*, the floor), the sensors' phases fall in different
  passes: a cycle cannot exceed one pass per sensor in turn, nor the asked
  period plus the longest single pass (a sensor that falls due while the
  longest pass runs waits for it, and its next sample is scheduled from there).

P2 (version 4) with EC, Bar30, pH, DO and C-FLUOR at 10 Hz: 6.0-8.2 Hz; the
firmware's own code measured 7.3-7.9 Hz (125-169 ms cycles, §4.11). P3
(version 5) with six sensors at 10 Hz: 6.9-10 Hz (measured 9.8-9.9, §4.12;
whether its Bar30 read blocks the loop is not known, so the floor assumes it
does). An unknown version is judged by the P2 loop, the slowest known.

A stream passes when its achieved rate (from the board's ticks) is at least
the floor less ``rate_margin`` (10 %: the rate is measured over a few seconds)
and it is steady: no interval between two samples longer than
``gap_periods`` (4) floor cycles since it began streaming.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Final

from jaiabot_sensors import catalog
from jaiabot_sensors.engine import EngineHealth, SensorHealth
from jaiabot_sensors.events import HostState, SensorState
from jaiabot_sensors.jsonform import JSON_VERSION
from jaiabot_sensors.messages import SensorData
from jaiabot_sensors.runtime import SensorLink
from jaiabot_sensors.wire import encode_sensor_data

__all__ = [
    "FIRMWARE_TIMING",
    "DryRunReport",
    "FirmwareTiming",
    "RateBounds",
    "SensorCheck",
    "format_report",
    "rate_bounds",
    "run_dry",
]

_BAR30 = catalog.BAR30.sensor
_BITS_PER_BYTE = 10  # 8N1
_BAUD = 115_200


@dataclass(frozen=True, slots=True)
class FirmwareTiming:
    """The main loop of one firmware version (§4.3, §4.11, §4.12), in ms."""

    version: int
    name: str
    #: ``HAL_Delay`` at the end of every pass.
    loop_delay_ms: float
    #: P2 sends with a blocking write, then ``HAL_Delay(10)``; P3 by interrupt.
    blocking_tx: bool
    after_frame_ms: float
    #: Two 20 ms conversions per Bar30 read.
    bar30_read_ms: float


FIRMWARE_TIMING: Final[dict[int, FirmwareTiming]] = {
    4: FirmwareTiming(4, "P2", 10.0, True, 10.0, 40.0),
    5: FirmwareTiming(5, "P3", 2.0, False, 0.0, 40.0),
}
#: Judge an unknown version by the slowest known loop.
_FALLBACK = FIRMWARE_TIMING[4]


@dataclass(frozen=True, slots=True)
class RateBounds:
    """What the firmware can deliver for one stream, in Hz (see the module docstring)."""

    low: float
    high: float
    firmware: str


def _frame_bytes(sensor: int) -> int:
    """The longest frame the board sends for ``sensor``: every field set, a 5-byte tick."""
    entry = catalog.by_sensor(sensor)
    field = None if entry is None else entry.payload
    data = SensorData(time=2**32 - 1)
    if field is None:
        return len(encode_sensor_data(data))
    sub = getattr(data, field)
    for f in sub.DESCRIPTOR.fields:
        if f.type in (f.TYPE_FLOAT, f.TYPE_DOUBLE):
            setattr(sub, f.name, 12345.678)
        elif f.type == f.TYPE_ENUM:
            setattr(sub, f.name, f.enum_type.values[-1].number)
        elif f.type in (f.TYPE_INT32, f.TYPE_UINT32, f.TYPE_INT64, f.TYPE_UINT64):
            setattr(sub, f.name, 2)
    return len(encode_sensor_data(data))


_FRAME_BYTES: Final[dict[int, int]] = {
    t.sensor: _frame_bytes(t.sensor) for t in catalog.types() if t.payload is not None
}


def rate_bounds(
    version: int | None, rate: float, streaming: Iterable[tuple[int, float]]
) -> RateBounds:
    """The rates a stream asked for ``rate`` Hz can reach, on firmware ``version``.

    Args:
        version: ``payload_board_version`` (4 = P2, 5 = P3; other: P2's loop).
        rate: the rate the board runs this stream at (Hz; its period is
            ``1000 // rate`` ms, §4.3).
        streaming: (Sensor value, rate) of every stream the board sends,
            this one included.
    """
    fw = FIRMWARE_TIMING.get(version, _FALLBACK) if version is not None else _FALLBACK
    period_ms = float(1000 // max(1, int(rate + 1e-9)))  # as the board truncates (§4.3)
    short_pass: list[float] = []  # each sensor read alone, least delays
    long_pass: list[float] = []  # each sensor read alone, longest delays
    for sensor, _ in streaming:
        tx = _FRAME_BYTES.get(sensor, 32) * _BITS_PER_BYTE * 1000.0 / _BAUD
        read = fw.bar30_read_ms if sensor == _BAR30 else 0.0
        frame = tx + fw.after_frame_ms if fw.blocking_tx else 0.0
        # A HAL_Delay(n) lasts n to n + 1 ms; P3 may wait for the frame before.
        short_pass.append(read + frame)
        long_pass.append(
            read
            + (2.0 if read else 0.0)
            + (frame + 1.0 if fw.blocking_tx else tx)
            + fw.loop_delay_ms
            + 1.0
        )
    all_in_one = fw.loop_delay_ms + sum(short_pass)
    high = 1000.0 / max(period_ms, all_in_one)
    worst = max(sum(long_pass), period_ms + max(long_pass, default=fw.loop_delay_ms + 1.0))
    low = min(high, 1000.0 / worst)
    return RateBounds(low=low, high=high, firmware=fw.name)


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
    required: bool = True
    #: The model's bounds for this stream (None when it does not stream).
    expected_low: float | None = None
    expected_high: float | None = None
    longest_gap: float | None = None

    def to_json(self) -> dict[str, object]:
        return {
            "sensor": self.sensor,
            "instance": self.instance,
            "state": self.state,
            "enabled": self.enabled,
            "required": self.required,
            "configured_rate": self.configured_rate,
            "expected_rate": (
                [round(self.expected_low, 3), round(self.expected_high, 3)]
                if self.expected_low is not None and self.expected_high is not None
                else None
            ),
            "achieved_rate": (
                round(self.achieved_rate, 3) if self.achieved_rate is not None else None
            ),
            "longest_gap": round(self.longest_gap, 3) if self.longest_gap is not None else None,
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
    none_announcements: int = 0
    unknown_fields: dict[str, int] | None = None
    disabled_samples: int = 0
    calibrations_ended: int = 0

    @staticmethod
    def never_connected(problem: str) -> dict[str, object]:
        """The report of a dry run whose port never opened (``specs/json.md`` §8)."""
        return {
            "event": "dry_run",
            "v": JSON_VERSION,
            "passed": False,
            "reason": f"never connected: {problem}",
        }

    def to_json(self) -> dict[str, object]:
        """``specs/json.md`` §8."""
        return {
            "event": "dry_run",
            "v": JSON_VERSION,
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
            "none_announcements": self.none_announcements,
            "unknown_fields": dict(self.unknown_fields or {}),
            "disabled_samples": self.disabled_samples,
            "calibrations_ended": self.calibrations_ended,
            "sensors": [s.to_json() for s in self.sensors],
        }


def run_dry(
    link: SensorLink,
    *,
    timeout: float = 40.0,
    settle: float = 4.0,
    rate_margin: float = 0.1,
    gap_periods: float = 4.0,
    max_error_rate: float = 0.01,
    on_poll: Callable[[], None] | None = None,
    poll_interval: float = 0.1,
) -> DryRunReport:
    """Watch a started link until it streams and has settled, or ``timeout``.

    Args:
        link: a started link.
        timeout: seconds to wait for every sensor to stream.
        settle: seconds of streaming over which rates are judged.
        rate_margin: how far below the model's floor an achieved rate may be.
        gap_periods: longest allowed interval between two samples, in floor cycles.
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
    return _judge(
        health.engine,
        first_streaming,
        time.monotonic() - start,
        rate_margin=rate_margin,
        gap_periods=gap_periods,
        max_error_rate=max_error_rate,
    )


def _judge(
    engine: EngineHealth,
    first_streaming: float | None,
    duration: float,
    *,
    rate_margin: float = 0.1,
    gap_periods: float = 4.0,
    max_error_rate: float = 0.01,
) -> DryRunReport:
    """The verdict on one health snapshot (pure: every verdict is tested on it)."""
    # What the board streams: every STREAMING sensor, and a disabled one it
    # sends anyway (after STOP_CALIBRATION, §4.11): each costs loop time.
    streams = [
        (s.key.sensor, s.expected_rate)
        for s in engine.sensors
        if s.state is SensorState.STREAMING or (s.state is SensorState.DISABLED and s.samples)
    ]
    checks = [
        _check_one(s, engine.board_version, streams, rate_margin, gap_periods)
        for s in engine.sensors
    ]
    answered = bool(engine.sensors) or engine.none_announcements > 0
    errors = engine.frame_errors_total
    error_rate = errors / max(engine.frames_ok, 1)
    unknown = {k: v for k, v in engine.unknown_fields.items() if v}
    if not answered:
        passed, reason = False, "the board did not answer (no metadata)"
    elif not all(c.passed for c in checks):
        failing = ", ".join(f"{c.sensor}/{c.instance}" for c in checks if not c.passed)
        passed, reason = False, f"sensor check failed: {failing}"
    elif error_rate > max_error_rate:
        passed, reason = False, f"{errors} framing errors for {engine.frames_ok} frames"
    elif unknown:
        tags = ", ".join(f"{k} ({v})" for k, v in sorted(unknown.items()))
        passed, reason = False, f"SensorData fields this host does not know: {tags}"
    else:
        n = sum(1 for c in checks if c.state == SensorState.STREAMING.value and c.enabled)
        silent = sum(1 for c in checks if c.reason == _NO_DATA)
        reason = f"{n} sensor(s) streaming at what the board can deliver"
        if silent:
            reason += f"; {silent} announced, no data"
        passed = True
    return DryRunReport(
        passed=passed,
        reason=reason,
        board_answered=answered,
        board_version=engine.board_version,
        time_to_streaming=first_streaming,
        duration=duration,
        frames_ok=engine.frames_ok,
        frame_errors={k: v for k, v in engine.frame_errors.items() if v},
        message_errors={k: v for k, v in engine.message_errors.items() if v},
        resets=engine.resets,
        sensors=tuple(checks),
        none_announcements=engine.none_announcements,
        unknown_fields=unknown,
        disabled_samples=engine.disabled_samples,
        calibrations_ended=engine.calibrations_ended,
    )


_NO_DATA = "announced, no data"


def _check_one(
    s: SensorHealth,
    version: int | None,
    streams: list[tuple[int, float]],
    rate_margin: float,
    gap_periods: float,
) -> SensorCheck:
    if not s.enabled:
        return _check(s, True, "disabled in settings")
    if not s.required and s.samples == 0 and s.state is not SensorState.FAILED:
        # The AML with no probe (§4.12), or absent hardware a calibration
        # made the firmware announce (§4.11): optional, and it never sent.
        return _check(s, True, _NO_DATA)
    if s.state is not SensorState.STREAMING:
        why = "board reports init_failed" if s.init_failed else f"not streaming ({s.state.value})"
        return _check(s, False, why)
    bounds = rate_bounds(version, s.expected_rate, streams)
    if s.achieved_rate is None:
        return _check(s, False, "no rate measured", bounds)
    floor = bounds.low * (1.0 - rate_margin)
    if s.achieved_rate < floor:
        return _check(
            s,
            False,
            f"rate too low: {s.achieved_rate:.2f} Hz, {bounds.firmware} delivers "
            f">= {bounds.low:.2f} Hz when asked {s.expected_rate:g} Hz",
            bounds,
        )
    max_gap = gap_periods / bounds.low
    if s.longest_gap is not None and s.longest_gap > max_gap:
        return _check(
            s,
            False,
            f"unsteady: a {s.longest_gap:.2f} s gap (allowed {max_gap:.2f} s)",
            bounds,
        )
    return _check(s, True, "streaming", bounds)


def _check(
    s: SensorHealth, passed: bool, reason: str, bounds: RateBounds | None = None
) -> SensorCheck:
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
        required=s.required,
        expected_low=bounds.low if bounds is not None else None,
        expected_high=bounds.high if bounds is not None else None,
        longest_gap=s.longest_gap,
    )


def format_report(report: DryRunReport, where: str) -> str:
    """The human-readable dry-run report (what ``jaiabot-sensors --dry-run`` prints)."""
    lines = [f"jaiabot-sensors dry run against {where}"]
    answered = "yes" if report.board_answered else "no"
    if report.board_version:
        answered += f" (payload_board_version {report.board_version})"
    lines.append(f"  board answered:    {answered}")
    tts = report.time_to_streaming
    lines.append(f"  all streaming in:  {f'{tts:.1f} s' if tts is not None else 'never'}")
    lines.append(f"  frames good:       {report.frames_ok}")
    errors = ", ".join(f"{k} {v}" for k, v in report.frame_errors.items()) or "none"
    lines.append(f"  framing errors:    {errors}")
    if report.message_errors:
        lines.append(f"  message errors:    {report.message_errors}")
    if report.unknown_fields:
        tags = ", ".join(f"{k} x{v}" for k, v in sorted(report.unknown_fields.items()))
        lines.append(f"  unknown fields:    {tags}")
    lines.append(f"  board resets:      {report.resets}")
    if report.board_answered:
        fw = FIRMWARE_TIMING.get(report.board_version or -1)
        model = f"{fw.name} main loop" if fw else f"{_FALLBACK.name} main loop (version unknown)"
        lines.append(f"  expected rates:    {model} (see jaiabot_sensors.dryrun)")
    if report.none_announcements:
        lines.append(
            f"  sensor NONE:       announced {report.none_announcements}x "
            "(after a calibration command, §4.11; ignored)"
        )
    if report.calibrations_ended:
        lines.append("  calibration:       the board was left calibrating; ended by this run")
    if report.disabled_samples:
        lines.append(f"  disabled samples:  {report.disabled_samples} (counted, not published)")
    lines.append(
        f"  {'sensor':<26} {'inst':>4} {'state':<11} {'asked':>6} {'expected':>11} "
        f"{'achieved':>8} {'samples':>8}  check"
    )
    for s in report.sensors:
        expected = (
            f"{s.expected_low:.1f}-{s.expected_high:.1f}"
            if s.expected_low is not None and s.expected_high is not None
            else "-"
        )
        achieved = f"{s.achieved_rate:.2f}" if s.achieved_rate is not None else "-"
        mark = "ok" if s.passed else "FAIL"
        lines.append(
            f"  {s.sensor:<26} {s.instance:>4} {s.state:<11} {s.configured_rate:>6g} "
            f"{expected:>11} {achieved:>8} {s.samples:>8}  {mark} ({s.reason})"
        )
    lines.append(f"{'PASS' if report.passed else 'FAIL'}: {report.reason}")
    return "\n".join(lines) + "\n"
