"""A simulated dive, run once per test session in memory: board -> engine -> Processor.

Shared by the science tests (functools.cache: one run, ~5 s of CPU).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.config import Config, parse_config
from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import BoardReset, HostState, Sample
from jaiabot_sensors.processing import Processor, Reading
from jaiabot_sensors.record import ScienceRecord, recorder_for
from jaiabot_sensors.sim import Scenario, SimConfig, SimulatedBoard
from jaiabot_sensors.sim.pair import LinkPair
from jaiabot_sensors.sim.values import DIVE_CYCLE_S

#: Host clock at the pair's time 0 (2027-01-15T08:00:00Z).
EPOCH = 1_800_000_000.0
DO = SensorKey.parse("ATLAS_SCIENTIFIC__OEM_DO")


@functools.cache
def dive_readings(
    spike_rate: float = 0.0, flatline: bool = False, seconds: float = DIVE_CYCLE_S + 30.0
) -> tuple[Reading, ...]:
    """Every reading of a dive (one full cycle and a bit) in time order."""
    scenario = Scenario(
        kind="dive",
        spike_rate=spike_rate,
        flatline=frozenset({DO}) if flatline else frozenset(),
        flatline_at=70.0,
        flatline_for=45.0,
    )
    board = SimulatedBoard(SimConfig(profile="p3", scenario=scenario, seed=3))
    pair = LinkPair(Engine(), board)
    pair.connect()
    pair.run_until(lambda p: p.engine.host_state is HostState.STREAMING, timeout=60)
    pair.run_until(lambda p: p.now > seconds, timeout=seconds + 60)
    processor = Processor()
    out = []
    for event in pair.events:
        if isinstance(event, BoardReset):
            processor.reset()
        elif isinstance(event, Sample):
            out.append(processor.process(event, EPOCH + event.now))
    return tuple(out)


def records(readings: tuple[Reading, ...], config: Config | None = None) -> list[ScienceRecord]:
    rec = recorder_for(config if config is not None else Config())
    out = [r for reading in readings for r in rec.add_reading(reading)]
    return out + rec.finish()


def config(text: str) -> Config:
    return parse_config(text)


def write_jsonl(readings: tuple[Reading, ...], path: Path) -> Path:
    with path.open("w", encoding="utf-8") as f:
        for r in readings:
            f.write(json.dumps(r.to_json()) + "\n")
    return path
