"""The Hypothesis profiles of conftest.py: no deadline in any of them."""

from __future__ import annotations

import pytest
from hypothesis import settings


@pytest.mark.parametrize("name", ["default", "ci", "dev", "fuzz", "mutation"])
def test_no_profile_has_a_deadline(name: str) -> None:
    # A deadline depends on the machine and its load (issue 10): the README's
    # command must pass on a fresh clone, with CI=true and without.
    assert settings.get_profile(name).deadline is None


def test_the_active_settings_have_no_deadline() -> None:
    assert settings().deadline is None
