"""Faults that lose nothing (specs/fleet.md §6): a whole fleet path — a simulated board over
a real pty, the bot's run with its outbox, a real Mosquitto, a dropout proxy, the hub — and
one fault each (tests/fleet_faults.py). After each, every reading and merged record the bot
printed is in the hub's archive exactly once, and ``hub status`` counts nothing missing and no
gap in any of the bot's sessions.

The five-minute dropout is run by ``python bench/fleet.py faults`` (too long for the suite).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fleet_faults import NoSmallDisk, run

pytestmark = pytest.mark.pty


@pytest.mark.parametrize(
    "fault",
    [
        "radio dropout 60 s",
        "kill -9 bot",
        "kill -9 broker",
        "kill -9 hub",
        "disk full",
        "bot clock 5 h ahead",
    ],
)
def test_a_fault_loses_nothing(tmp_path: Path, fault: str) -> None:
    try:
        outcome = run(tmp_path, fault)
    except NoSmallDisk as exc:
        # A full disk needs a disk of its own to fill; tests/test_outbox.py
        # still fills SQLite's own bound (max_page_count) there.
        pytest.skip(f"{fault}: {exc}")
    assert outcome.printed > 0
    assert outcome.archived == outcome.printed
    assert outcome.duplicates == 0
    assert outcome.missing == 0
    assert outcome.gaps == 0
