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
