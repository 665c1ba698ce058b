"""Where the records of an export or a plot come from: a capture or a JSON Lines file.

* A capture (``--record``, :mod:`jaiabot_sensors.capture`) is replayed by
  :class:`~jaiabot_sensors.replay.CaptureReplay`, the path
  ``jaiabot-sensors replay`` takes: the same files (its session's, oldest
  first, ``specs/capture.md`` §4.1), the run's own wall clock, and the
  readings feed a :class:`~jaiabot_sensors.record.ScienceRecorder`.
  Unlike replay, a damaged record is skipped and counted. The processing
  settings are replay's too (:meth:`CaptureReplay.processing`): the live
  run's, recorded in the capture, unless a ``--config`` with other ones was
  given (used, and noted), so one capture gives the same derived values from
  ``replay``, ``export`` and ``plot``.
* A JSON Lines file (``--json`` output or ``--output FILE.jsonl``): its
  ``reading`` objects feed the recorder the same way, with the host receive
  time they carry; a new ``session``/``epoch`` label on a reading (``run``
  in a version-1 file) restarts it where the live run restarted it
  (``specs/time.md`` §3, ``specs/json.md`` §9); in a file without
  labels, ``board_reset`` objects and a ``host_state`` leaving ``idle`` (the
  port opened) do. Lines that are not JSON objects are counted and skipped.

Both feed the one time base (:mod:`jaiabot_sensors.timebase`) the same
inputs, so a session gives the same records from its capture and from its
``--output`` file.

Either way the rest (the QC, the science settings) is the configuration
given now, so the same input and configuration always give the same
records. The instruments' firmware versions and calibration confirmations
are gathered from the readings, for the export's metadata.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from jaiabot_sensors.capture import MAGIC
from jaiabot_sensors.config import Config
from jaiabot_sensors.jsonform import JSON_VERSION
from jaiabot_sensors.products.series import SeriesBuilder
from jaiabot_sensors.record import ScienceRecord, recorder_for
from jaiabot_sensors.settings import SensorKey

__all__ = ["Instrument", "Loaded", "SourceError", "load_records"]


class SourceError(Exception):
    """The input cannot be read as a capture or a JSON Lines file."""


@dataclass(slots=True)
class Instrument:
    """What the readings said about one sensor."""

    key: str
    readings: int = 0
    firmware_version: int | None = None
    calibration_confirmation: int | None = None


@dataclass(slots=True)
class Loaded:
    """The records of an input, and what was learnt on the way.

    ``records`` takes each record into compact columns as it is made: the
    input is streamed, never held (issue 15.12).
    """

    records: SeriesBuilder = field(default_factory=SeriesBuilder)
    instruments: dict[str, Instrument] = field(default_factory=dict)
    skipped_lines: int = 0
    #: Damaged stretches of a capture skipped (each held at least one
    #: record), a truncated last record and an unreadable file counted too.
    damaged_records: int = 0
    #: JSON objects among the lines of a JSON Lines input (0: it is none).
    json_objects: int = 0
    #: Those of them that are events (an ``"event"`` key: an output of ours).
    events: int = 0
    #: Readings (``"event": "reading"``) among them.
    readings: int = 0
    problems: list[str] = field(default_factory=list)
    kind: str = ""


def _note(loaded: Loaded, key: str, version: Any, confirmation: Any) -> None:
    inst = loaded.instruments.get(key)
    if inst is None:
        inst = loaded.instruments[key] = Instrument(key)
    inst.readings += 1
    if isinstance(version, int):
        inst.firmware_version = version
    if isinstance(confirmation, int):
        inst.calibration_confirmation = confirmation


def load_records(path: Path, config: Config | None = None) -> Loaded:
    """The merged records of a capture or a JSON Lines file (module docstring).

    Raises:
        SourceError: the file cannot be opened.
    """
    cfg = config if config is not None else Config()
    try:
        with path.open("rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise SourceError(str(exc)) from None
    if head == MAGIC:
        return _from_capture(path, cfg)
    return _from_jsonl(path, cfg)


def _from_capture(path: Path, config: Config) -> Loaded:
    from jaiabot_sensors.feed import ItemFeed
    from jaiabot_sensors.processing import Processor, Reading
    from jaiabot_sensors.replay import CaptureReplay

    loaded = Loaded(kind="capture")
    # A damaged record is skipped and counted: a product is still made.
    run = CaptureReplay.open(path, resync=True)
    settings = run.processing(config.processing, given=config.source is not None)
    # The record's derived values (depth, salinity, ...) rest on the same
    # settings as the readings' (its temperature source, its latitude).
    # The same feed as a live run's: a reset or a port opening ends the held
    # records of its epoch, each reading goes to the recorder.
    feed = ItemFeed(recorder_for(replace(config, processing=settings)), run.identity())
    for item in run.items(Processor(settings)):
        for emitted, _ in feed.add(item):
            if isinstance(emitted, Reading):
                _note(
                    loaded,
                    str(emitted.key),
                    emitted.firmware_version,
                    emitted.calibration_confirmation,
                )
            elif isinstance(emitted, ScienceRecord):
                loaded.records.append(emitted)
    loaded.records.extend(
        record for record, _ in feed.finish() if isinstance(record, ScienceRecord)
    )
    loaded.problems += run.notes + run.problems + run.processing_problems()
    loaded.damaged_records = run.damaged
    return loaded


def _lines(path: Path) -> Iterator[str]:
    try:
        with path.open(encoding="utf-8", errors="replace") as f:
            yield from f
    except OSError as exc:
        raise SourceError(str(exc)) from None


def _number(v: Any) -> Any:
    """A JSON value as the recorder takes it: a number beyond a float (a
    400-digit integer) is no value (None), not an OverflowError."""
    if isinstance(v, int) and not isinstance(v, bool):
        try:
            float(v)
        except OverflowError:
            return None
    return v


def _from_jsonl(path: Path, config: Config) -> Loaded:
    loaded = Loaded(kind="jsonl")
    recorder = recorder_for(config)
    label: tuple[Any, Any] | None = None  # the (session, epoch) of the readings so far
    label_reboots: Any = None  # and the run's count of board resets then
    for line in _lines(path):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except ValueError:
            loaded.skipped_lines += 1
            continue
        if not isinstance(obj, dict):
            loaded.skipped_lines += 1
            continue
        loaded.json_objects += 1
        version = obj.get("v")
        if isinstance(version, int) and version > JSON_VERSION:
            # A later form may mean something else by the same key (specs/json.md §1).
            loaded.skipped_lines += 1
            continue
        event = obj.get("event")
        if isinstance(event, str):
            loaded.events += 1
        if event == "board_reset" or (event == "host_state" and obj.get("old") == "idle"):
            loaded.records.extend(recorder.reset(rebooted=event == "board_reset"))
            continue
        if event != "reading":
            continue
        if "epoch" in obj:
            # Version 1 named the program's run "run" (8 hex digits), 2 "session".
            here = (obj.get("session", obj.get("run")), obj["epoch"])
            reboots = obj.get("reboots")
            if label is not None and here[0] != label[0]:
                # Another run appended to the file: it began with nothing known,
                # as its live run and its capture did (no datum carried over).
                loaded.records.extend(recorder.finish())
                recorder = recorder_for(config)
            elif label is not None and here != label:
                # A board reset began this epoch if the run's count of them rose.
                rebooted = (
                    isinstance(reboots, int)
                    and isinstance(label_reboots, int)
                    and reboots > label_reboots
                )
                loaded.records.extend(recorder.reset(rebooted=rebooted))
            label, label_reboots = here, reboots
        try:
            key = SensorKey.parse(f"{obj['sensor']}/{obj['instance']}")
            tick = obj["mcu_time_ms"]
            if not isinstance(tick, int) or isinstance(tick, bool) or not 0 <= tick < 1 << 32:
                raise ValueError("mcu_time_ms: not a 32-bit tick")
            host = obj.get("host_time")
            host_time = float(host) if isinstance(host, int | float) else math.nan
            values = obj.get("values") or {}
            if not isinstance(values, dict):
                raise TypeError("values")
            values = {name: _number(v) for name, v in values.items()}
        except (KeyError, TypeError, ValueError, OverflowError):
            loaded.skipped_lines += 1
            continue
        loaded.readings += 1
        _note(loaded, str(key), obj.get("firmware_version"), obj.get("calibration_confirmation"))
        loaded.records.extend(recorder.add(key, tick, host_time, values))
    loaded.records.extend(recorder.finish())
    return loaded
