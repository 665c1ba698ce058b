"""What the firmware does when a sensor's hardware is not fitted (§4.2).

A board cannot be told which sensors it carries; each one's init finds out,
and what follows depends on the sensor:

* TSYS01: its init fails quietly: it is never announced.
* Bar30: its init fails and the board says so: announced ``init_failed``.
* EC, pH or DO (an Atlas chip): the init calls ``Error_Handler()`` before the
  main loop; the watchdog resets the board every ≈ 33 s: it never answers.
* C-FLUOR: nothing detects it: announced, and it reads 0 V.
* AML: nothing detects it either: announced, and it never sends a sample.

:func:`absent_hardware` turns "these are not fitted" into the
:class:`~jaiabot_sensors.sim.SimConfig` fields that make the simulated board
do exactly that, for ``simulate --absent`` and the dry run's board.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from jaiabot_sensors import catalog
from jaiabot_sensors.settings import SensorKey
from jaiabot_sensors.sim.board import ATLAS_CHIPS, Profile, SimConfig

__all__ = ["Fitting", "absent_hardware"]

_BAR30 = catalog.BAR30.sensor


@dataclass(frozen=True, slots=True)
class Fitting:
    """The :class:`SimConfig` fields of a board with some hardware absent.

    Attributes:
        sensors: what the board has behind it (a Bar30 stays: its failed init
            is what the board reports).
        failed: ``Sensor`` values whose init fails (a Bar30 that is not there).
        missing_atlas: the Atlas chips that do not answer at init.
    """

    sensors: tuple[SensorKey, ...]
    failed: frozenset[int]
    missing_atlas: frozenset[int]


def absent_hardware(profile: Profile, absent: Iterable[SensorKey]) -> Fitting:
    """The board of ``profile`` with the ``absent`` sensors not fitted (module docstring).

    Raises:
        ValueError: a key that is not on a board of that profile.
    """
    missing = set(absent)
    fitted = SimConfig(profile=profile).fitted
    unknown = sorted(missing - set(fitted))
    if unknown:
        raise ValueError(f"{unknown[0]} is not on a {profile.upper()} board")
    return Fitting(
        sensors=tuple(k for k in fitted if k not in missing or k.sensor == _BAR30),
        failed=frozenset(k.sensor for k in missing if k.sensor == _BAR30),
        missing_atlas=frozenset(k.sensor for k in missing if k.sensor in ATLAS_CHIPS),
    )
