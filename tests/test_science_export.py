"""`export` and `plot`: CF/ACDD NetCDF that passes compliance-checker, tidy CSV, the dive plot."""

from __future__ import annotations

import csv
import datetime as dt
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from science_dive import dive_readings, write_jsonl
from test_replay import RecordedSession

from jaiabot_sensors.capture import CaptureWriter
from jaiabot_sensors.cli import main
from jaiabot_sensors.processing import ProcessingSettings
from jaiabot_sensors.qc.qartod import FLAG_MEANINGS
from jaiabot_sensors.record import RECORD_VARIABLES, ScienceRecord
from jaiabot_sensors.sim import Scenario, SimConfig, SimulatedBoard

CONFIG = """
[sensors."TURNER__C_FLUOR/1"]
analyte_name = "chlorophyll"
[sensors."TURNER__C_FLUOR/1".fluorometer]
offset = 0.02
coefficient = 10.0
serial_number = 12345
[processing]
latitude = 41.52
longitude = -70.67
[science.attributes]
platform = "JaiaBot 7"
institution = "Jaia Robotics"
"""


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("export")
    config = d / "dive.toml"
    config.write_text(CONFIG)
    # The same dive as test_science_record's oracle test (one simulation, cached).
    jsonl = write_jsonl(dive_readings(spike_rate=0.03, flatline=True), d / "dive.jsonl")
    out = {"config": config, "jsonl": jsonl, "nc": d / "dive.nc", "csv": d / "dive.csv"}
    for kind in ("nc", "csv"):
        result = CliRunner().invoke(
            main, ["--config", str(config), "export", str(jsonl), "-o", str(out[kind])]
        )
        assert result.exit_code == 0, result.output
        assert "3 casts" in result.output
    return out


def test_the_netcdf_passes_compliance_checker_with_no_high_priority_failure(
    files: dict[str, Path], tmp_path: Path
) -> None:
    pytest.importorskip("compliance_checker")
    report = tmp_path / "report.json"
    checker = Path(sys.executable).with_name("compliance-checker")
    cmd = [str(checker), "-t", "cf:1.8", "-t", "acdd:1.3", "-f", "json", "-o", str(report)]
    subprocess.run([*cmd, str(files["nc"])], check=False, capture_output=True, timeout=300)
    suites = json.loads(report.read_text())
    assert set(suites) == {"cf:1.8", "acdd:1.3"}
    for name, suite in suites.items():
        high = suite["high_priorities"]
        assert high, name  # the suite ran its checks
        failed = [(c["name"], c["msgs"]) for c in high if c["value"][0] != c["value"][1]]
        assert failed == [], name
    # CF has no medium/low failure left either; ACDD's left are "recommended".
    cf = suites["cf:1.8"]
    assert all(c["value"][0] == c["value"][1] for c in cf["medium_priorities"])


def test_the_netcdf_holds_the_record_qc_casts_bins_and_metadata(files: dict[str, Path]) -> None:
    netCDF4 = pytest.importorskip("netCDF4")
    with netCDF4.Dataset(files["nc"]) as ds:
        assert ds.Conventions == "CF-1.8, ACDD-1.3"
        assert ds.platform == "JaiaBot 7"
        assert ds.institution == "Jaia Robotics"
        assert "ATLAS_SCIENTIFIC__OEM_EC/1: 5" in ds.instrument_firmware_versions
        assert "TURNER__C_FLUOR/1: 12345 (offset 0.02, coefficient 10)" in (
            ds.instrument_serial_numbers
        )
        assert "ATLAS_SCIENTIFIC__OEM_EC/1: 0 (no points)" in ds.calibration_confirmations
        assert ds.geospatial_lat_min == 41.52
        t = ds["time"]
        assert t.units == "seconds since 1970-01-01T00:00:00Z"
        assert t.standard_name == "time"
        n = t.shape[0]
        steps = sorted(b - a for a, b in itertools.pairwise(t[:].tolist()))
        mid = (steps[(len(steps) - 1) // 2] + steps[len(steps) // 2]) / 2
        assert ds.time_coverage_resolution == f"PT{mid:.3f}S"
        for name in RECORD_VARIABLES:
            v = ds[name]
            assert v.shape == (n,)
            assert hasattr(v, "units")
            assert hasattr(v, "standard_name"), name
            for anc in v.ancillary_variables.split():
                a = ds[anc]
                assert list(a.flag_values) == list(FLAG_MEANINGS)
                assert a.flag_meanings == "pass not_evaluated suspect fail missing"
        assert (
            ds["fluorescence"].standard_name == "mass_concentration_of_chlorophyll_a_in_sea_water"
        )
        assert ds["salinity"].ancillary_variables.split()[0] == "salinity_qc_agg"
        flags = ds["dissolved_oxygen_qartod_flat_line_test"][:]
        assert 4 in set(flags.tolist())  # the stuck DO
        assert set(ds["cast"][:].tolist()) == {0, 1, 2, 3}
        assert ds["profile_direction"][:].tolist() == [1, 2, 1]
        binned = ds["temperature_binned"]
        assert binned.dimensions == ("profile", "depth_bin")
        assert ds["depth_bin"][:2].tolist() == [0.25, 0.75]
        assert ds["depth_bin"].positive == "down"
        deep = float(binned[0, 38])  # 19.25 m, the first descent
        assert 9.9 < deep < 10.2


def test_the_csv_is_tidy(files: dict[str, Path]) -> None:
    with files["csv"].open(newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    names, units, first = rows[0], rows[1], rows[2]
    assert names[:6] == [
        "time",
        "mcu_time_ms",
        "host_time",
        "cast",
        "cast_direction",
        "temperature_source",
    ]
    assert names[6 : 6 + len(RECORD_VARIABLES)] == list(RECORD_VARIABLES)
    assert len(set(names)) == len(names)  # one named column per variable: no two `conductivity`
    assert dict(zip(names, units, strict=True))["conductivity"] == "µS/cm"
    assert dict(zip(names, units, strict=True))["salinity_qc"] == "IOOS QARTOD flag"
    assert first[0].endswith("Z")
    assert dt.datetime.fromisoformat(first[0]).tzinfo == dt.UTC
    assert all(len(r) == len(names) for r in rows)
    with pytest.importorskip("netCDF4").Dataset(files["nc"]) as ds:
        assert len(rows) - 2 == ds["time"].shape[0]
    values = [float(r[names.index("salinity")]) for r in rows[2:] if r[names.index("salinity")]]
    assert all(math.isfinite(v) for v in values)


def test_export_from_a_capture(tmp_path: Path) -> None:
    path = tmp_path / "dive.jsc"
    board = SimulatedBoard(SimConfig(profile="p3", scenario=Scenario(kind="dive")), now=81_230.0)
    with CaptureWriter(path) as rec:
        session = RecordedSession(board, rec)
        session.open()
        session.run(62.0)
        session.close()
    out = tmp_path / "dive.csv"
    result = CliRunner().invoke(main, ["export", str(path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    with out.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))[1:]
    assert len(rows) > 400
    assert {r["cast_direction"] for r in rows} == {"", "descent"}
    # `replay --json` prints the merged records beside the readings: the same ones.
    result = CliRunner().invoke(main, ["replay", "--json", str(path)])
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    science = [ScienceRecord.from_json(d) for d in lines if d["event"] == "science"]
    assert len(science) == len(rows)
    assert [
        repr(r.values["salinity"]) if r.values["salinity"] is not None else "" for r in science
    ] == [r["salinity"] for r in rows]
    assert all(set(r.qc) >= {"salinity", "temperature"} for r in science)


def test_bad_output_and_empty_input(tmp_path: Path) -> None:
    empty = tmp_path / "empty.jsonl"
    empty.write_text('{"event": "health"}\nnot json\n')
    result = CliRunner().invoke(main, ["export", str(empty), "-o", str(tmp_path / "x.txt")])
    assert result.exit_code == 2
    result = CliRunner().invoke(main, ["export", str(empty), "-o", str(tmp_path / "x.csv")])
    assert result.exit_code == 1
    assert "no merged records" in result.output


def test_the_plot_renders_with_the_expected_axes(files: dict[str, Path], tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from matplotlib import image

    from jaiabot_sensors.products.plot import PROFILE_VARIABLES, TIME_SERIES_VARIABLES, plot_series
    from jaiabot_sensors.products.series import build_series
    from jaiabot_sensors.products.source import load_records

    # The command, on the first 20 s of the dive.
    head = tmp_path / "head.jsonl"
    head.write_text("".join(files["jsonl"].read_text().splitlines(keepends=True)[:1600]))
    result = CliRunner().invoke(main, ["plot", str(head), "-o", str(tmp_path / "head.png")])
    assert result.exit_code == 0, result.output
    assert image.imread(tmp_path / "head.png").shape[:2] == (1500, 1600)

    png = tmp_path / "dive.png"
    fig = plot_series(build_series(load_records(files["jsonl"]).records), png)
    pixels = image.imread(png)
    assert pixels.shape[:2] == (1500, 1600)
    assert pixels.std() > 0.05  # not blank
    axes = fig.get_axes()
    n_t, n_p = len(TIME_SERIES_VARIABLES), len(PROFILE_VARIABLES)
    ylabels = [ax.get_ylabel() for ax in axes[:n_t]]
    assert ylabels[0] == "Temperature [°C]"
    assert ylabels[2] == "Depth [m]"
    assert axes[2].yaxis_inverted()
    # Suspect and fail marks on the DO panel (the stuck sensor).
    do_labels = axes[3].get_legend_handles_labels()[1]
    assert any(lab.startswith("suspect") for lab in do_labels)
    assert any(lab.startswith("fail") for lab in do_labels)
    profiles = axes[n_t : n_t + n_p]
    assert [ax.get_xlabel().split(" [")[0] for ax in profiles] == [
        "Temperature",
        "Practical salinity",
        "Dissolved O₂",
        "pH",
        "Fluorescence",
    ]
    for ax in profiles:
        assert ax.yaxis_inverted()  # depth increases downward
        assert len(ax.get_lines()) == 3  # one line per cast
    ts = axes[n_t + n_p]
    assert ts.get_xlabel() == "Absolute salinity [g/kg]"
    assert ts.get_ylabel() == "Conservative temperature [°C]"
    assert len(ts.collections) >= 2  # sigma0 contours and the records


_BLOCKED = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {"xarray", "netCDF4", "matplotlib", "ioos_qc", "pandas", "scipy"}:
            raise ImportError(f"blocked: {name}")
        return None
sys.meta_path.insert(0, Block())
import importlib.util
importlib.util.find_spec = lambda name, *a: None if name.split(".")[0] in {
    "xarray", "netCDF4", "matplotlib"} else importlib.util._find_spec(name, *a)
"""


def test_the_core_runs_without_the_science_extra(files: dict[str, Path], tmp_path: Path) -> None:
    script = (
        "import importlib.util as u; u._find_spec = u.find_spec\n"
        + _BLOCKED
        + f"""
import jaiabot_sensors
from jaiabot_sensors.cli import main
from jaiabot_sensors.processing import Processor
Processor()
for args in (["export", {str(files["jsonl"])!r}, "-o", {str(tmp_path / "x.nc")!r}],
             ["plot", {str(files["jsonl"])!r}, "-o", {str(tmp_path / "x.png")!r}],
             ["export", {str(files["jsonl"])!r}, "-o", {str(tmp_path / "x.csv")!r}]):
    try:
        main(args)
    except SystemExit as e:
        print("exit", e.code)
"""
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.stdout.splitlines()[:2] == ["exit 2", "exit 2"], done.stderr
    assert done.stdout.splitlines()[-1] == "exit 0", done.stderr  # CSV needs no extra
    assert "pip install 'jaiabot-sensors[science]'" in done.stderr
    assert (tmp_path / "x.csv").stat().st_size > 0


def test_the_time_resolution_is_the_median_step_between_records() -> None:
    from jaiabot_sensors.products.export import _median_step

    assert _median_step([0.0, 1.0, 3.0]) == 1.5  # an even count: the mean of the middle two
    assert _median_step([0.0, 1.0, 3.0, 3.5]) == 1.0
    assert _median_step([7.0]) == 0.0


def test_export_and_replay_read_the_same_session_beside_another_ones_files(
    tmp_path: Path,
) -> None:
    # Two runs recorded to one path: the second moved the first one's files
    # aside (CAP.<session>.<n>). Export read every file beside CAP, replay only
    # CAP's session: the records differed. Both now read the session's own.
    path = tmp_path / "dive.jsc"
    for start in (81_230.0, 91_230.0):
        board = SimulatedBoard(SimConfig(profile="p3", scenario=Scenario(kind="dive")), now=start)
        with CaptureWriter(path, max_bytes=100_000) as rec:
            session = RecordedSession(board, rec, start=start)
            session.open()
            session.run(62.0)
            session.close()
    out = tmp_path / "dive.csv"
    result = CliRunner().invoke(main, ["export", str(path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "another session" in result.output
    with out.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))[1:]
    result = CliRunner().invoke(main, ["replay", "--json", str(path)])
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    (summary,) = [d for d in lines if d["event"] == "replay"]
    assert len(summary["files"]) >= 2  # the session rotated
    assert len(summary["skipped"]) >= 2  # and the first run's files lie beside it
    science = [ScienceRecord.from_json(d) for d in lines if d["event"] == "science"]
    assert len(rows) > 400
    assert len(science) == len(rows)
    assert [(str(r.mcu_time_ms), _cell(r.values["salinity"])) for r in science] == [
        (r["mcu_time_ms"], r["salinity"]) for r in rows
    ]


def _cell(v: float | None) -> str:
    return repr(v) if v is not None else ""


def _dive_capture(path: Path, processing: ProcessingSettings) -> Path:
    """A 62 s dive recorded as a live run with ``processing`` records it."""
    board = SimulatedBoard(SimConfig(profile="p3", scenario=Scenario(kind="dive")), now=81_230.0)
    with CaptureWriter(path, processing=processing) as rec:
        session = RecordedSession(board, rec)
        session.open()
        session.run(62.0)
        session.close()
    return path


def _derived(records: list[tuple[str, float | None, float | None]]) -> list[tuple[str, str, str]]:
    return [(tick, _cell(depth), _cell(salinity)) for tick, depth, salinity in records]


def _exported(path: Path, out: Path, *config: str) -> tuple[list[tuple[str, str, str]], str]:
    result = CliRunner().invoke(main, [*config, "export", str(path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    with out.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))[1:]
    return [(r["mcu_time_ms"], r["depth"], r["salinity"]) for r in rows], result.stderr


def _replayed(path: Path, *config: str) -> tuple[list[tuple[str, str, str]], dict[str, Any]]:
    result = CliRunner().invoke(main, [*config, "replay", "--json", str(path)])
    assert result.exit_code == 0, result.output
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    science = [ScienceRecord.from_json(d) for d in lines if d["event"] == "science"]
    records = [(str(r.mcu_time_ms), r.values["depth"], r.values["salinity"]) for r in science]
    return _derived(records), lines[-1]


def test_export_of_a_capture_uses_the_processing_settings_replay_uses(tmp_path: Path) -> None:
    # Export processed a capture with the settings of --config, or the defaults
    # without one, where replay used those the capture recorded: one capture
    # gave two depths. Both now take the recorded ones unless --config differs.
    cap = _dive_capture(tmp_path / "dive.jsc", ProcessingSettings(latitude=10.0))
    exported, said = _exported(cap, tmp_path / "recorded.csv")
    replayed, summary = _replayed(cap)
    assert summary["processing_settings"] == "capture"
    assert len(exported) > 400
    assert sum(1 for _, depth, _ in exported if depth) > 400
    assert exported == replayed
    assert "differ" not in said
    with (tmp_path / "recorded.csv").open(newline="", encoding="utf-8") as f:
        row = next(r for r in list(csv.DictReader(f))[1:] if r["depth"])
    gsw = pytest.importorskip("gsw")
    assert float(row["depth"]) == pytest.approx(-gsw.z_from_p(float(row["pressure"]), 10.0))

    # A --config with other processing settings: its values, and said so, in both.
    site = tmp_path / "site.toml"
    site.write_text("[processing]\nlatitude = 45.0\n")
    reprocessed, said = _exported(cap, tmp_path / "site.csv", "--config", str(site))
    replayed, summary = _replayed(cap, "--config", str(site))
    assert summary["processing_settings"] == "config"
    assert reprocessed == replayed
    assert "differ from the live run's: used" in said
    # The latitude reached the depth: 10 N and 45 N give other depths.
    assert [depth for _, depth, _ in reprocessed] != [depth for _, depth, _ in exported]
    assert [t for t, _, _ in reprocessed] == [t for t, _, _ in exported]
