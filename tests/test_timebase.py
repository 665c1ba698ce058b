"""The one board tick -> UTC rule (specs/time.md): resets, reconnections, a backlog, the wrap."""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaiabot_sensors.capture import read_capture
from jaiabot_sensors.config import Config, load_config
from jaiabot_sensors.fleet.identity import is_session_id
from jaiabot_sensors.products.series import SeriesBuilder, build_series
from jaiabot_sensors.products.source import load_records
from jaiabot_sensors.record import ScienceRecord, ScienceRecorder
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.sim import PtyBoard, Scenario, SimConfig, SimulatedBoard
from jaiabot_sensors.timebase import (
    LATE_S,
    MAX_HELD,
    SETTLE_S,
    Stamped,
    Timebase,
    TimebaseStats,
)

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


def test_the_counters_count_every_stamp_every_late_one_and_every_forced_release() -> None:
    tb: Timebase[int] = Timebase(settle=0, max_held=1)  # a hold of one is allowed
    tb.place(0, tb.sample(0, T0), T0)
    tb.place(1, tb.sample(100, T0 + 0.1), T0 + 0.1)
    # received exactly LATE_S after the board measured it: not late (> LATE_S is)
    tb.place(2, tb.sample(200, T0 + 0.2 + LATE_S), T0 + 0.2 + LATE_S)
    tb.place(3, tb.sample(300, T0 + 0.3 + LATE_S + 0.01), T0 + 0.3 + LATE_S + 0.01)
    assert len(tb.take()) == 4
    assert tb.stats() == TimebaseStats(epochs=1, stamped=4, late=1, forced=0)
    bounded: Timebase[int] = Timebase(max_held=2)
    for i in range(4):  # two epochs' worth of a full hold
        bounded.place(i, bounded.sample(i, T0), T0)
        if i == 1:
            bounded.restart()
    assert bounded.stats().forced == 2
    assert bounded.stats().epochs == 2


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


# --------------------------------------------------------------------------- end to end

#: Three sensors fitted, the detectable-by-nothing ones off: each epoch
#: configures in ~3 s (the firmware takes one request a second, protocol.md §1).
_E2E_CONFIG = """
[sensors."TURNER__C_FLUOR/1"]
enabled = false
[sensors."TURNER__C_FLUOR/2"]
enabled = false
[sensors."AML__SENSOR"]
enabled = false
[science]
live_record = true
"""


def _jsonl(text: str) -> list[dict[str, Any]]:
    out = []
    for line in text.splitlines():
        with contextlib.suppress(ValueError):
            obj = json.loads(line)
            if isinstance(obj, dict):
                out.append(obj)
    return out


def _wait_for(path: Path, predicate: Callable[[list[dict[str, Any]]], bool], proc: Any) -> None:
    end = time.monotonic() + 20.0
    while time.monotonic() < end:
        assert proc.poll() is None, f"the run ended early ({proc.returncode})"
        if path.exists() and predicate(_jsonl(path.read_text(errors="replace"))):
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting on {path}")


def _products(records: Iterable[ScienceRecord] | SeriesBuilder, config: Config) -> dict[str, Any]:
    # What export writes: the series' columns (its flags recomputed from the
    # tests, as the CSV and the NetCDF get them), its casts and its bins.
    series = build_series(records, config.science)
    return {
        "ticks": list(series.mcu_time_ms),
        "times": list(series.time),
        "host_times": list(series.host_time),
        # the moved Bar30 datum after a reset below the surface (specs/science.md §2)
        "pressure_flags": list(series.flags["pressure"]["aggregate"]),
        "depth_flags": list(series.flags["depth"]["aggregate"]),
        "casts": [(c.number, c.direction, c.start, c.stop) for c in series.casts],
        "bins": [(b.cast, b.direction, b.depth, b.count) for b in series.bins],
    }


def _identified(lines: list[dict[str, Any]], kind: str) -> dict[tuple[Any, Any, Any], Any]:
    """(bot, session, seq) -> the record's own keys, for the records of ``kind``."""
    out = {}
    for o in lines:
        if o.get("event") == kind:
            key = (o["bot"], o["session"], o["seq"])
            assert key not in out, key  # one record per seq
            out[key] = (o.get("sensor"), o.get("instance"), o["mcu_time_ms"], o["values"])
    return out


def _check_identities(live: list[dict[str, Any]], output: list[dict[str, Any]], cap: Path) -> None:
    """One session and bot 7 in every record, each kind's seq 1, 2, 3 … with
    no gap through the reset, the unplug and the pause; the --output file's
    readings are the --json ones; the capture's header names the session."""
    sessions = {o["session"] for o in live if o.get("event") in ("reading", "science", "health")}
    assert len(sessions) == 1
    (session,) = sessions
    assert is_session_id(session)
    for kind in ("reading", "science", "health"):
        mine = [o for o in live if o.get("event") == kind]
        assert {o["bot"] for o in mine} == {7}, kind
        assert [o["seq"] for o in mine] == list(range(1, len(mine) + 1)), kind
    assert len([o for o in live if o.get("event") == "health"]) >= 2  # every 10 s, and at the end
    assert output == [o for o in live if o.get("event") == "reading"]
    with read_capture(cap) as reader:
        assert reader.meta is not None
        assert (reader.meta.bot, reader.meta.session) == (7, session)


@pytest.mark.pty
def test_a_session_with_a_reset_and_an_unplug_gives_one_product_every_way(tmp_path: Path) -> None:
    sensors = tuple(
        SensorKey.parse(k)
        for k in ("ATLAS_SCIENTIFIC__OEM_EC", "BLUE_ROBOTICS__BAR30", "TSYS01__SENSOR")
    )
    # 17 s into the dive scenario: it starts its descent 3 s from now.
    board = SimulatedBoard(
        SimConfig(profile="p3", sensors=sensors, scenario=Scenario(kind="dive")),
        now=time.monotonic() - 17.0,
    )
    cfg = tmp_path / "site.toml"
    cfg.write_text(_E2E_CONFIG)
    config = load_config(cfg)
    cap, out = tmp_path / "run.capture", tmp_path / "run.jsonl"

    def readings(epoch: int, n: int) -> Callable[[list[dict[str, Any]]], bool]:
        return lambda lines: sum(1 for o in lines if o.get("epoch", 0) >= epoch) >= n

    stdout_path, stderr_path = tmp_path / "stdout", tmp_path / "stderr"
    with (
        PtyBoard(board, symlink=tmp_path / "bio-payload") as pty,
        stdout_path.open("w") as stdout_file,
        stderr_path.open("w") as stderr_file,
    ):
        # --output flushes every 50 rows: its file shows how far the run is.
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "jaiabot_sensors",
                "--port",
                str(pty.symlink),
                "--json",
                "--duration",
                "45",
                "--config",
                str(cfg),
                "--record",
                str(cap),
                "--output",
                str(out),
                "--bot-id",
                "7",
            ],
            stdout=stdout_file,  # a file: a pipe nobody reads would stall the run
            stderr=stderr_file,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        try:
            _wait_for(out, readings(1, 100), proc)
            pty.reset()  # the board reboots under the host: a new epoch
            _wait_for(out, readings(2, 100), proc)
            pty.unplug(1.0)  # the cable: the port goes, comes back, the board rebooted
            _wait_for(out, readings(3, 100), proc)
            # The host stops 4 s while the board streams on: the frames wait in
            # the pty and come in a burst, a backlog inside the epoch.
            proc.send_signal(signal.SIGSTOP)
            time.sleep(4.0)
            proc.send_signal(signal.SIGCONT)
            _wait_for(out, readings(3, 250), proc)
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    stdout, stderr = stdout_path.read_text(), stderr_path.read_text()
    assert proc.returncode == 0, stderr[-3000:]
    live_lines = _jsonl(stdout)
    assert any(o.get("event") == "board_reset" for o in live_lines)
    epochs = {
        (o["session"], o["epoch"]) for o in _jsonl(out.read_text()) if o.get("event") == "reading"
    }
    assert len(epochs) >= 3
    _check_identities(live_lines, _jsonl(out.read_text()), cap)

    live = [ScienceRecord.from_json(o) for o in live_lines if o.get("event") == "science"]
    from_capture = load_records(cap, config)
    from_jsonl = load_records(out, config)
    replay = subprocess.run(
        [sys.executable, "-m", "jaiabot_sensors", "replay", str(cap), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert replay.returncode == 0, replay.stderr[-3000:]
    # Replay gives every record the live run's identity: each seq is the same record's.
    assert _identified(_jsonl(replay.stdout), "reading") == _identified(live_lines, "reading")
    assert _identified(_jsonl(replay.stdout), "science") == _identified(live_lines, "science")
    replayed = [
        ScienceRecord.from_json(o) for o in _jsonl(replay.stdout) if o.get("event") == "science"
    ]
    assert not from_capture.problems
    products = {
        "live": _products(live, config),
        "capture": _products(from_capture.records, config),
        "jsonl": _products(from_jsonl.records, config),
        "replay": _products(replayed, config),
    }
    first = products["capture"]
    assert first["casts"]
    assert first["bins"]
    for name, p in products.items():
        assert p == first, name
    times = first["times"]
    assert times == sorted(times)  # no step back, across the reset and the unplug too
    ages = [h - t for h, t in zip(first["host_times"], times, strict=True)]
    assert min(ages) >= 0.0  # never stamped after it was received
    # The reset came below the surface: its epoch's pressure and depth are
    # flagged suspect in every product, the exported columns included.
    assert sum(f == 3 for f in first["pressure_flags"]) > 50
    assert sum(f == 3 for f in first["depth_flags"]) > 50
    # The pause: the frames it held are dated when the board measured them,
    # seconds before they were read, and the host saw no reset in it.
    assert max(ages) > 3.0
    assert ages[-1] < 1.0
    assert len(epochs) == 3
