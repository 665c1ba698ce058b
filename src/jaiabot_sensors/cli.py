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

from jaiabot_sensors._version import __version__
from jaiabot_sensors.config import Config, ConfigError, load_config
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
from jaiabot_sensors.output import ReadingWriter
from jaiabot_sensors.processing import Processor, Reading
from jaiabot_sensors.runtime import SensorLink
from jaiabot_sensors.science.record import recorder_for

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
    if kind == "science":
        values = " ".join(
            f"{k}={v:.4g}" for k, v in (data.get("values") or {}).items() if v is not None
        )
        return f"science t={data['mcu_time_ms']} {values}"
    if kind in ("host_state", "sensor_state"):
        who = f"{data['sensor']}/{data['instance']} " if kind == "sensor_state" else ""
        return f"{kind} {who}{data['old']} -> {data['new']} ({data['reason']})"
    if kind in ("frame_rejected", "board_reset", "unknown_sensor", "metadata"):
        return f"{kind} " + " ".join(f"{k}={v}" for k, v in data.items() if k != "t")
    return None


class _Printer:
    def __init__(
        self,
        as_json: bool,
        out: TextIO,
        *,
        readings: bool = True,
        writer: ReadingWriter | None = None,
        science: Any = None,
    ) -> None:
        self.as_json = as_json
        self.out = out
        self.readings = readings
        self.writer = writer
        # A ScienceRecorder: the merged record, emitted after the reading that completes it.
        self.science = science

    def emit(self, item: Any) -> None:
        self._emit(item)
        if self.science is not None:
            if isinstance(item, BoardReset):
                self.science.reset()
            elif isinstance(item, Reading):
                record = self.science.add_reading(item)
                if record is not None:
                    self._emit(record)

    def _emit(self, item: Any) -> None:
        if self.writer is not None and hasattr(item, "csv_row"):
            self.writer.write(item)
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
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="TOML configuration (rates, timeouts, fluorometers, processing); defaults without.",
)
@click.option(
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write every reading to FILE.csv or FILE.jsonl.",
)
@click.option(
    "--record",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Record every byte and engine input to FILE (rotated by size) for `replay`.",
)
@click.option(
    "--record-max-mb",
    default=64,
    show_default=True,
    type=click.IntRange(min=1),
    help="Rotate the capture at this size; 4 older files are kept.",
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
    config_path: Path | None,
    output: Path | None,
    record: Path | None,
    record_max_mb: int,
    log_format: str,
    verbose: int,
) -> None:
    """Host side of the JaiaBot BIO payload sensor board link.

    With --port, discovers, configures and streams every sensor of the board and
    prints readings and state changes. With --dry-run, runs the whole protocol
    against the built-in simulated board (or the board at --port) and reports.
    """
    _configure_logging(log_format, verbose)
    config = _load(config_path)
    ctx.ensure_object(dict)
    ctx.obj.update(as_json=as_json, config=config, port=port, baud=baud)
    if ctx.invoked_subcommand is not None:
        return
    if output is not None and output.suffix.lower() not in (".csv", ".jsonl"):
        raise click.BadParameter("must end in .csv or .jsonl", param_hint="--output")
    recorder = _recorder(record, record_max_mb)
    if dry_run:
        ctx.exit(_dry_run(port, baud, as_json, profile, timeout, config, recorder))
    if port is None:
        raise click.UsageError("give --port PATH (or --dry-run to check against a simulated board)")
    ctx.exit(_run(port, baud, duration, as_json, config, output, recorder))


def _recorder(path: Path | None, max_mb: int) -> Any:
    if path is None:
        return None
    from jaiabot_sensors.capture import CaptureWriter

    try:
        return CaptureWriter(path, max_bytes=max_mb * 1024 * 1024)
    except OSError as exc:
        raise click.BadParameter(str(exc), param_hint="--record") from None


def _load(path: Path | None) -> Config:
    try:
        return load_config(path)
    except ConfigError as exc:
        raise click.BadParameter(str(exc), param_hint="--config") from None


def _dry_run(
    port: str | None,
    baud: int,
    as_json: bool,
    profile: str,
    timeout: float,
    config: Config,
    recorder: Any = None,
) -> int:
    printer = _Printer(as_json, sys.stdout, readings=False)
    with _board(port, profile) as path:
        link = SensorLink(
            path,
            baudrate=baud,
            settings=config.engine,
            processor=Processor(config.processing),
            recorder=recorder,
        )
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


def _run(
    port: str,
    baud: int,
    duration: float | None,
    as_json: bool,
    config: Config,
    output: Path | None,
    recorder: Any = None,
) -> int:
    stop = threading.Event()
    writer = ReadingWriter(output) if output is not None else None
    printer = _Printer(as_json, sys.stdout, writer=writer, science=recorder_for(config))
    with _signals(stop), contextlib.ExitStack() as stack:
        if writer is not None:
            stack.callback(writer.close)
        link = SensorLink(
            port,
            baudrate=baud,
            settings=config.engine,
            processor=Processor(config.processing),
            recorder=recorder,
        )
        with link:
            end = time.monotonic() + duration if duration is not None else math.inf
            last_health = time.monotonic()
            while not stop.is_set() and time.monotonic() < end:
                _drain(link, printer, timeout=min(0.5, max(0.0, end - time.monotonic())))
                link.check()
                if as_json and time.monotonic() - last_health >= 10.0:
                    last_health = time.monotonic()
                    printer.emit_obj(_health_json(link))
            if as_json:
                printer.emit_obj(_health_json(link))
        _drain(link, printer)  # what the link said on its way down (port closed)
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
@click.option(
    "--scenario",
    type=click.Choice(["drift", "dive"]),
    default="drift",
    show_default=True,
    help="drift: at the surface; dive: 20 m dives through a stratified column.",
)
@click.option(
    "--spikes", default=0.0, type=click.FloatRange(0, 1), help="Spike this fraction of samples."
)
@click.option(
    "--flatline", multiple=True, metavar="SENSOR[/N]", help="Sensor that sticks (repeats)."
)
@click.option("--flatline-at", default=60.0, show_default=True, help="S after start it sticks.")
@click.option("--flatline-for", default=40.0, show_default=True, help="Seconds it stays stuck.")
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
    scenario: str,
    spikes: float,
    flatline: tuple[str, ...],
    flatline_at: float,
    flatline_for: float,
) -> None:
    """Run the simulated board on a pty and print its device path."""
    from jaiabot_sensors.messages import Sensor
    from jaiabot_sensors.settings import SensorKey
    from jaiabot_sensors.sim import FaultConfig, PtyBoard, Scenario, SimConfig, SimulatedBoard

    try:
        stuck = frozenset(SensorKey.parse(name) for name in flatline)
        water = Scenario(
            kind=scenario,  # type: ignore[arg-type]
            spike_rate=spikes,
            flatline=stuck,
            flatline_at=flatline_at,
            flatline_for=flatline_for,
        )
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--flatline") from None

    try:
        failed_values = frozenset(Sensor.Value(name) for name in failed)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--failed") from None
    config = SimConfig(
        profile=profile,  # type: ignore[arg-type]
        failed=failed_values,
        seed=seed,
        constant_values=constant,
        scenario=water,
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


# --------------------------------------------------------------------------- calibration


def _link_for_command(ctx: click.Context) -> SensorLink:
    port = ctx.obj.get("port")
    if port is None:
        raise click.UsageError("give --port PATH before the command")
    config: Config = ctx.obj["config"]
    return SensorLink(port, baudrate=ctx.obj["baud"], settings=config.engine)


def _wait_for_version(link: SensorLink, timeout: float) -> int | None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        link.check()
        with contextlib.suppress(queue.Empty):
            item = link.get(timeout=0.1)
            if isinstance(item, SensorAnnounced) and item.info.payload_board_version is not None:
                return item.info.payload_board_version
    return None


def _await_answer(
    link: SensorLink, what: str, sensor: int | None, timeout: float
) -> tuple[bool, SensorAnnounced | None]:
    """Wait until the request ``what`` left, then (unless ``sensor`` is None) for
    that sensor's announcement in the metadata burst that answers it."""
    end = time.monotonic() + timeout
    sent = False
    while time.monotonic() < end:
        link.check()
        try:
            item = link.get(timeout=0.1)
        except queue.Empty:
            continue
        if isinstance(item, CommandSent) and item.what.startswith(what):
            sent = True
            if sensor is None:
                return True, None
        elif sent and isinstance(item, SensorAnnounced) and item.info.key.sensor == sensor:
            return True, item
    return sent, None


@main.command()
@click.argument("procedure", type=click.Choice(["ec", "do", "ph"]))
@click.option(
    "--value",
    "values",
    multiple=True,
    metavar="STEP=VALUE",
    help="The value of a step (e.g. low=12880), instead of asking.",
)
@click.option("--yes", is_flag=True, help="Run the optional steps too, without asking.")
@click.option("--timeout", default=20.0, show_default=True, help="Seconds to wait for the board.")
@click.pass_context
def calibrate(
    ctx: click.Context, procedure: str, values: tuple[str, ...], yes: bool, timeout: float
) -> None:
    """Guide a calibration of the EC, DO or pH chip, step by step.

    Needs --port. Refuses to run unless the board announced a firmware version
    whose calibration numbering is known (4 or 5): other versions run a
    different calibration for the same request (§6.2 #11). Always ends with
    STOP_CALIBRATION, after which every sensor's rate is restored.
    """
    from jaiabot_sensors.calibration import (
        PROCEDURES,
        CalibrationError,
        check_firmware,
        decode_confirmation,
        step_confirmed,
        validate_value,
    )

    proc = PROCEDURES[procedure]
    given: dict[str, float] = {}
    for item in values:
        name, sep, text = item.partition("=")
        try:
            proc.step(name)
            given[name] = float(text)
        except (KeyError, ValueError):
            raise click.BadParameter(
                f"{item!r}: expected STEP=NUMBER", param_hint="--value"
            ) from None
        if not sep:
            raise click.BadParameter(f"{item!r}: expected STEP=NUMBER", param_hint="--value")
    link = _link_for_command(ctx)
    failures = 0
    started = stopped = False
    with link:
        version = _wait_for_version(link, timeout)
        try:
            check_firmware(version)
        except CalibrationError as exc:
            click.echo(f"refused: {exc}", err=True)
            ctx.exit(EXIT_FAIL)
        click.echo(f"board firmware version {version}: {procedure.upper()} calibration")
        try:
            for n, step in enumerate(proc.steps, 1):
                click.echo(f"\n[{n}/{len(proc.steps)}] {step.name}: {step.prompt}")
                if step.optional and not yes and not click.confirm("Run this step?", default=False):
                    continue
                value: float | None = None
                if step.value is not None:
                    spec = step.value
                    while True:
                        raw = given.get(step.name)
                        if raw is None:
                            default = spec.typical[0] if spec.typical else None
                            raw = click.prompt(f"value ({spec.unit})", type=float, default=default)
                        try:
                            value = validate_value(step, raw)
                            break
                        except CalibrationError as exc:
                            click.echo(str(exc), err=True)
                            if step.name in given:
                                ctx.exit(EXIT_FAIL)
                elif step.name not in ("start", "stop") and not given and sys.stdin.isatty():
                    click.prompt("Press Enter when ready", default="", show_default=False)
                if step.fixed_value is not None:
                    value = step.fixed_value
                link.calibrate(step.calibration_type, value)
                started = started or step.name == "start"
                left, answer = _await_answer(
                    link, f"calibration {step.type_name}", proc.sensor, timeout
                )
                if step.name == "stop":
                    stopped = left
                if not left:
                    click.echo("  the request did not leave in time", err=True)
                    failures += 1
                    continue
                conf = answer.info.calibration_confirmation if answer else None
                if conf is None:
                    click.echo("  no confirmation received")
                    if step.confirms is not None or step.clears:
                        failures += 1
                    continue
                decoded = decode_confirmation(proc, conf)
                verdict = step_confirmed(step, conf)
                points = ", ".join(decoded.points) or "none"
                mark = {True: "confirmed", False: "NOT confirmed", None: "ok"}[verdict]
                click.echo(f"  confirmation {conf} (points stored: {points}): {mark}")
                if verdict is False:
                    failures += 1
        finally:
            if started and not stopped:
                # Never leave the board calibrating: every other sensor is stopped.
                with contextlib.suppress(Exception):
                    link.calibrate(proc.step("stop").calibration_type)
                    _await_answer(link, "calibration STOP_CALIBRATION", proc.sensor, timeout)
    click.echo(
        "\ncalibration " + ("done" if failures == 0 else f"ended with {failures} problem(s)")
    )
    ctx.exit(EXIT_PASS if failures == 0 else EXIT_FAIL)


@main.command()
@click.argument(
    "name",
    type=click.Choice(
        ["ec_temperature", "do_salinity", "do_pressure", "do_temperature", "ph_temperature"]
    ),
)
@click.argument("value", type=float)
@click.option("--timeout", default=20.0, show_default=True, help="Seconds to wait for the board.")
@click.pass_context
def compensate(ctx: click.Context, name: str, value: float, timeout: float) -> None:
    """Set a compensation register of the EC, DO or pH chip (no reply from the board)."""
    from jaiabot_sensors.calibration import (
        COMPENSATIONS,
        CalibrationError,
        check_firmware,
        validate_compensation,
    )

    comp = COMPENSATIONS[name]
    try:
        value = validate_compensation(comp, value)
    except CalibrationError as exc:
        raise click.BadParameter(str(exc), param_hint="VALUE") from None
    with _link_for_command(ctx) as link:
        version = _wait_for_version(link, timeout)
        try:
            check_firmware(version)
        except CalibrationError as exc:
            click.echo(f"refused: {exc}", err=True)
            ctx.exit(EXIT_FAIL)
        link.compensate(comp.compensation_type, value)
        left, _ = _await_answer(link, f"compensation {comp.type_name}", None, timeout)
    click.echo(f"{comp.type_name} {value:g} {comp.unit}: " + ("sent" if left else "NOT sent"))
    ctx.exit(EXIT_PASS if left else EXIT_FAIL)


# --------------------------------------------------------------------------- replay


@main.command()
@click.argument("capture", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="One JSON object per line on stdout.")
@click.pass_context
def replay(ctx: click.Context, capture: Path, as_json: bool) -> None:
    """Feed a capture (from --record) through the engine with its recorded times.

    Prints the events and readings the live run gave (--json: one object per
    line, as the live run printed them) and checks every frame the live run
    sent against what the engine sends now. Rotated files (CAPTURE.1, ...) are
    replayed oldest first. Exit 0: replayed without divergence; 1: diverged
    or the capture is damaged.
    """
    from jaiabot_sensors.capture import CaptureError, capture_files, read_capture
    from jaiabot_sensors.replay import Replayer

    config: Config = ctx.obj["config"]
    as_json = as_json or ctx.obj["as_json"]
    printer = _Printer(as_json, sys.stdout, science=recorder_for(config))
    processor = Processor(config.processing)
    replayer = Replayer(strict=False)
    problems: list[str] = []
    for path in capture_files(capture):
        try:
            reader = read_capture(path)
            for record in reader:
                offset = record.wall - record.now  # the run's wall clock beside its `now`
                for event in replayer.feed(record):
                    printer.emit(event)
                    if isinstance(event, BoardReset):
                        processor.reset()
                    if isinstance(event, Sample):
                        printer.emit(processor.process(event, event.now + offset))
            if reader.truncated is not None:
                problems.append(f"{path}: {reader.truncated}")
        except (CaptureError, OSError) as exc:
            problems.append(str(exc))
            break
    summary = replayer.finish()
    problems += [str(d) for d in summary.divergences]
    if as_json:
        printer.emit_obj(
            {
                "event": "replay",
                "ok": not problems,
                "records": summary.records,
                "events": summary.events,
                "tx_checked": summary.tx_checked,
                "tx_exact": summary.tx_exact,
                "partial": summary.partial,
                "problems": problems,
            }
        )
    for problem in problems:
        click.echo(f"replay: {problem}", err=True)
    ctx.exit(EXIT_PASS if not problems else EXIT_FAIL)


# --------------------------------------------------------------------------- science

from jaiabot_sensors.cli_science import export, plot  # noqa: E402 (the commands, registered here)

main.add_command(export)
main.add_command(plot)
