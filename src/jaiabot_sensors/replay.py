"""Replay a capture through a fresh engine: the same inputs at the same times.

The engine is sans-I/O and reads no clock, so given the inputs
a live run gave it, with the same float ``now`` values, it gives the same
events. A capture (:mod:`jaiabot_sensors.capture`) holds exactly those
inputs; :class:`Replayer` feeds them back::

    open   -> engine.connection_made(now)
    rx     -> engine.receive_data(data, now)
    tick   -> engine.tick(now)
    close  -> engine.connection_lost(now[, reason=data]) (data: a close by the host)
    call   -> engine.<command>(*args)     (request_metadata, calibrate, ...)
    engine -> the settings, epoch offset and frame bound to build the engine with

and checks every ``tx`` record against what the engine hands out after the
input before it (``data_to_send()``): a live run and its replay that do not
send the same bytes have diverged, which a capture from a faithful runtime
never shows. Divergences are collected (or raised, ``strict=True``).

What replay cannot know: the engine's state before the first record. A file
that starts with a ``resume`` marker (a rotated file whose predecessors are
gone) is replayed from a fresh engine connected at the marker; its events
then only approximate the live ones, and nothing is compared
(:attr:`ReplaySummary.partial`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from jaiabot_sensors._log import get_logger
from jaiabot_sensors.capture import (
    CaptureError,
    CaptureMeta,
    EngineConfig,
    Record,
    RecordKind,
    decode_call,
    decode_engine_config,
    decode_processing,
    read_capture,
    session_files,
)
from jaiabot_sensors.engine import CommandRefused, Engine
from jaiabot_sensors.events import Event, HostState, Sample, restarts_ticks
from jaiabot_sensors.fleet.identity import Session, is_session_id
from jaiabot_sensors.jsonform import JSON_VERSION
from jaiabot_sensors.machines import ProtocolStateError
from jaiabot_sensors.messages import SensorRequest
from jaiabot_sensors.settings import EngineSettings
from jaiabot_sensors.wire import (
    DEFAULT_MAX_FRAME_SIZE,
    Frame,
    FrameDecoder,
    MessageError,
    decode_request,
)

if TYPE_CHECKING:
    from jaiabot_sensors.processing import ProcessingSettings, Processor
    from jaiabot_sensors.runtime import Item

_log = get_logger("jaiabot_sensors.replay")

__all__ = [
    "CaptureReplay",
    "Divergence",
    "ReplayDivergence",
    "ReplaySummary",
    "Replayer",
    "replay",
]


@dataclass(frozen=True, slots=True)
class Divergence:
    """A point where the replayed engine did not do what the capture shows.

    ``index`` is the 0-based position of the record in the replayed stream,
    ``expected`` what the capture holds there (bytes sent), ``actual`` what
    the engine gave (bytes it would send).
    """

    index: int
    now: float
    reason: str
    expected: bytes = b""
    actual: bytes = b""

    def __str__(self) -> str:
        text = f"record {self.index} (now={self.now!r}): {self.reason}"
        if self.expected or self.actual:
            text += f"; capture {self.expected.hex(' ')!r}, engine {self.actual.hex(' ')!r}"
        return text


class ReplayDivergence(Exception):
    """Raised at the first divergence when replaying with ``strict=True``."""

    def __init__(self, divergence: Divergence) -> None:
        super().__init__(str(divergence))
        self.divergence = divergence


@dataclass(frozen=True, slots=True)
class ReplaySummary:
    """What a replay found, from :meth:`Replayer.finish`."""

    records: int
    events: int
    #: ``tx`` records checked against the engine's output.
    tx_checked: int
    #: True when ``tx`` bytes were compared exactly: the epoch offset was known
    #: (an ``engine`` record, or given). Otherwise requests were compared with
    #: their ``time`` field cleared (it is the epoch offset plus ``now``).
    tx_exact: bool
    #: The replay started mid-session (a ``resume`` marker first): events
    #: approximate, nothing compared.
    partial: bool
    divergences: tuple[Divergence, ...]
    #: Engine output at the end of the capture that no ``tx`` record matched
    #: (the capture ended, e.g. in a crash, before it was recorded).
    unsent: bytes

    @property
    def ok(self) -> bool:
        return not self.divergences


class Replayer:
    """Feeds capture records to a fresh :class:`Engine`; see the module docstring.

    Args:
        settings: the engine settings; None takes those of the capture's
            ``engine`` record, or the defaults when it has none.
        epoch_offset: overrides the capture's; None takes the capture's, or
            leaves it unknown (``tx`` compared without the request time).
        max_frame_size: overrides the capture's frame decoder bound.
        strict: raise :class:`ReplayDivergence` at the first divergence
            instead of collecting it.
    """

    def __init__(
        self,
        settings: EngineSettings | None = None,
        *,
        epoch_offset: float | None = None,
        max_frame_size: int | None = None,
        strict: bool = False,
    ) -> None:
        self._settings = settings
        self._epoch_offset = epoch_offset
        self._max_frame_size = max_frame_size
        self.strict = strict
        self._config: EngineConfig | None = None
        self._engine: Engine | None = None
        self._fed = False
        self._compare = True
        self._exact = epoch_offset is not None
        self._pending: tuple[bytes, int] | None = None
        self._records = 0
        self._events = 0
        self._tx_checked = 0
        self._partial = False
        self._divergences: list[Divergence] = []

    @property
    def engine(self) -> Engine | None:
        """The engine being fed (None before the first input record)."""
        return self._engine

    @property
    def divergences(self) -> list[Divergence]:
        return list(self._divergences)

    def feed(self, record: Record) -> list[Event]:
        """Replay one record; the events the engine gave for it.

        Raises:
            ReplayDivergence: in strict mode, at the first divergence.
        """
        index = self._records
        self._records += 1
        kind = record.kind
        if kind is RecordKind.ENGINE:
            self._engine_record(index, record)
            return []
        if kind is RecordKind.TX:
            self._match_tx(index, record)
            return []
        if kind is RecordKind.CALL:
            self._call(index, record)
            return []
        if kind is RecordKind.RESUME:
            self._resume(index, record)
            return []
        self._check_unsent(record)
        engine = self._ensure_engine()
        now = record.now
        try:
            if kind is RecordKind.OPEN:
                events = engine.connection_made(now)
            elif kind is RecordKind.RX:
                events = engine.receive_data(record.data, now)
            elif kind is RecordKind.TICK:
                events = engine.tick(now)
            elif record.data:  # the host closed the port: its reason
                events = engine.connection_lost(now, reason=record.data.decode("utf-8", "replace"))
            else:
                events = engine.connection_lost(now)
        except ProtocolStateError as exc:
            # A runtime never makes these calls out of order; this capture's did.
            self._diverge(index, now, f"the engine refused {kind.value}: {exc}")
            return []
        out = engine.data_to_send()
        if out:
            self._pending = (out, index)
        self._events += len(events)
        return events

    def finish(self) -> ReplaySummary:
        """The summary of everything fed so far."""
        pending = self._pending[0] if self._pending is not None else b""
        return ReplaySummary(
            records=self._records,
            events=self._events,
            tx_checked=self._tx_checked,
            tx_exact=self._exact,
            partial=self._partial,
            divergences=tuple(self._divergences),
            unsent=pending,
        )

    # ------------------------------------------------------------------ internals

    def _ensure_engine(self) -> Engine:
        if self._engine is None:
            config = self._config
            settings = self._settings
            if settings is None:
                settings = config.settings if config is not None else EngineSettings()
            offset = self._epoch_offset
            if offset is None:
                offset = config.epoch_offset if config is not None else 0.0
            bound = self._max_frame_size
            if bound is None:
                bound = config.max_frame_size if config is not None else DEFAULT_MAX_FRAME_SIZE
            self._engine = Engine(settings, epoch_offset=offset, max_frame_size=bound)
        self._fed = True
        return self._engine

    def _engine_record(self, index: int, record: Record) -> None:
        try:
            config = decode_engine_config(record.data)
        except ValueError as exc:
            self._diverge(index, record.now, str(exc))
            return
        if config == self._config:
            return  # repeated at the start of a rotated file
        if self._engine is not None and self._fed:
            # Another session in the same stream (files of two runs, in order).
            self._check_unsent(record)
            self._engine = None
            self._fed = False
            self._compare = True
        self._config = config
        self._exact = True  # the capture knows its epoch offset

    def _check_unsent(self, record: Record) -> None:
        if self._pending is None:
            return
        out, at = self._pending
        self._pending = None
        if record.kind is RecordKind.CLOSE:
            return  # the write failed and the port closed: the runtime records no tx
        if self._compare:
            self._diverge(
                at,
                record.now,
                "the engine gave bytes to send that the capture does not show sent",
                actual=out,
            )

    def _match_tx(self, index: int, record: Record) -> None:
        pending = self._pending
        self._pending = None
        if not self._compare:
            # Mid-session: the board answers what the live engine sent, not
            # what this one would have; tell it, or every answer to a
            # metadata request it did not make reads as a reset.
            if self._engine is not None:
                for req in _decoded_requests(record.data):
                    self._engine.note_request(req, record.now)
            return
        if pending is None:
            self._diverge(
                index,
                record.now,
                "the capture shows bytes sent that the engine did not give",
                expected=record.data,
            )
            return
        out, _ = pending
        self._tx_checked += 1
        same = out == record.data if self._exact else _same_requests(out, record.data)
        if not same:
            self._diverge(
                index, record.now, "the bytes sent differ", expected=record.data, actual=out
            )

    def _call(self, index: int, record: Record) -> None:
        try:
            method, args = decode_call(record.data)
        except ValueError as exc:
            self._diverge(index, record.now, str(exc))
            return
        engine = self._ensure_engine()
        try:
            getattr(engine, method)(*args)
        except (CommandRefused, ProtocolStateError, TypeError) as exc:
            if self._compare:
                self._diverge(
                    index, record.now, f"{method}{args!r} was accepted live, refused here: {exc}"
                )

    def _resume(self, index: int, record: Record) -> None:
        connected = record.data[:1] == b"\x01"
        if self._engine is None or not self._fed:
            # The file starts mid-session: what the engine knew is not here.
            self._partial = True
            self._compare = False
            engine = self._ensure_engine()
            if connected:
                engine.connection_made(record.now)
                engine.data_to_send()
            return
        replaying = self._engine.host_state is not HostState.IDLE
        if replaying != connected and self._compare:
            self._diverge(
                index,
                record.now,
                f"the capture says the port was {'open' if connected else 'closed'} here, "
                f"the replay has it {'open' if replaying else 'closed'}",
            )

    def _diverge(
        self, index: int, now: float, reason: str, *, expected: bytes = b"", actual: bytes = b""
    ) -> None:
        divergence = Divergence(index, now, reason, expected, actual)
        self._divergences.append(divergence)
        if self.strict:
            raise ReplayDivergence(divergence)


def _decoded_requests(data: bytes) -> list[SensorRequest]:
    """The whole requests in ``data`` (anything else skipped)."""
    out = []
    for item in FrameDecoder().feed(data):
        if isinstance(item, Frame):
            req = decode_request(item.payload)
            if not isinstance(req, MessageError):
                out.append(req)
    return out


def _requests(data: bytes) -> list[bytes] | None:
    decoder = FrameDecoder()
    out = []
    for item in decoder.feed(data):
        if not isinstance(item, Frame):
            return None
        req = decode_request(item.payload)
        if isinstance(req, MessageError):
            return None
        req.time = 0
        out.append(req.SerializeToString(deterministic=True))
    return out if decoder.stats().buffered == 0 else None


def _same_requests(a: bytes, b: bytes) -> bool:
    """The same requests, ignoring ``time`` (it depends on the unknown epoch offset)."""
    ra = _requests(a)
    return ra is not None and ra == _requests(b)


def replay(
    records: Iterable[Record],
    settings: EngineSettings | None = None,
    *,
    epoch_offset: float | None = None,
    strict: bool = True,
) -> Iterator[Event]:
    """The events a fresh engine gives for ``records``, as the live run gave them.

    A generator over a :class:`Replayer`. Settings, epoch offset and frame
    bound come from the capture's ``engine`` record unless given; without
    one, the defaults (and ``tx`` compared without the request time).

    Raises:
        ReplayDivergence: (strict, the default) at the first divergence.
    """
    replayer = Replayer(settings, epoch_offset=epoch_offset, strict=strict)
    for record in records:
        yield from replayer.feed(record)


# --------------------------------------------------------------------------- offline


@dataclass(slots=True)
class CaptureReplay:
    """The one offline path: a capture's session through a fresh engine and a
    processor, as items (events and readings) in the order the live run
    handed them over. ``replay``, ``export`` and ``plot`` all read a capture
    through it.

    Which files: those of the session that wrote ``path`` (``session_files``,
    ``specs/capture.md`` §4.1), oldest first; the files another session left
    beside it are skipped and named (:attr:`notes`). Each sample is processed
    with the receive time the live run gave it, the read's wall clock.

    Use :meth:`open`, then :meth:`items` once, then :meth:`finish`.

    Attributes:
        path: the capture as given (its newest file).
        files: the session's files, oldest first.
        skipped: other sessions' files beside it.
        meta: the newest file's header meta (None: version 1, or unreadable).
        resync: a damaged record is skipped and counted, not the end of the
            capture (export's choice; replay stops there, to compare exactly).
        problems: what could not be read, and (after :meth:`finish`) the
            divergences.
        notes: what was done that a user should know (files skipped, settings).
        damaged: damaged stretches skipped, truncated records and unreadable
            files.
        processing_errors: samples the processor raised on, skipped (as the
            live link skips them); each sensor and exception type is logged
            once and, at :meth:`finish`, one problem.
    """

    path: Path
    files: list[Path]
    skipped: list[Path]
    meta: CaptureMeta | None
    resync: bool = False
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    damaged: int = 0
    #: Where the processing settings came from (:meth:`processing`).
    processing_from: str = "config"
    processing_errors: int = 0
    summary: ReplaySummary | None = None
    #: (sensor, exception type) -> (samples, the first one's message).
    _failures: dict[tuple[str, str], tuple[int, str]] = field(default_factory=dict)
    _replayer: Replayer = field(default_factory=lambda: Replayer(strict=False))

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, resync: bool = False) -> CaptureReplay:
        """The session of ``path``; never raises (an unreadable capture is a problem)."""
        base = Path(path)
        try:
            files, skipped = session_files(base)
            with read_capture(base) as newest:
                meta = newest.meta
        except (CaptureError, OSError) as exc:
            run = cls(base, [], [], None, resync=resync)
            run.problems.append(str(exc))
            run.damaged += 1
            return run
        run = cls(base, files, skipped, meta, resync=resync)
        run.notes += [f"skipped {p}: another session (an earlier run)" for p in skipped]
        return run

    def identity(self) -> Session | None:
        """The live run's bot and session, from the capture's header, so that a
        replay gives every record the identity the live run gave it
        (``specs/json.md`` §9); None for a capture that holds none (version 1,
        or written before identities: its session id is not of that form).

        Only a replay from the session's first file counts every record the
        live run counted: one whose first files are gone (rotated away) would
        number its records from 1 again, records the live run numbered
        otherwise, so it claims no identity either (None).
        """
        meta = self.meta
        if meta is None or not is_session_id(meta.session) or not self.files:
            return None
        try:
            with read_capture(self.files[0]) as oldest:
                first = oldest.meta
        except (CaptureError, OSError):
            return None
        if first is None or first.file != 0 or first.session != meta.session:
            return None
        return Session(meta.bot, meta.session)

    def processing(self, config: ProcessingSettings, *, given: bool) -> ProcessingSettings:
        """The processing settings of every offline read of a capture (replay,
        export, plot): the live run's, from the capture, unless ``config`` was
        ``given`` (``--config``) and differs (used, and noted); without recorded
        ones, ``config`` (noted).

        The QC is never recorded (``ProcessingSettings.qc``), so it is left out
        of the comparison, and ``config``'s runs either way: a ``[qc]`` table
        alone is no reason to say the settings differ.
        """
        meta = self.meta
        recorded = None
        if meta is not None and meta.processing is not None:
            try:
                recorded = decode_processing(meta.processing)
            except ValueError as exc:
                self.problems.append(f"{self.path}: {exc}")
        if recorded is None:
            self.processing_from = "config" if given else "defaults"
            if meta is None or meta.processing is None:
                self.notes.append(
                    "the capture does not hold the live run's processing settings: derived "
                    f"values use {'--config' if given else 'the defaults'}"
                )
            return config
        if given and replace(config, qc=None) != replace(recorded, qc=None):
            self.processing_from = "config"
            self.notes.append("--config's processing settings differ from the live run's: used")
            return config
        self.processing_from = "capture"
        return replace(recorded, qc=config.qc)

    def items(self, processor: Processor) -> Iterator[Item]:
        """Every event, and after each sample its reading (``processor`` is
        reset where the board's ticks restart, as live)."""
        replayer = self._replayer
        for part in self.files:
            try:
                reader = read_capture(part, resync=self.resync)
                for record in reader:
                    offset = record.wall - record.now  # the run's wall clock beside its `now`
                    for event in replayer.feed(record):
                        yield event
                        if restarts_ticks(event):
                            processor.reset()
                        elif isinstance(event, Sample):
                            # The receive time live used: the read's wall clock.
                            host = record.wall if event.now == record.now else event.now + offset
                            try:
                                reading = processor.process(event, host)
                            except Exception as exc:
                                # A driver bug: the live link skipped this sample
                                # and went on, and so does its replay.
                                self._processing_failed(event, exc)
                                continue
                            yield reading
            except (CaptureError, OSError) as exc:
                self.problems.append(str(exc))
                self.damaged += 1
                break
            if reader.truncated is not None:
                self.problems.append(f"{part}: {reader.truncated}")
                self.damaged += 1
            self.damaged += reader.damaged
            self.problems += [f"{part}: {skip}" for skip in reader.skips]
            if reader.damaged > len(reader.skips):
                self.problems.append(
                    f"{part}: {reader.damaged - len(reader.skips)} more damaged stretch(es)"
                )

    def _processing_failed(self, sample: Sample, exc: Exception) -> None:
        self.processing_errors += 1
        kind = (str(sample.key), type(exc).__name__)
        seen = self._failures.get(kind)
        if seen is not None:
            self._failures[kind] = (seen[0] + 1, seen[1])
            return
        self._failures[kind] = (1, str(exc))
        # Once per kind, not once per sample: a broken driver fails every one.
        _log.warning("processing_failed", sensor=kind[0], error=f"{kind[1]}: {exc}")

    def finish(self) -> ReplaySummary:
        """The engine's summary; its divergences and the processing errors
        join :attr:`problems`."""
        self.summary = self._replayer.finish()
        self.problems += self.processing_problems()
        self.problems += [str(d) for d in self.summary.divergences]
        return self.summary

    def processing_problems(self) -> list[str]:
        """One line per sensor and error the processor raised (:attr:`processing_errors`)."""
        return [
            f"{sensor}: {count} sample(s) not processed ({error}: {message})"
            for (sensor, error), (count, message) in self._failures.items()
        ]

    def to_json(self) -> dict[str, Any]:
        """The replay line (``specs/json.md`` §7), after :meth:`finish`."""
        summary = self.summary if self.summary is not None else self.finish()
        return {
            "event": "replay",
            "v": JSON_VERSION,
            "ok": not self.problems,
            "records": summary.records,
            "events": summary.events,
            "tx_checked": summary.tx_checked,
            "tx_exact": summary.tx_exact,
            "partial": summary.partial,
            "files": [str(p) for p in self.files],
            "skipped": [str(p) for p in self.skipped],
            "processing_settings": self.processing_from,
            "processing_errors": self.processing_errors,
            "notes": self.notes,
            "problems": self.problems,
        }
