"""Hypothesis profiles for the whole suite (specs/libraries.md §6).

No profile has a deadline: how long an example takes depends on the machine
and its load (two cores shared by several jobs here), so a deadline makes a
test pass on one machine and fail on another, and a failing example saved in
``.hypothesis/`` then fails every run. The ``default`` profile, active when
neither ``CI`` nor ``HYPOTHESIS_PROFILE`` is set (the README's command on a
fresh clone), is re-registered without one and without the ``too_slow``
health check, which is a deadline on generating the inputs: under load it
failed the README's command on a busy 2-core machine while CI's profile,
which suppresses it, passed. Re-registering the active profile takes effect at
once. Speed is measured in ``bench/``, not asserted here.

With ``CI`` set, Hypothesis loads its own ``ci`` profile (derandomized, no
database, no deadline) before this file runs; re-registering ``ci`` below
keeps that profile in force and only raises its example count. A profile is
loaded here only when ``HYPOTHESIS_PROFILE`` asks for one: loading a default
unconditionally would silently replace ``ci`` in CI.

    HYPOTHESIS_PROFILE=dev  pytest   # quick local loop
    HYPOTHESIS_PROFILE=fuzz pytest   # long run, keeps .hypothesis/ to find new cases
    HYPOTHESIS_PROFILE=mutation      # set by scripts/mutate.py
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest
from hypothesis import HealthCheck, settings

if TYPE_CHECKING:
    from broker import Mosquitto

settings.register_profile(
    "default",
    settings.get_profile("default"),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("ci", settings.get_profile("ci"), max_examples=200)
settings.register_profile("dev", settings.get_profile("default"), max_examples=30)
# From "default", not from whatever is loaded: under CI=true that is "ci"
# (derandomized, no database), which a fuzz run must not inherit.
settings.register_profile(
    "fuzz",
    settings.get_profile("default"),
    max_examples=20_000,
    deadline=None,
    stateful_step_count=200,
)

# For mutation runs (scripts/mutate.py): the same examples every run, so that
# a mutant's verdict does not depend on luck, and fewer of them.
settings.register_profile(
    "mutation",
    settings.get_profile("default"),
    derandomize=True,
    database=None,
    max_examples=50,
)

if profile := os.getenv("HYPOTHESIS_PROFILE"):
    settings.load_profile(profile)


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    """``-n auto`` (the README's test command): two workers per core.

    Most of the suite's wall time is tests over a real pty waiting on the
    simulated board in real time (its firmware takes one request a second,
    §4.4): with one worker a core the cores sit idle about half the run
    (2 cores: 6 min 16 s with two workers, 3 min 39 s with four, one quiet
    machine, the same 1458 tests). Nothing in the suite depends on a worker
    having a core to itself: no timed assertion, every wait a condition with
    a generous ceiling. ``PYTEST_XDIST_AUTO_NUM_WORKERS`` still wins.
    """
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None  # xdist's own hook reads it
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return 2 * (cores or 1)


@pytest.fixture
def mosquitto(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Mosquitto]:
    """A real Mosquitto broker of this test's own, on a free loopback port (tests/broker.py)."""
    from broker import Mosquitto

    broker = Mosquitto(tmp_path_factory.mktemp("mosquitto"))
    broker.start()
    try:
        yield broker
    finally:
        broker.kill()
