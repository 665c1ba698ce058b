"""Hypothesis profiles for the whole suite (libraries.md §6).

With ``CI`` set, Hypothesis loads its own ``ci`` profile (derandomized, no
database, no deadline) before this file runs; re-registering ``ci`` below
keeps that profile in force and only raises its example count. A profile is
loaded here only when ``HYPOTHESIS_PROFILE`` asks for one: loading a default
unconditionally would silently replace ``ci`` in CI.

    HYPOTHESIS_PROFILE=dev  pytest   # quick local loop
    HYPOTHESIS_PROFILE=fuzz pytest   # long run, keeps .hypothesis/ to find new cases
"""

from __future__ import annotations

import os

from hypothesis import settings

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

if profile := os.getenv("HYPOTHESIS_PROFILE"):
    settings.load_profile(profile)
