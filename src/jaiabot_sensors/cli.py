"""The ``jaiabot-sensors`` command line: a thin shell around the library.

Only this module configures logging (structlog, to stderr) and writes to
stdout; exit codes: 0 pass, 1 protocol failure, 2 usage error.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import queue
import signal
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import click
import structlog

from jaiabot_sensors import catalog
from jaiabot_sensors._stop import stop_signals
from jaiabot_sensors._version import __version__
from jaiabot_sensors.calibration_session import (
    CalibrationPrompts,
    CalibrationSession,
    PortNeverOpened,
    send_compensation,
    wait_for_version,
)
from jaiabot_sensors.config import Config, ConfigError, load_config
from jaiabot_sensors.dryrun import DryRunReport, format_report, run_dry
from jaiabot_sensors.events import (
    Sample,
)
from jaiabot_sensors.feed import Emitted, ItemFeed, Label
from jaiabot_sensors.fleet.identity import Session
from jaiabot_sensors.fleet.settings import FleetSettings
from jaiabot_sensors.jsonform import dumps
from jaiabot_sensors.messages import Sensor
from jaiabot_sensors.output import ReadingWriter
from jaiabot_sensors.processing import Processor, Reading
from jaiabot_sensors.record import ScienceRecord, ScienceRecorder, recorder_for
from jaiabot_sensors.runtime import MAX_BAUDRATE, Item, SensorLink
from jaiabot_sensors.settings import EngineSettings

if TYPE_CHECKING:
    from jaiabot_sensors.calibration import CalibrationProcedure
    from jaiabot_sensors.capture import CaptureWriter
    from jaiabot_sensors.fleet.outbox import OutboxRecord

EXIT_PASS = 0
EXIT_FAIL = 1
EXIT_USAGE = 2

_SIM_PROFILES = ("p2", "p3")


class _Seconds(click.FloatRange):
    """A finite number of seconds: click's FloatRange lets NaN and inf through
    (no comparison refuses NaN), and ``--duration nan`` would never end."""

    name = "seconds"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        result = super().convert(value, param, ctx)
        if not math.isfinite(result):
            self.fail(f"{value!r} is not a finite number of seconds", param, ctx)
        return result


#: Seconds >= 0 (a duration), and > 0 (a timeout to wait for something).
_DURATION = _Seconds(min=0)
#: The longest simulated unplug (s): a day, far beyond any test; inf
#: overflowed the pty thread's deadline, a negative value raised in it.
_MAX_UNPLUG = 86_400.0

#: The run's batch window (s): its lines go to a terminal or a log, which a
#: reading up to half a second late does not hurt, while each hand-over costs
#: a wake-up and a cold start of the code that handles it (README, "CPU at the
#: link": 0.5 s takes the CLI under the minimal host's CPU, 0.2 s does not).
#: The library's own default (runtime.BATCH_WINDOW) is 0.2 s.
CLI_BATCH_WINDOW = 0.5
_TIMEOUT = _Seconds(min=0, min_open=True)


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


def _tolerant_streams() -> None:
    """A file name that is not UTF-8 (its bytes decoded as surrogates, PEP 383)
    prints escaped (``\\udcff``) instead of raising UnicodeEncodeError from a
    message that names it: a strict UTF-8 stdout refuses surrogates."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if callable(reconfigure):
            with contextlib.suppress(ValueError, OSError):
                reconfigure(errors="backslashreplace")


def _human(data: dict[str, Any]) -> str | None:
    """The text line of an item's JSON form; None for the kinds a person is not shown."""
    kind = data.pop("event")
    data.pop("v", None)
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


class _Journal:
    """The run's fleet path: its outbox and its publisher (specs/outbox.md).

    Opened before anything runs: an outbox another run holds, or a directory
    that cannot be written, is a usage error (exit 2).
    """

    def __init__(self, fleet: FleetSettings, session: Session) -> None:
        from jaiabot_sensors.fleet.outbox import Outbox, OutboxError, OutboxLocked
        from jaiabot_sensors.fleet.publisher import Publisher

        assert fleet.publish is not None
        assert fleet.bot_id is not None
        where = fleet.outbox_dir
        try:
            self.outbox = Outbox(
                where,
                max_mb=fleet.outbox_max_mb,
                sync="full" if fleet.outbox_sync == "full" else "normal",
            )
        except OutboxLocked:
            raise click.BadParameter(
                f"{where} is in use by another run (one run per outbox)", param_hint="--outbox"
            ) from None
        except OutboxError as exc:
            raise click.BadParameter(str(exc), param_hint="--outbox") from None
        try:
            self.publisher = Publisher(
                fleet.publish,
                fleet.bot_id,
                self.outbox,
                session=session.session_id,
                resend_after=fleet.resend_after,
                status_every=fleet.status_every,
            )
        except BaseException:
            self.outbox.close()
            raise
        self.health_every = fleet.health_every
        self._unjournaled: list[tuple[str, bytes]] = []

    def start(self) -> None:
        self.publisher.start()

    def commit(self, records: list[OutboxRecord]) -> None:
        """Journal one batch (before it is written anywhere); a batch the outbox
        refused (a full disk) is handed to the publisher to send live, once."""
        if records and not self.outbox.append(records).journaled:
            self._unjournaled += [(r.topic, r.payload) for r in records]

    def notify(self) -> None:
        unjournaled, self._unjournaled = self._unjournaled, []
        self.publisher.notify(unjournaled)

    def check(self) -> None:
        self.publisher.check()

    def health_json(self) -> dict[str, Any]:
        return {
            "outbox": self.outbox.stats().to_json(),
            "publisher": self.publisher.health().to_json(),
        }

    def close(self) -> None:
        """Stop the publisher (it sends what it can, briefly), then close the outbox."""
        try:
            self.publisher.stop()
        finally:
            self.outbox.close()


#: Records a journaled batch holds at most before it is committed and written.
_MAX_BATCH = 1000


class _Printer:
    """Writes items as JSON lines or text; one batch per :meth:`flush`.

    With a journal, items wait in the batch until :meth:`flush` (or until
    it holds :data:`_MAX_BATCH`): the batch's records are committed to the
    outbox first, before anything of it is written to ``out`` or the
    ``--output`` file (specs/outbox.md §1). Without one, each is written at
    once, as before.
    """

    def __init__(
        self,
        as_json: bool,
        out: TextIO,
        *,
        readings: bool = True,
        writer: ReadingWriter | None = None,
        science: ScienceRecorder | None = None,
        session: Session | None = None,
        journal: _Journal | None = None,
    ) -> None:
        self.as_json = as_json
        self.out = out
        self.readings = readings
        self.writer = writer
        self.journal = journal
        # Readings with their identities and board epochs; the merged record
        # (with a ScienceRecorder) after the reading that completes it.
        self.feed = ItemFeed(science, session)
        # (record for the outbox, reading for --output, its JSON text, its
        # identity, the line for out), in the order of the items.
        self._batch: list[
            tuple[
                OutboxRecord | None,
                Reading | None,
                str | None,
                dict[str, Any] | None,
                str | None,
            ]
        ] = []

    def emit(self, item: Item) -> None:
        """Write one item; it reaches ``out`` at the next :meth:`flush`."""
        if isinstance(item, Sample):
            return  # never printed: its reading is (one per sample)
        for emitted, label in self.feed.add(item):
            self._emit(emitted, label)

    def finish(self) -> None:
        """The end of the input: emit the merged records still held (``specs/time.md``)."""
        for record, label in self.feed.finish():
            self._emit(record, label)

    def _emit(self, item: Emitted, label: Label | None) -> None:
        reading = isinstance(item, Reading)
        data = item.to_json()
        identity = label.to_json() if label is not None else None
        if identity is not None:
            data.update(identity)
        # One JSON text for the outbox, --output and --json alike.
        journaled = self.journal is not None and identity is not None
        wants_text = self.as_json or journaled
        text = dumps(data) if wants_text or (self.writer and self.writer.json_lines) else None
        record = _outbox_record(data, text) if journaled and text is not None else None
        line = None
        # readings=False: no reading, and no merged record either on a terminal.
        if self.readings or not (reading or (not self.as_json and isinstance(item, ScienceRecord))):
            line = text + "\n" if self.as_json and text is not None else _human_line(data)
        for_writer = item if self.writer is not None and isinstance(item, Reading) else None
        self._batch.append((record, for_writer, text, identity, line))
        # Without a journal nothing waits (a replay's items stream out); with
        # one, a batch is bounded all the same.
        if self.journal is None or len(self._batch) >= _MAX_BATCH:
            self._release(flush=False)

    def _write(self, text: str, *, flush: bool = False) -> None:
        # A terminal that hung up (EIO) or a closed pipe: nobody reads this
        # stream any more, but --output still gets every reading (written
        # first, in flush) and the run still ends cleanly.
        try:
            self.out.write(text)
            if flush:
                self.out.flush()
        except OSError:
            self.out = open(os.devnull, "w")  # noqa: SIM115 - replaces the stream for good

    def flush(self) -> None:
        """The batch: to the outbox first, then --output and ``out``, then the publisher."""
        self._release(flush=True)

    def _release(self, *, flush: bool) -> None:
        batch, self._batch = self._batch, []
        if self.journal is not None:
            self.journal.commit([record for record, *_ in batch if record is not None])
        for _, reading, text, identity, line in batch:
            if reading is not None and self.writer is not None:
                self.writer.write(reading, text if self.writer.json_lines else None, identity)
            if line is not None:
                self._write(line)
        if flush:
            self._write("", flush=True)
        if self.journal is not None and batch:
            self.journal.notify()

    def emit_obj(self, data: dict[str, Any]) -> None:
        self.flush()
        self._write(dumps(data) + "\n", flush=True)

    def emit_health(self, data: dict[str, Any], *, show: bool = True) -> None:
        """A health snapshot, with its identity (the next of the health series);
        journaled with a journal, printed when ``show``."""
        obj = data | self.feed.health().to_json()
        text = dumps(obj)
        record = _outbox_record(obj, text) if self.journal is not None else None
        self._batch.append((record, None, text, None, text + "\n" if show else None))
        self.flush()


def _human_line(data: dict[str, Any]) -> str | None:
    line = _human(data)
    return line + "\n" if line is not None else None


def _outbox_record(data: dict[str, Any], text: str) -> OutboxRecord:
    from jaiabot_sensors.fleet.outbox import outbox_record

    return outbox_record(data, text)


def _drain(link: SensorLink, printer: _Printer, timeout: float = 0.0) -> None:
    """Print what the link has queued (waiting up to ``timeout`` for the first
    item), one batch per read of the port, one flush per call."""
    try:
        with contextlib.suppress(queue.Empty):
            for item in link.get_batch(timeout=timeout):
                printer.emit(item)
            while True:
                for item in link.get_batch(timeout=0):
                    printer.emit(item)
    finally:
        printer.flush()  # with a journal: one outbox transaction per call


# --------------------------------------------------------------------------- commands


class _Main(click.Group):
    """The command group; a Ctrl-C before a command installs its own handling
    (loading the configuration, opening the link) exits 130 quietly, not with
    click's "Aborted!" and status 1."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            raise click.exceptions.Exit(128 + signal.SIGINT) from None


@click.group(
    cls=_Main,
    invoke_without_command=True,
    context_settings={"help_option_names": ["-h", "--help"]},
)
@click.option("--port", metavar="PATH", help="Serial device of the board (e.g. /dev/bio-payload).")
@click.option(
    "--baud", default=115200, show_default=True, type=click.IntRange(min=1, max=MAX_BAUDRATE)
)
@click.option("--duration", type=_DURATION, help="Stop after S seconds.")
@click.option("--dry-run", is_flag=True, help="Check the protocol end to end and exit 0/1.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per line on stdout.")
@click.option(
    "--profile",
    type=click.Choice(_SIM_PROFILES),
    default="p3",
    show_default=True,
    help="Firmware profile of the built-in simulated board (dry run without --port): "
    "every sensor of that firmware but the AML probe.",
)
@click.option(
    "--timeout",
    default=40.0,
    show_default=True,
    type=_TIMEOUT,
    help="Dry run: seconds to reach streaming.",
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
    "--batch-window",
    default=CLI_BATCH_WINDOW,
    show_default=True,
    type=_Seconds(min=0, max=1.0),
    help="Run: seconds the reader gathers what the board sends before handing it over "
    "(a line is up to this late; less is more CPU; 0: each read at once).",
)
@click.option(
    "--bot-id",
    type=click.IntRange(min=0),
    help="This bot's number, in every record (specs/json.md §9; overrides [fleet] bot_id).",
)
@click.option(
    "--publish",
    metavar="URL",
    help="Publish every record to the broker at mqtt://HOST[:PORT] (needs a bot id).",
)
@click.option(
    "--outbox",
    type=click.Path(file_okay=False, path_type=Path),
    help="Directory of the outbox of records not yet acknowledged (with --publish).",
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
    batch_window: float,
    bot_id: int | None,
    publish: str | None,
    outbox: Path | None,
    log_format: str,
    verbose: int,
) -> None:
    """Host side of the JaiaBot BIO payload sensor board link.

    With --port, discovers, configures and streams every sensor of the board and
    prints readings and state changes. With --dry-run, runs the whole protocol
    against the built-in simulated board (or the board at --port) and reports.
    """
    _tolerant_streams()
    _configure_logging(log_format, verbose)
    if ctx.invoked_subcommand is not None:
        _refuse_ignored(ctx, ctx.invoked_subcommand)
    config = _load(config_path)
    ctx.ensure_object(dict)
    ctx.obj.update(
        as_json=as_json,
        config=config,
        port=port,
        baud=baud,
        record=record,
        record_max_mb=record_max_mb,
    )
    if ctx.invoked_subcommand is not None:
        return
    if output is not None and output.suffix.lower() not in (".csv", ".jsonl"):
        raise click.BadParameter("must end in .csv or .jsonl", param_hint="--output")
    if port is None and not dry_run:
        # Before --record makes its file: a usage error leaves nothing behind.
        raise click.UsageError("give --port PATH (or --dry-run to check against a simulated board)")
    fleet = _fleet(config.fleet, bot_id, publish, outbox)
    if dry_run and (publish is not None or outbox is not None):
        raise click.UsageError("--publish and --outbox do not apply to --dry-run")
    # The one identity of this run: its records and its capture carry it.
    session = Session.new(fleet.bot_id)
    # The outbox before --record makes its file: a usage error leaves nothing behind.
    journal = _Journal(fleet, session) if fleet.publish is not None and not dry_run else None
    try:
        recorder = _recorder(record, record_max_mb, config, session)
    except BaseException:
        if journal is not None:
            journal.outbox.close()
        raise
    if dry_run:
        ctx.exit(_dry_run(port, baud, as_json, profile, timeout, config, recorder, verbose))
    assert port is not None
    ctx.exit(
        _run(
            port,
            baud,
            duration,
            as_json,
            config,
            output,
            recorder,
            batch_window,
            session=session,
            journal=journal,
        )
    )


#: Options of the run and the dry run (no command): a command never reads them.
_RUN_ONLY = (
    "dry_run",
    "duration",
    "profile",
    "timeout",
    "output",
    "batch_window",
    "bot_id",
    "publish",
    "outbox",
)
#: And those `simulate` has no use for: it serves a board, it talks to none.
_NOT_FOR_SIMULATE = ("port", "baud", "as_json", "config_path", "record", "record_max_mb")


def _refuse_ignored(ctx: click.Context, command: str) -> None:
    """A usage error for a global option given with a command that would ignore
    it (``--dry-run simulate``, ``--port X simulate``, ``--duration 5 replay``)."""
    ignored = _RUN_ONLY + (_NOT_FOR_SIMULATE if command == "simulate" else ())
    for param in ctx.command.params:
        if param.name not in ignored:
            continue
        source = ctx.get_parameter_source(param.name)
        if source is not None and source is not click.core.ParameterSource.DEFAULT:
            own = any(param.opts[0] in p.opts for p in _command_params(ctx, command))
            hint = f" (give it after the command: {command} {param.opts[0]})" if own else ""
            raise click.UsageError(f"{param.opts[0]} does not apply to {command}{hint}")


def _command_params(ctx: click.Context, command: str) -> list[click.Parameter]:
    group = ctx.command
    sub = group.get_command(ctx, command) if isinstance(group, click.Group) else None
    return list(sub.params) if sub is not None else []


def _fleet(
    settings: FleetSettings, bot_id: int | None, publish: str | None, outbox: Path | None
) -> FleetSettings:
    """The [fleet] settings with the command line's over them; a usage error
    for a --publish that is no mqtt:// URL or has no bot id to publish as."""
    given: dict[str, Any] = {"bot_id": bot_id, "publish": publish}
    given["outbox"] = str(outbox) if outbox is not None else None
    try:
        fleet = replace(settings, **{k: v for k, v in given.items() if v is not None})
    except ValueError as exc:
        # FleetSettings names the field first: bot_id, publish or outbox.
        hint = "--" + str(exc).partition(" ")[0].replace("_", "-")
        raise click.BadParameter(str(exc), param_hint=hint) from None
    if fleet.publish is not None and fleet.bot_id is None:
        raise click.UsageError("--publish needs a bot id: give --bot-id N (or [fleet] bot_id)")
    return fleet


def _recorder(
    path: Path | None, max_mb: int, config: Config | None = None, session: Session | None = None
) -> CaptureWriter | None:
    if path is None:
        return None
    from jaiabot_sensors.capture import CaptureWriter

    try:
        return CaptureWriter(
            path,
            max_bytes=max_mb * 1024 * 1024,
            processing=config.processing if config is not None else None,
            # The capture's session is the run's: replay gives its records
            # the same identities (specs/capture.md §4.1).
            session=session.session_id if session is not None else None,
            bot=session.bot if session is not None else None,
        )
    except OSError as exc:
        raise click.BadParameter(str(exc), param_hint="--record") from None


def _load(path: Path | None) -> Config:
    try:
        return load_config(path)
    except ConfigError as exc:
        raise click.BadParameter(str(exc), param_hint="--config") from None


#: Seconds a full board takes from the first request to streaming: the
#: metadata answer (about 1 s) and one paced cfg per sensor, 7 x 1.1 s
#: (specs/protocol.md §3). A dry run given less cannot see it stream.
_MIN_STREAMING = 9.0


def _dry_run(
    port: str | None,
    baud: int,
    as_json: bool,
    profile: str,
    timeout: float,
    config: Config,
    recorder: CaptureWriter | None = None,
    verbose: int = 0,
) -> int:
    # The events (about 45 lines) before the report only with -v; --json keeps them.
    events = contextlib.ExitStack()
    out = sys.stdout if as_json or verbose else events.enter_context(open(os.devnull, "w"))  # noqa: SIM115
    printer = _Printer(as_json, out, readings=False)
    with events, _board(port, profile) as path:
        link = SensorLink(
            path,
            baudrate=baud,
            settings=config.engine,
            processor=Processor(config.processing),
            recorder=recorder,
        )
        watch = _PortWatch(path)

        def poll() -> None:
            _drain(link, printer)
            watch.give_up(link, timeout)

        with link:
            try:
                report = run_dry(link, timeout=timeout, on_poll=poll)
            except PortNeverOpened as exc:
                return _port_failure(as_json, printer, exc.problem)
        _drain(link, printer)
    if not report.passed and report.time_to_streaming is None and timeout < _MIN_STREAMING:
        report = replace(
            report,
            reason=f"--timeout {timeout:g} s is too short: a board takes about "
            f"{_MIN_STREAMING:g} s to stream ({report.reason})",
        )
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
    from jaiabot_sensors.sim.absent import absent_hardware

    # A BIO board as most bots carry it: every sensor of the profile but the
    # AML probe, an add-on. The board announces the AML all the same and never
    # sends for it (§4.12), so the check shows how that is judged; a P2 board
    # then streams five sensors at ~7.6 Hz for 10 Hz asked (§4.11).
    aml = catalog.AML.key()
    fitting = absent_hardware(profile, [aml])  # type: ignore[arg-type]
    config = SimConfig(profile=profile, sensors=fitting.sensors)  # type: ignore[arg-type]
    with PtyBoard(SimulatedBoard(config, now=time.monotonic())) as board:
        yield board.path


def _print_report(report: DryRunReport, where: str) -> None:
    sys.stdout.write(format_report(report, where))
    sys.stdout.flush()


def _run(
    port: str,
    baud: int,
    duration: float | None,
    as_json: bool,
    config: Config,
    output: Path | None,
    recorder: CaptureWriter | None = None,
    batch_window: float = CLI_BATCH_WINDOW,
    *,
    session: Session | None = None,
    journal: _Journal | None = None,
) -> int:
    # journal: with --publish, the outbox (open) and the publisher (started
    # here); every record goes to the outbox before anywhere else.
    try:
        writer = _reading_writer(output)
    except BaseException:
        if journal is not None:
            journal.outbox.close()
        raise
    # The merged record only when asked for ([science] live_record): export
    # and replay rebuild it from the readings.
    science = recorder_for(config) if config.science.live_record else None
    printer = _Printer(
        as_json, sys.stdout, writer=writer, science=science, session=session, journal=journal
    )
    # Health snapshots: every 10 s on a --json run; with a journal every
    # [fleet] health_every s, journaled and published (printed with --json).
    health_every = journal.health_every if journal is not None else 10.0
    with stop_signals() as stop, contextlib.ExitStack() as stack:
        if journal is not None:
            journal.start()
            stack.callback(journal.close)  # last: after the final records are committed
        if writer is not None:
            stack.callback(writer.close)
        link = SensorLink(
            port,
            baudrate=baud,
            settings=config.engine,
            processor=Processor(config.processing),
            recorder=recorder,
            batch_window=batch_window,
        )
        watch = _PortWatch(port)
        with link:
            end = time.monotonic() + duration if duration is not None else math.inf
            last_health = time.monotonic()
            while not stop.requested and time.monotonic() < end:
                _drain(link, printer, timeout=min(0.5, max(0.0, end - time.monotonic())))
                link.check()
                watch.check(link)
                if journal is not None:
                    journal.check()
                if (as_json or journal) and time.monotonic() - last_health >= health_every:
                    last_health = time.monotonic()
                    printer.emit_health(_health_json(link, writer, journal), show=as_json)
            if as_json or journal:
                printer.emit_health(_health_json(link, writer, journal), show=as_json)
        _drain(link, printer)  # what the link said on its way down (port closed)
        printer.finish()
        printer.flush()
        watch.check(link)
    if writer is not None:
        _report_output(writer)
    if not as_json and watch.connected:
        _say(_summary(link))  # --json ends with its health line instead
    if not watch.connected:
        # A run that never had a port did nothing it was asked to (issue 9.6).
        problem = watch.problem or f"{port} never opened"
        _say(f"jaiabot-sensors: never connected: {problem}", err=True)
        return EXIT_FAIL
    return EXIT_PASS


class _PortWatch:
    """Tells the user, once, why the port does not open (the link keeps retrying)."""

    #: Seconds of failed opens after which a dry run gives up.
    DRY_RUN_PATIENCE = 5.0

    def __init__(self, port: str) -> None:
        self.port = port
        self.started = time.monotonic()
        self.connected = False
        self.told = False
        self.problem: str | None = None

    def check(self, link: SensorLink) -> None:
        if self.connected:
            return
        h = link.health()
        if h.engine.connections > 0:
            self.connected = True
        elif h.port_error is not None:
            self.problem = h.port_error.message  # the runtime's classification
            if not self.told:
                self.told = True
                _say(f"jaiabot-sensors: cannot open the port: {self.problem} (retrying)", err=True)

    def give_up(self, link: SensorLink, timeout: float) -> None:
        """For a dry run: raise :class:`PortNeverOpened` once opening has failed for a while."""
        self.check(link)
        waited = time.monotonic() - self.started
        patience = min(timeout, self.DRY_RUN_PATIENCE)
        if not self.connected and self.problem is not None and waited >= patience:
            raise PortNeverOpened(self.problem)


def _port_failure(as_json: bool, printer: _Printer, problem: str) -> int:
    _say(f"jaiabot-sensors: never connected: {problem}", err=True)
    if as_json:
        printer.emit_obj(DryRunReport.never_connected(problem))
    return EXIT_FAIL


def _reading_writer(output: Path | None) -> ReadingWriter | None:
    """The --output file, opened at start: a path that cannot be written is a
    usage error now (exit 2), like --record; later errors never end the run."""
    if output is None:
        return None
    try:
        return ReadingWriter(output)
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise click.BadParameter(
            f"cannot write {output}: {reason}", param_hint="--output"
        ) from None


def _report_output(writer: ReadingWriter) -> None:
    """One line on stderr at the end if the file missed readings (the log said when)."""
    stats = writer.stats()
    if stats.errors:
        click.echo(
            f"--output {stats.path}: {stats.rows_dropped} reading(s) not written "
            f"({stats.errors} failed write(s); last: {stats.last_error})",
            err=True,
        )


def _summary(link: SensorLink) -> str:
    """The human run's last line: what it got and what it lost."""
    h = link.health()
    e = h.engine
    sensors = e.sensors
    streaming = sum(1 for s in sensors if s.samples)
    return (
        f"summary: {sum(s.samples for s in sensors)} readings from {streaming} of "
        f"{len(sensors)} sensor(s), {sum(s.samples_lost for s in sensors)} samples lost, "
        f"{e.resets} board reset(s), {h.reconnects} reconnect(s), "
        f"{e.frame_errors_total} bad frame(s), {h.items_dropped} dropped by the queue"
    )


def _health_json(
    link: SensorLink, writer: ReadingWriter | None = None, journal: _Journal | None = None
) -> dict[str, Any]:
    """The health line: the link's, the --output file's when there is one, the
    outbox's and the publisher's with --publish (specs/json.md §6)."""
    data = link.health().to_json()
    if writer is not None:
        data.update(writer.stats().to_json())
    if journal is not None:
        data.update(journal.health_json())
    return data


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
    "--reset-at", multiple=True, type=_DURATION, help="Reset the board S seconds after start."
)
@click.option("--unplug-at", multiple=True, type=_DURATION, help="Unplug S seconds after start.")
@click.option(
    "--unplug-for",
    default=2.0,
    show_default=True,
    type=_Seconds(min=0, max=_MAX_UNPLUG),
    help="Seconds an unplug lasts.",
)
@click.option("--failed", multiple=True, help="Sensor whose init fails, e.g. BLUE_ROBOTICS__BAR30.")
@click.option(
    "--no-aml",
    is_flag=True,
    help="No AML probe fitted: the board still announces AML (it cannot detect it) "
    "but never sends anything for it.",
)
@click.option(
    "--absent",
    multiple=True,
    metavar="SENSOR[/N]",
    help="Hardware not fitted, as the firmware sees it (§4.2): an absent TSYS01 is not "
    "announced; an absent Bar30 fails its init (announced init_failed); an absent EC, pH "
    "or DO chip stops the board before its main loop, and the watchdog resets it every "
    "33 s: it never answers. An absent C-FLUOR is still announced and reads 0 V; an absent "
    "AML is --no-aml.",
)
@click.option("--constant", is_flag=True, help="Constant sensor values (for derived-value checks).")
@click.option("--duration", type=_DURATION, help="Exit after S seconds.")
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
@click.option(
    "--flatline-at",
    default=60.0,
    show_default=True,
    type=_DURATION,
    help="S after start it sticks.",
)
@click.option(
    "--flatline-for",
    default=40.0,
    show_default=True,
    type=_DURATION,
    help="Seconds it stays stuck.",
)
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
    no_aml: bool,
    absent: tuple[str, ...],
    constant: bool,
    duration: float | None,
    scenario: str,
    spikes: float,
    flatline: tuple[str, ...],
    flatline_at: float,
    flatline_for: float,
) -> None:
    """Run the simulated board on a pty and print its device path.

    The board behaves like the firmware of the chosen profile, timing included
    (§4.11, §4.12): a P2 board streams five sensors asked
    for 10 Hz at about 7.6 Hz each, a P3 board six at about 9.9 Hz.
    """
    from jaiabot_sensors.settings import SensorKey
    from jaiabot_sensors.sim import FaultConfig, PtyBoard, Scenario, SimConfig, SimulatedBoard
    from jaiabot_sensors.sim.absent import absent_hardware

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

    names = [n for n in Sensor.keys() if n != "NONE"]  # noqa: SIM118 - an enum wrapper, not a dict
    bad = [name for name in failed if name not in names]
    if bad:
        raise click.BadParameter(
            f"{bad[0][:60]!r} is not a sensor; one of {', '.join(names)}", param_hint="--failed"
        )
    failed_values = frozenset(Sensor.Value(name) for name in failed)
    try:
        missing = {SensorKey.parse(text) for text in absent}
        if no_aml:
            missing.add(catalog.AML.key())
        fitting = absent_hardware(profile, missing)  # type: ignore[arg-type]
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--absent") from None
    try:
        config = SimConfig(
            profile=profile,  # type: ignore[arg-type]
            sensors=fitting.sensors,
            failed=failed_values | fitting.failed,
            missing_atlas=fitting.missing_atlas,
            seed=seed,
            constant_values=constant,
            scenario=water,
        )
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    faults = FaultConfig(
        corrupt=corrupt, drop=drop, duplicate=duplicate, delay=delay, garbage_text=garbage
    )
    schedule = sorted([(t, "reset") for t in reset_at] + [(t, "unplug") for t in unplug_at])
    if symlink is not None:
        _check_link(symlink)
    with contextlib.ExitStack() as stack:
        stop = stack.enter_context(stop_signals())
        # The terminal closing ends it like SIGTERM: the symlink goes with the board.
        hup = signal.signal(signal.SIGHUP, lambda signum, frame: setattr(stop, "signum", signum))
        stack.callback(signal.signal, signal.SIGHUP, hup)
        try:
            board = stack.enter_context(
                PtyBoard(SimulatedBoard(config, faults, now=time.monotonic()), symlink=symlink)
            )
        except OSError as exc:
            raise click.BadParameter(
                f"{symlink}: {exc.strerror or exc}", param_hint="--link"
            ) from None
        click.echo(str(symlink) if symlink is not None else board.path)
        start = time.monotonic()
        end = start + duration if duration is not None else math.inf
        while not stop.requested and time.monotonic() < end:
            while schedule and time.monotonic() - start >= schedule[0][0]:
                _, what = schedule.pop(0)
                if what == "reset":
                    board.reset()
                else:
                    board.unplug(unplug_for)
            time.sleep(0.05)  # a signal is seen within 50 ms


def _check_link(link: Path) -> None:
    """``simulate --link`` makes and removes ``link``: refuse a path it would
    clobber (a file, a directory, a symlink to something that is not a pty
    left by an earlier run) or cannot make (no such directory)."""
    parent = link.parent
    if not parent.is_dir():
        raise click.BadParameter(f"{link}: no directory {parent}", param_hint="--link")
    if link.is_symlink():
        target = os.readlink(link)
        if link.exists() and not target.startswith("/dev/pts/"):
            raise click.BadParameter(
                f"{link} is a symlink to {target}, not to a simulated board's pty: not replaced",
                param_hint="--link",
            )
    elif link.exists():
        raise click.BadParameter(
            f"{link} exists and is not a symlink: not replaced", param_hint="--link"
        )


# --------------------------------------------------------------------------- calibration


def _config_option(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``--config`` after the command too (``replay CAP --config F``); it wins over one before."""
    return click.option(
        "--config",
        "config_path",
        type=click.Path(dir_okay=False, path_type=Path),
        help="TOML configuration (as before the command).",
    )(fn)


def _board_timeout_option(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``--timeout`` of a board command (``calibrate``, ``compensate``)."""
    return click.option(
        "--timeout",
        default=20.0,
        show_default=True,
        type=_TIMEOUT,
        help="Seconds to wait for the board.",
    )(fn)


def _port_options(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``--port``, ``--record`` and ``--record-max-mb`` after a board command too."""
    fn = click.option(
        "--record-max-mb",
        type=click.IntRange(min=1),
        help="Rotate the capture at this size (as before the command).",
    )(fn)
    fn = click.option(
        "--record",
        type=click.Path(dir_okay=False, path_type=Path),
        help="Record the session to FILE for `replay` (as before the command).",
    )(fn)
    return click.option("--port", metavar="PATH", help="Serial device (as before the command).")(fn)


def _apply_overrides(ctx: click.Context, overrides: dict[str, Any]) -> None:
    """Options given after the command replace the same ones given before it."""
    path = overrides.get("config_path")
    if path is not None:
        ctx.obj["config"] = _load(path)
    for name in ("port", "record", "record_max_mb"):
        if overrides.get(name) is not None:
            ctx.obj[name] = overrides[name]


def _link_for_command(ctx: click.Context, settings: EngineSettings | None = None) -> SensorLink:
    port = ctx.obj.get("port")
    if port is None:
        raise click.UsageError("give --port PATH")
    config: Config = ctx.obj["config"]
    recorder = _recorder(ctx.obj.get("record"), ctx.obj.get("record_max_mb") or 64, config)
    engine = settings if settings is not None else config.engine
    return SensorLink(port, baudrate=ctx.obj["baud"], settings=engine, recorder=recorder)


class _Interrupted(Exception):
    """A signal ended the calibration: SIGINT, SIGTERM or SIGHUP (terminal closed)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(self.name)


class _CalibrationSignals:
    """While a calibration runs, SIGINT, SIGTERM and SIGHUP raise :class:`_Interrupted`
    in the main thread (at a prompt or in a wait) instead of killing the process or
    becoming click's "Aborted!" before the board was told to stop calibrating.

    After :meth:`quiet` (STOP_CALIBRATION going out, the link closing), a signal is
    only noted: a second Ctrl-C must not leave every other sensor STOPPED (issue 9.1).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.caught: list[int] = []
        self._deferring = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _CalibrationSignals:
        self._old = {s: signal.signal(s, self._handler) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    def quiet(self) -> None:
        """From now on only note signals: the calibration is over, the link closing."""
        self._deferring = True

    def _handler(self, signum: int, frame: object) -> None:
        self.caught.append(signum)
        if not self._deferring:
            raise _Interrupted(signum)
        if len(self.caught) == 2 or signum != signal.SIGINT:
            _say_from_handler("(ending the calibration first: sending STOP_CALIBRATION)")


def _say_from_handler(text: str) -> None:
    """One line to stderr from a signal handler: a single ``os.write`` on its fd.

    A handler runs between two bytecodes of the main thread, perhaps inside a
    write to the same stream, and a buffered stream refuses a reentrant write
    (RuntimeError, raised into the main thread wherever it was).
    """
    try:  # noqa: SIM105 - contextlib.suppress is Python code running in the handler
        os.write(2, text.encode() + b"\n")  # fd 2, whatever sys.stderr is now (or None)
    except OSError:  # the terminal is gone, or fd 2 was closed
        pass


def _say(text: str, *, err: bool = False) -> None:
    """click.echo that survives a terminal that is gone (SIGHUP, EIO, a closed pipe)."""
    try:
        click.echo(text, err=err)
    except OSError:
        # Nobody reads this stream any more; don't fail (or fail again at exit) on it.
        with contextlib.suppress(OSError):
            devnull = open(os.devnull, "w")  # noqa: SIM115 - replaces the stream for good
            if err:
                sys.stderr = devnull
            else:
                sys.stdout = devnull


def _value_options(proc: CalibrationProcedure, values: tuple[str, ...]) -> dict[str, float]:
    """``--value STEP=NUMBER`` items, parsed (checked by the calibration's plan)."""
    names = [s.name for s in proc.steps if s.value is not None]
    given: dict[str, float] = {}
    for item in values:
        name, sep, text = item.partition("=")
        try:
            step = proc.step(name)
        except KeyError:
            raise click.BadParameter(
                f"{item!r}: {proc.name} has no step {name!r}; steps taking a value: "
                f"{', '.join(names)}",
                param_hint="--value",
            ) from None
        if step.value is None:
            raise click.BadParameter(
                f"{item!r}: step {name!r} takes no value; steps taking a value: {', '.join(names)}",
                param_hint="--value",
            )
        try:
            if not sep:
                raise ValueError
            given[name] = float(text)
        except ValueError:
            raise click.BadParameter(
                f"{item!r}: expected STEP=NUMBER, e.g. {names[0]}={step.value.default:g}",
                param_hint="--value",
            ) from None
    return given


def _calibrate_epilog() -> str:
    from jaiabot_sensors.calibration import (
        EC_PROBES,
        PROCEDURES,
        CalibrationSettings,
        describe_procedure,
        procedure,
    )

    lines = ["\b", "Steps, in order (keys of --value STEP=VALUE and --ready STEP):"]
    for name in PROCEDURES:
        probes = sorted(EC_PROBES, reverse=True) if name == "ec" else [None]
        for k in probes:
            if k is None:
                proc, title = PROCEDURES[name], name
            else:
                proc = procedure(name, CalibrationSettings(ec_probe_k=k))
                title = f"{name}, K {k:.1f} probe (probe_k = {k:.1f})"
            lines.append(f"  {title}:")
            lines += [f"    {line}" for line in describe_procedure(proc)]
    lines += [
        "",
        "The EC probe's K is [sensors.ATLAS_SCIENTIFIC__OEM_EC] probe_k in --config (1.0 by "
        "default). Every value and their order (EC low < high, pH low < mid < high) are "
        "checked before anything is sent. A step done by hand (the probe dried, in a "
        "standard, a buffer or zero-oxygen solution) waits for Enter at the terminal, even "
        "with --yes, unless its value (or --ready) is given; with no terminal, that input "
        "is required.",
    ]
    return "\n".join(lines)


@main.command(epilog=_calibrate_epilog())
@click.argument("procedure", type=click.Choice(["ec", "do", "ph"]))
@click.option(
    "--value",
    "values",
    multiple=True,
    metavar="STEP=VALUE",
    help="The value of a step (e.g. low=12880), instead of asking; the probe is in that "
    "standard when the step runs.",
)
@click.option(
    "--ready",
    "ready",
    multiple=True,
    metavar="STEP",
    help="A step done by hand that takes no value (ec dry, do high, do low) needs no "
    "confirmation: the probe is ready for it when it runs.",
)
@click.option("--yes", is_flag=True, help="Run the optional steps too, without asking.")
@_board_timeout_option
@_config_option
@_port_options
@click.pass_context
def calibrate(
    ctx: click.Context,
    /,
    procedure: str,
    values: tuple[str, ...],
    ready: tuple[str, ...],
    yes: bool,
    timeout: float,
    **overrides: Any,
) -> None:
    """Guide a calibration of the EC, DO or pH chip, step by step.

    Needs --port. Refuses to run unless the board announced a firmware version
    whose calibration numbering is known (4 or 5): other versions run a
    different calibration for the same request (§6.2 #11). Always ends with
    STOP_CALIBRATION, after which every sensor's rate is restored, whatever
    ends it: the last step, Ctrl-C (once or more), SIGTERM, SIGHUP (the
    terminal closed), the end of input, or an error. Exit 0 when every step
    was confirmed; 1 on a problem; 2 on a refused value or missing input
    (nothing sent); 128 + the signal's number when a signal ended it.
    """
    from jaiabot_sensors import calibration as cal

    _apply_overrides(ctx, overrides)
    config: Config = ctx.obj["config"]
    proc = cal.procedure(procedure, config.calibration)
    given = _value_options(proc, values)
    try:
        plan = cal.plan_calibration(
            proc, given, set(ready), interactive=sys.stdin.isatty(), run_optional=yes
        )
    except cal.ValueRefused as exc:
        hint = "--ready" if exc.key in ready else "--value"
        raise click.BadParameter(str(exc), param_hint=hint) from None
    except cal.InputNeeded as exc:
        raise click.UsageError(f"{procedure} calibration: {exc}; run it at a terminal") from None
    with _CalibrationSignals() as signals:
        link = _link_for_command(ctx)
        session = CalibrationSession(
            link, proc, plan, given, timeout=timeout, prompts=_TERMINAL_PROMPTS
        )
        outcome: tuple[str, int] | None = None
        with link:
            try:
                try:
                    version = wait_for_version(link, timeout)
                    cal.check_firmware(version)
                except (cal.CalibrationError, PortNeverOpened) as exc:
                    _say(f"refused: {_refusal(exc)}", err=True)
                    ctx.exit(EXIT_FAIL)
                _say(f"board firmware version {version}: {procedure.upper()} calibration")
                session.run()
            except _Interrupted as exc:
                outcome = (f"interrupted by {exc.name}", 128 + exc.signum)
            except click.exceptions.Exit:
                raise
            except click.Abort:
                outcome = ("input ended (no terminal to ask at)", EXIT_FAIL)
            except Exception as exc:
                outcome = (f"failed: {exc}", EXIT_FAIL)
            finally:
                signals.quiet()  # a signal from here on is only noted
                if session.needs_stop:
                    if outcome is not None:
                        _say(f"{outcome[0]}: ending the calibration (STOP_CALIBRATION)", err=True)
                    # Never leave the board calibrating: every other sensor is
                    # STOPPED until STOP_CALIBRATION (§4.8).
                    if not session.end():
                        _say(
                            "STOP_CALIBRATION could not be sent: the board may still be "
                            "calibrating (the next run ends it)",
                            err=True,
                        )
                    elif outcome is not None:
                        _say("STOP_CALIBRATION sent: every sensor streams again", err=True)
    if outcome is not None:
        _say(f"calibration {outcome[0]}", err=True)
        ctx.exit(outcome[1])
    failures = session.failures
    _say("\ncalibration " + ("done" if failures == 0 else f"ended with {failures} problem(s)"))
    ctx.exit(EXIT_PASS if failures == 0 and session.stopped else EXIT_FAIL)


#: The calibration's prompts at a terminal (click: a closed input is click.Abort).
_TERMINAL_PROMPTS = CalibrationPrompts(
    say=lambda text, err: _say(text, err=err),
    confirm=lambda question: click.confirm(question, default=False),
    value=lambda label, default: click.prompt(label, type=float, default=default),
    ready=lambda: click.prompt("Press Enter when ready", default="", show_default=False),
)


def _refusal(exc: Exception) -> str:
    if isinstance(exc, PortNeverOpened):
        return f"cannot open the port: {exc.problem}"
    return str(exc)


@main.command()
@click.argument(
    "name",
    type=click.Choice(
        ["ec_temperature", "do_salinity", "do_pressure", "do_temperature", "ph_temperature"]
    ),
)
@click.argument("value", type=float)
@_board_timeout_option
@_config_option
@_port_options
@click.pass_context
def compensate(
    ctx: click.Context, /, name: str, value: float, timeout: float, **overrides: Any
) -> None:
    """Set a compensation register of the EC, DO or pH chip (no reply from the board).

    Needs --port (before or after the command); --record records the session.
    Sends only the metadata request that tells the firmware version and then
    the compensation; no sensor is configured. Waits one request slot after
    it left, so that the board takes it before the port closes.
    """
    from jaiabot_sensors.calibration import (
        COMPENSATIONS,
        CalibrationError,
        check_firmware,
        compensation_settings,
        validate_compensation,
    )

    _apply_overrides(ctx, overrides)
    comp = COMPENSATIONS[name]
    try:
        value = validate_compensation(comp, value)
    except CalibrationError as exc:
        raise click.BadParameter(str(exc), param_hint="VALUE") from None
    config: Config = ctx.obj["config"]
    settings = compensation_settings(config.engine)
    with _link_for_command(ctx, settings) as link:
        try:
            version = wait_for_version(link, timeout)
            check_firmware(version)
        except (CalibrationError, PortNeverOpened) as exc:
            _say(f"refused: {_refusal(exc)}", err=True)
            ctx.exit(EXIT_FAIL)
        left = send_compensation(
            link, comp, value, timeout=timeout, slot=settings.min_send_interval
        )
    _say(f"{comp.type_name} {value:g} {comp.unit}: " + ("sent" if left else "NOT sent"))
    ctx.exit(EXIT_PASS if left else EXIT_FAIL)


# --------------------------------------------------------------------------- replay


@main.command()
@click.argument("capture", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="One JSON object per line on stdout.")
@_config_option
@click.pass_context
def replay(ctx: click.Context, /, capture: Path, as_json: bool, **overrides: Any) -> None:
    """Feed a capture (from --record) through the engine with its recorded times.

    Prints the events and readings the live run gave (--json: one object per
    line, as the live run printed them) and checks every frame the live run
    sent against what the engine sends now. Rotated files of the same session
    (CAPTURE.1, ...) are replayed oldest first; files an earlier run left
    beside it are skipped (and named). The engine and processing settings are
    the live run's, from the capture; a --config whose processing settings
    differ is used, and flagged. Exit 0: replayed without divergence; 1:
    diverged or the capture is damaged.
    """
    from jaiabot_sensors.replay import CaptureReplay

    if ctx.obj.get("record") is not None:
        raise click.UsageError("--record does not apply to replay")
    _apply_overrides(ctx, overrides)
    config: Config = ctx.obj["config"]
    as_json = as_json or ctx.obj["as_json"]
    run = CaptureReplay.open(capture)
    settings = run.processing(config.processing, given=config.source is not None)
    # The merged records rest on the settings the readings were made with.
    science = recorder_for(replace(config, processing=settings))
    printer = _Printer(as_json, sys.stdout, science=science, session=run.identity())
    for item in run.items(Processor(settings)):
        printer.emit(item)
    printer.finish()
    run.finish()
    if as_json:
        printer.emit_obj(run.to_json())
    for line in run.notes + run.problems:
        _say(f"replay: {line}", err=True)
    ctx.exit(EXIT_PASS if not run.problems else EXIT_FAIL)


# --------------------------------------------------------------------------- science

from jaiabot_sensors.cli_hub import hub  # noqa: E402
from jaiabot_sensors.cli_science import export, plot  # noqa: E402 (the commands, registered here)

main.add_command(export)
main.add_command(plot)
main.add_command(hub)
