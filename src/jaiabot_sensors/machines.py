"""The two state machines of the host, as declarative ``transitions`` tables.

Theory of operation
===================

The board does nothing until asked (§3.2): the host
asks for metadata, the board announces each attached sensor, the host sends a
``cfg`` per (sensor, instance), and the board then streams that sensor at its
period until it resets. The board never acknowledges anything (§6.2 #6), so the
host learns that a request worked only by watching the data: a sensor is
*streaming* on its first sample, not when its cfg was sent.

The **host machine** is the link as a whole::

    IDLE --connect--> DISCOVERY --discovered--> CONFIGURING --all_streaming--> STREAMING
                          ^                          ^    ^                       |
                          +--------silence-----------+    +-------degraded--------+

``board_reset`` (the tick went back, or metadata came unasked) sends every
state that talks to the board back to CONFIGURING: the board forgot every cfg.
``silence`` (no valid frame while sensors should stream) goes back to
DISCOVERY: the board may be a different one, or freshly booted and waiting.
CALIBRATING is entered when a START_x_CALIBRATION request leaves, and left
when STOP_CALIBRATION leaves (the board then forces every sensor to 10 Hz, so
the engine re-sends every cfg, §6.2 #18). BOOTLOADER is absorbing: the board
erased its application (§4.9) and nothing more may be sent.

The **sensor machine** is one (sensor, instance)::

    ANNOUNCED --send_cfg--> CONFIGURING --sample--> STREAMING --stale--> STALE
                               |  ^                    ^                  |
                               |  +----reconfigure-----+-----sample-------+
                               +--give_up--> FAILED --send_cfg--> CONFIGURING (slow retry)
                               +--no_data--> SILENT --sample--> STREAMING

``announce_failed`` (the board said ``init_failed``) makes any sensor FAILED;
while the board says so (the ``init_failed`` condition), ``reconfigure``
leaves it FAILED, no cfg is sent to it and its samples do not make it
STREAMING; a later ``announce`` without the flag clears it.
``no_data`` is an *optional* sensor's first cfg going unanswered: the AML the
board always announces, fitted or not (§4.12), or a sensor first announced
after a calibration command or after NONE (absent hardware the firmware then
announces, §4.11). It is "announced, no data": nothing waits for it, its cfg is re-sent
at most ``max_cfg_attempts`` times, and its first sample makes it STREAMING.
``stop`` is another sensor's calibration starting (the board ignores this
sensor's cfgs until STOP_CALIBRATION, §4.2), ``lose`` is the link going down or
the board going silent: nothing is known any more until it is announced again.
A DISABLED sensor stays DISABLED through everything: the settings said so, and
its samples (the board streams every entry after STOP_CALIBRATION, §4.11) are
counted, never published.

Sensor NONE (1) has no machine: the firmware announces it in every burst after
a calibration command (§4.11, §4.12) and it never streams, so the engine only
counts it.

Rules for these tables: no convention callbacks (``on_enter_<state>`` names
fail silently when misspelled), no Timeout states, no threads: time is an
input of the engine, which decides *when* a trigger fires; the tables decide
only *whether* it may. A trigger with no row for the current state raises
:class:`transitions.MachineError`; the engine turns that into
:class:`ProtocolStateError`. ``dest=None`` marks an internal transition: the
trigger is legal there and changes nothing (a repeated announcement, a sample
of a sensor that already streams).

A row may have ``conditions`` / ``unless``: names of :class:`SensorModel`'s
facts (``init_failed``: the board's word; ``cfg_owed``: ours has not left
since the board's cfg went wrong). Rows are tried in order; a row without
conditions after a conditional one for the same (state, trigger) is its
"otherwise", so every (state, trigger) pair with rows has exactly one outcome
for every value of the facts (tests/test_machines.py walks them all).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import Any, Final

from transitions import Machine, MachineError

from jaiabot_sensors.events import HostState, SensorState

__all__ = [
    "HOST_TRANSITIONS",
    "SENSOR_TRANSITIONS",
    "HostModel",
    "ProtocolStateError",
    "SensorModel",
    "fire",
    "host_machine",
    "mermaid",
    "sensor_machine",
]

H = HostState
S = SensorState

_TALKING = [H.DISCOVERY, H.CONFIGURING, H.STREAMING, H.CALIBRATING]

#: (trigger, sources, destination). One row per line; the why beside it.
HOST_TRANSITIONS: Final[list[dict[str, Any]]] = [
    # Port opened: ask the board what it has, at once.
    {"trigger": "connect", "source": H.IDLE, "dest": H.DISCOVERY},
    # Port closed or lost: nothing is known any more.
    {"trigger": "disconnect", "source": _TALKING, "dest": H.IDLE},
    # The board erased its application; a reconnect does not bring it back.
    {"trigger": "disconnect", "source": H.BOOTLOADER, "dest": None},
    # Quiet period after the last announcement: the board sends no count.
    {"trigger": "discovered", "source": H.DISCOVERY, "dest": H.CONFIGURING},
    # Every enabled, non-failed sensor streams.
    {"trigger": "all_streaming", "source": H.CONFIGURING, "dest": H.STREAMING},
    # A sensor stopped streaming, or a new one was announced.
    {"trigger": "degraded", "source": H.STREAMING, "dest": H.CONFIGURING},
    # No valid frame for a while although sensors should stream: re-discover.
    {
        "trigger": "silence",
        "source": [H.CONFIGURING, H.STREAMING, H.CALIBRATING],
        "dest": H.DISCOVERY,
    },
    # The board rebooted: every cfg is gone, a calibration too.
    {
        "trigger": "board_reset",
        "source": [H.CONFIGURING, H.STREAMING, H.CALIBRATING],
        "dest": H.CONFIGURING,
    },
    # A reboot noticed while still discovering changes nothing: cfgs follow anyway.
    {"trigger": "board_reset", "source": H.DISCOVERY, "dest": None},
    # START_x_CALIBRATION left: the board stops every other sensor.
    {
        "trigger": "start_calibration",
        "source": [H.DISCOVERY, H.CONFIGURING, H.STREAMING],
        "dest": H.CALIBRATING,
    },
    # Another START while calibrating (a different target, or the same again).
    {"trigger": "start_calibration", "source": H.CALIBRATING, "dest": None},
    # STOP_CALIBRATION left: the board set everything to 10 Hz; cfgs are re-sent.
    {"trigger": "stop_calibration", "source": H.CALIBRATING, "dest": H.CONFIGURING},
    # A STOP with no calibration running (or one a reset already ended) still
    # forces 10 Hz on every sensor: the cfgs are re-sent, the state says so.
    {
        "trigger": "stop_calibration",
        "source": [H.DISCOVERY, H.CONFIGURING, H.STREAMING],
        "dest": None,
    },
    # ENTER_BOOTLOADER_MODE left: never send anything again.
    {"trigger": "enter_bootloader", "source": _TALKING, "dest": H.BOOTLOADER},
]

_ALL_SENSOR = list(SensorState)
#: States a first sample moves on to STREAMING (see the ``sample`` rows).
_ANSWERING = [S.CONFIGURING, S.STALE, S.FAILED, S.SILENT]
_KNOWN = [S.ANNOUNCED, S.CONFIGURING, S.STREAMING, S.STALE, S.SILENT, S.STOPPED, S.DISABLED]

SENSOR_TRANSITIONS: Final[list[dict[str, Any]]] = [
    # Announced again after being lost, or announced without init_failed after
    # a failure: known and waiting for its cfg.
    {"trigger": "announce", "source": [S.LOST, S.FAILED], "dest": S.ANNOUNCED},
    # A repeated announcement (the board re-sends all metadata after every
    # calibration command, §3.5): recognised, nothing changes.
    {"trigger": "announce", "source": _KNOWN, "dest": None},
    # The board reports init_failed (§4.2): no cfg is sent to it.
    {
        "trigger": "announce_failed",
        "source": [
            S.ANNOUNCED,
            S.CONFIGURING,
            S.STREAMING,
            S.STALE,
            S.SILENT,
            S.STOPPED,
            S.LOST,
        ],
        "dest": S.FAILED,
    },
    {"trigger": "announce_failed", "source": [S.FAILED, S.DISABLED], "dest": None},
    # Disabled in the settings (e.g. the second fluorometer, §6.2 #20).
    {"trigger": "disable", "source": S.ANNOUNCED, "dest": S.DISABLED},
    # A cfg left for the board; from FAILED this is the slow retry.
    {"trigger": "send_cfg", "source": [S.ANNOUNCED, S.FAILED], "dest": S.CONFIGURING},
    # A re-sent cfg (no first sample yet, or stale, or an optional sensor's
    # bounded retries): the state says why already.
    {"trigger": "send_cfg", "source": [S.CONFIGURING, S.STALE, S.SILENT], "dest": None},
    # First sample after a cfg: streaming. From FAILED: the retry worked. From
    # SILENT: an optional sensor (an AML probe plugged in) sent after all.
    # Not while the board runs a cfg that is not ours (cfg_owed: new, reset,
    # STOP_CALIBRATION; ours has not left yet) and not while the board reports
    # the sensor's init failed (after STOP_CALIBRATION it streams empty
    # sub-messages for it, §4.2, §4.8): such a sample proves nothing.
    {
        "trigger": "sample",
        "source": _ANSWERING,
        "dest": S.STREAMING,
        "unless": ["cfg_owed", "init_failed"],
    },
    # Samples while streaming, before our cfg left (the board still has an old
    # one), while stopped, disabled or not (re)announced, or from a sensor the
    # board reports failed: data, no state change.
    {
        "trigger": "sample",
        "source": [S.STREAMING, S.ANNOUNCED, S.STOPPED, S.DISABLED, S.LOST, *_ANSWERING],
        "dest": None,
    },
    # Several periods without a sample.
    {"trigger": "stale", "source": S.STREAMING, "dest": S.STALE},
    # A required sensor's cfgs went unanswered max_cfg_attempts times.
    {"trigger": "give_up", "source": [S.CONFIGURING, S.STALE], "dest": S.FAILED},
    # An optional sensor's first cfg went unanswered: announced, no data
    # (the AML with no probe, §4.12; absent hardware announced after a
    # calibration, §4.11). Nothing waits for it.
    {"trigger": "no_data", "source": S.CONFIGURING, "dest": S.SILENT},
    # Another sensor's calibration started; the board ignores our cfgs now.
    {
        "trigger": "stop",
        "source": [S.ANNOUNCED, S.CONFIGURING, S.STREAMING, S.STALE, S.SILENT, S.FAILED],
        "dest": S.STOPPED,
    },
    {"trigger": "stop", "source": [S.STOPPED, S.DISABLED, S.LOST], "dest": None},
    # The board forgot or overrode our cfg (reset, STOP_CALIBRATION): send it
    # again. A sensor the board reports init_failed stays FAILED: no cfg is
    # sent to it (§4.2); a healthy announcement clears it.
    {
        "trigger": "reconfigure",
        "source": [S.STREAMING, S.STALE, S.SILENT, S.STOPPED],
        "dest": S.CONFIGURING,
    },
    {"trigger": "reconfigure", "source": S.FAILED, "dest": S.CONFIGURING, "unless": "init_failed"},
    {
        "trigger": "reconfigure",
        "source": [S.ANNOUNCED, S.CONFIGURING, S.DISABLED, S.FAILED],
        "dest": None,
    },
    # Link down or board silent: unknown until announced again. A DISABLED
    # sensor stays disabled: its samples must never be published (§4.11).
    {
        "trigger": "lose",
        "source": [s for s in _ALL_SENSOR if s not in (S.LOST, S.DISABLED)],
        "dest": S.LOST,
    },
    {"trigger": "lose", "source": [S.LOST, S.DISABLED], "dest": None},
]


class ProtocolStateError(RuntimeError):
    """A trigger was fired in a state whose table has no row for it.

    Raised to the caller for local misuse (e.g. a calibration command while no
    board is connected); the engine itself never fires an illegal trigger.
    """

    def __init__(self, machine: str, state: object, trigger: str) -> None:
        super().__init__(f"{machine}: {trigger!r} is not allowed in state {state}")
        self.machine = machine
        self.state = state
        self.trigger = trigger


class HostModel:
    """The host machine's model: its state, and the trigger ``transitions`` binds to it."""

    state: HostState
    #: Fire a trigger by name (bound by ``transitions`` when the model is
    #: added to its machine, as every convenience method it adds).
    trigger: Callable[[str], bool]


class SensorModel:
    """One sensor's machine model: its state and what the table's conditions read."""

    state: SensorState
    #: Fire a trigger by name (bound by ``transitions``, as for :class:`HostModel`).
    trigger: Callable[[str], bool]
    #: The board's latest announcement of this sensor says ``init_failed`` (§4.2).
    init_failed: bool = False
    #: The board runs a cfg for this sensor that is not ours (it is new, the
    #: board reset, STOP_CALIBRATION set 10 Hz) and ours has not left yet.
    cfg_owed: bool = True


#: What a row of these tables may say: no callbacks (see the theory of operation).
_ROW_KEYS = frozenset(("trigger", "source", "dest", "conditions", "unless"))


def _inert(table: list[dict[str, Any]]) -> frozenset[tuple[enum.Enum, str]]:
    """The (state, trigger) pairs whose first row is internal and unconditional.

    transitions tries a pair's rows in order, and the first unconditional one
    always applies: if it is internal (``dest=None``) and has no callbacks,
    the trigger changes nothing whatever the model's facts.
    """
    first: dict[tuple[enum.Enum, str], dict[str, Any]] = {}
    for row in table:
        if not row.keys() <= _ROW_KEYS:
            raise ValueError(f"a row may only say {sorted(_ROW_KEYS)}: {row}")
        sources = row["source"] if isinstance(row["source"], list) else [row["source"]]
        for source in sources:
            first.setdefault((source, row["trigger"]), row)
    return frozenset(
        pair
        for pair, row in first.items()
        if row["dest"] is None and not row.get("conditions") and not row.get("unless")
    )


# HostState and SensorState are plain enums: a member of one never equals one of the other.
_INERT: Final = _inert(HOST_TRANSITIONS) | _inert(SENSOR_TRANSITIONS)


def host_machine(model: HostModel) -> Machine:
    """A host machine bound to ``model``, starting in IDLE."""
    return Machine(
        model=model,
        states=HostState,
        transitions=HOST_TRANSITIONS,
        initial=HostState.IDLE,
        auto_transitions=False,
    )


def sensor_machine() -> Machine:
    """The machine shared by all sensor models (each added with ``add_model``)."""
    return Machine(
        model=None,
        states=SensorState,
        transitions=SENSOR_TRANSITIONS,
        initial=SensorState.ANNOUNCED,
        auto_transitions=False,
    )


def fire(machine: Machine, name: object, model: HostModel | SensorModel, trigger: str) -> bool:
    """Fire ``trigger`` on ``model``, which was added to ``machine``; True if the state changed.

    ``name`` names the machine in the error (a key is made a string only then).
    A (state, trigger) whose first row is an internal transition without
    conditions (``dest=None``: a sample of a sensor that streams, a repeated
    announcement) changes nothing whatever the model's facts: the table says
    so, and it is answered from the table without running the machine (which
    costs ~14 µs a trigger, once per sample otherwise). Any other runs through
    the model's ``trigger``, as ``transitions`` documents.

    Raises:
        ProtocolStateError: if the table has no row for (state, trigger).
    """
    before = model.state
    if (before, trigger) in _INERT:
        return False
    try:
        model.trigger(trigger)
    except MachineError:
        raise ProtocolStateError(str(name), before, trigger) from None
    return model.state is not before


def mermaid(kind: str) -> str:
    """The mermaid ``stateDiagram-v2`` of one table, drawn from the table itself."""
    from transitions.extensions import GraphMachine

    states: type[HostState] | type[SensorState]
    initial: HostState | SensorState
    if kind == "host":
        states, table, initial = HostState, HOST_TRANSITIONS, HostState.IDLE
    elif kind == "sensor":
        states, table, initial = SensorState, SENSOR_TRANSITIONS, SensorState.ANNOUNCED
    else:
        raise ValueError(f"kind must be 'host' or 'sensor', got {kind!r}")
    graph = GraphMachine(
        states=states,
        transitions=table,
        initial=initial,
        auto_transitions=False,
        graph_engine="mermaid",
        show_conditions=True,  # the conditions are part of the story
        title=f"{kind} state machine",
    )
    text: str = graph.get_graph().draw(None)
    return text
