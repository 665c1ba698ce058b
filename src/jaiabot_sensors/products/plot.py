"""Plots of a record series (matplotlib, no display: a bare Figure on the Agg canvas).

One figure, three parts:

* time series, one panel per variable (temperature, salinity, depth,
  dissolved oxygen, pH, fluorescence), with the QARTOD aggregate's suspect
  (orange) and failed (red) records marked;
* profiles against depth (increasing downward) of the depth-bin averages of
  each cast, one line per cast, for T, S, DO, pH and fluorescence (more
  than :data:`LEGEND_CASTS` casts: coloured by cast number, a colourbar
  instead of a legend entry each);
* a T-S diagram (absolute salinity, conservative temperature) coloured by
  depth, over contours of sigma0 (TEOS-10); records whose salinity or
  temperature QC is suspect or fail are grey crosses.

A panel with nothing to draw says so in its middle ("no casts ...").

Needs the ``science`` extra (matplotlib); imported only by the ``plot`` command.
"""

from __future__ import annotations

import datetime as dt
import math
from pathlib import Path
from typing import Any

import gsw
import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from jaiabot_sensors.products._files import named_error, replacing
from jaiabot_sensors.products.casts import DESCENT, BinAverage
from jaiabot_sensors.products.series import Series
from jaiabot_sensors.qc.qartod import FAIL, SUSPECT
from jaiabot_sensors.record import RECORD_UNITS

__all__ = ["LEGEND_CASTS", "NOTE_GID", "PROFILE_VARIABLES", "TIME_SERIES_VARIABLES", "plot_series"]

#: The time-series panels, top to bottom.
TIME_SERIES_VARIABLES = (
    "temperature",
    "salinity",
    "depth",
    "dissolved_oxygen",
    "ph",
    "fluorescence",
)
#: The profile panels, left to right.
PROFILE_VARIABLES = ("temperature", "salinity", "dissolved_oxygen", "ph", "fluorescence")
#: Up to this many casts each has a colour of its own and a legend entry;
#: beyond it (a 6 h capture has hundreds) they are coloured by cast number,
#: with a colourbar, and the legend says only which line style is which.
LEGEND_CASTS = 10
#: The ``gid`` of the note an empty panel gets ("no casts ...").
NOTE_GID = "empty-panel-note"

_LABELS = {
    "temperature": "Temperature",
    "salinity": "Practical salinity",
    "depth": "Depth",
    "dissolved_oxygen": "Dissolved O₂",
    "ph": "pH",
    "fluorescence": "Fluorescence",
}


def _label(name: str) -> str:
    return f"{_LABELS.get(name, name)} [{RECORD_UNITS[name]}]"


def _noun(name: str) -> str:
    """``dissolved O₂``: the label, in a sentence."""
    label = _LABELS.get(name, name)
    return label[0].lower() + label[1:]


def _note(ax: Any, text: str) -> None:
    """``text`` in the middle of an axes that has nothing to show."""
    ax.text(
        0.5,
        0.5,
        text,
        transform=ax.transAxes,
        ha="center",
        va="center",
        fontsize=9,
        color="0.4",
        gid=NOTE_GID,
    )


def _column(series: Series, name: str) -> Any:
    return np.array([math.nan if v is None else v for v in series.values[name]], dtype=float)


def plot_series(series: Series, path: Path | None = None, *, title: str = "") -> Figure:
    """Draw ``series``; save it to ``path`` (format from its suffix) if given.

    Returns the figure (its axes: the time-series panels, then the profiles,
    then the T-S diagram).
    """
    fig = Figure(figsize=(16, 15), layout="constrained")
    FigureCanvasAgg(fig)
    parts = fig.subfigures(2, 1, height_ratios=[1.5, 1.0])
    top, bottom = parts[0], parts[1]  # type: ignore[index]
    if title:
        fig.suptitle(title)
    times = [dt.datetime.fromtimestamp(t, dt.UTC) for t in series.time]
    t_axes = top.subplots(len(TIME_SERIES_VARIABLES), 1, sharex=True)
    for ax, name in zip(t_axes, TIME_SERIES_VARIABLES, strict=True):
        y = _column(series, name)
        ax.plot(times, y, lw=0.8, color="tab:blue")
        agg = series.flags.get(name, {}).get("aggregate")
        if agg is not None:
            for flag, colour, marker, text in (
                (SUSPECT, "tab:orange", "^", "suspect"),
                (FAIL, "tab:red", "x", "fail"),
            ):
                idx = [i for i, f in enumerate(agg) if f == flag and math.isfinite(y[i])]
                if idx:
                    ax.scatter(
                        [times[i] for i in idx],
                        y[idx],
                        s=18,
                        color=colour,
                        marker=marker,
                        label=f"{text} ({len(idx)})",
                        zorder=3,
                    )
            if any(f in (SUSPECT, FAIL) for f in agg):
                ax.legend(loc="upper right", fontsize=7)
        if not np.isfinite(y).any():
            _note(ax, f"no {_noun(name)} readings")
        ax.set_ylabel(_label(name), fontsize=8)
        if name == "depth":
            ax.invert_yaxis()
        ax.grid(alpha=0.3)
    t_axes[-1].set_xlabel("Time (UTC)")
    t_axes[0].set_title("Time series (QARTOD aggregate: suspect ▲, fail ✕)")

    p_axes = bottom.subplots(1, len(PROFILE_VARIABLES) + 1, sharey=False)
    by_cast: dict[int, list[BinAverage]] = {}
    for b in series.bins:
        by_cast.setdefault(b.cast, []).append(b)
    casts = sorted(by_cast)
    many = len(casts) > LEGEND_CASTS
    colours: dict[int, Any]
    if many:  # colour by cast number, a colourbar for it; the legend only says ↓ / ↑
        norm = Normalize(vmin=casts[0], vmax=casts[-1])
        cmap = colormaps["viridis"]
        colours = {c: cmap(norm(c)) for c in casts}
    else:
        colours = {c: f"C{i % 10}" for i, c in enumerate(casts)}
    deepest = max((b.depth for b in series.bins), default=1.0)
    for ax, name in zip(p_axes, PROFILE_VARIABLES, strict=False):
        drawn = 0
        for c in casts:
            bins = by_cast[c]
            xs = [b.values.get(name) for b in bins]
            x = np.array([math.nan if v is None else v for v in xs], dtype=float)
            z = np.array([b.depth for b in bins], dtype=float)
            down = bins[0].direction == DESCENT
            drawn += int(np.isfinite(x).any())
            if many:
                ax.plot(x, z, lw=0.6, alpha=0.7, color=colours[c], ls="-" if down else ":")
            else:
                arrow = "↓" if down else "↑"
                ax.plot(x, z, marker=".", ms=3, lw=1, color=colours[c], label=f"cast {c} {arrow}")
        if not drawn:
            _note(
                ax,
                f"no {_noun(name)} in the {len(casts)} cast(s)"
                if casts
                else "no casts: no descent or ascent found",
            )
        ax.set_xlabel(_label(name), fontsize=8)
        ax.set_ylabel("Depth [m]" if name == PROFILE_VARIABLES[0] else "")
        ax.set_ylim(bottom=deepest + 0.5, top=0.0)
        ax.grid(alpha=0.3)
    p_axes[0].set_title(f"Profiles ({series.bin_size:g} m bins, {len(casts)} casts)", loc="left")
    if many:
        bottom.colorbar(
            ScalarMappable(norm=norm, cmap=cmap),
            ax=list(p_axes[: len(PROFILE_VARIABLES)]),
            location="bottom",
            shrink=0.6,
            aspect=60,
            label="Cast number",
        )
        p_axes[0].legend(
            handles=[
                Line2D(
                    [],
                    [],
                    color="0.3",
                    lw=1,
                    ls="-",
                    label=f"descent ↓ (colour: cast {casts[0]}–{casts[-1]})",
                ),
                Line2D([], [], color="0.3", lw=1, ls=":", label="ascent ↑"),
            ],
            fontsize=7,
            loc="lower left",
        )
    elif casts:
        p_axes[0].legend(fontsize=7, loc="lower left")

    ts = p_axes[-1]
    sa = _column(series, "absolute_salinity")
    ct = _column(series, "conservative_temperature")
    z = _column(series, "depth")
    finite = np.isfinite(sa) & np.isfinite(ct)
    # Records whose salinity or temperature QC says suspect or fail: grey crosses.
    bad = np.zeros(len(series), dtype=bool)
    for name in ("salinity", "temperature"):
        agg = series.flags.get(name, {}).get("aggregate")
        if agg is not None:
            bad |= np.isin(np.array(agg), (SUSPECT, FAIL))
    ok = finite & ~bad
    if ok.any():
        pad_s = max(0.2, 0.1 * float(np.ptp(sa[ok])))
        pad_t = max(0.5, 0.1 * float(np.ptp(ct[ok])))
        s_grid = np.linspace(sa[ok].min() - pad_s, sa[ok].max() + pad_s, 60)
        t_grid = np.linspace(ct[ok].min() - pad_t, ct[ok].max() + pad_t, 60)
        sg, tg = np.meshgrid(s_grid, t_grid)
        sigma = gsw.sigma0(sg, tg)
        contours = ts.contour(sg, tg, sigma, colors="0.6", linewidths=0.7)
        ts.clabel(contours, fontsize=7, fmt="%.1f")
        points = ts.scatter(sa[ok], ct[ok], c=z[ok], s=6, cmap="viridis_r")
        fig.colorbar(points, ax=ts, label="Depth [m]")
        flagged = finite & bad
        if flagged.any():
            ts.scatter(
                sa[flagged],
                ct[flagged],
                s=12,
                marker="x",
                color="0.5",
                lw=0.8,
                label=f"suspect/fail ({int(flagged.sum())})",
            )
            ts.legend(fontsize=7, loc="upper left")
        # The axes frame the good records (and the contours); flagged ones
        # beyond it are clipped, their count is in the legend.
        ts.set_xlim(s_grid[0], s_grid[-1])
        ts.set_ylim(t_grid[0], t_grid[-1])
    else:
        _note(
            ts,
            "no salinity and temperature that pass QC"
            if finite.any()
            else "no records with salinity and temperature",
        )
    ts.set_xlabel("Absolute salinity [g/kg]", fontsize=8)
    ts.set_ylabel("Conservative temperature [°C]", fontsize=8)
    ts.set_title("T–S, σ₀ contours [kg/m³]")
    if path is not None:
        fmt = path.suffix.lstrip(".").lower() or "png"
        try:
            with replacing(path) as tmp:  # the old plot survives a failure
                fig.savefig(tmp, dpi=100, format=fmt)
        except FileExistsError:
            raise
        except OSError as exc:
            raise named_error(exc, path) from exc
    return fig
