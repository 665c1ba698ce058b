"""The ``export`` and ``plot`` commands: science products from a capture or a JSONL file.

Registered on the main group by :mod:`jaiabot_sensors.cli`. The NetCDF export
and the plots need the ``science`` extra (``pip install
'jaiabot-sensors[science]'``); without it they say so and exit 2. The CSV
export needs nothing beyond the core.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import click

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


def _series(ctx: click.Context, source: Path) -> tuple[Any, Any]:
    from jaiabot_sensors.science.series import build_series
    from jaiabot_sensors.science.source import SourceError, load_records

    config = ctx.obj["config"]
    try:
        loaded = load_records(source, config)
    except SourceError as exc:
        click.echo(f"cannot read {source}: {exc}", err=True)
        ctx.exit(EXIT_FAIL)
    for problem in loaded.problems:
        click.echo(f"{source}: {problem}", err=True)
    if loaded.skipped_lines:
        click.echo(f"{source}: {loaded.skipped_lines} lines skipped (not readings)", err=True)
    if not loaded.records:
        click.echo(f"{source}: no merged records (no EC readings in it?)", err=True)
        ctx.exit(EXIT_FAIL)
    return build_series(loaded.records, config.science), loaded


@click.command()
@click.argument("source", metavar="INPUT", type=_INPUT)
@click.option("-o", "--output", required=True, type=_OUTPUT, help="OUT.nc or OUT.csv")
@click.pass_context
def export(ctx: click.Context, source: Path, output: Path) -> None:
    """Export the merged science record of INPUT as CF/ACDD NetCDF or a tidy CSV.

    INPUT is a capture (from --record; replayed through the engine and the
    processing with --config) or a JSON Lines output (--json or --output
    FILE.jsonl). OUT.nc: CF-1.8 + ACDD-1.3 with QARTOD flags, casts and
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
    series, loaded = _series(ctx, source)
    from jaiabot_sensors.science import export as writer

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
        click.echo(f"cannot write {output}: {exc}", err=True)
        ctx.exit(EXIT_FAIL)
    click.echo(
        f"{output}: {len(series)} records, {len(series.casts)} casts, {len(series.bins)} depth bins"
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
    series, _ = _series(ctx, source)
    from jaiabot_sensors.science.plot import plot_series

    try:
        plot_series(series, output, title=_text(Path(source.name)))
    except (OSError, ValueError) as exc:
        click.echo(f"cannot write {output}: {exc}", err=True)
        ctx.exit(EXIT_FAIL)
    click.echo(f"{output}: {len(series)} records, {len(series.casts)} casts")
    ctx.exit(EXIT_PASS)
