"""Each per-sensor reading carries its QARTOD flags (`qc`), in JSON and CSV, from the config."""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools

from test_processing import sample

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.config import parse_config
from jaiabot_sensors.processing import ProcessingSettings, Processor, csv_header
from jaiabot_sensors.qc.qartod import FAIL, NOT_EVALUATED, PASS, SUSPECT
from jaiabot_sensors.qc.reading_qc import ReadingQc

EC = SensorKey.parse("ATLAS_SCIENTIFIC__OEM_EC")
TSYS = SensorKey.parse("TSYS01__SENSOR")
AML = SensorKey.parse("AML__SENSOR")


def test_a_reading_carries_its_qc_in_json_and_csv() -> None:
    p = Processor()
    r = p.process(sample(EC, tick=1000, conductivity_raw=40000.0), 1.0)
    assert r.qc is not None
    assert set(r.qc) == {"conductivity_raw", "salinity"}
    assert r.qc["conductivity_raw"] == {
        "gross_range_test": PASS,
        "spike_test": NOT_EVALUATED,
        "rate_of_change_test": PASS,
        "flat_line_test": PASS,
        "aggregate": PASS,
    }
    # No temperature and pressure yet: no salinity, MISSING.
    assert r.qc["salinity"]["aggregate"] == 9
    assert r.to_json()["qc"] == {k: dict(v) for k, v in r.qc.items()}
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=csv_header())
    w.writeheader()
    w.writerow(r.csv_row())
    row = next(csv.DictReader(io.StringIO(out.getvalue())))
    assert "conductivity_raw.gross_range_test=1" in row["qc"].split(";")
    assert "salinity.aggregate=9" in row["qc"].split(";")


def test_the_series_of_a_sensor_is_tested_on_its_ticks() -> None:
    p = Processor()
    flags = []
    for i, t in enumerate((15.0, 15.0, 30.0, 15.0, 15.0)):
        r = p.process(sample(TSYS, tick=1000 + 100 * i, temperature=t), 1.0)
        assert r.qc is not None
        flags.append(r.qc["temperature"])
    # 15 -> 30 in 0.1 s: 150 °C/s; the spike's flag comes with the next sample.
    assert flags[2]["rate_of_change_test"] == SUSPECT
    assert flags[3]["spike_test"] == FAIL
    assert flags[2]["gross_range_test"] == PASS  # 30 °C is within -2..35
    p.reset()
    r = p.process(sample(TSYS, tick=50, temperature=15.0), 1.0)
    assert r.qc is not None
    assert r.qc["temperature"]["spike_test"] == NOT_EVALUATED  # a new series


def test_qc_comes_from_the_config_and_can_be_off() -> None:
    config = parse_config(
        "[qc.temperature.qartod]\n"
        "gross_range_test = {fail_span = [0, 40], suspect_span = [10, 20]}\n"
    )
    p = Processor(config.processing)
    r = p.process(sample(AML, tick=1000, conductivity=40.0, temperature=25.0), 1.0)
    assert r.qc == {"temperature": {"gross_range_test": SUSPECT, "aggregate": SUSPECT}}
    off = Processor(dataclasses.replace(ProcessingSettings(), qc=None))
    assert off.process(sample(TSYS, tick=1000, temperature=25.0), 1.0).qc is None


def test_the_flat_line_starts_with_the_sensors_configured_rate() -> None:
    config = parse_config('[sensors."TSYS01__SENSOR"]\nsample_rate = 1\n')
    qc = config.processing.qc
    assert qc is not None
    assert qc.interval_for(TSYS) == 1.0
    assert qc.interval_for(EC) == 0.1
    p = Processor(config.processing)
    last = None
    for i in range(12):  # 11 identical samples, 1 s apart: 10 s = the suspect threshold
        last = p.process(sample(TSYS, tick=1000 * (i + 1), temperature=12.5), 1.0).qc
    assert last is not None
    assert last["temperature"]["flat_line_test"] == SUSPECT


def test_the_series_runs_on_across_the_boards_tick_wrap() -> None:
    # 32-bit ms tick (§6.2 #10): a slow warming, 1 s a sample, the tick
    # wrapping after the 5th. Unwrapped, the step over the wrap is 1 s, not
    # -49.7 days (which the rate-of-change test takes for an infinite rate).
    config = parse_config('[sensors."TSYS01__SENSOR"]\nsample_rate = 1\n')
    p = Processor(config.processing)
    start = 2**32 - 5000
    for i in range(10):
        tick = (start + 1000 * i) % 2**32
        qc = p.process(sample(TSYS, tick=tick, temperature=12.5 + 0.01 * i), 1.0).qc
        assert qc is not None
        assert qc["temperature"]["rate_of_change_test"] == PASS, (i, tick)


def test_a_sensor_with_no_checked_field_has_no_qc_and_the_default_settings_apply() -> None:
    qc = ReadingQc()  # the default thresholds
    assert qc.annotate(SensorKey(0), 1000, {"temperature": 15.0}) is None  # NONE: no fields
    flags = qc.annotate(TSYS, 1000, {"temperature": 15.0})
    assert flags is not None
    assert flags["temperature"]["gross_range_test"] == PASS


def test_the_tests_see_the_tick_in_seconds() -> None:
    # 0.5 °C in 1000 ms is 0.5 °C/s: at the threshold, not above it (a tick
    # read as anything but ms would make it a hair more, or far less).
    settings = parse_config(
        "[qc.temperature.qartod]\nrate_of_change_test = {threshold = 0.5}\n"
    ).processing.qc
    assert settings is not None
    qc = ReadingQc(settings)
    qc.annotate(TSYS, 1000, {"temperature": 15.0})
    same = qc.annotate(TSYS, 2000, {"temperature": 15.5})
    steep = qc.annotate(TSYS, 2500, {"temperature": 16.0})  # 1 °C/s
    assert same is not None
    assert steep is not None
    assert same["temperature"]["rate_of_change_test"] == PASS
    assert steep["temperature"]["rate_of_change_test"] == SUSPECT


def _first_flat_suspect(step_ms: int | list[int], samples: int = 200) -> int | None:
    """Index of the first SUSPECT flat line of a stuck TSYS01 asked for 10 Hz.

    Its ticks are ``step_ms`` apart, or follow the steps given, over and over.
    """
    steps = itertools.accumulate(
        itertools.cycle([step_ms] if isinstance(step_ms, int) else step_ms), initial=1000
    )
    ticks = list(itertools.islice(steps, samples))
    flags = _flat_line_flags(ReadingQc(), ticks, [12.5] * samples)  # suspect after 10 s
    return flags.index(SUSPECT) if SUSPECT in flags else None


def _flat_line_flags(qc: ReadingQc, ticks: list[int], temperatures: list[float]) -> list[int]:
    """The TSYS01's flat line flag for each (tick, temperature)."""
    flags = []
    for tick, temperature in zip(ticks, temperatures, strict=True):
        got = qc.annotate(TSYS, tick, {"temperature": temperature})
        assert got is not None
        flags.append(got["temperature"]["flat_line_test"])
    return flags


def test_the_flat_line_counts_in_the_spacing_the_board_delivers() -> None:
    # Asked for 10 Hz, a P2 board sends ~7.7 a second (§4.11): 10 s of flat
    # line is 76 steps of 130 ms, not the 100 the asked rate would count.
    assert _first_flat_suspect(130) == 76
    assert _first_flat_suspect(100) == 100  # as asked
    # Within 2 % of the interval in use, the interval stays: 100 steps of 101 ms.
    assert _first_flat_suspect(101) == 100
    # The median of 16 steps, not the latest: a long step now and then changes nothing.
    assert _first_flat_suspect([100, 100, 100, 400]) == 100
    # A repeated tick (the same sample twice) is no step: the spacing stays
    # 130 ms (the flat run itself counts every reading it is given).
    assert _first_flat_suspect([0, 130]) == 76
    # A late frame (its tick behind the latest) is no step, nor is the step after it.
    assert _first_flat_suspect([100, -50, 150]) == 100
    # The median of the 16 steps: the mean of the 8th and 9th, 130 ms here
    # (100 ms is the 5th, 120 ms the 8th, 140 ms the 9th and 10th).
    assert _first_flat_suspect([100] * 7 + [120] + [140] * 8) == 76


def test_the_median_step_is_read_in_milliseconds() -> None:
    # 1429 ms steps: 10 s of flat line is 6 steps (6.998 of them), not 7; a
    # scale off by 1/2000 would make it 7.
    ticks = [1000 + 1429 * i for i in range(40)]
    temperatures = [12.0 + i if i < 20 else 30.0 for i in range(40)]
    flags = _flat_line_flags(ReadingQc(), ticks, temperatures)
    assert flags.index(SUSPECT) == 20 + 6


def test_a_faster_rate_is_followed_before_the_flat_line_counts_go_wrong() -> None:
    # 1 Hz (a calibration's target), then 10 Hz again: 5 s of a flat line
    # at 10 Hz is no flat line of 10 s, while the median catches up.
    config = parse_config('[sensors."TSYS01__SENSOR"]\nsample_rate = 1\n')
    assert config.processing.qc is not None
    ticks = [1000 * i for i in range(1, 21)] + [20_000 + 100 * i for i in range(1, 51)]
    temperatures = [12.0 + i for i in range(20)] + [30.0] * 50
    flags = _flat_line_flags(ReadingQc(config.processing.qc), ticks, temperatures)
    assert set(flags[20:]) == {PASS}
