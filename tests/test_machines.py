"""The two state tables: every (state, trigger) pair, reachability, the diagrams."""

from __future__ import annotations

import enum
import itertools
import logging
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


#: The facts the sensor table's conditions read (SensorModel's attributes).
FACTS = ("init_failed", "cfg_owed")


def _names(value: object) -> tuple[str, ...]:
    if value is None:
        return ()
    return (value,) if isinstance(value, str) else tuple(value)  # type: ignore[arg-type]


def _rows(
    table: list[dict[str, object]],
) -> dict[tuple[object, str], list[tuple[tuple[str, ...], tuple[str, ...], object]]]:
    """(source, trigger) -> [(conditions, unless, dest)], in the table's order (None = internal)."""
    rows: dict[tuple[object, str], list[tuple[tuple[str, ...], tuple[str, ...], object]]] = {}
    for row in table:
        sources = row["source"] if isinstance(row["source"], list) else [row["source"]]
        conditions, unless = _names(row.get("conditions")), _names(row.get("unless"))
        assert set(conditions) | set(unless) <= set(FACTS), f"unknown fact in {row}"
        for source in sources:
            key = (source, str(row["trigger"]))
            earlier = rows.setdefault(key, [])
            # A row after an unconditional one for the same pair could never fire.
            assert all(c or u for c, u, _ in earlier), f"unreachable row for {key}"
            earlier.append((conditions, unless, row["dest"]))
    return rows


def _outcome(
    rows: list[tuple[tuple[str, ...], tuple[str, ...], object]], facts: dict[str, bool]
) -> object:
    """The dest of the first row whose conditions hold, as transitions tries them."""
    for conditions, unless, dest in rows:
        if all(facts[c] for c in conditions) and not any(facts[u] for u in unless):
            return dest
    raise AssertionError(f"no row holds for {facts}: the pair has no outcome")


def _dests(
    rows: dict[tuple[object, str], list[tuple[tuple[str, ...], tuple[str, ...], object]]],
) -> dict[tuple[object, str], set[object]]:
    return {key: {dest for _, _, dest in options} for key, options in rows.items()}


HOST_ROWS = _rows(HOST_TRANSITIONS)
SENSOR_ROWS = _rows(SENSOR_TRANSITIONS)
HOST_TRIGGERS = sorted({str(r["trigger"]) for r in HOST_TRANSITIONS})
SENSOR_TRIGGERS = sorted({str(r["trigger"]) for r in SENSOR_TRANSITIONS})
FACT_VALUES = [
    dict(zip(FACTS, values, strict=True))
    for values in itertools.product((False, True), repeat=len(FACTS))
]


def test_the_host_table_has_no_conditions() -> None:
    assert all(c == u == () for options in HOST_ROWS.values() for c, u, _ in options)


@pytest.mark.parametrize("state", list(HostState))
@pytest.mark.parametrize("trigger", HOST_TRIGGERS)
def test_every_host_state_and_trigger(state: HostState, trigger: str) -> None:
    model = HostModel()
    machine = host_machine(model)
    machine.set_state(state, model)
    key = (state, trigger)
    if key in HOST_ROWS:
        changed = fire(machine, "host", model, trigger)
        dest = _outcome(HOST_ROWS[key], {})
        expected = state if dest is None else dest
        assert model.state is expected
        assert changed is (expected is not state)
    else:
        with pytest.raises(ProtocolStateError) as info:
            fire(machine, "host", model, trigger)
        assert info.value.state is state
        assert info.value.trigger == trigger
        assert info.value.machine == "host"
        assert str(info.value) == f"host: {trigger!r} is not allowed in state {state}"
        assert model.state is state  # a refused trigger changes nothing


@pytest.mark.parametrize(
    "facts", FACT_VALUES, ids=lambda f: ",".join(k for k, v in f.items() if v) or "none"
)
@pytest.mark.parametrize("state", list(SensorState))
@pytest.mark.parametrize("trigger", SENSOR_TRIGGERS)
def test_every_sensor_state_and_trigger(
    state: SensorState, trigger: str, facts: dict[str, bool]
) -> None:
    machine = sensor_machine()
    model = SensorModel()
    for name, value in facts.items():
        setattr(model, name, value)
    machine.add_model(model)
    machine.set_state(state, model)
    key = (state, trigger)
    if key in SENSOR_ROWS:
        changed = fire(machine, "sensor", model, trigger)
        dest = _outcome(SENSOR_ROWS[key], facts)
        expected = state if dest is None else dest
        assert model.state is expected
        assert changed is (expected is not state)
    else:
        with pytest.raises(ProtocolStateError):
            fire(machine, "sensor", model, trigger)
        assert model.state is state


def test_a_sample_counts_only_once_our_cfg_left_and_the_board_reports_no_failure() -> None:
    # The two conditions of the table, read as the protocol states them.
    for state in (
        SensorState.CONFIGURING,
        SensorState.STALE,
        SensorState.FAILED,
        SensorState.SILENT,
    ):
        rows = SENSOR_ROWS[(state, "sample")]
        assert _outcome(rows, {"init_failed": False, "cfg_owed": False}) is SensorState.STREAMING
        assert _outcome(rows, {"init_failed": True, "cfg_owed": False}) is None
        assert _outcome(rows, {"init_failed": False, "cfg_owed": True}) is None
    rows = SENSOR_ROWS[(SensorState.FAILED, "reconfigure")]
    assert _outcome(rows, {"init_failed": True, "cfg_owed": False}) is None
    assert _outcome(rows, {"init_failed": False, "cfg_owed": False}) is SensorState.CONFIGURING


def _reachable(rows: dict[tuple[object, str], set[object]], start: object) -> set[object]:
    seen = {start}
    frontier = [start]
    while frontier:
        state = frontier.pop()
        for (source, _), dests in rows.items():
            for dest in dests:
                if source == state and dest is not None and dest not in seen:
                    seen.add(dest)
                    frontier.append(dest)
    return seen


def test_every_host_state_is_reachable_and_can_lose_the_port() -> None:
    assert _reachable(_dests(HOST_ROWS), HostState.IDLE) == set(HostState)
    for state in HostState:
        if state is not HostState.IDLE:  # IDLE has no port to lose
            assert (state, "disconnect") in HOST_ROWS, f"{state} cannot lose its port"


def test_every_sensor_state_is_reachable_and_can_be_lost() -> None:
    assert _reachable(_dests(SENSOR_ROWS), SensorState.ANNOUNCED) | {SensorState.ANNOUNCED} == set(
        SensorState
    )
    for state in SensorState:
        assert (state, "lose") in SENSOR_ROWS


def test_bootloader_is_absorbing() -> None:
    leaving = [
        trigger
        for (source, trigger), dests in _dests(HOST_ROWS).items()
        if source is HostState.BOOTLOADER and dests - {None, HostState.BOOTLOADER}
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


class _T(enum.Enum):
    A = "a"
    B = "b"


class _Toy:
    state: _T
    c = False

    def __init__(self) -> None:
        self.calls = 0

    def count(self) -> None:
        self.calls += 1


def _toy(rows: list[dict[str, object]]) -> tuple[object, _Toy]:
    from transitions import Machine

    model = _Toy()
    machine = Machine(model=model, states=_T, transitions=rows, initial=_T.A)
    return machine, model


def test_an_internal_row_with_a_condition_is_run_by_the_machine() -> None:
    # fire() answers "changes nothing" from the table only for an internal row
    # without conditions; a conditional one may fall through to the next row.
    machine, model = _toy(
        [
            {"trigger": "t", "source": _T.A, "dest": None, "conditions": "c"},
            {"trigger": "t", "source": _T.A, "dest": _T.B},
        ]
    )
    assert fire(machine, "toy", model, "t") is True  # type: ignore[arg-type]
    assert model.state is _T.B


def test_an_internal_row_with_callbacks_is_run_by_the_machine() -> None:
    for when in ("prepare", "before", "after"):
        machine, model = _toy([{"trigger": "t", "source": _T.A, "dest": None, when: "count"}])
        assert fire(machine, "toy", model, "t") is False  # type: ignore[arg-type]
        assert model.calls == 1, when


def test_a_row_that_changes_nothing_is_answered_without_running_the_machine(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # A sample of a streaming sensor is the commonest trigger (one per frame):
    # the table says it changes nothing, so transitions (~14 µs) is not run.
    machine = sensor_machine()
    model = SensorModel()
    machine.add_model(model)
    machine.set_state(SensorState.STREAMING, model)

    def refuse(*_args: object, **_kwargs: object) -> bool:
        raise AssertionError("the machine ran")

    monkeypatch.setattr(machine.events["sample"], "trigger", refuse)
    assert fire(machine, "sensor", model, "sample") is False
    assert model.state is SensorState.STREAMING
    # A row that does change the state still runs it.
    machine.set_state(SensorState.CONFIGURING, model)
    model.cfg_owed = False
    with pytest.raises(AssertionError, match="the machine ran"):
        fire(machine, "sensor", model, "sample")


def test_a_refused_trigger_names_the_sensor_it_was_fired_on() -> None:
    # The engine passes the sensor's key (made a string only for the error).
    from jaiabot_sensors.messages import Sensor
    from jaiabot_sensors.settings import SensorKey

    machine = sensor_machine()
    model = SensorModel()
    machine.add_model(model)
    machine.set_state(SensorState.LOST, model)
    key = SensorKey(Sensor.Value("TSYS01__SENSOR"))
    with pytest.raises(ProtocolStateError) as info:
        fire(machine, key, model, "stale")  # only a streaming sensor goes stale
    assert info.value.machine == "TSYS01__SENSOR/1"


def test_the_machines_have_the_tables_triggers_and_no_others() -> None:
    # auto_transitions=False (specs/libraries.md §0): no to_<STATE> triggers that would
    # let a caller jump to any state past the table.
    host = host_machine(HostModel())
    assert set(host.events) == {row["trigger"] for row in HOST_TRANSITIONS}
    sensor = sensor_machine()
    assert set(sensor.events) == {row["trigger"] for row in SENSOR_TRANSITIONS}


def test_mermaid_refuses_an_unknown_kind() -> None:
    with pytest.raises(ValueError, match="kind must be 'host' or 'sensor', got 'engine'"):
        mermaid("engine")


def test_binding_a_model_logs_nothing_and_binds_its_trigger(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # transitions warns (and binds nothing) for a convenience name the model
    # already has: a record field named like a trigger would be that.
    from jaiabot_sensors.engine.sensor_record import SensorRecord
    from jaiabot_sensors.events import SensorInfo
    from jaiabot_sensors.settings import SensorKey, SensorSettings

    key = SensorKey(4)
    record = SensorRecord(key, SensorSettings(), SensorInfo(key, None, False, None))
    host = HostModel()
    with caplog.at_level("DEBUG", logger="transitions"):
        sensor_machine().add_model(record)
        host_machine(host)
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []
    assert record.trigger("send_cfg") is True
    assert record.state is SensorState.CONFIGURING
    assert host.trigger("connect") is True
    assert host.state is HostState.DISCOVERY


def test_only_an_unconditional_internal_first_row_is_taken_as_changing_nothing() -> None:
    # The table the shortcut is built from (machines._inert), tested on its
    # own: the two real tables have no conditional internal first row, so
    # only this shows that a condition (or an unless) keeps a pair out.
    from jaiabot_sensors.machines import _inert

    plain = {"trigger": "t", "source": _T.A, "dest": None}
    assert _inert([plain]) == {(_T.A, "t")}
    for guard in ("conditions", "unless"):
        assert _inert([{**plain, guard: "c"}, {**plain, "dest": _T.B}]) == set(), guard
    # The first row of a pair decides: an internal row after a moving one is not inert.
    assert _inert([{**plain, "dest": _T.B}, plain]) == set()
    assert _inert([{**plain, "source": [_T.A, _T.B]}]) == {(_T.A, "t"), (_T.B, "t")}


def test_a_table_row_with_callbacks_is_refused() -> None:
    from jaiabot_sensors.machines import _inert

    for when in ("prepare", "before", "after"):
        with pytest.raises(ValueError, match="may only say"):
            _inert([{"trigger": "t", "source": _T.A, "dest": None, when: "count"}])
