"""The two state tables: every (state, trigger) pair, reachability, the diagrams."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from jaiabot_sensors.events import HostState, SensorState
from jaiabot_sensors.machines import (
    HOST_TRANSITIONS,
    SENSOR_TRANSITIONS,
    HostModel,
    ProtocolStateError,
    SensorModel,
    fire,
    host_machine,
    mermaid,
    sensor_machine,
)

ROOT = Path(__file__).resolve().parent.parent


def _rows(table: list[dict[str, object]]) -> dict[tuple[object, str], object]:
    """(source, trigger) -> dest, as the table declares it (None = internal)."""
    rows: dict[tuple[object, str], object] = {}
    for row in table:
        sources = row["source"] if isinstance(row["source"], list) else [row["source"]]
        for source in sources:
            key = (source, str(row["trigger"]))
            assert key not in rows, f"duplicate row for {key}"
            rows[key] = row["dest"]
    return rows


HOST_ROWS = _rows(HOST_TRANSITIONS)
SENSOR_ROWS = _rows(SENSOR_TRANSITIONS)
HOST_TRIGGERS = sorted({str(r["trigger"]) for r in HOST_TRANSITIONS})
SENSOR_TRIGGERS = sorted({str(r["trigger"]) for r in SENSOR_TRANSITIONS})


@pytest.mark.parametrize("state", list(HostState))
@pytest.mark.parametrize("trigger", HOST_TRIGGERS)
def test_every_host_state_and_trigger(state: HostState, trigger: str) -> None:
    model = HostModel()
    machine = host_machine(model)
    machine.set_state(state, model)
    key = (state, trigger)
    if key in HOST_ROWS:
        changed = fire(machine, "host", model, trigger)
        dest = HOST_ROWS[key]
        expected = state if dest is None else dest
        assert model.state is expected
        assert changed is (expected is not state)
    else:
        with pytest.raises(ProtocolStateError) as info:
            fire(machine, "host", model, trigger)
        assert info.value.state is state
        assert info.value.trigger == trigger
        assert model.state is state  # a refused trigger changes nothing


@pytest.mark.parametrize("state", list(SensorState))
@pytest.mark.parametrize("trigger", SENSOR_TRIGGERS)
def test_every_sensor_state_and_trigger(state: SensorState, trigger: str) -> None:
    machine = sensor_machine()
    model = SensorModel()
    machine.add_model(model)
    machine.set_state(state, model)
    key = (state, trigger)
    if key in SENSOR_ROWS:
        fire(machine, "sensor", model, trigger)
        dest = SENSOR_ROWS[key]
        assert model.state is (state if dest is None else dest)
    else:
        with pytest.raises(ProtocolStateError):
            fire(machine, "sensor", model, trigger)
        assert model.state is state


def _reachable(rows: dict[tuple[object, str], object], start: object) -> set[object]:
    seen = {start}
    frontier = [start]
    while frontier:
        state = frontier.pop()
        for (source, _), dest in rows.items():
            if source == state and dest is not None and dest not in seen:
                seen.add(dest)
                frontier.append(dest)
    return seen


def test_every_host_state_is_reachable_and_can_lose_the_port() -> None:
    assert _reachable(HOST_ROWS, HostState.IDLE) == set(HostState)
    for state in HostState:
        if state is not HostState.IDLE:  # IDLE has no port to lose
            assert (state, "disconnect") in HOST_ROWS, f"{state} cannot lose its port"


def test_every_sensor_state_is_reachable_and_can_be_lost() -> None:
    assert _reachable(SENSOR_ROWS, SensorState.ANNOUNCED) | {SensorState.ANNOUNCED} == set(
        SensorState
    )
    for state in SensorState:
        assert (state, "lose") in SENSOR_ROWS


def test_bootloader_is_absorbing() -> None:
    leaving = [
        trigger
        for (source, trigger), dest in HOST_ROWS.items()
        if source is HostState.BOOTLOADER and dest not in (None, HostState.BOOTLOADER)
    ]
    assert leaving == []


_BLOCK = re.compile(
    r"<!-- BEGIN (\w+) DIAGRAM -->\n```mermaid\n(.*?)```\n<!-- END \1 DIAGRAM -->", re.S
)


def test_checked_in_diagrams_match_the_tables() -> None:
    text = (ROOT / "specs" / "protocol.md").read_text()
    blocks = {name.lower(): body for name, body in _BLOCK.findall(text)}
    assert set(blocks) == {"host", "sensor"}, "specs/protocol.md lacks a diagram block"
    for kind, body in blocks.items():
        assert body == mermaid(kind) + "\n", (
            f"the {kind} diagram in specs/protocol.md is stale: run scripts/gen_diagrams.py"
        )
