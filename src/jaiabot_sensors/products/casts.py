"""Casts (descents and ascents) from pressure, and depth-bin averages per cast.

Post-processing over a whole record series, the way CTD toolboxes do it
(RBR's pyRSKtools ``computeprofiles`` and oce's ``ctdFindProfiles``: a
profile is a stretch of steady ascent or descent that spans at least a
minimum pressure and a minimum number of samples):

1. The vertical speed of each record is the pressure change over a window
   of ``window`` seconds centred on it (the two records nearest the window's
   ends), in dbar/s.
2. A record descends at a speed >= ``min_speed``, ascends at <= -``min_speed``,
   and is in no cast otherwise (at the surface, holding at depth, turning).
3. A run of consecutive records of one direction is a cast if its pressure
   spans at least ``min_span`` dbar and it has at least ``min_points``
   records. Casts are numbered from 1 in time order, a descent and the
   ascent after it being two casts; a record in no cast has number 0.

Defaults (``[science]``): ``cast_min_speed`` 0.1 dbar/s (a quarter of the
bot's 0.5 m/s), ``cast_min_span`` 1 dbar, ``cast_window`` 2 s, 10 points (oce's
``minLength``).

Bins: bin k of a cast holds the records with ``k * size <= depth < (k + 1)
* size``; its depth is the bin centre, ``(k + 0.5) * size``; each variable's
average is the plain mean of its values in the bin whose QARTOD aggregate is
1 (pass) or 2 (not evaluated): suspect, failed and missing values are left
out (None if nothing is left).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

__all__ = [
    "ASCENT",
    "DESCENT",
    "BinAverage",
    "Cast",
    "bin_average",
    "detect_casts",
    "label",
    "vertical_speed",
]

DESCENT = "descent"
ASCENT = "ascent"
#: Aggregate flags whose values enter the bin averages.
BINNED_FLAGS = frozenset((1, 2))


@dataclass(frozen=True, slots=True)
class Cast:
    """Records ``start`` (included) to ``stop`` (excluded), all one direction."""

    number: int
    direction: str
    start: int
    stop: int


def _ok(v: float | None) -> bool:
    return v is not None and math.isfinite(v)


def vertical_speed(
    times: Sequence[float], pressure: Sequence[float | None], window: float
) -> list[float | None]:
    """dbar/s of each record over a centred window (None without two pressures in it)."""
    idx = [i for i, p in enumerate(pressure) if _ok(p)]
    out: list[float | None] = [None] * len(times)
    lo = hi = 0
    half = window / 2.0
    for i in idx:
        t = times[i]
        while times[idx[lo]] < t - half:
            lo += 1
        while hi + 1 < len(idx) and times[idx[hi + 1]] <= t + half:
            hi += 1
        a, b = idx[lo], idx[hi]
        if times[b] > times[a]:
            pa, pb = pressure[a], pressure[b]
            assert pa is not None
            assert pb is not None
            out[i] = (pb - pa) / (times[b] - times[a])
    return out


def detect_casts(
    times: Sequence[float],
    pressure: Sequence[float | None],
    *,
    min_speed: float = 0.1,
    min_span: float = 1.0,
    window: float = 2.0,
    min_points: int = 10,
) -> list[Cast]:
    """The casts of a series (module docstring); ``times`` in seconds, rising."""
    speed = vertical_speed(times, pressure, window)
    casts: list[Cast] = []
    i, n = 0, len(times)
    while i < n:
        v = speed[i]
        d = (
            None
            if v is None
            else DESCENT
            if v >= min_speed
            else ASCENT
            if v <= -min_speed
            else None
        )
        if d is None:
            i += 1
            continue
        j = i
        while j < n:
            w = speed[j]
            if w is None or (w < min_speed if d == DESCENT else w > -min_speed):
                break
            j += 1
        ps = [p for p in pressure[i:j] if p is not None and math.isfinite(p)]
        if j - i >= min_points and ps and max(ps) - min(ps) >= min_span:
            casts.append(Cast(len(casts) + 1, d, i, j))
        i = j
    return casts


def label(n: int, casts: Sequence[Cast]) -> tuple[list[int], list[str]]:
    """Per record: its cast number (0: none) and direction (``""``: none)."""
    numbers = [0] * n
    directions = [""] * n
    for c in casts:
        for i in range(c.start, c.stop):
            numbers[i] = c.number
            directions[i] = c.direction
    return numbers, directions


@dataclass(frozen=True, slots=True)
class BinAverage:
    """One depth bin of one cast: its centre (m), the records in it, the means."""

    cast: int
    direction: str
    depth: float
    count: int
    values: Mapping[str, float | None]


def bin_average(
    depth: Sequence[float | None],
    values: Mapping[str, Sequence[float | None]],
    flags: Mapping[str, Sequence[int]],
    casts: Sequence[Cast],
    bin_size: float = 0.5,
) -> list[BinAverage]:
    """Depth-bin averages per cast (module docstring), bins in increasing depth.

    ``values`` and ``flags`` (each variable's aggregate flags; a variable
    without flags is taken as passing) are aligned with ``depth``.
    """
    if not bin_size > 0:
        raise ValueError(f"bin_size must be > 0, got {bin_size}")
    out: list[BinAverage] = []
    for cast in casts:
        bins: dict[int, list[int]] = {}
        for i in range(cast.start, cast.stop):
            z = depth[i]
            if z is None or not math.isfinite(z):
                continue
            bins.setdefault(math.floor(z / bin_size), []).append(i)
        for k in sorted(bins):
            rows = bins[k]
            means: dict[str, float | None] = {}
            for name, series in values.items():
                f = flags.get(name)
                good = [
                    v
                    for i in rows
                    if (v := series[i]) is not None
                    and math.isfinite(v)
                    and (f is None or f[i] in BINNED_FLAGS)
                ]
                means[name] = sum(good) / len(good) if good else None
            out.append(
                BinAverage(cast.number, cast.direction, (k + 0.5) * bin_size, len(rows), means)
            )
    return out
