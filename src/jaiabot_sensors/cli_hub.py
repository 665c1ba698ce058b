"""The ``hub`` command and ``hub status``: the fleet's archive on shore (specs/fleet.md §7–§10).

Registered on the main group by :mod:`jaiabot_sensors.cli`. ``hub`` runs
until SIGINT, SIGTERM or SIGHUP (exit 0), logging to stderr (``-v`` for each
connection, ``-vv`` for more); ``hub status`` reads the archive's ledger,
read-only, even while a hub writes it.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from jaiabot_sensors._log import get_logger
from jaiabot_sensors._stop import stop_signals
from jaiabot_sensors.fleet.archive import ArchiveLocked
from jaiabot_sensors.fleet.hub import DEFAULT_CLIENT_ID, Hub, HubFailure
from jaiabot_sensors.fleet.ledger import LEDGER_NAME, LedgerError, archive_status, format_status
from jaiabot_sensors.fleet.settings import parse_mqtt_url
from jaiabot_sensors.jsonform import dumps

__all__ = ["hub"]

EXIT_PASS = 0
EXIT_FAIL = 1
EXIT_USAGE = 2

#: Seconds between the writer's health checks (and how late a signal is seen).
_POLL = 0.2
#: Seconds between two ``hub_stats`` lines in the log (``-v``): a hub runs for days.
_STATS_EVERY = 60.0

log = get_logger("jaiabot_sensors.cli_hub")


def _say(text: str) -> None:
    click.echo(f"jaiabot-sensors hub: {text}", err=True)


def _broker(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    if value is not None:
        try:
            parse_mqtt_url(value)
        except ValueError as exc:
            raise click.BadParameter(str(exc)) from None
    return value


@click.group(invoke_without_command=True)
@click.option(
    "--broker", metavar="mqtt://HOST:PORT", callback=_broker, help="The MQTT broker (port 1883)."
)
@click.option(
    "--archive",
    type=click.Path(file_okay=False, path_type=Path),
    help="The archive directory (created if missing).",
)
@click.option(
    "--client-id",
    default=DEFAULT_CLIENT_ID,
    show_default=True,
    help="MQTT client id of the hub's persistent session.",
)
@click.option(
    "--rotate-mb",
    default=64,
    show_default=True,
    type=click.IntRange(min=1),
    help="Start a new archive file before one passes this size.",
)
@click.pass_context
def hub(
    ctx: click.Context, broker: str | None, archive: Path | None, client_id: str, rotate_mb: int
) -> None:
    """Archive every bot's records from the broker under ARCHIVE/<bot>/, exactly once.

    Each record is appended to a JSON Lines file, fsynced, entered in the
    ledger (ARCHIVE/ledger.sqlite3) and only then acknowledged to its bot,
    which deletes it from its outbox. Runs until SIGINT, SIGTERM or SIGHUP.
    `hub status --archive ARCHIVE` shows what it holds and what is missing.
    """
    if ctx.invoked_subcommand is not None:
        if broker is not None or archive is not None:
            raise click.UsageError(
                f"give --archive after `hub {ctx.invoked_subcommand}`; --broker runs the hub"
            )
        return
    if broker is None or archive is None:
        raise click.UsageError("give --broker mqtt://HOST:PORT and --archive DIR")
    ctx.exit(_run(broker, archive, client_id, rotate_mb << 20))


def _run(broker: str, archive: Path, client_id: str, rotate_bytes: int) -> int:
    with stop_signals() as stop:
        the_hub = Hub(broker, archive, client_id=client_id, rotate_bytes=rotate_bytes)
        try:
            the_hub.start()
        except ArchiveLocked as exc:
            _say(str(exc))
            return EXIT_FAIL
        except (LedgerError, OSError) as exc:
            _say(f"cannot open the archive: {exc}")
            return EXIT_FAIL
        _say(f"archiving {broker} into {archive} as {client_id!r}")
        failure: HubFailure | None = None
        try:
            last_stats = time.monotonic()
            while stop.signum is None:
                time.sleep(_POLL)
                the_hub.check()
                if time.monotonic() - last_stats >= _STATS_EVERY:
                    last_stats = time.monotonic()
                    log.info("hub_stats", **the_hub.stats.to_json())
        except HubFailure as exc:
            failure = exc
        finally:
            try:
                the_hub.stop()
            except HubFailure as exc:
                failure = failure or exc
        s = the_hub.stats
        _say(
            f"stopped: {s.received} messages, {s.archived} archived, "
            f"{s.duplicates} duplicates, {s.rejected} rejected, {s.batches} batches, "
            f"{s.acks_sent} acks"
        )
        if failure is not None:
            _say(f"failed: {failure.__cause__!r}")
            return EXIT_FAIL
    return EXIT_PASS


@hub.command()
@click.option(
    "--archive",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="The hub's archive directory.",
)
@click.option("--json", "as_json", is_flag=True, help="One JSON object (specs/fleet.md §10).")
@click.pass_context
def status(ctx: click.Context, archive: Path, as_json: bool) -> None:
    """Per bot and session: received, first and last seq, missing, gaps, last
    seen, and the backlog and drops the bot reports. Exit 0; 2 when ARCHIVE
    is not a hub's archive."""
    as_json = as_json or bool((ctx.find_root().obj or {}).get("as_json"))
    if not (archive / LEDGER_NAME).is_file():
        what = "no such directory" if not archive.is_dir() else f"no {LEDGER_NAME}"
        click.echo(f"{archive}: not a hub archive ({what})", err=True)
        ctx.exit(EXIT_USAGE)
    try:
        obj = archive_status(archive)
    except LedgerError as exc:
        click.echo(f"cannot read the ledger: {exc}", err=True)
        ctx.exit(EXIT_FAIL)
    sys.stdout.write((dumps(obj) if as_json else format_status(obj)) + "\n")
    ctx.exit(EXIT_PASS)
