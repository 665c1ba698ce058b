"""The merged science record, casts and depth bins, on a simulated dive and by hand."""

from __future__ import annotations

import dataclasses
import itertools
import math

import gsw
import pytest
from science_dive import EPOCH, config, dive_readings, records

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.products.casts import (
    ASCENT,
    DESCENT,
    Cast,
    bin_average,
    detect_casts,
)
from jaiabot_sensors.products.series import build_series
from jaiabot_sensors.qc.qartod import FAIL, MISSING, PASS, SUSPECT, TESTS
from jaiabot_sensors.record import (
    DATUM_TEST,
    RECORD_VARIABLES,
    ScienceRecord,
    ScienceRecorder,
)
from jaiabot_sensors.science_settings import ScienceSettings
from jaiabot_sensors.sim.values import dive_depth, water_column

EC = SensorKey.parse("ATLAS_SCIENTIFIC__OEM_EC")
PH = SensorKey.parse("ATLAS_SCIENTIFIC__OEM_PH")
BAR30 = SensorKey.parse("BLUE_ROBOTICS__BAR30")
TSYS01 = SensorKey.parse("TSYS01__SENSOR")


def test_one_record_per_ec_sample_with_every_variable() -> None:
    readings = dive_readings()
    recs = records(readings)
    assert len(recs) == sum(1 for r in readings if r.key == EC)
    late = recs[len(recs) // 2]
    assert set(late.values) == set(RECORD_VARIABLES)
    assert all(v is not None for v in late.values.values()), late.values
    assert late.temperature_source == "TSYS01__SENSOR/1"
    assert all(a is not None and 0 <= a <= 0.2 for a in late.age.values()), late.age


def test_derived_values_are_gsws_on_the_records_own_inputs() -> None:
    lat, lon = 41.5, -70.7
    cfg = config(f"[processing]\nlatitude = {lat}\nlongitude = {lon}\n")
    rec = records(dive_readings(), cfg)[700]
    v = rec.values
    c, t, p = v["conductivity"], v["temperature"], v["pressure"]
    assert c is not None
    assert t is not None
    assert p is not None
    sp = gsw.SP_from_C(c / 1000, t, p)
    sa = gsw.SA_from_SP(sp, p, lon, lat)
    ct = gsw.CT_from_t(sa, t, p)
    assert v["salinity"] == pytest.approx(sp, abs=1e-12)
    assert v["absolute_salinity"] == pytest.approx(sa, abs=1e-12)
    assert v["conservative_temperature"] == pytest.approx(ct, abs=1e-12)
    assert v["sigma0"] == pytest.approx(gsw.sigma0(sa, ct), abs=1e-12)
    assert v["sound_speed"] == pytest.approx(gsw.sound_speed(sa, ct, p), abs=1e-9)
    assert v["depth"] == pytest.approx(-gsw.z_from_p(p, lat), abs=1e-12)


def test_the_dive_passes_through_the_stratified_column() -> None:
    recs = [r for r in records(dive_readings()) if None not in r.values.values()]
    deep = [r for r in recs if r.values["depth"] > 18]  # type: ignore[operator]
    shallow = [r for r in recs if r.values["depth"] < 2]  # type: ignore[operator]
    assert deep
    assert shallow

    def mean(rs: list[ScienceRecord], k: str) -> float:
        return sum(r.values[k] or 0.0 for r in rs) / len(rs)

    # Bar30 zero is the surface depth at boot (0.3 m): the bottom reads ~19.7 m.
    assert mean(deep, "temperature") == pytest.approx(water_column(19.7).temperature, abs=0.1)
    assert mean(shallow, "temperature") - mean(deep, "temperature") > 7
    assert mean(deep, "salinity") - mean(shallow, "salinity") > 1.2
    assert mean(shallow, "dissolved_oxygen") - mean(deep, "dissolved_oxygen") > 2.5
    assert mean(deep, "sigma0") > mean(shallow, "sigma0") + 2


def _add(rec: ScienceRecorder, key: SensorKey, tick: int, **values: float) -> ScienceRecord | None:
    """The record this reading makes (recorders here stamp at once: ``settle=0``)."""
    made = rec.add(key, tick, EPOCH + tick / 1000 + 0.05 * (tick % 3), values)
    assert len(made) <= 1
    return made[0] if made else None


def test_an_input_older_than_the_limit_is_missing_never_reused() -> None:
    rec = ScienceRecorder(settle=0, science=ScienceSettings(max_input_age=1.0))
    _add(rec, TSYS01, 0, temperature=15.0)
    _add(rec, BAR30, 0, pressure=5.0)
    _add(rec, PH, 0, ph_raw=8.0)
    first = _add(rec, EC, 100, conductivity_raw=40000.0)
    assert first is not None
    assert first.values["ph"] == 8.0
    assert first.age["ph"] == pytest.approx(0.1)
    _add(rec, TSYS01, 1400, temperature=15.1)
    _add(rec, BAR30, 1400, pressure=5.1)
    late = _add(rec, EC, 1500, conductivity_raw=40010.0)
    assert late is not None
    assert late.values["ph"] is None  # 1.5 s old
    assert late.age["ph"] == pytest.approx(1.5)
    # Every flag of this record is MISSING (spike_test is the previous record's).
    assert {t: f for t, f in late.qc["ph"].items() if t != "spike_test"} == dict.fromkeys(
        ("gross_range_test", "rate_of_change_test", "flat_line_test", "aggregate"), MISSING
    )
    assert late.values["dissolved_oxygen"] is None
    assert late.age["dissolved_oxygen"] is None
    assert late.values["salinity"] is not None  # its inputs are fresh


def test_the_time_base_is_the_board_tick_and_both_clocks_are_kept() -> None:
    rec = ScienceRecorder()  # held while the epoch settles, then stamped on one anchor
    for tick in (1000, 1100, 1200, 1300):
        assert (
            rec.add(EC, tick, EPOCH + tick / 1000 + 0.05 * (tick % 3), {"conductivity_raw": 1.0})
            == []
        )
    recs = rec.finish()
    # The host clock jitters by up to 0.1 s; record spacing is the tick's.
    spacing = [r.time - recs[0].time for r in recs]
    assert spacing == pytest.approx([0.0, 0.1, 0.2, 0.3], abs=1e-6)  # float64 at 1.8e9 s
    assert [r.mcu_time_ms for r in recs] == [1000, 1100, 1200, 1300]
    assert recs[1].host_time == EPOCH + 1.1 + 0.05 * (1100 % 3)
    wrap = ScienceRecorder(settle=0)
    (a,) = wrap.add(EC, 2**32 - 50, EPOCH, {"conductivity_raw": 1.0})
    (b,) = wrap.add(EC, 50, EPOCH + 0.1, {"conductivity_raw": 1.0})
    assert a is not None
    assert b is not None
    assert b.time - a.time == pytest.approx(0.1)


def test_a_configured_record_rate() -> None:
    rec = ScienceRecorder(settle=0, science=ScienceSettings(record_rate=1.0))
    made = []
    for tick in range(0, 5000, 100):
        # Any reading at or past a slot of the record clock makes the record.
        for r in (
            _add(rec, TSYS01, tick, temperature=10.0),
            _add(rec, EC, tick + 10, conductivity_raw=30000.0),
        ):
            if r is not None:
                made.append(r)
    assert [r.mcu_time_ms for r in made] == [0, 1000, 2000, 3000, 4000]
    # At slot 1000 the latest EC reading is the one at tick 910.
    assert made[1].age["conductivity"] == pytest.approx(0.09)


def test_record_qc_equals_ioos_qc_on_the_recorded_series() -> None:
    """At 1 Hz (ioos_qc needs whole seconds, see test_science_qartod), spikes and a stuck DO."""
    np = pytest.importorskip("numpy")
    qartod = pytest.importorskip("ioos_qc.qartod")
    cfg = config("[science]\nrecord_rate = 1\n")
    recs = records(dive_readings(spike_rate=0.03, flatline=True), cfg)
    series = build_series(recs)
    times = (np.array([round(r.time * 1000) for r in recs])).astype("datetime64[ms]")
    qc = cfg.processing.qc
    assert qc is not None
    seen: set[int] = set()
    for name in ("temperature", "conductivity", "salinity", "dissolved_oxygen", "ph"):
        xs = [math.nan if v is None else v for v in series.values[name]]
        for test, kwargs in qc.variables[name].to_ioos().items():
            fn = getattr(qartod, test)
            timed = test in ("rate_of_change_test", "flat_line_test")
            ref = fn(inp=xs, tinp=times, **kwargs) if timed else fn(inp=xs, **kwargs)
            ref_flags = [int(f) for f in np.ma.filled(ref, 0)]
            assert list(series.flags[name][test]) == ref_flags, (name, test)
            seen.update(ref_flags)
        agg = qartod.qartod_compare([np.array(series.flags[name][t]) for t in TESTS])
        assert list(series.flags[name]["aggregate"]) == [int(f) for f in agg]
    assert {PASS, SUSPECT, FAIL, MISSING} <= seen
    stuck = series.flags["dissolved_oxygen"]["flat_line_test"]
    assert FAIL in stuck


# --------------------------------------------------------------------------- casts


def test_a_dive_is_a_descent_then_an_ascent() -> None:
    series = build_series(records(dive_readings()))
    # One dive, and the next one's first 10 s (5 m): a third cast.
    assert [c.direction for c in series.casts] == [DESCENT, ASCENT, DESCENT]
    down, up, _ = series.casts
    p = [v if v is not None else math.nan for v in series.values["pressure"]]
    assert max(p[down.start : down.stop]) > 18
    assert min(p[up.start : up.stop]) < 1.5
    # Labelled records: the hold at the bottom and the surface are in no cast.
    t0 = series.time[0] - (dive_readings()[0].host_time - EPOCH)
    for i in range(0, len(series), 25):
        phase_depth = dive_depth(series.time[i] - t0)
        if series.cast[i] == 0:
            assert phase_depth < 0.5 or phase_depth > 19.5, (i, phase_depth)
        else:
            assert 0.2 < phase_depth < 20.0  # a cast starts once the speed shows
    assert set(series.direction) == {"", DESCENT, ASCENT}


def test_casts_need_span_and_length() -> None:
    times = [0.5 * i for i in range(40)]
    # Down and up at 0.12 dbar/s, spanning 1.14 dbar.
    small = [0.06 * i for i in range(20)] + [1.14 - 0.06 * i for i in range(20)]
    assert detect_casts(times, small, min_span=1.5) == []
    assert [c.direction for c in detect_casts(times, small, min_span=0.8)] == [DESCENT, ASCENT]
    assert detect_casts(times, small, min_span=0.8, min_speed=0.2) == []  # too slow
    short = [0.0] * 30 + [0.5 * i for i in range(5)] + [2.0] * 5
    assert detect_casts(times, short, min_span=1.0) == []  # 5 points < 10


def test_bin_averages_equal_a_hand_computation() -> None:
    depth = [0.10, 0.30, 0.45, 0.60, 0.70, 0.99, 1.20, 1.49, None, 2.6]
    temp = [10.0, 11.0, 12.0, 13.0, 100.0, 14.0, 15.0, None, 9.0, 8.0]
    flags = [1, 2, 3, 1, 4, 1, 1, 9, 1, 1]
    cast = Cast(1, DESCENT, 0, 9)  # the last record is not in the cast
    bins = bin_average(depth, {"temperature": temp}, {"temperature": flags}, [cast], 0.5)
    # [0, 0.5): 10 (pass) and 11 (not evaluated) count, 12 is suspect: (10 + 11) / 2.
    # [0.5, 1.0): 13 and 14 pass, 100 failed: (13 + 14) / 2.
    # [1.0, 1.5): 15; the missing value at 1.49 is left out; no depth: no bin.
    assert [(b.depth, b.count, b.values["temperature"]) for b in bins] == [
        (0.25, 3, 10.5),
        (0.75, 3, 13.5),
        (1.25, 2, 15.0),
    ]
    one = bin_average(depth, {"temperature": temp}, {"temperature": flags}, [cast], 1.0)
    assert [(b.depth, b.values["temperature"]) for b in one] == [(0.5, 12.0), (1.5, 15.0)]


def test_dive_bins_hold_the_water_column() -> None:
    series = build_series(records(dive_readings()), ScienceSettings(bin_size=0.5))
    down = [b for b in series.bins if b.cast == 1]
    assert [b.depth for b in down] == sorted(b.depth for b in down)
    assert all(b2.depth - b1.depth == pytest.approx(0.5) for b1, b2 in itertools.pairwise(down))
    by_depth = {b.depth: b for b in down}
    for z in (2.25, 10.25, 17.75):
        # The Bar30 zero sits 0.3 m below the surface (its boot reading).
        want = water_column(z + 0.3).temperature
        got = by_depth[z].values["temperature"]
        assert got == pytest.approx(want, abs=0.35), z
    # Every record is labelled with the cast it falls in, 0 between casts: the
    # dive's casts, numbered in order, and records outside every cast.
    assert sorted(set(series.cast)) == [0, *range(1, len(series.casts) + 1)]
    for c in series.casts:
        assert set(series.cast[c.start : c.stop]) == {c.number}
    inside = {i for c in series.casts for i in range(c.start, c.stop)}
    assert all(series.cast[i] == 0 for i in range(len(series)) if i not in inside)


def test_a_record_without_a_host_time_prints_null() -> None:
    # A JSONL without host_time gives NaN (products/source.py); JSON has no NaN.
    rec = ScienceRecorder(settle=0)
    record = _add(rec, EC, 1000, conductivity_raw=45000.0)
    assert record is not None
    data = dataclasses.replace(record, host_time=math.nan).to_json()
    assert data["host_time"] is None
    assert dataclasses.replace(record, host_time=5.0).to_json()["host_time"] == 5.0


def _dive_with_resets(reset_at: tuple[float, ...], until: float) -> list[tuple[int, ScienceRecord]]:
    """The records of a simulated dive whose board resets at each time of
    ``reset_at``, each with the number of resets the host had seen by then."""
    from jaiabot_sensors.engine import Engine
    from jaiabot_sensors.events import BoardReset, HostState, Sample, restarts_ticks
    from jaiabot_sensors.processing import Processor
    from jaiabot_sensors.sim import Scenario, SimConfig, SimulatedBoard
    from jaiabot_sensors.sim.pair import LinkPair

    board = SimulatedBoard(SimConfig(profile="p3", scenario=Scenario(kind="dive"), seed=3))
    pair = LinkPair(Engine(), board)
    pair.connect()
    assert pair.run_until(lambda p: p.engine.host_state is HostState.STREAMING, timeout=60)
    for when in reset_at:
        pair.run(when - pair.now)
        pair.reset_board()
    pair.run(until - pair.now)
    processor = Processor()
    recorder = ScienceRecorder()
    out = []
    seen = 0
    for event in pair.events:
        if restarts_ticks(event):
            processor.reset()
            held = recorder.reset(rebooted=isinstance(event, BoardReset))
            out += [(seen, r) for r in held]  # the ending epoch's
            seen += isinstance(event, BoardReset)
        elif isinstance(event, Sample):
            made = recorder.add_reading(processor.process(event, EPOCH + event.now))
            out += [(seen, r) for r in made]
    assert seen == len(reset_at)
    return out


def test_a_reset_at_depth_flags_pressure_and_depth_until_a_reset_at_the_surface() -> None:
    # The dive holds at 20 m from 59 to 79 s, is back at the surface at 119 s.
    # A reset at 65 s tares the Bar30 at 20 m: on the way up the sea reads
    # 0 ... -20 dbar, inside every QC span. Every record after it is suspect
    # for pressure and depth until the reset at the surface (128 s) tares it
    # afresh (specs/science.md §2, "Pressure datum").
    timed = _dive_with_resets((65.0, 128.0), until=150.0)
    before = [r for n, r in timed if n == 0 and r.time > EPOCH + 30.0]
    moved = [r for n, r in timed if n == 1 and r.values["pressure"] is not None]
    after = [r for n, r in timed if n == 2 and r.values["pressure"] is not None]
    p_moved = [r.values["pressure"] or 0.0 for r in moved]
    p_after = [r.values["pressure"] or 0.0 for r in after]
    assert before
    assert moved
    assert after
    assert all(r.qc["pressure"]["aggregate"] == PASS for r in before)
    # the symptom: records read above the surface after the reset
    assert sum(p < -1.0 for p in p_moved) > 100
    for r in moved:
        for name in ("pressure", "depth", "sigma0", "sound_speed"):
            assert r.qc[name]["aggregate"] in (SUSPECT, FAIL), (name, r)
    # a fresh tare at the surface: pressure reads the sea again, and passes
    assert all(r.qc["pressure"]["aggregate"] == PASS for r in after[5:])
    assert all(p > -1.0 for p in p_after)


def test_the_moved_datum_reaches_the_exported_flags_and_places_nothing_in_casts_or_bins() -> None:
    # The reviewer's case: the records carried the flag, but build_series
    # recomputed each aggregate from the QARTOD tests and lost it, so CSV,
    # NetCDF and bins showed the ascent after a reset at 20 m as good data.
    timed = _dive_with_resets((65.0, 128.0), until=150.0)
    recs = [r for _, r in timed]
    moved = [i for i, (n, r) in enumerate(timed) if n == 1 and r.values["pressure"] is not None]
    series = build_series(recs)
    for name in ("pressure", "depth", "sigma0", "sound_speed"):
        assert all(series.flags[name]["aggregate"][i] in (SUSPECT, FAIL) for i in moved), name
    assert all(series.flags["pressure"][DATUM_TEST][i] == SUSPECT for i in moved)
    placed = {i for c in series.casts for i in range(c.start, c.stop)}
    assert not placed & set(moved)  # no cast runs through the records on the moved datum
    assert series.casts  # the dive before the reset is still one
    assert sum(b.count for b in series.bins) <= len(recs) - len(moved)


def test_a_reset_at_the_surface_or_a_reconnection_flags_nothing() -> None:
    recorder = ScienceRecorder()
    bar30 = SensorKey.parse("BLUE_ROBOTICS__BAR30")
    recorder.add(bar30, 1000, EPOCH, {"pressure": 0.4})
    recorder.reset(rebooted=True)  # at the surface: a fresh tare
    assert recorder.datum_dbar is None
    recorder.add(bar30, 1000, EPOCH, {"pressure": 20.0})
    recorder.reset()  # the port reopened: the board did not restart, nothing re-tared
    assert recorder.datum_dbar is None
    recorder.add(bar30, 1000, EPOCH, {"pressure": 20.0})
    recorder.reset(rebooted=True)  # at 20 m
    assert recorder.datum_dbar == pytest.approx(20.0)
    recorder.reset(rebooted=True)  # no Bar30 reading since: where it was is unknown
    assert recorder.datum_dbar == pytest.approx(20.0)
    recorder.add(bar30, 1000, EPOCH, {"pressure": -19.7})  # back at the surface, on the old datum
    recorder.reset(rebooted=True)
    assert recorder.datum_dbar is None
