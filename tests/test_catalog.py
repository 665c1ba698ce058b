"""The sensor catalog: one definition per sensor type, read by everything else.

Three kinds of evidence: the source spells no payload field name and no
``Sensor`` enum number outside ``catalog.py`` (read with ``ast``); a payload
field the catalog does not claim is an unknown field, never another sensor's
sample; and a new type is one catalog entry plus one driver module, seen
discovered, configured, streamed and processed through the simulator.
"""

from __future__ import annotations

import ast
import queue
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import toy_sensor

from jaiabot_sensors import catalog
from jaiabot_sensors.catalog import QUANTITIES, SensorKey
from jaiabot_sensors.engine import Engine
from jaiabot_sensors.events import (
    HostState,
    Sample,
    SensorAnnounced,
    SensorState,
    UnknownSensor,
)
from jaiabot_sensors.messages import Sensor, SensorData
from jaiabot_sensors.processing import (
    DEFAULT_TEMPERATURE_SOURCES,
    DRIVERS,
    ProcessingSettings,
    Processor,
)
from jaiabot_sensors.qc.config import DEFAULTS
from jaiabot_sensors.runtime import SensorLink
from jaiabot_sensors.settings import EngineSettings
from jaiabot_sensors.sim import PtyBoard, SimConfig, SimulatedBoard
from jaiabot_sensors.sim.pair import LinkPair
from jaiabot_sensors.wire import encode_sensor_data

SRC = Path(__file__).resolve().parent.parent / "src" / "jaiabot_sensors"

# ----------------------------------------------------------------- one definition


def _sources() -> Iterator[tuple[Path, ast.Module]]:
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC)
        if rel.parts[0] == "_proto" or rel == Path("catalog.py"):
            continue
        yield path, ast.parse(path.read_text(encoding="utf-8"))


def _docstrings(tree: ast.Module) -> set[int]:
    """The ids of the docstring constants of a module (prose may name a field)."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                found.add(id(body[0].value))
    return found


def test_no_module_but_the_catalog_spells_a_payload_field() -> None:
    # A payload field as a string, or read as an attribute (`data.oem_ec`):
    # every such use goes through a catalog entry's `payload`.
    fields = catalog.PAYLOAD_FIELDS
    assert fields == {t.payload for t in catalog.types() if t.payload is not None}
    hits = []
    for path, tree in _sources():
        prose = _docstrings(tree)
        for node in ast.walk(tree):
            spelled = (
                isinstance(node, ast.Constant)
                and isinstance(node.value, str)
                and node.value in fields
                and id(node) not in prose
            ) or (isinstance(node, ast.Attribute) and node.attr in fields)
            if spelled:
                hits.append(f"{path.relative_to(SRC)}:{getattr(node, 'lineno', '?')}")
    assert hits == []


def test_no_module_spells_a_sensor_enum_number() -> None:
    # `SensorKey(3)`, `key.sensor == 6`, `_EC = 2`: the numbers are the proto's,
    # and the catalog's entries carry them.
    numbers = set(Sensor.values())
    names = {t.name.split("__")[-1] for t in catalog.types()} | {"EC", "PH", "DO", "C_FLUOR"}

    def number(node: ast.expr) -> bool:
        return isinstance(node, ast.Constant) and type(node.value) is int and node.value in numbers

    hits = []
    for path, tree in _sources():
        for node in ast.walk(tree):
            bad = False
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "SensorKey":
                bad = bool(node.args) and number(node.args[0])
            elif isinstance(node, ast.Compare):
                sides = [node.left, *node.comparators]
                bad = any(getattr(s, "attr", None) == "sensor" for s in sides) and any(
                    number(s) for s in sides
                )
            elif isinstance(node, ast.Assign) and number(node.value):
                targets = [t.id for t in node.targets if isinstance(t, ast.Name)]
                bad = any(t.strip("_") in names for t in targets)
            if bad:
                hits.append(f"{path.relative_to(SRC)}:{getattr(node, 'lineno', '?')}")
    assert hits == []


def test_every_entry_is_a_whole_type() -> None:
    for entry in catalog.types():
        assert Sensor.Name(entry.sensor) == entry.name
        if entry.payload is None:
            continue
        oneof = SensorData.DESCRIPTOR.fields_by_name[entry.payload].containing_oneof
        assert oneof is not None
        assert oneof.name == "data"
        driver = DRIVERS[entry.sensor]
        assert driver.sensor_type is entry
        cls = driver.reading_type
        assert [f.name for f in entry.fields] == list(cls.value_names())
        payload = SensorData.DESCRIPTOR.fields_by_name[entry.payload].message_type
        assert payload is not None
        for _, wire in entry.wire_fields:
            assert wire in payload.fields_by_name
        for name, _ in entry.qc:
            assert name in cls.CHECKED


def test_one_range_per_quantity_for_the_drivers_and_the_qc() -> None:
    # The QC's fail span of a variable is the range of the same quantity the
    # drivers flag out_of_range by (TSYS01 temperature: -5..50 both).
    tsys01 = DRIVERS[catalog.TSYS01.sensor].reading_type
    assert tsys01.RANGES["temperature"] == QUANTITIES["temperature"].range == (-5.0, 50.0)
    for variable, qc in DEFAULTS.items():
        quantity = "fluorescence_voltage" if variable == "fluorescence" else variable
        assert qc.gross_range_test is not None
        assert qc.gross_range_test.fail_span == QUANTITIES[quantity].range
    # What each driver really checks (build's rows, default settings) is its
    # fields' quantities' ranges, scaled where the unit differs.
    settings = ProcessingSettings()
    for entry in catalog.types():
        driver = DRIVERS.get(entry.sensor)
        if driver is None:
            continue
        rows = {
            name: (lo, hi) for name, lo, hi in settings.checks(driver.reading_type, entry.sensor)
        }
        for f in entry.fields:
            span = QUANTITIES[f.quantity].range if f.quantity is not None else None
            if f.checked and span is not None:
                assert rows[f.name] == span, (entry.name, f.name)


def test_the_firmware_timing_facts() -> None:
    # HAL_Delay(n) waits n + 1 ms: the Bar30's two conversions 42 ms, the TSYS01's 11 (§4.11, §4.3).
    assert catalog.BAR30.tick_latency == pytest.approx(0.042)
    assert catalog.TSYS01.tick_latency == pytest.approx(0.011)
    assert pytest.approx(0.042) == DRIVERS[catalog.BAR30.sensor].reading_type.TICK_LATENCY


def test_registration_is_checked_and_undone() -> None:
    with pytest.raises(ValueError, match="registered already"):
        catalog.register(catalog.OEM_EC)
    with pytest.raises(ValueError, match="no SensorData payload field"):
        catalog.SensorType("TSYS01__SENSOR", "no_such_field")
    before = catalog.types()
    with catalog.registered(toy_sensor.TOY, replacing=catalog.TSYS01):
        assert catalog.by_field("tsys01") is toy_sensor.TOY
    assert catalog.types() == before
    assert catalog.by_field("tsys01") is catalog.TSYS01


# ----------------------------------------------------------------- unknown fields


def test_a_payload_field_no_entry_claims_is_counted_never_a_c_fluor() -> None:
    engine = Engine()
    engine.connection_made(0.0)
    frame = encode_sensor_data(SensorData(time=5, tsys01={"temperature": 12.0}))
    with catalog.withdrawn(catalog.TSYS01):
        events = engine.receive_data(frame, 0.1)
        health = engine.health(0.1)
    assert not any(isinstance(e, Sample) for e in events)
    assert [e for e in events if isinstance(e, UnknownSensor)]
    assert health.uncatalogued_payloads == {"tsys01": 1}
    assert health.unknown_sensors == 1
    # ... and in the health line every output prints (specs/json.md §6).
    assert health.to_json()["uncatalogued_payloads"] == {"tsys01": 1}
    assert engine.sensor_keys == ()
    # With its entry back, the same frame is a TSYS01 sample (unannounced).
    samples = [e for e in engine.receive_data(frame, 0.2) if isinstance(e, Sample)]
    assert [s.key for s in samples] == [catalog.TSYS01.key()]


# ----------------------------------------------------------------- a new type


def test_a_new_type_is_one_catalog_entry_and_one_driver_module() -> None:
    """A toy type, registered for this test only, goes through the whole link.

    The wire is the one thing a test cannot add: ``Sensor`` is a closed proto2
    enum (an unknown value in a ``Metadata`` is dropped into its unknown
    fields, so the engine would see an announcement without a sensor) and
    ``SensorData.data`` a fixed oneof, both generated from the ``.proto``. A
    new type's first step is its message in ``proto/`` and a regenerated
    ``_proto``; compiling a second schema into the test would prove a copy of
    the engine's decoder, not the engine. So the toy borrows an existing slot
    honestly: it takes the TSYS01's enum value and payload field, with the
    real entry withdrawn while it is registered, and everything else is its
    own: its fields and units (``water_temperature``, ``kelvin``), its
    conversion delay, its QC pairs, its driver (``tests/toy_sensor.py``) and
    its simulator value model. Nothing outside the catalog entry and that
    module is edited or patched: the simulator builds its P3 array, the
    engine discovers and configures, the processor finds the driver, and the
    reading QC its variables, all from the catalog.
    """
    key = SensorKey(catalog.TSYS01.sensor)
    with catalog.registered(toy_sensor.TOY, replacing=catalog.TSYS01):
        board = SimulatedBoard(SimConfig(profile="p3", seed=3))
        pair = LinkPair(Engine(EngineSettings()), board)
        # The default temperature precedence names the TSYS01's key, whose slot
        # the toy holds and which carries no `temperature`: the settings check
        # that against the catalog, so the EC's sources are the others here.
        sources = tuple(k for k in DEFAULT_TEMPERATURE_SOURCES if k != key)
        processor = Processor(ProcessingSettings(temperature_sources=sources))
        pair.connect()
        pair.run_until(lambda p: p.engine.host_state is HostState.STREAMING, timeout=30)
        pair.run(3.0)
        readings = [
            processor.process(e, e.now)
            for e in pair.events
            if isinstance(e, Sample) and e.key == key
        ]
        announced = [e for e in pair.events if isinstance(e, SensorAnnounced)]
        state = pair.engine.sensor_state(key)

    # Discovered and configured (the board processed a cfg for it).
    assert key in {e.info.key for e in announced}
    assert any(r.cfg.sensor == key.sensor for r in board.requests if r.HasField("cfg"))
    assert state is SensorState.STREAMING
    # Streamed and processed by the toy's driver, with the toy's model's values.
    assert len(readings) >= 20
    for r in readings:
        assert isinstance(r, toy_sensor.ToyReading)
        assert r.water_temperature is not None
        assert 0.0 <= r.water_temperature - toy_sensor.TOY_CONSTANT < 1.0
        assert r.kelvin == pytest.approx(r.water_temperature + 273.15)
        assert not r.flags
        assert r.qc is not None
        assert "water_temperature" in r.qc
        assert pytest.approx(0.004) == r.TICK_LATENCY
        assert r.to_json()["units"] == {"water_temperature": "°C"}
    # Undone: the real TSYS01 is back, with its own driver.
    assert DRIVERS[key.sensor].sensor_type is catalog.TSYS01


@pytest.mark.pty
def test_a_new_type_over_a_pty(tmp_path: Path) -> None:
    """The same toy through a real pseudo-terminal: the runtime's reader thread,
    the engine, the processor and the board on the other end of the line."""
    key = SensorKey(catalog.TSYS01.sensor)
    fitted = (catalog.OEM_EC.key(), key)
    with catalog.registered(toy_sensor.TOY, replacing=catalog.TSYS01):
        sources = tuple(k for k in DEFAULT_TEMPERATURE_SOURCES if k != key)
        processor = Processor(ProcessingSettings(temperature_sources=sources))
        board = SimulatedBoard(SimConfig(profile="p3", sensors=fitted), now=time.monotonic())
        with (
            PtyBoard(board, symlink=tmp_path / "bio-payload") as pty,
            SensorLink(str(pty.symlink), processor=processor) as link,
        ):
            readings: list[toy_sensor.ToyReading] = []
            end = time.monotonic() + 20
            while len(readings) < 10 and time.monotonic() < end:
                try:
                    item = link.get(timeout=0.2)
                except queue.Empty:
                    continue
                if isinstance(item, toy_sensor.ToyReading):
                    readings.append(item)
            state = link.health().engine
    assert len(readings) >= 10
    assert all(r.kelvin == pytest.approx((r.water_temperature or 0) + 273.15) for r in readings)
    assert {s.key: s.state for s in state.sensors}[key] is SensorState.STREAMING


def test_every_qc_variable_of_the_catalog_has_thresholds() -> None:
    for entry in catalog.types():
        for name, variable in entry.qc:
            assert variable in DEFAULTS, f"{entry.name}.{name}: {variable}"


def test_an_entry_naming_a_qc_variable_without_thresholds_is_refused_before_any_sample() -> None:
    from dataclasses import replace

    from jaiabot_sensors.qc.reading_qc import ReadingQc

    bad = replace(toy_sensor.TOY, qc=(("water_temperature", "turbidity"),))
    with (
        catalog.registered(bad, replacing=catalog.TSYS01),
        pytest.raises(ValueError, match="turbidity"),
    ):
        ReadingQc()
