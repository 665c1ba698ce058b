"""The one board tick -> UTC rule (specs/time.md): resets, reconnections, a backlog, the wrap."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaiabot_sensors.science.record import ScienceRecord, ScienceRecorder
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.timebase import LATE_S, MAX_HELD, SETTLE_S, Stamped, Timebase

T0 = 1_766_500_000.0  # host wall clock at the first frame
EC = SensorKey.parse("ATLAS_SCIENTIFIC__OEM_EC")

Frame = tuple[int, float]  # (raw tick ms, host receive time)


def run(tb: Timebase[int], frames: list[Frame]) -> list[Stamped[int]]:
    """Each frame is a sample and a record at its own tick; the item is its index."""
    for i, (raw, host) in enumerate(frames):
        tick = tb.sample(raw, host)
        tb.place(i, tick, host)
    tb.finish()
    return tb.take()


def fresh(start_tick: int, start_host: float, n: int, *, step_ms: int = 100) -> list[Frame]:
    """Frames at line pace: received 5..25 ms after they were sent, in batches."""
    return [
        (start_tick + i * step_ms, start_host + i * step_ms / 1000 + 0.005 + 0.02 * (i % 2))
        for i in range(n)
    ]


def check_invariants(frames: list[Frame], out: list[Stamped[int]]) -> None:
    assert [s.item for s in out] == list(range(len(frames)))
    for s in out:
        assert s.utc <= frames[s.item][1]  # never after it was received
    by_epoch: dict[int, list[float]] = {}
    for s in out:
        by_epoch.setdefault(s.epoch, []).append(s.utc)
    for stamps in by_epoch.values():
        assert stamps == sorted(stamps)  # monotone within an epoch


def test_fresh_data_is_stamped_on_its_tick_just_before_it_arrived() -> None:
    frames = fresh(5_000, T0, 100)
    out = run(Timebase(), frames)
    check_invariants(frames, out)
    # Anchored on the least-delayed frames (5 ms): the send time plus that.
    assert [s.utc for s in out] == pytest.approx(
        [T0 + 0.005 + i / 10 for i in range(100)], abs=1e-6
    )
    spacing = {round(b.utc - a.utc, 6) for a, b in itertools.pairwise(out)}
    assert spacing == {0.1}  # the board's spacing, not the host's batching


def test_a_backlog_read_at_connect_is_dated_by_its_ticks_and_nothing_is_in_the_future() -> None:
    # The board streamed ten minutes before the host opened the port: the
    # buffers kept its first 20 s (ticks 0..20 s), then lost bytes; the host
    # reads that burst in 50 ms at T0, then fresh frames at line pace.
    backlog = [(i * 100, T0 + i * 0.00025) for i in range(200)]
    live = fresh(600_000, T0 + 0.06, 50)
    frames = backlog + live
    tb: Timebase[int] = Timebase()
    out = run(tb, frames)
    check_invariants(frames, out)
    stamps = {s.item: s.utc for s in out}
    # The fresh frames: when they were received, at best.
    assert stamps[200] == pytest.approx(T0 + 0.065, abs=1e-6)
    # The backlog: where the board measured it, ~10 minutes before it was read.
    assert stamps[0] == pytest.approx(T0 + 0.065 - 600.0, abs=1e-6)
    assert stamps[199] - stamps[0] == pytest.approx(19.9)
    assert tb.stats().late == 200  # the backlog, counted


def test_the_old_rule_anchored_on_the_backlog_put_fresh_data_in_the_future() -> None:
    # What "anchor on the first record" did (the issue: 576 s in the future);
    # the same frames through the recorder now stamp nothing after receipt.
    rec = ScienceRecorder()
    made: list[ScienceRecord] = []
    for raw, host in [(i * 100, T0 + i * 0.00025) for i in range(200)] + fresh(
        600_000, T0 + 0.06, 50
    ):
        made += rec.add(EC, raw, host, {"conductivity_raw": 1.0})
    made += rec.finish()
    assert len(made) == 250
    assert max(r.time - r.host_time for r in made) <= 0.0
    assert [r.time for r in made] == sorted(r.time for r in made)
    old_rule_last = T0 + (made[-1].mcu_time_ms - 0) / 1000  # first tick 0 at host T0
    assert old_rule_last - made[-1].host_time > 500


def test_a_reset_starts_a_new_epoch_anchored_on_its_own_fresh_data() -> None:
    before = fresh(3_600_000, T0, 40)  # up an hour
    after = fresh(0, T0 + 4.0 + 1.5, 40)  # rebooted: tick 0 again, 1.5 s later
    tb: Timebase[int] = Timebase()
    for i, (raw, host) in enumerate(before):
        tb.place(i, tb.sample(raw, host), host)
    out = tb.take()
    assert len(out) == len(before)  # settled after 2 s of host time, the rest at once
    tb.restart()
    assert tb.epoch == 2
    for i, (raw, host) in enumerate(after, start=len(before)):
        tb.place(i, tb.sample(raw, host), host)
    tb.finish()
    out += tb.take()
    frames = before + after
    check_invariants(frames, out)
    assert [s.epoch for s in out] == [1] * 40 + [2] * 40
    first_after = next(s for s in out if s.epoch == 2)
    assert first_after.utc == pytest.approx(T0 + 5.505, abs=1e-6)
    last_before = max(s.utc for s in out if s.epoch == 1)
    assert last_before == pytest.approx(T0 + 3.905, abs=1e-6)


def test_a_reconnection_without_a_reboot_gives_the_same_times() -> None:
    frames = fresh(1_000, T0, 60)
    whole = run(Timebase(), frames)
    tb: Timebase[int] = Timebase()
    for i, (raw, host) in enumerate(frames):
        if i == 30:
            tb.restart()  # the port closed and opened again; the tick ran on
        tb.place(i, tb.sample(raw, host), host)
    tb.finish()
    split = tb.take()
    assert [s.utc for s in split] == pytest.approx([s.utc for s in whole], abs=1e-6)


def test_the_tick_wrap_is_not_a_step() -> None:
    start = 2**32 - 2_000
    frames = [((start + i * 100) % 2**32, T0 + i * 0.1 + 0.005) for i in range(40)]
    out = run(Timebase(), frames)
    check_invariants(frames, out)
    assert [b.utc - a.utc for a, b in itertools.pairwise(out)] == pytest.approx(
        [0.1] * 39, abs=1e-6
    )
    assert {s.epoch for s in out} == {1}


def test_a_host_pause_inside_an_epoch_is_stamped_by_the_tick() -> None:
    frames = fresh(0, T0, 40)
    # The host was stopped 5 s: 50 frames arrive at once when it resumes.
    frames += [(4_000 + i * 100, T0 + 9.0) for i in range(50)]
    frames += fresh(9_000, T0 + 9.0, 10)
    tb: Timebase[int] = Timebase()
    out = run(tb, frames)
    check_invariants(frames, out)
    stamps = [s.utc for s in out]
    assert stamps[40] == pytest.approx(T0 + 4.005, abs=1e-6)
    assert stamps[89] == pytest.approx(T0 + 8.905, abs=1e-6)
    assert tb.stats().late == sum(1 for i in range(40, 90) if T0 + 9.0 - stamps[i] > LATE_S)


def test_records_are_held_while_the_epoch_settles_and_the_hold_is_bounded() -> None:
    tb: Timebase[int] = Timebase()
    tb.place(0, tb.sample(0, T0), T0)
    assert tb.take() == []
    tb.place(1, tb.sample(1_000, T0 + 1.0), T0 + 1.0)
    assert tb.take() == []
    tb.sample(round(SETTLE_S * 1000), T0 + SETTLE_S)
    assert [s.item for s in tb.take()] == [0, 1]
    tb.place(2, round(SETTLE_S * 1000), T0 + SETTLE_S)
    assert [s.item for s in tb.take()] == [2]  # settled: at once

    bounded: Timebase[int] = Timebase(max_held=3)
    for i in range(3):
        bounded.place(i, bounded.sample(i, T0), T0)
    assert [s.item for s in bounded.take()] == [0, 1, 2]
    assert bounded.stats().forced == 1
    assert MAX_HELD >= 2 * SETTLE_S * 70  # two seconds of a P3 board's every frame


def test_no_host_time_anchors_nothing() -> None:
    out = run(Timebase(settle=0), [(0, math.nan), (100, math.nan)])
    assert all(math.isnan(s.utc) for s in out)
    with pytest.raises(ValueError, match="settle"):
        Timebase(settle=-1)
    with pytest.raises(ValueError, match="max_held"):
        Timebase(max_held=0)


@given(
    st.lists(
        st.tuples(
            st.integers(0, 2_000),  # tick step, ms (late frames: 0)
            st.floats(0.0, 3.0),  # host step, s
            st.booleans(),  # a restart before this frame
        ),
        min_size=1,
        max_size=80,
    ),
    st.integers(0, 2**32 - 1),
)
def test_never_after_receipt_and_monotone_within_an_epoch(
    steps: list[tuple[int, float, bool]], first_tick: int
) -> None:
    tb: Timebase[int] = Timebase()
    tick, host = first_tick, T0
    frames: list[Frame] = []
    for i, (dt_ms, dh, restart) in enumerate(steps):
        tick, host = (tick + dt_ms) % 2**32, host + dh
        if restart:
            tb.restart()
        frames.append((tick, host))
        tb.place(i, tb.sample(tick, host), host)
    tb.finish()
    check_invariants(frames, tb.take())
