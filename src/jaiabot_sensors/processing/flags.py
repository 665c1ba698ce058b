"""The QA/QC vocabulary: the strings a reading's ``flags`` hold.

A flag is ``"<kind>:<name>"`` (``name`` a value field or an input) or a bare
``"<kind>"`` for the whole reading. Flags annotate; they never alter a value
(the raw numbers are kept exactly as the board sent them, §3.6, §9.2).

==================  =======================================================
kind                meaning
==================  =======================================================
``absent``          the board did not set the field (its read failed, §4.7)
``nonfinite``       the value is NaN or infinite (raw, or a derived value;
                    gsw returns NaN rather than raising); JSON carries null
``out_of_range``    outside the physical range of the quantity
``outlier``         flagged by the causal Hampel filter (§3.6)
``out_of_domain``   a derived value not computed: its inputs lie outside
                    the domain of the formula (e.g. conductivity < 0)
``missing_input``   a derived value not computed: no reading of the input
                    (``temperature``, ``pressure``, ``salinity``), or none
                    with a finite value
``stale_input``     a derived value not computed: the input's latest
                    reading is older than ``stale_age`` on the board's
                    tick, or from a later tick (another boot)
``suspect_input``   the input used was itself flagged out of range or
                    outlier in its own reading
``assumed_input``   a configured value stood in for the input
``init_failed``     the board announced this sensor with ``init_failed``
``unannounced``     no announcement known for this sensor (firmware
                    version and calibration state unknown)
``payload_mismatch`` the sample's payload is not the one of its sensor type
``no_driver``       no driver for this sensor type; no values
==================  =======================================================
"""

from __future__ import annotations

__all__ = [
    "ABSENT",
    "ASSUMED_INPUT",
    "INIT_FAILED",
    "MISSING_INPUT",
    "NONFINITE",
    "NO_DRIVER",
    "OUTLIER",
    "OUT_OF_DOMAIN",
    "OUT_OF_RANGE",
    "PAYLOAD_MISMATCH",
    "STALE_INPUT",
    "SUSPECT_INPUT",
    "UNANNOUNCED",
    "flag",
]

ABSENT = "absent"
NONFINITE = "nonfinite"
OUT_OF_RANGE = "out_of_range"
OUTLIER = "outlier"
OUT_OF_DOMAIN = "out_of_domain"
MISSING_INPUT = "missing_input"
STALE_INPUT = "stale_input"
SUSPECT_INPUT = "suspect_input"
ASSUMED_INPUT = "assumed_input"
INIT_FAILED = "init_failed"
UNANNOUNCED = "unannounced"
PAYLOAD_MISMATCH = "payload_mismatch"
NO_DRIVER = "no_driver"


def flag(kind: str, name: str) -> str:
    """``flag(OUTLIER, "ph_raw")`` -> ``"outlier:ph_raw"``."""
    return f"{kind}:{name}"
