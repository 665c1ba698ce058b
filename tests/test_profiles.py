"""The Hypothesis profile in force is the one asked for (see conftest.py).

Guards the pitfall of specs/libraries.md §6: a conftest that loads a default
profile unconditionally silently replaces Hypothesis's own ``ci`` profile
(derandomized, no database) when CI=true.
"""

from __future__ import annotations

import os

from hypothesis import settings


def test_profile_in_force() -> None:
    asked = os.getenv("HYPOTHESIS_PROFILE")
    if asked:
        assert settings.get_current_profile_name() == asked
    elif os.getenv("CI"):
        assert settings.get_current_profile_name() == "ci"
        current = settings.get_profile("ci")
        assert current.derandomize
        assert current.database is None
        assert current.max_examples == 200
    else:
        assert settings.get_current_profile_name() == "default"


def test_long_profile_is_registered() -> None:
    fuzz = settings.get_profile("fuzz")
    assert fuzz.max_examples == 20_000
    assert fuzz.deadline is None
    assert fuzz.stateful_step_count == 200
