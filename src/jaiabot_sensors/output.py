"""Writing processed readings to a file: CSV or JSON Lines, chosen by the suffix.

One row (CSV) or one line (JSONL) per reading; the file is flushed every
``flush_every`` readings and on close, so a crash loses at most that many.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Protocol

from jaiabot_sensors.processing import csv_header

__all__ = ["ReadingWriter"]


class _Reading(Protocol):
    def to_json(self) -> dict[str, Any]: ...

    def csv_row(self) -> dict[str, str]: ...


class ReadingWriter:
    """Append readings to ``path`` (``.csv`` or ``.jsonl``).

    Raises:
        ValueError: for another suffix.
        OSError: if the file cannot be opened.
    """

    def __init__(self, path: Path, *, flush_every: int = 50) -> None:
        suffix = path.suffix.lower()
        if suffix not in (".csv", ".jsonl"):
            raise ValueError(f"--output must end in .csv or .jsonl, got {path.name!r}")
        self.path = path
        self._csv = suffix == ".csv"
        self._flush_every = max(1, flush_every)
        self._pending = 0
        self.rows = 0
        new = not path.exists() or path.stat().st_size == 0
        self._file: IO[str] = path.open("a", newline="", encoding="utf-8")
        self._writer: csv.DictWriter[str] | None = None
        if self._csv:
            self._writer = csv.DictWriter(
                self._file, fieldnames=csv_header(), extrasaction="ignore"
            )
            if new:
                self._writer.writeheader()

    def write(self, reading: _Reading) -> None:
        if self._writer is not None:
            self._writer.writerow(reading.csv_row())
        else:
            self._file.write(json.dumps(reading.to_json(), separators=(",", ":")) + "\n")
        self.rows += 1
        self._pending += 1
        if self._pending >= self._flush_every:
            self._file.flush()
            self._pending = 0

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> ReadingWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
