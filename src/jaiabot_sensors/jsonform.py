"""The JSON form of what the library reports: one version, one encoder.

Every event, reading, merged record and health snapshot has a ``to_json()``
that returns a dict with ``"event"`` (its kind) and ``"v"``
(:data:`JSON_VERSION`); ``specs/json.md`` lists every key of every kind.
The CLI's ``--json`` lines, the ``--output FILE.jsonl`` file, export from
JSON Lines and any publisher use these dicts, never a copy of their own.
:func:`dumps` writes one as a compact line.
"""

from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["JSON_VERSION", "dumps", "json_safe"]

#: The version of every JSON form (``"v"``). It rises when a key changes its
#: meaning, type or unit or goes away; a new key does not raise it
#: (``specs/json.md`` §1): a reader ignores keys it does not know. 2: a
#: reading's ``run`` became ``session`` (``specs/json.md`` §9).
JSON_VERSION = 2

# NaN and infinities are not JSON: they are written as null. Almost no object
# has one, so the walk through every value (json_safe) runs only when the
# strict encoder refuses. Every dict given was built for that line (a
# to_json), so none can contain itself and the circular-reference
# bookkeeping is skipped.
_strict = json.JSONEncoder(separators=(",", ":"), allow_nan=False, check_circular=False)
_lenient = json.JSONEncoder(separators=(",", ":"), check_circular=False)


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float (in dicts, lists, tuples) replaced by None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def dumps(data: dict[str, Any]) -> str:
    """One compact JSON text (no newline); NaN and infinities as null."""
    try:
        return _strict.encode(data)
    except ValueError:
        return _lenient.encode(json_safe(data))
