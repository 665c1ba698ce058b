"""Hypothesis profiles for the whole suite (libraries.md §6).

No profile has a deadline: how long an example takes depends on the machine
and its load (two cores shared by several jobs here), so a deadline makes a
test pass on one machine and fail on another, and a failing example saved in
``.hypothesis/`` then fails every run. The ``default`` profile, active when
neither ``CI`` nor ``HYPOTHESIS_PROFILE`` is set (the README's command on a
fresh clone), is re-registered without one; re-registering the active profile
takes effect at once. Speed is measured in ``bench/``, not asserted here.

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

import pytest
from hypothesis import settings

settings.register_profile("default", settings.get_profile("default"), deadline=None)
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


# ----------------------------------------------------------------------------- scheduling
#
# Most of the suite's wall time is tests over a real pty waiting on the simulated
# board in real time (its firmware takes one request a second, §4.4: discovery
# and one cfg per sensor take ~10 s before anything streams); they use little CPU.
# Two things keep `pytest -n auto` short on a small machine without touching a test:

#: The longest, measured (20-43 s down to 16 s each with -n 2 on 2 cores), longest first. They
#: start first, so that no worker picks one up at the end while the others idle.
#: A test missing here only starts later (after the other pty tests); nothing fails.
LONGEST_FIRST = (
    "tests/test_cli.py::test_every_way_out_of_calibrate_sends_stop_calibration",
    "tests/test_dryrun.py::test_dry_run_passes_on_a_board_after_a_completed_calibration",
    "tests/test_dryrun.py::test_dry_run_passes_after_a_calibration_killed_at_its_prompt",
    "tests/test_engine_stateful.py::TestEngineAgainstBoard::runTest",
    "tests/test_science_export.py::test_the_netcdf_passes_compliance_checker_with_no_high_priority_failure",
    "tests/test_runtime_pty.py::test_a_full_queue_keeps_the_unplug_and_drops_the_oldest_readings",
    "tests/test_runtime_pty.py::test_drop_newest_keeps_the_first_readings_and_still_the_unplug",
    "tests/test_cli.py::test_calibrate_runs_every_step_and_surfaces_confirmations",
    "tests/test_cli.py::test_the_human_dry_run_report",
    "tests/test_dryrun.py::test_builtin_dry_run_passes_on_both_firmwares_at_the_rates_they_deliver",
    "tests/test_runtime_pty.py::test_unplug_and_replug_resume_streaming",
    "tests/test_runtime_pty.py::test_reset_is_detected_and_recovered",
    "tests/test_runtime_pty.py::test_cli_dry_run_json_exits_zero_and_lists_every_sensor",
    "tests/test_dryrun.py::test_end_to_end_pass_human_report_against_the_simulated_board",
)


def _start_rank(item: pytest.Item) -> int:
    try:
        return LONGEST_FIRST.index(item.nodeid)
    except ValueError:
        # Then every other pty test (each waits seconds), then the rest.
        return len(LONGEST_FIRST) + (0 if item.get_closest_marker("pty") else 1)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Longest first (a stable sort: the same order in every xdist worker).

    xdist deals the first quarter of the list out in turn, and the rest to
    whichever worker is free: the long waits are spread over the workers from
    the start, and the short tests fill in around them to the end.
    """
    items.sort(key=_start_rank)


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    """``-n auto``: two workers per core (PYTEST_XDIST_AUTO_NUM_WORKERS still wins).

    A pty test mostly sleeps in select() while the simulated board paces its
    requests, so one worker per core leaves the cores idle half the run; with
    two, a CPU-bound test runs while another waits. Nothing in the suite
    depends on a worker having a core to itself (no timed assertions; every
    wait is a condition with a generous ceiling).
    """
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None  # xdist's own hook reads it
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return 2 * (cores or 1)
