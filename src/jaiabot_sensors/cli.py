"""The ``jaiabot-sensors`` command line: a thin shell around the library.

Only this module configures logging (structlog, to stderr) and writes to
stdout; exit codes: 0 pass, 1 protocol failure, 2 usage error.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import queue
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import click
import structlog
from google.protobuf.json_format import MessageToDict

from jaiabot_sensors._version import __version__
from jaiabot_sensors.dryrun import DryRunReport, run_dry
from jaiabot_sensors.events import (
    BoardReset,
    CommandSent,
    FrameRejected,
    HostStateChanged,
    Sample,
    SensorAnnounced,
    SensorStateChanged,
    UnknownSensor,
)
from jaiabot_sensors.runtime import SensorLink
from jaiabot_sensors.settings import EngineSettings

EXIT_PASS = 0
EXIT_FAIL = 1
EXIT_USAGE = 2

_SIM_PROFILES = ("p2", "p3")


# --------------------------------------------------------------------------- logging


def _configure_logging(log_format: str, verbose: int) -> None:
    level = logging.WARNING - 10 * min(verbose, 2)
    renderer: Any = (
        structlog.processors.JSONRenderer()
        if log_format == "json"
        else structlog.dev.ConsoleRenderer(colors=sys.stderr.isatty())
    )
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(
        structlog.stdlib.ProcessorFormatter(
            foreign_pre_chain=[
                structlog.stdlib.ExtraAdder(),
                structlog.stdlib.add_log_level,
                structlog.stdlib.add_logger_name,
                structlog.processors.TimeStamper(fmt="iso", utc=True),
            ],
            processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta, renderer],
        )
    )
    root = logging.getLogger("jaiabot_sensors")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


# --------------------------------------------------------------------------- output


class _RawProcessor:
    """Readings as the board sent them (before the drivers' processing)."""

    def process(self, sample: Sample, host_time: float) -> dict[str, Any]:
        payload = getattr(sample.data, sample.field)
        return {
            "event": "reading",
            "sensor": sample.key.name,
            "instance": sample.key.instance,
            "mcu_time_ms": sample.mcu_time_ms,
            "host_time": host_time,
            "firmware_version": sample.info.payload_board_version if sample.info else None,
            "values": MessageToDict(payload, preserving_proto_field_name=True),
            "flags": [],
        }


def _event_json(item: Any) -> dict[str, Any] | None:
    """One JSON object for an engine event or a reading; None to skip it."""
    if isinstance(item, dict):
        return item
    to_json = getattr(item, "to_json", None)
    if callable(to_json):
        result: dict[str, Any] = to_json()
        return result
    if isinstance(item, HostStateChanged):
        return {
            "event": "host_state",
            "t": item.now,
            "old": item.old.value,
            "new": item.new.value,
            "reason": item.reason,
        }
    if isinstance(item, SensorStateChanged):
        return {
            "event": "sensor_state",
            "t": item.now,
            "sensor": item.key.name,
            "instance": item.key.instance,
            "old": item.old.value if item.old else None,
            "new": item.new.value,
            "reason": item.reason,
        }
    if isinstance(item, SensorAnnounced):
        return {
            "event": "metadata",
            "t": item.now,
            "sensor": item.info.key.name,
            "instance": item.info.key.instance,
            "repeated": item.repeated,
            "payload_board_version": item.info.payload_board_version,
            "init_failed": item.info.init_failed,
            "calibration_confirmation": item.info.calibration_confirmation,
            "mcu_time_ms": item.mcu_time_ms,
        }
    if isinstance(item, BoardReset):
        return {
            "event": "board_reset",
            "t": item.now,
            "cause": item.cause.value,
            "last_tick_ms": item.last_tick_ms,
            "new_tick_ms": item.new_tick_ms,
        }
    if isinstance(item, FrameRejected):
        err = item.error
        return {
            "event": "frame_rejected",
            "t": item.now,
            "kind": err.kind.value,
            "detail": getattr(err, "detail", None) or f"{getattr(err, 'dropped', 0)} bytes",
        }
    if isinstance(item, UnknownSensor):
        return {
            "event": "unknown_sensor",
            "t": item.now,
            "value": item.value,
            "detail": item.detail,
        }
    if isinstance(item, CommandSent):
        return {"event": "request", "t": item.now, "what": item.what, "size": item.size}
    return None


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _human(item: Any) -> str | None:
    data = _event_json(item)
    if data is None:
        return None
    kind = data.pop("event")
    if kind == "reading":
        values = " ".join(f"{k}={v}" for k, v in (data.get("values") or {}).items())
        flags = data.get("flags") or []
        tail = f"  flags={','.join(flags)}" if flags else ""
        return f"reading {data['sensor']}/{data['instance']} t={data['mcu_time_ms']} {values}{tail}"
    if kind in ("host_state", "sensor_state"):
        who = f"{data['sensor']}/{data['instance']} " if kind == "sensor_state" else ""
        return f"{kind} {who}{data['old']} -> {data['new']} ({data['reason']})"
    if kind in ("frame_rejected", "board_reset", "unknown_sensor", "metadata"):
        return f"{kind} " + " ".join(f"{k}={v}" for k, v in data.items() if k != "t")
    return None


class _Printer:
    def __init__(self, as_json: bool, out: TextIO, *, readings: bool = True) -> None:
        self.as_json = as_json
        self.out = out
        self.readings = readings

    def emit(self, item: Any) -> None:
        if self.as_json:
            data = _event_json(item)
            if data is None or (not self.readings and data.get("event") == "reading"):
                return
            self.out.write(json.dumps(_json_safe(data), separators=(",", ":")) + "\n")
        else:
            if not self.readings and (isinstance(item, dict) or hasattr(item, "to_json")):
                return
            line = _human(item)
            if line is not None:
                self.out.write(line + "\n")
        self.out.flush()

    def emit_obj(self, data: dict[str, Any]) -> None:
        self.out.write(json.dumps(_json_safe(data), separators=(",", ":")) + "\n")
        self.out.flush()


def _drain(link: SensorLink, printer: _Printer, timeout: float = 0.0) -> None:
    with contextlib.suppress(queue.Empty):
        printer.emit(link.get(timeout=timeout))
        while True:
            printer.emit(link.get(timeout=0))


# --------------------------------------------------------------------------- commands


@click.group(invoke_without_command=True, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--port", metavar="PATH", help="Serial device of the board (e.g. /dev/bio-payload).")
@click.option("--baud", default=115200, show_default=True, type=click.IntRange(min=1))
@click.option("--duration", type=click.FloatRange(min=0), help="Stop after S seconds.")
@click.option("--dry-run", is_flag=True, help="Check the protocol end to end and exit 0/1.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per line on stdout.")
@click.option(
    "--profile",
    type=click.Choice(_SIM_PROFILES),
    default="p3",
    show_default=True,
    help="Firmware profile of the built-in simulated board (dry run without --port).",
)
@click.option(
    "--timeout", default=40.0, show_default=True, help="Dry run: seconds to reach streaming."
)
@click.option(
    "--log-format", type=click.Choice(["console", "json"]), default="console", show_default=True
)
@click.option("-v", "--verbose", count=True, help="More logging on stderr (-v info, -vv debug).")
@click.version_option(__version__, prog_name="jaiabot-sensors")
@click.pass_context
def main(
    ctx: click.Context,
    port: str | None,
    baud: int,
    duration: float | None,
    dry_run: bool,
    as_json: bool,
    profile: str,
    timeout: float,
    log_format: str,
    verbose: int,
) -> None:
    """Host side of the JaiaBot BIO payload sensor board link.

    With --port, discovers, configures and streams every sensor of the board and
    prints readings and state changes. With --dry-run, runs the whole protocol
    against the built-in simulated board (or the board at --port) and reports.
    """
    _configure_logging(log_format, verbose)
    ctx.ensure_object(dict)
    ctx.obj.update(as_json=as_json)
    if ctx.invoked_subcommand is not None:
        return
    if dry_run:
        ctx.exit(_dry_run(port, baud, as_json, profile, timeout))
    if port is None:
        raise click.UsageError("give --port PATH (or --dry-run to check against a simulated board)")
    ctx.exit(_run(port, baud, duration, as_json))


def _dry_run(port: str | None, baud: int, as_json: bool, profile: str, timeout: float) -> int:
    printer = _Printer(as_json, sys.stdout, readings=False)
    with _board(port, profile) as path:
        link = SensorLink(path, baudrate=baud, settings=EngineSettings(), processor=_RawProcessor())
        with link:
            report = run_dry(link, timeout=timeout, on_poll=lambda: _drain(link, printer))
            _drain(link, printer)
    if as_json:
        printer.emit_obj(report.to_json())
    else:
        _print_report(report, path if port else f"simulated board ({profile}) on {path}")
    return EXIT_PASS if report.passed else EXIT_FAIL


@contextlib.contextmanager
def _board(port: str | None, profile: str) -> Iterator[str]:
    if port is not None:
        yield port
        return
    from jaiabot_sensors.sim import PtyBoard, SimConfig, SimulatedBoard

    board = PtyBoard(SimulatedBoard(SimConfig(profile=profile), now=time.monotonic()))  # type: ignore[arg-type]
    with board:
        yield board.path


def _print_report(report: DryRunReport, where: str) -> None:
    out = sys.stdout
    verdict = "PASS" if report.passed else "FAIL"
    out.write(f"jaiabot-sensors dry run against {where}\n")
    out.write(f"  board answered:    {'yes' if report.board_answered else 'no'}")
    out.write(
        f" (payload_board_version {report.board_version})\n" if report.board_version else "\n"
    )
    tts = report.time_to_streaming
    out.write(f"  all streaming in:  {f'{tts:.1f} s' if tts is not None else 'never'}\n")
    out.write(f"  frames good:       {report.frames_ok}\n")
    errors = ", ".join(f"{k} {v}" for k, v in report.frame_errors.items()) or "none"
    out.write(f"  framing errors:    {errors}\n")
    if report.message_errors:
        out.write(f"  message errors:    {report.message_errors}\n")
    out.write(f"  board resets:      {report.resets}\n")
    out.write(
        f"  {'sensor':<28} {'inst':>4} {'state':<12} {'rate (Hz)':>15} {'samples':>8}  check\n"
    )
    for s in report.sensors:
        rate = (
            f"{s.achieved_rate:6.2f} / {s.configured_rate:<4g}"
            if s.achieved_rate is not None
            else f"{'-':>6} / {s.configured_rate:<4g}"
        )
        mark = "ok" if s.passed else "FAIL"
        out.write(
            f"  {s.sensor:<28} {s.instance:>4} {s.state:<12} {rate:>15} {s.samples:>8}  "
            f"{mark} ({s.reason})\n"
        )
    out.write(f"{verdict}: {report.reason}\n")
    out.flush()


def _run(port: str, baud: int, duration: float | None, as_json: bool) -> int:
    printer = _Printer(as_json, sys.stdout)
    stop = threading.Event()
    with _signals(stop):
        link = SensorLink(port, baudrate=baud, settings=EngineSettings(), processor=_RawProcessor())
        with link:
            end = time.monotonic() + duration if duration is not None else math.inf
            last_health = time.monotonic()
            while not stop.is_set() and time.monotonic() < end:
                _drain(link, printer, timeout=0.1)
                link.check()
                if as_json and time.monotonic() - last_health >= 10.0:
                    last_health = time.monotonic()
                    printer.emit_obj(_health_json(link))
            _drain(link, printer)
            if as_json:
                printer.emit_obj(_health_json(link))
    return EXIT_PASS


def _health_json(link: SensorLink) -> dict[str, Any]:
    h = link.health()
    e = h.engine
    return {
        "event": "health",
        "host_state": e.host_state.value,
        "state_age": round(e.state_age, 3),
        "connected": h.connected,
        "port": h.port,
        "board_version": e.board_version,
        "frames_ok": e.frames_ok,
        "frame_errors": e.frame_errors,
        "message_errors": e.message_errors,
        "resets": e.resets,
        "reconnects": h.reconnects,
        "items_dropped": h.items_dropped,
        "sensors": [
            {
                "sensor": s.key.name,
                "instance": s.key.instance,
                "state": s.state.value,
                "configured_rate": s.configured_rate,
                "achieved_rate": s.achieved_rate,
                "last_sample_age": s.last_sample_age,
                "samples": s.samples,
                "samples_lost": s.samples_lost,
            }
            for s in e.sensors
        ],
    }


@contextlib.contextmanager
def _signals(stop: threading.Event) -> Iterator[None]:
    def handler(signum: int, frame: object) -> None:
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@main.command()
@click.option("--profile", type=click.Choice(_SIM_PROFILES), default="p3", show_default=True)
@click.option(
    "--link",
    "symlink",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Keep this symlink pointing at the current pty (a stand-in for /dev/bio-payload).",
)
@click.option("--seed", default=0, show_default=True)
@click.option(
    "--corrupt", default=0.0, type=click.FloatRange(0, 1), help="Corrupt this fraction of frames."
)
@click.option(
    "--drop", default=0.0, type=click.FloatRange(0, 1), help="Drop this fraction of frames."
)
@click.option("--duplicate", default=0.0, type=click.FloatRange(0, 1), help="Duplicate frames.")
@click.option(
    "--delay", default=0.0, type=click.FloatRange(0, 1), help="Delay this fraction of frames."
)
@click.option(
    "--garbage",
    default=0.0,
    type=click.FloatRange(0, 1),
    help="Text on the data line before frames.",
)
@click.option(
    "--reset-at", multiple=True, type=float, help="Reset the board S seconds after start."
)
@click.option("--unplug-at", multiple=True, type=float, help="Unplug S seconds after start.")
@click.option("--unplug-for", default=2.0, show_default=True, help="Seconds an unplug lasts.")
@click.option("--failed", multiple=True, help="Sensor whose init fails, e.g. BLUE_ROBOTICS__BAR30.")
@click.option("--constant", is_flag=True, help="Constant sensor values (for derived-value checks).")
@click.option("--duration", type=click.FloatRange(min=0), help="Exit after S seconds.")
def simulate(
    profile: str,
    symlink: Path | None,
    seed: int,
    corrupt: float,
    drop: float,
    duplicate: float,
    delay: float,
    garbage: float,
    reset_at: tuple[float, ...],
    unplug_at: tuple[float, ...],
    unplug_for: float,
    failed: tuple[str, ...],
    constant: bool,
    duration: float | None,
) -> None:
    """Run the simulated board on a pty and print its device path."""
    from jaiabot_sensors.messages import Sensor
    from jaiabot_sensors.sim import FaultConfig, PtyBoard, SimConfig, SimulatedBoard

    try:
        failed_values = frozenset(Sensor.Value(name) for name in failed)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--failed") from None
    config = SimConfig(
        profile=profile,  # type: ignore[arg-type]
        failed=failed_values,
        seed=seed,
        constant_values=constant,
    )
    faults = FaultConfig(
        corrupt=corrupt, drop=drop, duplicate=duplicate, delay=delay, garbage_text=garbage
    )
    stop = threading.Event()
    schedule = sorted([(t, "reset") for t in reset_at] + [(t, "unplug") for t in unplug_at])
    with (
        _signals(stop),
        PtyBoard(SimulatedBoard(config, faults, now=time.monotonic()), symlink=symlink) as board,
    ):
        click.echo(str(symlink) if symlink is not None else board.path)
        start = time.monotonic()
        end = start + duration if duration is not None else math.inf
        while not stop.is_set() and time.monotonic() < end:
            while schedule and time.monotonic() - start >= schedule[0][0]:
                _, what = schedule.pop(0)
                if what == "reset":
                    board.reset()
                else:
                    board.unplug(unplug_for)
            stop.wait(0.05)
