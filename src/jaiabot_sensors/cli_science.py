"""The ``export`` and ``plot`` commands: science products from a capture or a JSONL file.

Registered on the main group by :mod:`jaiabot_sensors.cli`. The NetCDF export
and the plots need the ``science`` extra (``pip install
'jaiabot-sensors[science]'``); without it they say so and exit 2. The CSV
export needs nothing beyond the core.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    from jaiabot_sensors.products.series import Series
    from jaiabot_sensors.products.source import Loaded

__all__ = ["export", "plot"]

EXIT_PASS = 0
EXIT_FAIL = 1
EXIT_USAGE = 2

_INPUT = click.Path(exists=True, dir_okay=False, path_type=Path)
_OUTPUT = click.Path(dir_okay=False, path_type=Path)


def _text(path: Path | str) -> str:
    """``path`` as text a product can hold (a NetCDF attribute, a plot
    title): a name that is not UTF-8 (its bytes decoded as
    surrogates, PEP 383) with those bytes escaped (``\\xff``); UTF-8 encoding,
    netCDF4's, refuses the surrogates."""
    text = str(path)
    try:
        return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    except UnicodeEncodeError:  # a surrogate that no byte decoded to
        return text.encode("utf-8", "backslashreplace").decode("utf-8")


def _require(ctx: click.Context, what: str, *modules: str) -> None:
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        click.echo(
            f"{what} needs the science extra ({', '.join(missing)} not installed): "
            "pip install 'jaiabot-sensors[science]'",
            err=True,
        )
        ctx.exit(EXIT_USAGE)


def _replaceable(output: Path) -> None:
    """A device, a directory or a link at -o is a usage error, found before any work."""
    from jaiabot_sensors.products._files import check_replaceable

    try:
        check_replaceable(output)
    except FileExistsError as exc:
        raise click.BadParameter(f"{output} {exc.strerror}", param_hint="-o/--output") from None


def _cannot_write(ctx: click.Context, output: Path, exc: OSError) -> None:
    from jaiabot_sensors.products._files import describe

    click.echo(f"cannot write {output}: {describe(exc)}; nothing was replaced", err=True)
    ctx.exit(EXIT_FAIL)


def _series(ctx: click.Context, source: Path, *, strict: bool = False) -> tuple[Series, Loaded]:
    from jaiabot_sensors.products.series import build_series
    from jaiabot_sensors.products.source import SourceError, load_records

    config = ctx.obj["config"]
    try:
        loaded = load_records(source, config)
    except SourceError as exc:
        click.echo(f"cannot read {source}: {exc}", err=True)
        ctx.exit(EXIT_FAIL)
    if loaded.kind == "jsonl" and not loaded.events:
        if loaded.json_objects:
            why = (
                f"none of its {loaded.json_objects} JSON objects is an event "
                "of --json or --output FILE.jsonl"
            )
        elif loaded.skipped_lines:
            why = "no line is a JSON object"
        else:
            why = "it is empty"
        click.echo(
            f"{source}: not a capture (it does not start with the capture magic) "
            f"nor JSON Lines of readings: {why}",
            err=True,
        )
        ctx.exit(EXIT_FAIL)
    for problem in loaded.problems:
        click.echo(f"{source}: {problem}", err=True)
    if loaded.skipped_lines:
        click.echo(f"{source}: {loaded.skipped_lines} lines skipped (not readings)", err=True)
    if loaded.damaged_records:
        click.echo(
            f"{source}: {loaded.damaged_records} damaged record(s) skipped"
            + ("; --strict: nothing written" if strict else ""),
            err=True,
        )
    if strict and (loaded.damaged_records or loaded.skipped_lines):
        ctx.exit(EXIT_FAIL)
    if not loaded.records:
        held = (
            f"{loaded.events} events but no reading"
            if loaded.kind == "jsonl" and not loaded.readings
            else "no EC (conductivity) readings, and a record is made at each"
        )
        click.echo(f"{source}: no merged records: the {loaded.kind} holds {held}", err=True)
        ctx.exit(EXIT_FAIL)
    return build_series(loaded.records, config.science), loaded


@click.command()
@click.argument("source", metavar="INPUT", type=_INPUT)
@click.option("-o", "--output", required=True, type=_OUTPUT, help="OUT.nc or OUT.csv")
@click.option(
    "--strict",
    is_flag=True,
    help="Exit 1 and write nothing if INPUT has damaged records or unreadable lines "
    "(by default they are skipped, counted and reported).",
)
@click.pass_context
def export(ctx: click.Context, source: Path, output: Path, strict: bool) -> None:
    """Export the merged science record of INPUT as CF/ACDD NetCDF or a tidy CSV.

    INPUT is a capture (from --record; replayed through the engine and the
    processing as `replay` does it: the live run's processing settings, from
    the capture, unless a --config with other ones is given) or a JSON Lines
    output (--json or --output FILE.jsonl). OUT.nc: CF-1.8 + ACDD-1.3 with QARTOD flags, casts and
    depth-bin averaged profiles. OUT.csv: one row per record, units in the
    second header row, ISO-8601 UTC times.
    """
    suffix = output.suffix.lower()
    if suffix not in (".nc", ".csv"):
        raise click.BadParameter("must end in .nc or .csv", param_hint="-o/--output")
    if suffix == ".nc":
        if _text(output) != str(output):
            # The NetCDF library opens its file by a UTF-8 name.
            raise click.BadParameter(
                f"{_text(output)}: a NetCDF file name must be UTF-8", param_hint="-o/--output"
            )
        _require(ctx, "NetCDF export", "xarray", "netCDF4")
    _replaceable(output)
    series, loaded = _series(ctx, source, strict=strict)
    from jaiabot_sensors.products import export as writer

    try:
        if suffix == ".nc":
            writer.write_netcdf(
                series,
                output,
                ctx.obj["config"],
                instruments=loaded.instruments,
                source=_text(source),
            )
        else:
            writer.write_csv(series, output)
    except OSError as exc:
        _cannot_write(ctx, output, exc)
    skipped = f", {loaded.damaged_records} damaged skipped" if loaded.damaged_records else ""
    click.echo(
        f"{output}: {len(series)} records, {len(series.casts)} casts, "
        f"{len(series.bins)} depth bins{skipped}"
    )
    ctx.exit(EXIT_PASS)


@click.command()
@click.argument("source", metavar="INPUT", type=_INPUT)
@click.option("-o", "--output", required=True, type=_OUTPUT, help="OUT.png (or .svg, .pdf)")
@click.pass_context
def plot(ctx: click.Context, source: Path, output: Path) -> None:
    """Plot INPUT: time series with QC marks, profiles per cast, a T-S diagram.

    INPUT as for `export`. Needs the science extra (matplotlib).
    """
    _require(ctx, "plot", "matplotlib")
    _replaceable(output)
    series, _ = _series(ctx, source)
    from jaiabot_sensors.products.plot import plot_series

    try:
        plot_series(series, output, title=_text(Path(source.name)))
    except OSError as exc:
        _cannot_write(ctx, output, exc)
    except ValueError as exc:  # a format matplotlib does not know
        click.echo(f"cannot write {output}: {exc}", err=True)
        ctx.exit(EXIT_FAIL)
    click.echo(f"{output}: {len(series)} records, {len(series.casts)} casts")
    ctx.exit(EXIT_PASS)
