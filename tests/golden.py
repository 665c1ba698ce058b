"""Loading the golden vectors of specs/vectors/ (the one place they live)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from google.protobuf import text_format

from jaiabot_sensors.messages import SensorData, SensorRequest

VECTORS = Path(__file__).resolve().parent.parent / "specs" / "vectors"

Case = dict[str, Any]


def load(name: str) -> dict[str, Any]:
    """One vector file, parsed."""
    doc: dict[str, Any] = json.loads((VECTORS / name).read_text(encoding="utf-8"))
    return doc


def cases(name: str, key: str = "cases") -> list[Case]:
    """The list ``key`` of one vector file."""
    found: list[Case] = load(name)[key]
    return found


def unhex(text: str) -> bytes:
    """Bytes from the vectors' space-separated hex."""
    return bytes.fromhex(text)


def message_of(case: Case) -> SensorRequest | SensorData:
    """The case's protobuf text parsed into its message type."""
    if case["message_type"] == "SensorRequest":
        return text_format.Parse(case["message"], SensorRequest())
    if case["message_type"] == "SensorData":
        return text_format.Parse(case["message"], SensorData())
    raise AssertionError(f"unknown message_type {case['message_type']!r}")


def ids(items: list[Case]) -> list[str]:
    """pytest ids: the cases' names."""
    return [str(c["name"]) for c in items]
