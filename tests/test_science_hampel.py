"""The Hampel flagger's false-alarm rate on white noise, with the pipeline's defaults."""

from __future__ import annotations

import random

from jaiabot_sensors.processing import Hampel, ProcessingSettings


def false_alarm_rate(window: int, threshold: float, n: int = 40_000) -> float:
    rng = random.Random(2026)
    h = Hampel(window, threshold)
    return sum(h.update(rng.gauss(0.0, 1.0)) for _ in range(n)) / n


def test_the_defaults_flag_well_under_one_percent_of_white_noise() -> None:
    s = ProcessingSettings()
    rate = false_alarm_rate(s.hampel_window, s.hampel_threshold)
    assert 0.001 < rate < 0.005  # 0.32 % measured over 100 000 samples


def test_the_original_window_of_7_and_3_mads_flags_about_5_percent() -> None:
    # Why the defaults changed (§3.6's 7 and 3): a 7-sample MAD underestimates sigma.
    assert 0.04 < false_alarm_rate(7, 3.0) < 0.056
