"""Streaming QARTOD against its oracle, ``ioos_qc.qartod``, and the ``[qc]`` config."""

from __future__ import annotations

import math
import random
import tomllib
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaiabot_sensors.binding import SettingsError
from jaiabot_sensors.qc.config import (
    DEFAULTS,
    VARIABLES,
    FlatLine,
    GrossRange,
    RateOfChange,
    Spike,
    VariableQc,
    parse_qc,
)
from jaiabot_sensors.qc.qartod import (
    FAIL,
    MISSING,
    NOT_EVALUATED,
    PASS,
    SUSPECT,
    TESTS,
    VariableQartod,
    aggregate,
    realign_spike,
)

np = pytest.importorskip("numpy")
qartod = pytest.importorskip("ioos_qc.qartod")

T0 = 1_800_000_000  # s since the epoch; whole seconds (see test_sub_second_rate_of_change)


def stream(cfg: VariableQc, xs: list[float], interval: float = 1.0) -> list[dict[str, int]]:
    qc = VariableQartod(cfg, interval)
    return [qc.update(T0 + i * interval, x) for i, x in enumerate(xs)]


def oracle(cfg: VariableQc, xs: list[float], interval: float = 1.0) -> dict[str, list[int]]:
    """ioos_qc's flags for the series, with the config in ioos_qc's own vocabulary."""
    times = (np.arange(len(xs)) * interval * 1000 + T0 * 1000).astype("datetime64[ms]")
    out: dict[str, list[int]] = {}
    for test, kwargs in cfg.to_ioos().items():
        fn = getattr(qartod, test)
        if test in ("rate_of_change_test", "flat_line_test"):
            flags = fn(inp=xs, tinp=times, **kwargs)
        else:
            flags = fn(inp=xs, **kwargs)
        out[test] = [int(f) for f in np.ma.filled(flags, 0)]
    out["aggregate"] = [int(f) for f in qartod.qartod_compare([np.array(v) for v in out.values()])]
    return out


def realigned(ours: list[dict[str, int]], xs: list[float]) -> dict[str, list[int]]:
    """Our streamed flags with the spike test moved back onto its sample."""
    got = {test: [d[test] for d in ours] for test in TESTS}
    got["spike_test"] = realign_spike(got["spike_test"], xs[-1])
    got["aggregate"] = [aggregate(f) for f in zip(*(got[t] for t in TESTS), strict=True)]
    return got


def dive_like(seed: int, n: int = 240) -> list[float]:
    """A temperature series: a thermocline crossing, injected spikes, a flat line, gaps."""
    rng = random.Random(seed)
    xs = []
    for i in range(n):
        depth = 20 * abs(math.sin(i / 40))
        xs.append(18 - 8 / (1 + math.exp(-(depth - 10))) + rng.gauss(0, 0.01))
    start = rng.randrange(20, n - 60)
    xs[start : start + 45] = [xs[start]] * 45  # a stuck sensor for 45 s
    # Spikes: suspect, fail, out of the user span, out of the sensor span.
    free = sorted(set(range(2, n - 2)) - set(range(start, start + 45)))
    spikes = rng.sample(free, 8)
    for i, jump in zip(spikes, [0.8, 3.0, 28.0, 60.0] * 2, strict=True):
        xs[i] += jump if jump > 3 else rng.choice([-1, 1]) * jump
    for i in rng.sample(sorted(set(free) - set(spikes)), 5):
        xs[i] = math.nan
    return xs


@pytest.mark.parametrize("seed", range(4))
def test_flags_equal_ioos_qc_on_a_series_with_spikes_and_a_flat_line(seed: int) -> None:
    cfg = DEFAULTS["temperature"]
    xs = dive_like(seed)
    ours = stream(cfg, xs)
    ref = oracle(cfg, xs)
    got = realigned(ours, xs)
    # The series exercises every flag of every test, so equality means something.
    assert {FAIL, SUSPECT, PASS} <= set(ref["spike_test"])
    assert {FAIL, SUSPECT} <= set(ref["flat_line_test"])
    assert {FAIL, SUSPECT, MISSING} <= set(ref["gross_range_test"])
    assert SUSPECT in ref["rate_of_change_test"]
    for test in (*TESTS, "aggregate"):
        assert got[test] == ref[test], test


def test_the_spike_flag_lags_by_one_sample() -> None:
    cfg = VariableQc(spike_test=Spike(0.5, 2.0))
    xs = [1.0, 1.0, 5.0, 1.0, 1.0]
    flags = [d["spike_test"] for d in stream(cfg, xs)]
    # Sample 2 is the spike (its neighbours sit 2 from their midpoint: suspect);
    # sample n's flag comes with sample n + 1.
    assert flags == [NOT_EVALUATED, NOT_EVALUATED, SUSPECT, FAIL, SUSPECT]
    assert realign_spike(flags, xs[-1]) == oracle(cfg, xs)["spike_test"]


_samples = st.one_of(
    st.floats(-20, 60, allow_nan=False),
    st.just(math.nan),
    st.sampled_from([0.0, 5.0, 35.0]),  # repeats, for the flat line
)


@given(st.lists(_samples, min_size=3, max_size=80), st.sampled_from([1.0, 2.0]))
def test_any_series_any_whole_second_interval(xs: list[float], interval: float) -> None:
    cfg = VariableQc(
        GrossRange((-5.0, 50.0), (-2.0, 35.0)),
        Spike(0.5, 2.0),
        RateOfChange(1.0, 5.0),
        FlatLine(4, 8, 0.01),
    )
    assert realigned(stream(cfg, xs, interval), xs) == oracle(cfg, xs, interval)


def test_every_default_variable_equals_ioos_qc() -> None:
    rng = random.Random(7)
    for name in VARIABLES:
        cfg = DEFAULTS[name]
        lo, hi = cfg.gross_range_test.fail_span  # type: ignore[union-attr]
        mid = (lo + hi) / 2 if hi < 1000 else 40000.0
        xs = [mid + rng.gauss(0, abs(mid) * 0.01 + 0.01) for _ in range(120)]
        xs[30:80] = [xs[30]] * 50
        xs[10] = hi + 1.0
        assert realigned(stream(cfg, xs), xs) == oracle(cfg, xs), name


def test_sub_second_sampling_is_where_ioos_qc_cannot_be_the_oracle() -> None:
    """ioos_qc 3.0.0 truncates intervals to whole seconds (``timedelta64[s]``).

    Below 1 s its rate of change divides by zero, numpy masks the result and
    keeps the numerator: the change per *sample* is compared with a threshold
    per *second*. Its flat line test raises. Ours uses the true interval.
    """
    cfg = VariableQc(rate_of_change_test=RateOfChange(1.0))
    xs = [10.0 + 0.5 * i for i in range(20)]  # 5 units/s at 10 Hz: above the threshold
    with np.errstate(divide="ignore", invalid="ignore"):
        ref = oracle(cfg, xs, interval=0.1)["rate_of_change_test"]
    assert ref == [PASS] * 20
    assert [d["rate_of_change_test"] for d in stream(cfg, xs, 0.1)] == [PASS] + [SUSPECT] * 19
    flat = VariableQc(flat_line_test=FlatLine(1, 2, 0.01))
    with pytest.raises(ValueError, match="negative dimensions"), np.errstate(all="ignore"):
        oracle(flat, xs, interval=0.1)


def test_flat_line_counts_samples_from_the_given_interval() -> None:
    cfg = VariableQc(flat_line_test=FlatLine(1, 2, 0.001))
    flags = [d["flat_line_test"] for d in stream(cfg, [3.0] * 25, interval=0.1)]
    # 1 s at 10 Hz = 10 samples: the 11th identical sample is suspect, the 21st fails.
    assert flags == [PASS] * 10 + [SUSPECT] * 10 + [FAIL] * 5


def test_missing_sample_and_reset() -> None:
    qc = VariableQartod(DEFAULTS["salinity"], 1.0)
    flags = qc.update(0.0, None)
    assert flags["gross_range_test"] == MISSING
    assert flags["aggregate"] == MISSING
    assert qc.update(1.0, math.inf)["gross_range_test"] == MISSING
    qc.update(2.0, 35.0)
    qc.reset()
    assert qc.update(3.0, 35.0)["spike_test"] == NOT_EVALUATED
    with pytest.raises(ValueError, match="interval"):
        VariableQartod(DEFAULTS["salinity"], 0.0)


def test_aggregate_precedence_is_qartod_compares() -> None:
    for flags in ([9, 1], [2, 9], [1, 2], [3, 1, 2], [4, 3, 9], [], [9, 9]):
        ref = qartod.qartod_compare([np.array([f]) for f in flags]) if flags else [MISSING]
        assert aggregate(flags) == int(ref[0]), flags


# --------------------------------------------------------------------------- [qc] config

TOML = """
[qc.salinity.qartod]
gross_range_test = {fail_span = [0.0, 42.0], suspect_span = [20.0, 38.0]}
spike_test = {suspect_threshold = 0.2, fail_threshold = 1.0, method = "average"}
flat_line_test = {tolerance = 0.001, suspect_threshold = 5, fail_threshold = 10}
"""


def test_a_configured_variable_is_exactly_its_table() -> None:
    qc = parse_qc(tomllib.loads(TOML)["qc"])
    sal = qc.variables["salinity"]
    assert sal.gross_range_test == GrossRange((0.0, 42.0), (20.0, 38.0))
    assert sal.rate_of_change_test is None  # left out: not run, as in ioos_qc
    assert qc.variables["temperature"] == DEFAULTS["temperature"]
    ioos: dict[str, Any] = sal.to_ioos()
    assert ioos["spike_test"] == {"suspect_threshold": 0.2, "fail_threshold": 1.0}
    assert set(stream(sal, [30.0, 30.0, 30.0])[0]) == {
        "gross_range_test",
        "spike_test",
        "flat_line_test",
        "aggregate",
    }


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[qc.salt.qartod]\n", "qc.salt"),
        ("[qc.ph.qartod]\nbogus_test = {}\n", "qc.ph.qartod.bogus_test"),
        ("[qc.ph.qartod]\nspike_test = {threshold = 1}\n", "qc.ph.qartod.spike_test.threshold"),
        ("[qc.ph.qartod]\nrate_of_change_test = {}\n", "qc.ph.qartod.rate_of_change_test"),
        (
            "[qc.ph.qartod]\ngross_range_test = {fail_span = [0, 14], suspect_span = [0, 15]}\n",
            "qc.ph.qartod.gross_range_test",
        ),
        ("[qc.ph.qartod]\ngross_range_test = {fail_span = [0]}\n", "qc.ph.qartod.gross_range"),
        ("[qc.ph]\nother = 1\n", "qc.ph"),
    ],
)
def test_bad_qc_tables_name_the_key(text: str, key: str) -> None:
    with pytest.raises(SettingsError) as err:
        parse_qc(tomllib.loads(text)["qc"])
    assert err.value.key.startswith(key)


def test_defaults_cover_every_variable_and_ioos_qc_accepts_them() -> None:
    assert set(DEFAULTS) == set(VARIABLES)
    config_mod = pytest.importorskip("ioos_qc.config")
    # ioos_qc's own Config parser takes our to_ioos() sections unchanged.
    config_mod.Config({name: {"qartod": DEFAULTS[name].to_ioos()} for name in VARIABLES})


def test_the_flat_line_state_stays_bounded_on_a_slow_drift() -> None:
    cfg = VariableQc(flat_line_test=FlatLine(2, 4, 1.0))
    qc = VariableQartod(cfg, 1.0)
    flags = [qc.update(float(i), 10.0 + 1e-6 * i)["flat_line_test"] for i in range(5000)]
    assert flags[:5] == [PASS, PASS, SUSPECT, SUSPECT, FAIL]
    assert set(flags[4:]) == {FAIL}
    run = qc._flat_run  # private, but its bound is the point
    assert run is not None
    assert len(run._lo) <= 5
    assert len(run._hi) <= 5


def test_set_interval_recounts_the_flat_line_and_keeps_its_run() -> None:
    cfg = VariableQc(flat_line_test=FlatLine(2.0, 4.0, 0.01))
    q = VariableQartod(cfg, 1.0)  # suspect after 2 samples, fail after 4
    flags = [q.update(float(t), 5.0)["flat_line_test"] for t in range(3)]
    assert flags == [PASS, PASS, SUSPECT]
    q.set_interval(0.5)  # now 4 and 8 samples, counted from the run's start at 0
    flags = [q.update(3.0 + t / 2, 5.0)["flat_line_test"] for t in range(6)]
    assert flags == [PASS, SUSPECT, SUSPECT, SUSPECT, SUSPECT, FAIL]
    with pytest.raises(ValueError, match="interval must be > 0 s"):
        q.set_interval(0.0)
    with pytest.raises(ValueError, match="interval must be > 0 s"):
        q.set_interval(math.nan)
