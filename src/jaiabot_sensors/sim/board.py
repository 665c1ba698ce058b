"""A sans-I/O model of the BIO payload board's firmware (specs/reference.md §4).

Bytes from the host go in with :meth:`SimulatedBoard.receive_data`, the bytes
the board transmitted come out of :meth:`SimulatedBoard.data_to_send`, and time
is an argument of both: the model never reads a clock, never sleeps and starts
no thread, so a test can run an hour of board time in a fraction of a second,
and the same seed and the same calls always give the same bytes.

Theory of operation
===================

Time. ``now`` is in seconds on the caller's clock; inside, time is integer
microseconds since the ``now`` the board was created with. The board's tick is
``HAL_GetTick()``: ms since boot, 32-bit (§1.1, §6.2 #10).

Every behaviour §4.11 (P2) and §4.12 (P3) observed in the firmware's own code
has a test named after its row in ``tests/test_sim_fidelity.py``.

Receive path (§2.4, §4.4 #1). Bytes arrive at 115200 baud. Bytes closer than
``idle_gap`` form one *idle window*; a window of one byte is ignored (§4.11
"Queue"); when a longer one closes the firmware NUL-terminates
its 256-byte DMA buffer and ``strcpy``s it into the next queue slot, so only the
bytes up to the first 0x00 survive: a second frame in the same window is lost
(counted in ``collisions``), and a window that starts with 0x00 becomes an
empty entry and loses everything in it. A window reaching 256 bytes is
discarded (the "Size == 256" event). DMA half-transfer events are not
filtered: a window of 128 bytes or more also queues its first 128 bytes as a
bogus fragment. The queue has 31 usable slots on P3 (lock-free ring), 32 on
P2; an entry that does not fit prints ``UART Queue full!`` onto the *data*
line (§6.2 #5).

Main loop (§4.3, §4.11). A pass ends with ``HAL_Delay(loop_delay_ms)``, which
waits until the tick has advanced by n + 1 (so an idle P2 pass takes 11 ms, a
P3 one 3 ms). The tick is read once at the start of a pass. If it is 1000 ms
past the last request slot, that pass is the next slot (``last = tick``, queue
empty or not: the slots are boot-aligned and drift by the part of a pass that
overshoots each second) and pops one queued request (§4.4 #2, #3). Then every
REQUESTED sensor with ``start - last >= period`` sends a sample and is
scheduled from the *start* of the pass (``last = start``), however long the
frames before it took. A sample's ``time`` is the tick before its read; the
Bar30's read blocks 2 × HAL_Delay(20), the TSYS01's HAL_Delay(10), the others
none. Passes that would do nothing are skipped arithmetically, so an idle
board costs nothing to simulate.

Sensors[] (§4.2, §4.11). One state per enum value from NONE (1) on (per
instance for P3's C-FLUOR). NONE and hardware that is not fitted start
UNINITIALIZED, C-FLUOR and AML always INITIALIZED (the board cannot detect
them). START_x makes every other entry STOPPED and STOP_CALIBRATION every
entry REQUESTED at 10 Hz (P3: C-FLUOR instances keep their own periods), so
from then on NONE and absent hardware are announced, but they never stream;
an AML without a probe never sends either. P2 prints seven ``SENSOR: n``
lines onto the data line on START_x. Each calibrate call blocks 1 s before
the confirmation register is read and the burst sent.

Transmit (§4.3, §4.10). Each frame takes 10 bits per byte at 115200 baud. P2
transmits blocking and then waits 10 ms, so the loop stalls: five sensors
asked for 10 Hz get ≈ 7.6 Hz each (§4.11), a metadata burst goes out ≈ 12 ms
per frame. P3 transmits by interrupt, waits up to 25 ms for the previous frame
and drops the new one on timeout; six sensors get ≈ 9.9 Hz (§4.12). A frame
becomes visible to the host when its last byte has left. Fault injection
(:class:`FaultConfig`) then acts on each frame on the line, with its own
seeded generator.
"""

from __future__ import annotations

import enum
import heapq
import math
import random
import re
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

from cobs import cobs

from jaiabot_sensors import catalog
from jaiabot_sensors.catalog import SensorKey
from jaiabot_sensors.messages import (
    AML,
    CalibrationType,
    Configuration,
    MCUCommand,
    SensorData,
    SensorRequest,
)
from jaiabot_sensors.sim.states import TRANSITIONS, McuState, Trigger
from jaiabot_sensors.sim.values import Environment, Scenario
from jaiabot_sensors.wire import (
    CRC_SIZE,
    MessageError,
    crc32,
    decode_request,
    encode_frame,
    encode_sensor_data,
)

__all__ = [
    "QUEUE_FULL_TEXT",
    "FaultConfig",
    "FaultKind",
    "FluorometerCfg",
    "Profile",
    "RejectKind",
    "SimConfig",
    "SimStats",
    "SimulatedBoard",
]

Profile = Literal["p2", "p3"]

#: What the firmware prints onto the data line when its request queue is full
#: (§4.4 #1). No 0x00: the host sees it glued to the front of the next frame.
QUEUE_FULL_TEXT = b"UART Queue full!\r\n"

_NONE = catalog.NONE.sensor
_EC = catalog.OEM_EC.sensor
_PH = catalog.OEM_PH.sensor
_DO = catalog.OEM_DO.sensor
_C_FLUOR = catalog.C_FLUOR.sensor
_AML = catalog.AML.sensor
_TSYS01 = catalog.TSYS01.sensor
#: The SensorData field of the TSYS01's payload in this schema.
_TSYS01_TAG: int = SensorData.DESCRIPTOR.fields_by_name[catalog.TSYS01.payload or ""].number
#: The Atlas chips: the firmware's init of an absent one never returns (§4.2).
ATLAS_CHIPS = (_EC, _PH, _DO)
#: The IWDG resets a board stuck in Error_Handler after ≈ 33 s (§4.2).
_IWDG_TIMEOUT_US = 33_000_000

_US = 1_000_000
_MS = 1000
#: 8N1: ten bit times per byte.
_BITS_PER_BYTE = 10
_BAUD = 115_200
_RX_BUFFER = 256
_HALF_TRANSFER = _RX_BUFFER // 2
_REQUEST_INTERVAL_MS = 1000
_P3_TX_WAIT_US = 25 * _MS
_P2_TX_DELAY_MS = 10
_CAL_SETTLE_MS = 1000
#: What P2 prints onto the data line while START_x_CALIBRATION walks its
#: array (§4.10, §4.11): seven lines, no 0x00, glued to the next frame.
_P2_START_TEXT = tuple(f"SENSOR: {i}\r\n".encode() for i in range(7))
_START_RATE_PERIOD_MS = 1000  # START_x: target at 1 Hz (§4.8)
_STOP_RATE_PERIOD_MS = 100  # STOP_CALIBRATION: everything at 10 Hz (§4.8)
_NEW_DECODER_MIN = CRC_SIZE
_NEW_DECODER_MAX = 256
# nanopb bounds of Configuration (§1.4): max_count 16, max_size 16/64 counting the NUL.
_CFG_MAX_COUNT = 16
_CFG_KEY_MAX = 15
_CFG_VALUE_MAX = 63
_UINT32 = 0xFFFF_FFFF
#: Bound on what the board holds for a caller that does not read: beyond it the
#: oldest bytes are lost, as on a line nobody listens to (counted).
_MAX_UNREAD = 1 << 16

#: Processed requests kept for :attr:`SimulatedBoard.requests` (the oldest go first).
_REQUEST_LOG = 1024


@dataclass(frozen=True, slots=True)
class _ProfileFacts:
    name: str
    software_version: int
    queue_slots: int
    loop_delay_ms: int
    old_decoder: bool
    blocking_tx: bool
    cfluor_keyed: bool
    #: P2 prints ``SENSOR: n`` lines on START_x_CALIBRATION (§4.11).
    start_text: bool
    #: P3's STOP_CALIBRATION leaves the C-FLUOR instances' own periods (§4.12).
    stop_keeps_cfluor_rate: bool

    @property
    def keys(self) -> tuple[SensorKey, ...]:
        """The firmware's Sensors[] array, from the catalog's entries of this profile.

        Indexed by enum value from NONE (1) on (§4.2, §4.11): NONE is an entry
        like any other, with no hardware behind it. A type whose payload names
        its instance has all of them only where the firmware keys it (P3's
        C-FLUOR, §4.6); elsewhere its first.
        """
        keys: list[SensorKey] = []
        for t in catalog.types():
            if self.name in t.profiles:
                many = self.cfluor_keyed or not t.keyed
                keys.extend(t.keys() if many else t.keys()[:1])
        return tuple(keys)

    @property
    def fittable(self) -> tuple[SensorKey, ...]:
        """The entries that stand for hardware (every one but NONE)."""
        return tuple(k for k in self.keys if k.sensor != _NONE)


# §4.10, §4.3, §2.3, §2.4.
_PROFILES: Mapping[str, _ProfileFacts] = MappingProxyType(
    {
        "p2": _ProfileFacts(
            name="p2",
            software_version=4,
            queue_slots=32,
            loop_delay_ms=10,
            old_decoder=True,
            blocking_tx=True,
            cfluor_keyed=False,
            start_text=True,
            stop_keeps_cfluor_rate=False,
        ),
        "p3": _ProfileFacts(
            name="p3",
            software_version=5,
            queue_slots=31,  # SPSC ring of 32: one slot always empty
            loop_delay_ms=2,
            old_decoder=False,
            blocking_tx=False,
            cfluor_keyed=True,
            start_text=False,
            stop_keeps_cfluor_rate=True,
        ),
    }
)


@dataclass(frozen=True, slots=True)
class SimConfig:
    """What board to simulate.

    Attributes:
        profile: ``"p2"`` (SOFTWARE_VERSION 4) or ``"p3"`` (5), §0.1, §4.10.
        sensors: the fitted sensors; None = the profile's full set, P3: EC,
            BAR30, PH, DO, C_FLUOR/1, C_FLUOR/2, AML, TSYS01; P2: EC, BAR30,
            PH, DO, C_FLUOR (one, announced without instance), AML. An entry
            left out has no hardware behind it. EC, pH, DO, Bar30 and TSYS01
            are then UNINITIALIZED at boot (not announced) and never stream,
            even once a calibration command or a cfg has made them announced
            (§4.11). A real board does that only without its TSYS01: it
            reports a missing Bar30 as failed (``failed``) and resets in a
            loop without an Atlas chip (``missing_atlas``), §4.2; leaving
            others out is a convenience for tests. C-FLUOR and AML cannot be
            detected, so they are announced whether fitted or not (§4.5,
            §4.12): a C-FLUOR left out reads 0 V, an AML left out never sends
            anything.
        failed: ``Sensor`` values whose init fails: announced with
            ``init_failed``, state FAILED; if configured they stream empty
            sub-messages (§4.2, §4.7).
        disconnected: fitted C-FLUOR or AML keys with nothing on the input:
            the same as leaving them out of ``sensors`` (§6.2 #20).
        seed: seeds the values and, separately, the fault injection.
        constant_values: every sample carries ``values.CONSTANT_VALUES``.
        scenario: what the water and sensors do (``values.Scenario``: the
            default drifts at the surface; ``kind="dive"`` dives, with
            optional spikes and flat-lined sensors).
        boot_tick_ms: tick at the first boot, to reach the 32-bit wrap;
            a :meth:`SimulatedBoard.reset` restarts the tick at 0.
        old_decoder: None = profile default (P2: the backward zero scan
            that drops a request whose CRC ends in 0x00, §2.3).
        idle_gap: seconds without a byte that close an RX idle window.
        loop_delay_ms: the main loop's ``HAL_Delay``; None = profile default
            (P2 10, P3 2, §4.3).
        aml_line_rate: lines per second the AML probe prints (its own output
            setting). The board sends an AML sample only when a new line came
            in since the last one (§4.7), so an AML asked for more than its
            probe prints under-delivers; None = a line for every sample.
        missing_atlas: Atlas chips (EC, pH, DO ``Sensor`` values) that do not
            answer at init. The firmware then calls ``Error_Handler()`` (IRQs
            off, an endless loop) before its main loop, and the IWDG resets
            it every ≈ 33 s, in a loop (§4.2): a board that never answers.
            ``stats.resets`` counts the watchdog resets.
        tsys01_tag: the ``SensorData`` field number the firmware sends the
            TSYS01's payload under (the schema's is 18). Another number is a
            firmware whose tag differs from the host's: the payload arrives
            as an unknown field of a valid message (§4.12).
    """

    profile: Profile = "p3"
    sensors: tuple[SensorKey, ...] | None = None
    failed: frozenset[int] = frozenset()
    disconnected: frozenset[SensorKey] = frozenset()
    seed: int = 0
    constant_values: bool = False
    scenario: Scenario = field(default_factory=Scenario)
    boot_tick_ms: int = 0
    old_decoder: bool | None = None
    idle_gap: float = 0.002
    loop_delay_ms: int | None = None
    aml_line_rate: float | None = None
    missing_atlas: frozenset[int] = frozenset()
    tsys01_tag: int = _TSYS01_TAG

    def __post_init__(self) -> None:
        if not 1 <= self.tsys01_tag < 2**29:
            raise ValueError(f"tsys01_tag must be a protobuf field number, got {self.tsys01_tag}")
        if self.profile not in _PROFILES:
            raise ValueError(f"profile must be 'p2' or 'p3', got {self.profile!r}")
        facts = _PROFILES[self.profile]
        keys = self.fitted
        for key in keys:
            if key not in facts.fittable:
                raise ValueError(f"{key} does not exist on a {self.profile.upper()} board")
        fitted_sensors = {k.sensor for k in keys}
        for sensor in self.failed:
            if sensor not in fitted_sensors:
                raise ValueError(f"failed sensor {sensor} is not among the fitted sensors")
        for key in self.disconnected:
            if key.sensor not in (_C_FLUOR, _AML) or key not in keys:
                raise ValueError(f"only a fitted C-FLUOR or AML can be disconnected, got {key}")
        if not 0 <= self.boot_tick_ms <= _UINT32:
            raise ValueError("boot_tick_ms must fit in 32 bits")
        if not self.idle_gap > 0:
            raise ValueError("idle_gap must be positive")
        if self.loop_delay_ms is not None and self.loop_delay_ms < 0:
            raise ValueError("loop_delay_ms must be >= 0")
        if self.aml_line_rate is not None and not (
            math.isfinite(self.aml_line_rate) and self.aml_line_rate > 0
        ):
            raise ValueError("aml_line_rate must be a positive number of lines per second")
        for sensor in self.missing_atlas:
            if sensor not in ATLAS_CHIPS:
                raise ValueError(f"missing_atlas takes EC, pH and DO only, got {sensor}")

    @property
    def fitted(self) -> tuple[SensorKey, ...]:
        """The fitted sensors, resolved against the profile, in announcement order."""
        keys = _PROFILES[self.profile].fittable if self.sensors is None else self.sensors
        return tuple(sorted({SensorKey(*k) for k in keys}))

    @property
    def software_version(self) -> int:
        """``payload_board_version`` the board announces."""
        return _PROFILES[self.profile].software_version

    @property
    def uses_old_decoder(self) -> bool:
        return _PROFILES[self.profile].old_decoder if self.old_decoder is None else self.old_decoder


def _probability(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {value}")


@dataclass(frozen=True, slots=True)
class FaultConfig:
    """Faults on the board's transmit line; each a probability per outgoing frame.

    Scheduled faults are methods of the board: :meth:`SimulatedBoard.reset`,
    :meth:`SimulatedBoard.silence` (and ``PtyBoard.unplug``).

    Attributes:
        corrupt: one byte of the frame XORed with a random non-zero value
            (which may make a 0x00 and split the frame).
        drop: the frame never reaches the host.
        duplicate: the frame arrives twice.
        delay: the frame arrives up to ``max_delay`` seconds late (and so
            possibly after frames sent after it).
        garbage_text: ``QUEUE_FULL_TEXT`` lands right before the frame.
    """

    corrupt: float = 0.0
    drop: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    max_delay: float = 0.5
    garbage_text: float = 0.0

    def __post_init__(self) -> None:
        for name in ("corrupt", "drop", "duplicate", "delay", "garbage_text"):
            _probability(name, getattr(self, name))
        if not self.max_delay >= 0:
            raise ValueError("max_delay must be >= 0")


class FaultKind(enum.StrEnum):
    CORRUPT = "corrupt"
    DROP = "drop"
    DUPLICATE = "duplicate"
    DELAY = "delay"
    GARBAGE_TEXT = "garbage_text"


class RejectKind(enum.StrEnum):
    """Why the firmware dropped a queued request (silently: no reply, §4.4 #2)."""

    #: A COBS code byte points past the end of the entry.
    COBS = "cobs"
    #: Fewer than 4 bytes after decoding (an empty entry, a leading 0x00).
    TOO_SHORT = "too_short"
    #: New decoder only: more than 256 bytes after decoding.
    TOO_LONG = "too_long"
    #: The CRC does not match (including the old decoder's CRC-LSB-0 loss).
    CRC = "crc"
    #: nanopb would not decode it: bad wire format, missing required field,
    #: or a cfg beyond nanopb's bounds (16 entries, 15/63-byte strings, §1.4).
    PROTOBUF = "protobuf"


@dataclass(frozen=True, slots=True)
class FluorometerCfg:
    """The C-FLUOR coefficients a board holds for one instance (§4.6).

    The board reports ``(V - offset) * coefficient`` as the concentration.
    Everything starts at 0, so the concentration reads 0 until a cfg with
    entries sets a coefficient (§4.11 "C-FLUOR before its cfg").
    """

    offset: float = 0.0
    coefficient: float = 0.0
    serial_number: float = 0.0


@dataclass(frozen=True, slots=True)
class SimStats:
    """A snapshot of the board's counters.

    ``requests_received`` counts queue entries taken (idle windows and
    half-transfer fragments; entries lost to a full queue are
    ``queue_overflows``), so ``requests_received == requests_processed +
    sum(requests_rejected.values()) + queue_depth``. ``frames_sent`` and
    ``samples_sent`` are what the firmware transmitted; faults and silences act
    on the line afterwards (``faults``, ``frames_silenced``).
    """

    requests_received: int
    requests_processed: int
    requests_rejected: Mapping[RejectKind, int]
    #: Frames lost because they shared an idle window with an earlier frame,
    #: or because the window started with 0x00 (§2.4).
    collisions: int
    queue_overflows: int
    half_transfer_fragments: int
    #: Idle windows that reached 256 bytes and were discarded.
    oversize_windows: int
    #: Idle windows of a single byte, which the firmware ignores (§4.11).
    short_windows: int
    queue_depth: int
    frames_sent: int
    metadata_sent: int
    samples_sent: Mapping[SensorKey, int]
    text_lines_sent: int
    #: P3: frames dropped because the previous one still sent after 25 ms.
    tx_dropped: int
    frames_silenced: int
    #: Frames and text lines lost because the caller did not read them in time.
    unread_dropped: int
    faults: Mapping[FaultKind, int]
    resets: int
    in_bootloader: bool


# --------------------------------------------------------------------------- helpers

_ATOF = re.compile(
    r"[ \t\n\v\f\r]*(?P<num>[+-]?(?:"
    r"0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?\d+)?"
    r"|(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
    r"|inf(?:inity)?|nan))",
    re.IGNORECASE,
)


def _atof(text: str) -> float:
    """C ``atof``: the longest numeric prefix after blanks, else 0 (§4.6)."""
    m = _ATOF.match(text)
    if m is None:
        return 0.0
    num = m.group("num")
    body = num.lstrip("+-")
    if body[:2].lower() == "0x":
        value = float.fromhex(body)
        return -value if num.startswith("-") else value
    return float(num)


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _under_tag(data: SensorData, field_name: str, tag: int) -> bytes:
    """``data`` framed with its payload field moved to field number ``tag``."""
    payload = getattr(data, field_name).SerializeToString()
    data.ClearField(field_name)
    raw = data.SerializeToString() + _varint(tag << 3 | 2) + _varint(len(payload)) + payload
    return encode_frame(raw)


def _hz_to_ms(cfg: Configuration) -> int:
    """``hz_to_ms(int(sample_freq))`` (§4.3): 1000 / hz in integer ms.

    0 means "never": absent, below 1 Hz (the firmware divides by zero), not
    finite, or above 1000 Hz (the integer division gives 0).
    """
    if not cfg.HasField("sample_freq") or not math.isfinite(cfg.sample_freq):
        return 0
    hz = int(cfg.sample_freq)
    return _MS // hz if hz >= 1 else 0


def _register(value: float, scale: int) -> int:
    """``(uint32_t)(value * scale)``: truncated, negatives wrap (§4.8)."""
    scaled = value * scale
    if not math.isfinite(scaled):
        return 0
    return int(scaled) & _UINT32


def _tx_us(size: int) -> int:
    return -(-size * _BITS_PER_BYTE * _US // _BAUD)


def _nanopb_accepts(req: SensorRequest) -> bool:
    if req.WhichOneof("request_data") != "cfg":
        return True
    entries = req.cfg.cfg
    if len(entries) > _CFG_MAX_COUNT:
        return False
    return all(
        len(e.key.encode()) <= _CFG_KEY_MAX and len(e.value.encode()) <= _CFG_VALUE_MAX
        for e in entries
    )


# Calibration actions (§4.8) on the Atlas chips' confirmation registers. The
# registers follow the chips' datasheets: EC 0 none / 1 dry / 2 one point / 3
# two points; DO bit 0 atmospheric, bit 1 zero; pH bit 0 low, bit 1 mid, bit 2
# high (a mid-point calibration clears low and high on the chip).
_CT = CalibrationType
_START_TARGET = {
    _CT.START_EC_CALIBRATION: _EC,
    _CT.START_DO_CALIBRATION: _DO,
    _CT.START_PH_CALIBRATION: _PH,
}
_EC_DRY, _EC_LOW, _EC_HIGH = 1, 2, 4
#: calibration type -> (sensor, bits to clear, bits to set) in that sensor's point mask.
_CAL_POINTS: Mapping[int, tuple[int, int, int]] = MappingProxyType(
    {
        _CT.CALIBRATE_EC_DRY: (_EC, _EC_LOW | _EC_HIGH, _EC_DRY),
        _CT.CALIBRATE_EC_LOW: (_EC, 0, _EC_LOW),
        _CT.CALIBRATE_EC_HIGH: (_EC, 0, _EC_HIGH),
        _CT.CLEAR_EC_CALIBRATION: (_EC, 7, 0),
        _CT.CALIBRATE_DO_HIGH: (_DO, 0, 1),
        _CT.CALIBRATE_DO_LOW: (_DO, 0, 2),
        _CT.CLEAR_DO_CALIBRATION: (_DO, 3, 0),
        _CT.CALIBRATE_PH_LOW: (_PH, 0, 1),
        _CT.CALIBRATE_PH_MID: (_PH, 5, 2),
        _CT.CALIBRATE_PH_HIGH: (_PH, 0, 4),
        _CT.CLEAR_PH_CALIBRATION: (_PH, 7, 0),
    }
)


def _confirmation(sensor: int, points: int) -> int:
    """The chip's calibration confirmation register, a bit field per point.

    [I] As the Atlas OEM datasheets lay the registers out (and the RIOT
    ``ec_oem``/``do_oem``/``ph_oem`` drivers read them; not checked on a
    board): EC bit 0 dry, 1 single point, 2 dual-point low, 3 dual-point high;
    DO bit 0 atmospheric, 1 zero; pH bit 0 low, 1 mid, 2 high. The host's
    ``calibration.decode_confirmation`` reads the same layout.
    """
    if sensor != _EC:
        return points
    return (
        (1 if points & _EC_DRY else 0)
        | (4 if points & _EC_LOW else 0)
        | (8 if points & _EC_HIGH else 0)
    )


# --------------------------------------------------------------------------- board


@dataclass(slots=True)
class _Counters:
    received: int = 0
    processed: int = 0
    rejected: dict[RejectKind, int] = field(default_factory=lambda: dict.fromkeys(RejectKind, 0))
    collisions: int = 0
    overflows: int = 0
    fragments: int = 0
    oversize: int = 0
    short_windows: int = 0
    frames: int = 0
    metadata: int = 0
    samples: dict[SensorKey, int] = field(default_factory=dict)
    text: int = 0
    tx_dropped: int = 0
    silenced: int = 0
    unread: int = 0
    faults: dict[FaultKind, int] = field(default_factory=lambda: dict.fromkeys(FaultKind, 0))
    resets: int = 0


_INF = 1 << 62


class SimulatedBoard:
    """The firmware of a BIO payload board, as a pure object (see the module docstring).

    Not thread-safe: one owner calls it (``PtyBoard`` runs it in one thread).
    """

    def __init__(
        self,
        config: SimConfig = SimConfig(),  # frozen, so sharing the default is safe
        faults: FaultConfig = FaultConfig(),
        *,
        now: float = 0.0,
    ) -> None:
        """Power the board on at ``now`` (seconds on the caller's clock).

        The board then answers requests only: it sends nothing unasked (§3.2).
        """
        self._cfg = config
        self._faults_cfg = faults
        self._facts = _PROFILES[config.profile]
        self._keys = self._facts.keys
        self._fitted = frozenset(config.fitted)
        self._t0 = now
        self._idle_us = max(1, round(config.idle_gap * _US))
        delay = self._facts.loop_delay_ms if config.loop_delay_ms is None else config.loop_delay_ms
        self._loop_delay_ms = delay
        self._env = Environment(
            config.seed, constant=config.constant_values, scenario=config.scenario
        )
        self._fault_rng = random.Random(f"jaiabot-sim-faults-{config.seed}")
        self._n = _Counters()
        self._n.samples = dict.fromkeys(self._keys, 0)
        self._now_us = 0
        # Chip state that survives an MCU reset: the Atlas calibration points (chip EEPROM).
        self._cal_points: dict[int, int] = dict.fromkeys(ATLAS_CHIPS, 0)
        self._bootloader = False
        #: When the watchdog next resets a board stuck in Error_Handler (§4.2), else None.
        self._halted_until_us: int | None = None
        #: Transmit line: (visible at µs, order, bytes, is a frame).
        self._out: list[tuple[int, int, bytes, bool]] = []
        self._out_seq = 0
        self._silences: list[tuple[int, int]] = []
        self._boot_id = 0
        # Everything _boot sets, declared here for the type checker.
        self._boot_us = 0
        self._boot_tick = 0
        self._rx: bytearray | None = None
        self._rx_end_us = 0
        self._queue: deque[bytes] = deque()
        self._last_request_ms = 0
        self._pass_us = 0
        self._tx_free_us = 0
        self._states: dict[SensorKey, McuState] = {}
        self._periods: dict[SensorKey, int] = {}
        self._last_ms: dict[SensorKey, int] = {}
        self._fluor: dict[SensorKey, FluorometerCfg] = {}
        self._compensation: dict[int, int] = {}
        self._requests: deque[SensorRequest] = deque(maxlen=_REQUEST_LOG)
        self._bar30_zero = 0.0
        self._boot(0, config.boot_tick_ms)

    # ------------------------------------------------------------------ public API

    @property
    def config(self) -> SimConfig:
        return self._cfg

    @property
    def fault_config(self) -> FaultConfig:
        return self._faults_cfg

    def receive_data(self, data: bytes, now: float) -> None:
        """Bytes from the host, written at ``now``.

        Raises:
            ValueError: if ``now`` is earlier than a previous call's.
        """
        now_us = self._advance_to(now)
        if not data or not self._main_loop_runs:
            return  # nothing listens
        if self._rx is None:
            self._rx = bytearray()
        # The bytes arrive one after another at 115200 baud; a write that
        # starts before the previous one has finished simply extends it.
        self._rx_end_us = max(now_us, self._rx_end_us) + _tx_us(len(data))
        self._rx += data

    def data_to_send(self, now: float) -> bytes:
        """Advance the board to ``now``; the bytes it transmitted since the last call.

        Raises:
            ValueError: if ``now`` is earlier than a previous call's.
        """
        now_us = self._advance_to(now)
        chunks = []
        while self._out and self._out[0][0] <= now_us:
            chunks.append(heapq.heappop(self._out)[2])
        return b"".join(chunks)

    def next_deadline(self) -> float:
        """The earliest time at which the board will do something; ``math.inf`` if never.

        "Something" is a byte becoming visible, an idle window closing, a
        main-loop pass with work to do, or the watchdog resetting a board stuck
        in ``Error_Handler``; a driver loop may sleep until then
        unless it has bytes to deliver. It may lie before the last ``now``
        given: bytes are then already waiting for :meth:`data_to_send`.
        """
        t = self._out[0][0] if self._out else _INF
        if self._halted_until_us is not None:
            t = min(t, self._halted_until_us)  # the watchdog's reset, for the stats
        elif not self._bootloader:
            t = min(t, self._rx_close_us(), self._next_work_us())
        return math.inf if t >= _INF else self._t0 + t / _US

    def reset(self, now: float) -> None:
        """A watchdog or power reset at ``now``.

        The tick restarts at 0, every sensor goes back to INITIALIZED (or
        FAILED, or UNINITIALIZED), the request queue, the RX window and any
        frame not yet fully sent are lost, the Bar30 zero is re-taken, the
        C-FLUOR coefficients and compensation registers are forgotten. The
        Atlas calibrations survive (they live in the chips). Nothing is sent
        unasked. A board in its bootloader stays there (§4.9).
        """
        now_us = self._advance_to(now)
        self._n.resets += 1
        self._cut_line(now_us)
        if self._bootloader:
            return
        self._boot(now_us, 0)

    def silence(self, now: float, duration: float) -> None:
        """Transmit nothing from ``now`` for ``duration`` seconds.

        The firmware keeps running (requests are processed, samples generated)
        but the frames it sends meanwhile, and any still on their way, are lost.
        """
        if duration < 0:
            raise ValueError("duration must be >= 0")
        now_us = self._advance_to(now)
        end_us = now_us + round(duration * _US)
        self._silences.append((now_us, end_us))
        kept = []
        for item in self._out:
            if now_us < item[0] <= end_us:
                self._n.silenced += item[3]
            else:
                kept.append(item)
        heapq.heapify(kept)
        self._out = kept

    @property
    def stats(self) -> SimStats:
        """The counters, as a frozen snapshot."""
        n = self._n
        return SimStats(
            requests_received=n.received,
            requests_processed=n.processed,
            requests_rejected=MappingProxyType(dict(n.rejected)),
            collisions=n.collisions,
            queue_overflows=n.overflows,
            half_transfer_fragments=n.fragments,
            oversize_windows=n.oversize,
            short_windows=n.short_windows,
            queue_depth=len(self._queue),
            frames_sent=n.frames,
            metadata_sent=n.metadata,
            samples_sent=MappingProxyType(dict(n.samples)),
            text_lines_sent=n.text,
            tx_dropped=n.tx_dropped,
            frames_silenced=n.silenced,
            unread_dropped=n.unread,
            faults=MappingProxyType(dict(n.faults)),
            resets=n.resets,
            in_bootloader=self._bootloader,
        )

    @property
    def sensor_states(self) -> Mapping[SensorKey, McuState]:
        """Every entry of the firmware's Sensors[] array, NONE first, fitted or not,
        in announcement order (§4.2, §4.11)."""
        return MappingProxyType(dict(self._states))

    @property
    def periods_ms(self) -> Mapping[SensorKey, int | None]:
        """Each sensor's sample period; None when it would never send (never
        configured, or a cfg without a usable ``sample_freq``, §4.3)."""
        return MappingProxyType({k: (p or None) for k, p in self._periods.items()})

    @property
    def compensation(self) -> Mapping[int, int]:
        """Last value written per ``CompensationType``: the uint32 register (value × 100)."""
        return MappingProxyType(dict(self._compensation))

    @property
    def requests(self) -> tuple[SensorRequest, ...]:
        """The requests the firmware processed (decoded and dispatched), oldest
        first, across resets; the last 1024."""
        return tuple(self._requests)

    @property
    def calibration_confirmation(self) -> Mapping[int, int]:
        """The Atlas chips' calibration confirmation registers, by ``Sensor`` value."""
        return MappingProxyType({s: _confirmation(s, p) for s, p in self._cal_points.items()})

    @property
    def fluorometer(self) -> Mapping[SensorKey, FluorometerCfg]:
        """The C-FLUOR coefficients the board holds, per instance."""
        return MappingProxyType(dict(self._fluor))

    def tick_ms(self, now: float) -> int:
        """The board's ``HAL_GetTick()`` at ``now``: ms since boot, 32-bit."""
        return self._tick(self._us(now))

    # ------------------------------------------------------------------ time

    def _us(self, now: float) -> int:
        return round((now - self._t0) * _US)

    def _ms(self, t_us: int) -> int:
        return (t_us - self._boot_us) // _MS

    def _tick(self, t_us: int) -> int:
        return (self._boot_tick + self._ms(t_us)) & _UINT32

    def _hal_delay(self, t_us: int, ms: int) -> int:
        # HAL_Delay(n) spins until the tick has advanced by n + 1 from the tick
        # at the call ("add a freq to guarantee minimum wait", STM32 HAL).
        return self._boot_us + (self._ms(t_us) + ms + 1) * _MS

    @property
    def _main_loop_runs(self) -> bool:
        """Not in the ROM bootloader (§4.9), nor stuck in Error_Handler (§4.2)."""
        return not self._bootloader and self._halted_until_us is None

    def _advance_to(self, now: float) -> int:
        now_us = self._us(now)
        if now_us < self._now_us:
            raise ValueError(
                f"time went backwards: {now} is before the board's {self._t0 + self._now_us / _US}"
            )
        while self._halted_until_us is not None and self._halted_until_us <= now_us:
            self._n.resets += 1  # the IWDG: the board boots, and its init fails again
            self._boot(self._halted_until_us, 0)
        while self._main_loop_runs:
            close = self._rx_close_us()
            work = self._next_work_us()
            if min(close, work) > now_us:
                break
            # An idle window closing (an interrupt) goes before a pass at the same µs.
            if close <= work:
                self._close_window(close)
            else:
                self._run_pass(work)
        self._now_us = now_us
        return now_us

    def _rx_close_us(self) -> int:
        return _INF if self._rx is None else self._rx_end_us + self._idle_us

    def _step_us(self) -> int:
        return (self._loop_delay_ms + 1) * _MS

    def _streams(self, key: SensorKey) -> bool:
        return (
            bool(self._periods[key])
            and self._states[key] is McuState.REQUESTED
            and (self._sends(key))
        )

    def _due_ms(self, key: SensorKey) -> int:
        """The ms since boot from which a streaming ``key`` sends its next sample."""
        due = self._last_ms[key] + self._periods[key]
        rate = self._cfg.aml_line_rate
        if key.sensor == _AML and rate is not None:
            # Only a line that came in after the last sample gives a new one (§4.7).
            next_line = math.floor(self._last_ms[key] * rate / _MS) + 1
            due = max(due, math.ceil(next_line * _MS / rate))
        return due

    def _next_work_us(self) -> int:
        """The first main-loop pass that has something to do."""
        due = _INF
        if self._queue:
            due = self._boot_us + (self._last_request_ms + _REQUEST_INTERVAL_MS) * _MS
        for key in self._keys:
            if self._streams(key):
                due = min(due, self._boot_us + self._due_ms(key) * _MS)
        if due >= _INF:
            return _INF
        if due <= self._pass_us:
            return self._pass_us
        step = self._step_us()
        return self._pass_us + -(-(due - self._pass_us) // step) * step

    # ------------------------------------------------------------------ boot

    def _boot(self, t_us: int, tick_ms: int) -> None:
        self._boot_id += 1
        self._boot_us = t_us
        self._boot_tick = tick_ms
        # An Atlas chip that does not answer: Error_Handler before the main loop.
        self._halted_until_us = t_us + _IWDG_TIMEOUT_US if self._cfg.missing_atlas else None
        self._rx = None
        self._rx_end_us = t_us
        self._queue.clear()
        # The request timer runs from boot: the first slot is the first pass
        # 1000 ms after boot (§4.11 "Queue").
        self._last_request_ms = 0
        self._pass_us = t_us
        self._tx_free_us = t_us
        failed = self._cfg.failed
        self._states = {}
        for key in self._keys:
            # NONE has no hardware; C-FLUOR and AML cannot be probed (§4.2).
            # The board cannot detect some: always INITIALIZED at boot, fitted
            # or not (§4.2, §4.5).
            entry = catalog.by_sensor(key.sensor)
            detectable = entry is None or entry.detectable
            absent = key not in self._fitted and detectable
            if key.sensor == _NONE or absent:
                self._states[key] = McuState.UNINITIALIZED
            elif key.sensor in failed:
                self._states[key] = McuState.FAILED
            else:
                self._states[key] = McuState.INITIALIZED
        self._periods = dict.fromkeys(self._keys, 0)
        self._last_ms = dict.fromkeys(self._keys, 0)  # static array: 0 at boot
        self._fluor = {k: FluorometerCfg() for k in self._keys if k.sensor == _C_FLUOR}
        self._compensation = {}
        # Bar30 pressure is relative to its first reading after boot (§1.5, §3.6).
        self._bar30_zero = self._env.bar30_absolute(t_us / _US)

    def _working(self, key: SensorKey) -> bool:
        return key in self._fitted and key.sensor not in self._cfg.failed

    def _connected(self, key: SensorKey) -> bool:
        return key in self._fitted and key not in self._cfg.disconnected

    def _sends(self, key: SensorKey) -> bool:
        """Whether a REQUESTED entry produces frames at all.

        NONE and an entry whose hardware is absent are REQUESTED after
        STOP_CALIBRATION (or a cfg) and announced, but never stream (§4.11).
        The AML is sampled only when a new line came in on its UART (§4.7,
        §4.12): a missing, failed or disconnected AML never sends. A C-FLUOR
        input always converts (0 V when nothing is on it), and a FAILED
        sensor that is fitted streams empty sub-messages (§4.2, §4.7).
        """
        if key.sensor == _NONE:
            return False
        if key.sensor == _AML:
            return self._working(key) and self._connected(key)
        return key in self._fitted or key.sensor == _C_FLUOR

    # ------------------------------------------------------------------ receive path

    def _close_window(self, at_us: int) -> None:
        raw = bytes(self._rx or b"")
        self._rx = None
        if len(raw) <= 1:
            # The firmware ignores idle events of a single byte (§4.11 "Queue").
            self._n.short_windows += 1
            return
        self._catch_up_timer(at_us)
        pos = 0
        # A full 256-byte DMA buffer ("Size == 256") is discarded, and the DMA
        # restarts on what follows (§2.4).
        while len(raw) - pos >= _RX_BUFFER:
            self._fragment(raw[pos : pos + _HALF_TRANSFER], at_us)
            self._n.oversize += 1
            pos += _RX_BUFFER
        rest = raw[pos:]
        if len(rest) >= _HALF_TRANSFER:
            # The unfiltered half-transfer event (§2.4, §6.2 #8).
            self._fragment(rest[:_HALF_TRANSFER], at_us)
        if rest:
            # strcpy: the entry ends at the first 0x00; every later frame of the
            # window is lost, all of them if the window starts with 0x00 (§2.4).
            kept, *others = rest.split(b"\x00")
            self._n.collisions += sum(1 for part in others if part)
            self._push(kept, at_us)

    def _fragment(self, head: bytes, at_us: int) -> None:
        self._n.fragments += 1
        self._push(head.split(b"\x00", 1)[0], at_us)

    def _push(self, entry: bytes, at_us: int) -> None:
        if len(self._queue) >= self._facts.queue_slots:
            self._n.overflows += 1
            self._send_text(QUEUE_FULL_TEXT, at_us)
            return
        self._n.received += 1
        self._queue.append(entry)

    def _catch_up_timer(self, until_us: int) -> None:
        """Replay the request timer over the idle passes skipped before ``until_us``.

        Every pass tests ``tick - last >= 1000`` and then sets ``last = tick``
        (§4.4 #2), queue empty or not, so the slots stay boot-aligned but drift
        by the part of a pass that overshoots each second (§4.11 "Queue").
        Passes with nothing to do are skipped arithmetically: they lie on the
        grid ``pass_us + k * step``, so the slots they open are computed here.
        With requests queued no skipped pass can open a slot (that pass would
        have had work), so this only runs while the queue is empty; replaying
        the same passes twice changes nothing.
        """
        if self._queue or self._pass_us >= until_us:
            return
        step_us = self._step_us()
        passes = -(-(until_us - self._pass_us) // step_us)
        step_ms = self._loop_delay_ms + 1
        first_ms = self._ms(self._pass_us)
        k = max(0, -(-(self._last_request_ms + _REQUEST_INTERVAL_MS - first_ms) // step_ms))
        if k >= passes:
            return
        # From a pass on the grid, the next slot opens ceil(1000 / step) passes later.
        per_slot = -(-_REQUEST_INTERVAL_MS // step_ms)
        k += (passes - 1 - k) // per_slot * per_slot
        self._last_request_ms = first_ms + k * step_ms

    # ------------------------------------------------------------------ main loop

    def _run_pass(self, p_us: int) -> None:
        """One pass of the main loop, starting at ``p_us`` (§4.3, §4.11).

        The tick is read once at the start of the pass; the request timer and
        every sensor's period are tested against it, and a sensor that fires
        is scheduled from it: ``last = start of pass``, however long the
        frames before it in the pass took. The pass then ends with the loop's
        ``HAL_Delay``.
        """
        self._catch_up_timer(p_us)
        t = p_us
        start_ms = self._ms(p_us)
        if start_ms - self._last_request_ms >= _REQUEST_INTERVAL_MS:
            self._last_request_ms = start_ms
            if self._queue:
                t = self._process(self._queue.popleft(), t)
                if self._bootloader:
                    return
        for key in self._keys:
            if self._streams(key) and start_ms >= self._due_ms(key):
                self._last_ms[key] = start_ms
                t = self._sample(key, t)
        self._pass_us = self._hal_delay(t, self._loop_delay_ms)

    def _decode(self, entry: bytes) -> SensorRequest | RejectKind:
        """§4.4 #2: COBS, length, CRC (MSB first), nanopb."""
        decoded = _cobs_decode(entry)
        if decoded is None:
            return RejectKind.COBS
        if self._cfg.uses_old_decoder:
            # The old decoder guesses the length by scanning back for the last
            # non-zero byte (§2.3): a CRC ending in 0x00 is cut short.
            decoded = decoded.rstrip(b"\x00")
        elif len(decoded) > _NEW_DECODER_MAX:
            return RejectKind.TOO_LONG
        if len(decoded) < _NEW_DECODER_MIN:
            return RejectKind.TOO_SHORT
        payload, crc = decoded[:-CRC_SIZE], decoded[-CRC_SIZE:]
        if crc32(payload) != int.from_bytes(crc, "big"):
            return RejectKind.CRC
        req = decode_request(payload)
        if isinstance(req, MessageError) or not _nanopb_accepts(req):
            return RejectKind.PROTOBUF
        return req

    def _process(self, entry: bytes, t: int) -> int:
        req = self._decode(entry)
        if isinstance(req, RejectKind):
            self._n.rejected[req] += 1
            return t
        self._n.processed += 1
        self._requests.append(req)
        # Dispatch order of §4.4 #3; one request may carry several of these.
        which = req.WhichOneof("request_data")
        if which == "request_metadata":
            if req.request_metadata:
                t = self._metadata_burst(t)
        elif which == "cfg":
            self._configure(req.cfg)
        if req.HasField("mcu_command") and req.mcu_command == MCUCommand.ENTER_BOOTLOADER_MODE:
            self._enter_bootloader(t)
            return t
        if req.HasField("calibration_type"):
            t = self._calibrate(req, t)
        if req.HasField("compensation_type"):
            value = req.compensation_value if req.HasField("compensation_value") else 0.0
            self._compensation[req.compensation_type] = _register(value, 100)
        return t

    def _transition(self, key: SensorKey, trigger: Trigger) -> McuState:
        new = TRANSITIONS[self._states[key], trigger]
        self._states[key] = new
        return new

    def _configure(self, cfg: Configuration) -> None:
        """§4.6."""
        instance = 1
        if cfg.sensor == _C_FLUOR and self._facts.cfluor_keyed:
            # P3: 1-based on the wire; absent or out of range -> instance 1. (A
            # value outside the enum never reaches here as set: proto2 keeps it
            # as an unknown field.) P2 does not know the field at all.
            instance = cfg.instance if cfg.HasField("instance") else 1
        key = SensorKey(cfg.sensor, instance)
        if key not in self._states:
            return  # a sensor beyond this firmware's array (NONE is in it, §4.11)
        if self._transition(key, Trigger.CFG) is not McuState.REQUESTED:
            return  # STOPPED by a calibration: the cfg is ignored (§6.2 #19)
        self._periods[key] = _hz_to_ms(cfg)
        if key.sensor == _C_FLUOR:
            self._fluor[key] = self._fluor_cfg(cfg, self._fluor[key])

    def _fluor_cfg(self, cfg: Configuration, old: FluorometerCfg) -> FluorometerCfg:
        entries = cfg.cfg
        if not self._facts.cfluor_keyed:
            # P2 reads cfg[0..2] by position when there is any cfg entry; a
            # missing entry reads as an empty string, so atof gives 0 (§4.6).
            if not entries:
                return old
            values = [entries[i].value if i < len(entries) else "" for i in range(3)]
            return FluorometerCfg(*(_atof(v) for v in values))
        offset, coefficient, serial = old.offset, old.coefficient, old.serial_number
        for e in entries:
            if e.key == "offset":
                offset = _atof(e.value)
            elif e.key == "coefficient":
                coefficient = _atof(e.value)
            elif e.key == "serial_number":
                serial = _atof(e.value)
        return FluorometerCfg(offset, coefficient, serial)

    def _calibrate(self, req: SensorRequest, t: int) -> int:
        """§4.8, then the metadata burst every calibration command answers with (§3.5)."""
        ct = req.calibration_type
        if ct in _START_TARGET:
            target = _START_TARGET[ct]
            # Every entry of the array, NONE and absent hardware included
            # (§4.11): those become STOPPED, and so announced from now on.
            for key in self._keys:
                trigger = Trigger.START_TARGET if key.sensor == target else Trigger.START_OTHER
                self._transition(key, trigger)
                if trigger is Trigger.START_TARGET:
                    self._periods[key] = _START_RATE_PERIOD_MS
            if self._facts.start_text:
                # P2 prints one debug line per entry onto the data UART, blocking.
                for line in _P2_START_TEXT:
                    self._send_text(line, t)
                t = max(t, self._tx_free_us)
        elif ct == _CT.STOP_CALIBRATION:
            # Every entry REQUESTED at 10 Hz (§4.8, §4.11); P3 keeps each
            # C-FLUOR instance's own period, 0 (silent) if never configured (§4.12).
            for key in self._keys:
                self._transition(key, Trigger.STOP_CALIBRATION)
                if key.sensor != _C_FLUOR or not self._facts.stop_keeps_cfluor_rate:
                    self._periods[key] = _STOP_RATE_PERIOD_MS
        elif ct in _CAL_POINTS:
            sensor, clear, points = _CAL_POINTS[ct]
            if self._working(SensorKey(sensor)):
                self._cal_points[sensor] = (self._cal_points[sensor] & ~clear) | points
            # The firmware waits for the chip, then reads its confirmation register.
            t = self._hal_delay(t, _CAL_SETTLE_MS)
        return self._metadata_burst(t)

    def _enter_bootloader(self, t: int) -> None:
        # §4.9: page 0 erased, jump to the ROM bootloader, IRQs off: a frame
        # still being sent is cut, nothing more is sent or received, ever.
        self._bootloader = True
        self._queue.clear()
        self._rx = None
        self._cut_line(t)

    # ------------------------------------------------------------------ transmit path

    def _metadata_burst(self, t: int) -> int:
        """§4.5: one frame per entry not UNINITIALIZED, ascending enum."""
        for key in self._keys:
            state = self._states[key]
            if state is McuState.UNINITIALIZED:
                continue
            data = SensorData()
            md = data.metadata
            md.sensor = key.sensor  # type: ignore[assignment]
            md.calibration.SetInParent()  # always present, may be empty: 1a 00
            if key.sensor in ATLAS_CHIPS:
                points = self._cal_points[key.sensor] if self._working(key) else 0
                md.calibration.confirmation = _confirmation(key.sensor, points)
            md.payload_board_version = self._facts.software_version
            if state is McuState.FAILED:
                md.init_failed = True
            if key.sensor == _C_FLUOR and self._facts.cfluor_keyed:
                md.instance = key.instance  # type: ignore[assignment]
            data.time = self._tick(t)
            t, sent = self._send_frame(encode_sensor_data(data), t)
            self._n.metadata += sent
        return t

    def _sample(self, key: SensorKey, t: int) -> int:
        """§4.7: a sample, or an empty sub-message when the sensor cannot be read.

        The frame's ``time`` is the tick before the read: the Bar30's two
        conversions (2 × HAL_Delay(20)) make its tick ≈ 44 ms older than the
        frame on the line (§4.11), the TSYS01's one (HAL_Delay(10), §4.3) ≈ 12
        ms; the Atlas chips and the ADC answer at once.
        """
        data = SensorData()
        data.time = self._tick(t)
        read_at = t
        entry = catalog.by_sensor(key.sensor)
        if entry is None or entry.payload is None:
            raise ValueError(f"{key} has no samples")  # NONE never streams (§4.2)
        # The conversions between the tick and the frame (the catalog's
        # firmware facts: the MS5837's two HAL_Delay(20), §4.11, the TSYS01's
        # one HAL_Delay(10), §4.3).
        for ms in entry.conversions_ms:
            t = self._hal_delay(t, ms)
        sub = getattr(data, entry.payload)
        sub.SetInParent()
        # The ADC converts whatever is on its input, fitted or not.
        adc = entry.adc and key.sensor not in self._cfg.failed
        if self._working(key) or adc:
            values = self._env.read(
                key,
                read_at / _US,
                connected=self._connected(key),
                bar30_zero=self._bar30_zero,
                boot_id=self._boot_id,
                ms_since_boot=self._ms(read_at),
            )
            for name, value in values.items():
                setattr(sub, name, value)
            if key.sensor == _C_FLUOR:
                fl = self._fluor[key]
                # §3.6: the board applies the coefficients it was sent.
                sub.concentration = (values["concentration_voltage"] - fl.offset) * fl.coefficient
            elif key.sensor == _AML:
                sub.sensor = AML.CONDUCTIVITY
        if entry.keyed and self._facts.cfluor_keyed:
            sub.instance = key.instance
        if key.sensor == _TSYS01 and self._cfg.tsys01_tag != _TSYS01_TAG:
            frame = _under_tag(data, entry.payload, self._cfg.tsys01_tag)
        else:
            frame = encode_sensor_data(data)
        t, sent = self._send_frame(frame, t)
        self._n.samples[key] += sent
        return t

    def _send_frame(self, frame: bytes, t: int) -> tuple[int, bool]:
        """Put one frame on the TX line; the loop time after it, and whether it went."""
        duration = _tx_us(len(frame))
        if self._facts.blocking_tx:
            start = max(t, self._tx_free_us)
            self._tx_free_us = start + duration
            after = self._hal_delay(self._tx_free_us, _P2_TX_DELAY_MS)
        else:
            if self._tx_free_us - t > _P3_TX_WAIT_US:
                self._n.tx_dropped += 1
                return t + _P3_TX_WAIT_US, False
            start = max(t, self._tx_free_us)
            self._tx_free_us = start + duration
            after = start
        self._n.frames += 1
        self._on_line(frame, start, self._tx_free_us)
        return after, True

    def _send_text(self, text: bytes, t: int) -> None:
        start = max(t, self._tx_free_us)
        self._tx_free_us = start + _tx_us(len(text))
        if self._silenced(start):
            return
        self._n.text += 1
        self._emit(self._tx_free_us, text, is_frame=False)

    def _silenced(self, t: int) -> bool:
        self._silences = [s for s in self._silences if s[1] > self._now_us]
        return any(start <= t < end for start, end in self._silences)

    def _on_line(self, frame: bytes, start: int, done: int) -> None:
        if self._silenced(start):
            self._n.silenced += 1
            return
        f = self._faults_cfg
        rng = self._fault_rng
        # Always draw the same number of values per frame, so that one fault's
        # probability does not change which frames another fault hits.
        u_text, u_drop, u_corrupt, u_dup, u_delay = (rng.random() for _ in range(5))
        position, flip, lag = rng.randrange(len(frame) - 1), rng.randrange(1, 256), rng.random()
        if u_text < f.garbage_text:
            self._n.faults[FaultKind.GARBAGE_TEXT] += 1
            self._emit(done, QUEUE_FULL_TEXT, is_frame=False)
        if u_drop < f.drop:
            self._n.faults[FaultKind.DROP] += 1
            return
        if u_corrupt < f.corrupt:
            self._n.faults[FaultKind.CORRUPT] += 1
            frame = frame[:position] + bytes([frame[position] ^ flip]) + frame[position + 1 :]
        if u_delay < f.delay:
            self._n.faults[FaultKind.DELAY] += 1
            done += round(lag * f.max_delay * _US)
        self._emit(done, frame, is_frame=True)
        if u_dup < f.duplicate:
            self._n.faults[FaultKind.DUPLICATE] += 1
            self._emit(done, frame, is_frame=True)

    def _emit(self, at_us: int, data: bytes, *, is_frame: bool) -> None:
        self._out_seq += 1
        heapq.heappush(self._out, (at_us, self._out_seq, data, is_frame))
        if len(self._out) > _MAX_UNREAD:
            heapq.heappop(self._out)
            self._n.unread += 1

    def _cut_line(self, t: int) -> None:
        """Forget every byte not fully on the line by ``t`` (reset, bootloader)."""
        kept = [item for item in self._out if item[0] <= t]
        heapq.heapify(kept)
        self._out = kept
        self._tx_free_us = min(self._tx_free_us, t)


def _cobs_decode(entry: bytes) -> bytes | None:
    """COBS decode of one queue entry (no 0x00 in it); None when a code overruns.

    The firmware does not bounds-check (§2.3) and would read stale bytes past
    the entry; what it makes of them fails the CRC, so the outcome is the same.
    """
    try:
        decoded: bytes = cobs.decode(entry)
    except cobs.DecodeError:
        return None
    return decoded
