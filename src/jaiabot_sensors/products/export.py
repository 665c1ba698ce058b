"""Export a record series: CF-1.8 / ACDD-1.3 NetCDF (xarray + netCDF4), or a tidy CSV.

Needs the ``science`` extra (xarray, netCDF4); imported only by the
``export`` command.

The NetCDF holds

* on dimension ``time`` (one per merged record): the coordinate ``time``
  (seconds since 1970-01-01 UTC, on the board's tick), every variable of
  :data:`~jaiabot_sensors.record.RECORD_UNITS` with its CF standard
  name and UDUNITS unit, each one's QARTOD flags as ancillary variables
  (``<var>_qc_agg`` and ``<var>_qartod_<test>``, with ``flag_values`` 1 2 3 4 9
  and ``flag_meanings`` ``pass not_evaluated suspect fail missing``), the
  inputs' ages, ``mcu_time_ms`` and ``host_time`` (both clocks), and each
  record's ``cast`` and ``cast_direction``;
* on dimensions ``profile`` x ``depth_bin``: the depth-bin averages of each
  cast (``<var>_binned``, ``bin_count``), with ``profile_cast`` and
  ``profile_direction``;
* global attributes: ACDD's (``[science.attributes]`` over the defaults),
  coverage in time, space and depth, and from the readings and the
  configuration: firmware versions, calibration confirmations, the
  fluorometers' serial numbers.

The CSV: one row per merged record, one named column per variable, a second
header row with the units, ISO-8601 UTC times.
"""

from __future__ import annotations

import csv
import datetime as dt
import itertools
import math
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from jaiabot_sensors.calibration import PROCEDURES, decode_confirmation
from jaiabot_sensors.config import Config
from jaiabot_sensors.products._files import named_error, replacing
from jaiabot_sensors.products.casts import ASCENT, DESCENT
from jaiabot_sensors.products.series import Series
from jaiabot_sensors.products.source import Instrument
from jaiabot_sensors.qc.qartod import FLAG_MEANINGS, TESTS
from jaiabot_sensors.record import RECORD_UNITS, RECORD_VARIABLES
from jaiabot_sensors.settings import SensorKey

__all__ = ["CF", "write_csv", "write_netcdf"]

#: variable -> (CF standard name or None, UDUNITS unit, long name).
CF: Mapping[str, tuple[str | None, str, str]] = {
    "temperature": ("sea_water_temperature", "degree_C", "sea water temperature (ITS-90)"),
    "conductivity": (
        "sea_water_electrical_conductivity",
        "uS cm-1",
        "in-situ electrical conductivity (Atlas OEM EC conductivity_raw)",
    ),
    "pressure": (
        "sea_water_pressure_due_to_sea_water",
        "dbar",
        "sea pressure (Bar30, relative to its reading at board boot)",
    ),
    "depth": ("depth", "m", "depth below the surface (TEOS-10 from sea pressure)"),
    "salinity": ("sea_water_practical_salinity", "1", "practical salinity (PSS-78)"),
    "absolute_salinity": ("sea_water_absolute_salinity", "g kg-1", "absolute salinity (TEOS-10)"),
    "conservative_temperature": (
        "sea_water_conservative_temperature",
        "degree_C",
        "conservative temperature (TEOS-10)",
    ),
    "sigma0": (
        "sea_water_sigma_theta",
        "kg m-3",
        "potential density anomaly referenced to 0 dbar (TEOS-10 sigma0)",
    ),
    "sound_speed": ("speed_of_sound_in_sea_water", "m s-1", "speed of sound (TEOS-10)"),
    "dissolved_oxygen": (
        "mass_concentration_of_oxygen_in_sea_water",
        "mg L-1",
        "dissolved oxygen (Atlas OEM DO)",
    ),
    "oxygen_saturation": (
        "fractional_saturation_of_oxygen_in_sea_water",
        "percent",
        "oxygen saturation (Weiss 1970 solubility)",
    ),
    # CF names pH on the total scale only; the Atlas probe is calibrated with
    # NBS buffers (see the variable's comment attribute, _PH_COMMENT).
    "ph": ("sea_water_ph_reported_on_total_scale", "1", "pH as the Atlas OEM pH chip reports it"),
    # A standard name only for a chlorophyll analyte (_fluorescence_cf).
    "fluorescence": (None, "1", "Turner C-FLUOR concentration (probe units)"),
}

_PH_COMMENT = (
    "The Atlas Scientific pH probe is calibrated with NBS (IUPAC) buffers, so the value is "
    "close to the NBS scale; CF has a standard name for the total scale only, which differs "
    "from NBS by about 0.1-0.2 in sea water. Compare with a total-scale reference before use."
)


def _fluorescence_cf(config: Config) -> tuple[str | None, str, str]:
    """C-FLUOR/1's CF description: a chlorophyll standard name if that is its analyte."""
    analyte = config.processing.analyte_names.get(1, "")
    if "chl" in analyte.lower():
        return (
            "mass_concentration_of_chlorophyll_a_in_sea_water",
            "ug L-1",
            f"{analyte} (Turner C-FLUOR, with the configured offset and coefficient)",
        )
    return (None, "1", f"Turner C-FLUOR concentration ({analyte or 'analyte not configured'})")


_TEST_STANDARD_NAMES = {
    "gross_range_test": "gross_range_test_quality_flag",
    "spike_test": "spike_test_quality_flag",
    "rate_of_change_test": "rate_of_change_test_quality_flag",
    "flat_line_test": "flat_line_test_quality_flag",
}
_FLAG_VALUES = tuple(FLAG_MEANINGS)
_FLAG_MEANINGS = " ".join(FLAG_MEANINGS.values())
_DIRECTIONS = {"": 0, DESCENT: 1, ASCENT: 2}
_EPOCH_UNITS = "seconds since 1970-01-01T00:00:00Z"


def iso(t: float) -> str:
    """``2027-01-15T08:00:09.123Z`` (UTC, milliseconds); empty for a non-finite time."""
    if not math.isfinite(t):
        return ""
    text = dt.datetime.fromtimestamp(t, dt.UTC).isoformat(timespec="milliseconds")
    return text.replace("+00:00", "Z")


def _nan(col: Sequence[float | None]) -> list[float]:
    return [math.nan if v is None else float(v) for v in col]


def _finite(col: Sequence[float | None]) -> list[float]:
    return [v for v in col if v is not None and math.isfinite(v)]


def _instrument_attributes(instruments: Mapping[str, Instrument], config: Config) -> dict[str, str]:
    versions = []
    confirmations = []
    by_sensor = {p.sensor: p for p in PROCEDURES.values()}
    for key, inst in sorted(instruments.items()):
        if inst.firmware_version is not None:
            versions.append(f"{key}: {inst.firmware_version}")
        if inst.calibration_confirmation is not None:
            text = f"{key}: {inst.calibration_confirmation}"
            proc = by_sensor.get(SensorKey.parse(key).sensor)
            if proc is not None:
                points = decode_confirmation(proc, inst.calibration_confirmation).points
                text += f" ({', '.join(points) or 'no points'})"
            confirmations.append(text)
    serials = []
    for sensor_key, settings in sorted(config.engine.sensors.items(), key=lambda kv: str(kv[0])):
        fl = settings.fluorometer
        if fl is not None and fl.serial_number:
            serials.append(
                f"{sensor_key}: {fl.serial_number} "
                f"(offset {fl.offset:g}, coefficient {fl.coefficient:g})"
            )
    return {
        "instrument_firmware_versions": "; ".join(versions) or "unknown",
        "calibration_confirmations": "; ".join(confirmations) or "none received",
        "instrument_serial_numbers": "; ".join(serials) or "not configured",
        "instruments_seen": "; ".join(
            f"{k} ({i.readings} readings)" for k, i in instruments.items()
        )
        or "none",
    }


def _global_attributes(
    series: Series,
    config: Config,
    instruments: Mapping[str, Instrument],
    source: str,
    now: float,
) -> dict[str, Any]:
    attrs: dict[str, Any] = {"Conventions": "CF-1.8, ACDD-1.3"}
    attrs.update(config.science.global_attributes())
    p = config.processing
    times = [t for t in series.time if math.isfinite(t)]
    depths = _finite(series.values["depth"])
    stamp = iso(now)
    attrs.update(
        {
            "id": f"jaiabot-sensors-{iso(times[0]) if times else 'empty'}",
            "date_created": stamp,
            "date_modified": stamp,
            "date_issued": stamp,
            "history": f"{stamp} jaiabot-sensors export {source}",
            "cdm_data_type": "Trajectory",
            "geospatial_lat_min": p.latitude,
            "geospatial_lat_max": p.latitude,
            "geospatial_lat_units": "degrees_north",
            "geospatial_lon_min": p.longitude,
            "geospatial_lon_max": p.longitude,
            "geospatial_lon_units": "degrees_east",
            "geospatial_vertical_min": min(depths) if depths else 0.0,
            "geospatial_vertical_max": max(depths) if depths else 0.0,
            "geospatial_vertical_units": "m",
            "geospatial_vertical_positive": "down",
            "geospatial_bounds": f"POINT ({p.latitude} {p.longitude})",
            "geospatial_bounds_crs": "EPSG:4326",
            "geospatial_bounds_vertical_crs": "EPSG:5831",
            "time_coverage_start": iso(times[0]) if times else "",
            "time_coverage_end": iso(times[-1]) if times else "",
            "time_coverage_duration": f"PT{(times[-1] - times[0]) if times else 0:.3f}S",
            "time_coverage_resolution": f"PT{_median_step(times):.3f}S",
            "qc_method": "IOOS QARTOD (ioos_qc 3.0 tests, streamed causally on the bot; "
            "spike flags realigned)",
            "qc_config": "; ".join(
                f"{name}: {cfg.to_ioos()}" for name, cfg in (p.qc.variables if p.qc else {}).items()
            ),
            "casts": f"{len(series.casts)} (min speed {config.science.cast_min_speed} dbar/s, "
            f"min span {config.science.cast_min_span} dbar)",
            "bin_size_m": config.science.bin_size,
        }
    )
    attrs.update(_instrument_attributes(instruments, config))
    return attrs


def _median_step(times: Sequence[float]) -> float:
    steps = [b - a for a, b in itertools.pairwise(times)]
    return statistics.median(steps) if steps else 0.0


def write_netcdf(
    series: Series,
    path: Path,
    config: Config | None = None,
    *,
    instruments: Mapping[str, Instrument] | None = None,
    source: str = "",
    now: float | None = None,
) -> None:
    """Write ``series`` as CF-1.8 / ACDD-1.3 NetCDF-4 (module docstring).

    ``now`` (UTC s) stamps ``date_created``; the current time if None.
    ``path`` is replaced atomically: a failure keeps the old file.

    Raises:
        FileExistsError: ``path`` is a device, a directory or a link.
        OSError: the file cannot be written; a full disk is ``ENOSPC``, even
            where the NetCDF library says "HDF error" or "Permission denied".
    """
    import numpy as np
    import xarray as xr

    cfg = config if config is not None else Config()
    stamp = now if now is not None else dt.datetime.now(dt.UTC).timestamp()
    data: dict[str, Any] = {}
    int8 = np.int8
    flag_attrs = {
        "flag_values": np.array(_FLAG_VALUES, dtype=int8),
        "flag_meanings": _FLAG_MEANINGS,
        "coverage_content_type": "qualityInformation",
        "valid_range": np.array([1, 9], dtype=int8),
    }
    cf = {**CF, "fluorescence": _fluorescence_cf(cfg)}
    # Labels of each record: auxiliary coordinates of every variable on time
    # (an input's age gives the time it was measured: time - age).
    labels = ["latitude", "longitude", "mcu_time_ms", "host_time", "cast", "cast_direction"]
    labels += [f"{name}_input_age" for name in RECORD_VARIABLES if name in series.age]
    for name in RECORD_VARIABLES:
        std, units, long_name = cf[name]
        attrs: dict[str, Any] = {
            "units": units,
            "long_name": long_name,
            "coverage_content_type": "physicalMeasurement",
        }
        if std is not None:
            attrs["standard_name"] = std
        if name == "depth":
            attrs["positive"] = "down"
        if name == "ph":
            attrs["comment"] = _PH_COMMENT
        attrs["coordinates"] = " ".join(labels)
        ancillary = []
        flags = series.flags.get(name, {})
        if "aggregate" in flags:
            qc_name = f"{name}_qc_agg"
            qc_attrs = {
                **flag_attrs,
                "long_name": f"{long_name}: QARTOD aggregate flag",
                "standard_name": "aggregate_quality_flag",
            }
            data[qc_name] = (("time",), np.array(flags["aggregate"], dtype=int8), qc_attrs)
            ancillary.append(qc_name)
        for test in TESTS:
            if test in flags:
                t_name = f"{name}_qartod_{test}"
                data[t_name] = (
                    ("time",),
                    np.array(flags[test], dtype=int8),
                    {
                        **flag_attrs,
                        "long_name": f"{long_name}: QARTOD {test.replace('_', ' ')} flag",
                        "standard_name": _TEST_STANDARD_NAMES[test],
                    },
                )
                ancillary.append(t_name)
        if name in series.age:
            age_name = f"{name}_input_age"
            data[age_name] = (
                ("time",),
                np.array(_nan(series.age[name]), dtype=np.float64),
                {
                    "units": "s",
                    "long_name": f"age of the {name} input at the record's board tick "
                    "(it was measured at time - age)",
                    "coverage_content_type": "auxiliaryInformation",
                },
            )
        if ancillary:
            attrs["ancillary_variables"] = " ".join(ancillary)
        data[name] = (("time",), np.array(_nan(series.values[name]), dtype=np.float64), attrs)
    data["mcu_time_ms"] = (
        ("time",),
        # float64 holds the 32-bit tick exactly; CF-1.8 has no 64-bit integers.
        np.array(series.mcu_time_ms, dtype=np.float64),
        {
            "units": "ms",
            "long_name": "BIO payload board tick (ms since its boot, 32-bit)",
            "coverage_content_type": "auxiliaryInformation",
        },
    )
    data["host_time"] = (
        ("time",),
        np.array(_nan(list(series.host_time)), dtype=np.float64),
        {
            "units": _EPOCH_UNITS,
            "long_name": "host clock when the record's reading was processed",
            "calendar": "standard",
            "coverage_content_type": "auxiliaryInformation",
        },
    )
    data["cast"] = (
        ("time",),
        np.array(series.cast, dtype=np.int32),
        {
            "long_name": "cast number (0: in no cast)",
            "units": "1",
            "coverage_content_type": "auxiliaryInformation",
        },
    )
    direction_attrs = {
        "long_name": "cast direction",
        "flag_values": np.array([0, 1, 2], dtype=int8),
        "flag_meanings": "none descent ascent",
        "coverage_content_type": "auxiliaryInformation",
    }
    data["cast_direction"] = (
        ("time",),
        np.array([_DIRECTIONS[d] for d in series.direction], dtype=int8),
        direction_attrs,
    )

    # Bin-averaged profiles: one row per cast, on a common depth grid.
    size = series.bin_size
    grid_n = 1 + max((math.floor(b.depth / size) for b in series.bins), default=-1)
    grid = [(k + 0.5) * size for k in range(grid_n)]
    casts = [c.number for c in series.casts]
    row = {c: i for i, c in enumerate(casts)}
    binned = {name: np.full((len(casts), grid_n), np.nan) for name in RECORD_VARIABLES}
    counts = np.zeros((len(casts), grid_n), dtype=np.int32)
    for b in series.bins:
        i, k = row[b.cast], math.floor(b.depth / size)
        counts[i, k] = b.count
        for name, v in b.values.items():
            if v is not None:
                binned[name][i, k] = v
    coords: dict[str, Any] = {
        "time": (
            ("time",),
            np.array(series.time, dtype=np.float64),
            {
                "standard_name": "time",
                "long_name": "time of the record (board tick, UTC)",
                "units": _EPOCH_UNITS,
                "calendar": "standard",
                "axis": "T",
                "coverage_content_type": "coordinate",
            },
        ),
        "depth_bin": (
            ("depth_bin",),
            np.array(grid, dtype=np.float64),
            {
                "standard_name": "depth",
                "long_name": "depth bin centre",
                "units": "m",
                "positive": "down",
                "axis": "Z",
                "bounds": "depth_bin_bounds",
                "coverage_content_type": "coordinate",
            },
        ),
        # The configured site (the bot has no GPS on this link): scalar coordinates.
        "latitude": (
            (),
            np.float64(cfg.processing.latitude),
            {
                "standard_name": "latitude",
                "long_name": "latitude of the site ([processing] latitude)",
                "units": "degrees_north",
                "coverage_content_type": "coordinate",
            },
        ),
        "longitude": (
            (),
            np.float64(cfg.processing.longitude),
            {
                "standard_name": "longitude",
                "long_name": "longitude of the site ([processing] longitude)",
                "units": "degrees_east",
                "coverage_content_type": "coordinate",
            },
        ),
        "profile": (
            ("profile",),
            np.array(casts, dtype=np.int32),
            {
                "long_name": "cast number of the profile",
                "units": "1",
                "coverage_content_type": "coordinate",
            },
        ),
    }
    data["depth_bin_bounds"] = (
        ("depth_bin", "nv"),
        np.array([[k * size, (k + 1) * size] for k in range(grid_n)], dtype=np.float64).reshape(
            grid_n, 2
        ),
        {"units": "m"},
    )
    data["profile_direction"] = (
        ("profile",),
        np.array([_DIRECTIONS[c.direction] for c in series.casts], dtype=int8),
        {**direction_attrs, "long_name": "direction of the profile's cast"},
    )
    data["bin_count"] = (
        ("profile", "depth_bin"),
        counts,
        {
            "standard_name": "number_of_observations",
            "long_name": "records in the depth bin",
            "units": "1",
            "coverage_content_type": "auxiliaryInformation",
        },
    )
    for name in RECORD_VARIABLES:
        if name == "depth":
            continue
        std, units, long_name = cf[name]
        attrs = {
            "units": units,
            "long_name": f"{long_name}, depth-bin average of the cast",
            "ancillary_variables": "bin_count",
            "cell_methods": "depth_bin: mean",
            "coverage_content_type": "physicalMeasurement",
        }
        if std is not None:
            attrs["standard_name"] = std
        if name == "ph":
            attrs["comment"] = _PH_COMMENT
        data[f"{name}_binned"] = (("profile", "depth_bin"), binned[name], attrs)

    ds = xr.Dataset(
        data_vars={k: xr.Variable(*v) for k, v in data.items()},
        coords={k: xr.Variable(*v) for k, v in coords.items()},
        attrs=_global_attributes(series, cfg, instruments or {}, source, stamp),
    )
    encoding: dict[str, dict[str, Any]] = {}
    no_fill = {*coords, "depth_bin_bounds"}
    for var_name, var in ds.variables.items():
        key = str(var_name)
        if var.dtype.kind == "f" and key not in no_fill:
            encoding[key] = {"_FillValue": np.nan}
        else:
            encoding[key] = {"_FillValue": None}
    try:
        with replacing(path) as tmp:  # the old file survives a failure
            ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding)
    except FileExistsError:
        raise
    except (OSError, RuntimeError) as exc:  # netCDF4: a full disk is "NetCDF: HDF error"
        raise named_error(exc, path) from exc


def write_csv(series: Series, path: Path) -> None:
    """Write ``series`` as a tidy CSV (module docstring), replacing ``path`` atomically.

    Raises:
        FileExistsError: ``path`` is a device, a directory or a link.
        OSError: the file cannot be written (the old one is kept); a full
            disk is ``ENOSPC``.
    """
    ages = [name for name in RECORD_VARIABLES if name in series.age]
    qc = [name for name in RECORD_VARIABLES if "aggregate" in series.flags.get(name, {})]
    names = [
        "time",
        "mcu_time_ms",
        "host_time",
        "cast",
        "cast_direction",
        "temperature_source",
        *RECORD_VARIABLES,
        *(f"{v}_qc" for v in qc),
        *(f"{v}_input_age" for v in ages),
    ]
    units = [
        "UTC",
        "ms",
        "UTC",
        "",
        "",
        "",
        *(RECORD_UNITS[v] for v in RECORD_VARIABLES),
        *("IOOS QARTOD flag" for _ in qc),
        *("s" for _ in ages),
    ]
    try:
        with replacing(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as f:
            _csv_rows(series, f, names=names, units=units, qc=qc, ages=ages)
    except FileExistsError:
        raise
    except OSError as exc:
        raise named_error(exc, path) from exc


def _csv_rows(
    series: Series, f: Any, *, names: list[str], units: list[str], qc: list[str], ages: list[str]
) -> None:
    """The rows of the CSV, to ``f``."""
    w = csv.writer(f)
    w.writerow(names)
    w.writerow(units)
    for i in range(len(series)):
        w.writerow(
            [
                iso(series.time[i]),
                series.mcu_time_ms[i],
                iso(series.host_time[i]),
                series.cast[i],
                series.direction[i],
                series.temperature_source[i] or "",
                *(_cell(series.values[v][i]) for v in RECORD_VARIABLES),
                *(series.flags[v]["aggregate"][i] for v in qc),
                *(_cell(series.age[v][i]) for v in ages),
            ]
        )


def _cell(v: float | None) -> str:
    return "" if v is None or not math.isfinite(v) else repr(v)
