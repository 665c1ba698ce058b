"""The ``[science]`` table: the merged record, casts, bins and the export's metadata.

::

    [science]
    live_record = false         # print the merged record in a --port run (replay always does)
    record_rate = 0             # Hz of the merged record; 0: one per EC sample
    max_input_age = 1.0         # s (board tick): an older input is missing (flag 9)
    bin_size = 0.5              # m, depth bins of the profiles
    cast_min_speed = 0.1        # dbar/s: slower is not part of a cast
    cast_min_span = 1.0         # dbar: a shorter run is no cast
    cast_window = 2.0           # s over which the vertical speed is taken
    [science.attributes]        # global attributes of the NetCDF (ACDD-1.3), all strings
    title = "JaiaBot BIO payload CTD"
    institution = "..."
    platform = "JaiaBot 12"     # and any other: creator_name, project, license, ...

The ``[processing]`` table's ``temperature_sources`` choose the record's
temperature, its ``latitude``/``longitude`` place TEOS-10, and ``[qc]`` its
QARTOD thresholds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from jaiabot_sensors._text import check_text, shown
from jaiabot_sensors.binding import setting

__all__ = ["DEFAULT_ATTRIBUTES", "ScienceSettings"]

#: ACDD-1.3 attributes the export writes unless ``[science.attributes]`` says otherwise.
DEFAULT_ATTRIBUTES: Mapping[str, str] = MappingProxyType(
    {
        "title": "JaiaBot BIO payload CTD and water-quality record",
        "summary": (
            "Time-aligned conductivity, temperature, pressure, TEOS-10 derived variables, "
            "dissolved oxygen, pH and fluorescence from a JaiaBot BIO payload board, with "
            "IOOS QARTOD real-time QC flags, casts and depth-bin averaged profiles."
        ),
        "comment": "Simulated or field data from jaiabot-sensors; see the qc_* attributes.",
        "acknowledgement": "unknown",
        "keywords": "CTD, conductivity, temperature, salinity, dissolved oxygen, pH, fluorescence",
        "institution": "unknown",
        "creator_name": "unknown",
        "creator_email": "unknown",
        "creator_url": "unknown",
        "publisher_name": "unknown",
        "publisher_email": "unknown",
        "publisher_url": "unknown",
        "project": "JaiaBot",
        "platform": "JaiaBot",
        "platform_vocabulary": "https://mmisw.org/ont/ioos/platform",
        "instrument": "JaiaBot BIO payload (Atlas Scientific OEM EC/DO/pH, Blue Robotics Bar30, "
        "TSYS01, Turner C-FLUOR)",
        "license": "unknown",
        "naming_authority": "com.jaia",
        "processing_level": "QARTOD real-time QC flags applied; values not altered",
        "source": "jaiabot-sensors",
        "standard_name_vocabulary": "CF Standard Name Table v79",
    }
)


#: Characters of a global attribute's name and value: far above any ACDD
#: attribute (a summary is a paragraph), and a bound on what the export writes.
MAX_ATTRIBUTE_NAME = 64
MAX_ATTRIBUTE_VALUE = 4096


@dataclass(frozen=True, slots=True)
class ScienceSettings:
    """How the merged record, casts and bins are made (module docstring).

    Attributes:
        live_record: whether ``--port`` runs print the merged record beside
            the readings. Off by default: it costs about a third of the
            CLI's CPU per reading on the bot (README, benchmarks), and
            ``export`` and ``replay`` rebuild the same records from the
            readings or a capture.
        record_rate: Hz; 0 makes one record per EC sample.
        max_input_age: s on the board's tick; an input older than this at a
            record's time is missing (value None, flag 9), never reused.
        bin_size: m.
        cast_min_speed: dbar/s.
        cast_min_span: dbar.
        cast_window: s.
        attributes: global attributes of the export (over
            :data:`DEFAULT_ATTRIBUTES`).
    """

    live_record: bool = setting(False, doc="print the merged record in a --port run")
    record_rate: float = setting(
        0.0, doc="merged records; 0: one per EC sample", unit="Hz", limits=">= 0"
    )
    max_input_age: float = setting(
        1.0, doc="on the board's tick: an older input is missing", unit="s", limits="> 0"
    )
    bin_size: float = setting(0.5, doc="depth bins of the profiles", unit="m", limits="> 0")
    cast_min_speed: float = setting(
        0.1, doc="slower is not part of a cast", unit="dbar/s", limits="> 0"
    )
    cast_min_span: float = setting(1.0, doc="a shorter run is no cast", unit="dbar", limits=">= 0")
    cast_window: float = setting(
        2.0, doc="over which the vertical speed is taken", unit="s", limits="> 0"
    )
    attributes: Mapping[str, str] = setting(
        default_factory=dict, doc="NetCDF global attributes (ACDD-1.3), strings"
    )

    def __post_init__(self) -> None:
        for name in ("record_rate", "max_input_age", "bin_size", "cast_min_speed"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0 or (v == 0 and name != "record_rate"):
                raise ValueError(f"{name} must be > 0, got {v}")
        if not (math.isfinite(self.cast_min_span) and self.cast_min_span >= 0):
            raise ValueError(f"cast_min_span must be >= 0, got {self.cast_min_span}")
        if not (math.isfinite(self.cast_window) and self.cast_window > 0):
            raise ValueError(f"cast_window must be > 0, got {self.cast_window}")
        for name, value in self.attributes.items():
            # Printable: a NUL would cut the attribute short in the NetCDF
            # library (a C string); a newline is fine in a summary.
            check_text("attribute name", name, max_chars=MAX_ATTRIBUTE_NAME)
            if not name or " " in name:
                raise ValueError(f"attribute name must be one word, got {shown(name)}")
            check_text(f"attribute {name}", value, max_chars=MAX_ATTRIBUTE_VALUE, multiline=True)

    def global_attributes(self) -> dict[str, str]:
        return {**DEFAULT_ATTRIBUTES, **self.attributes}
