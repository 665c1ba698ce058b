"""The fuzz job: Hypothesis under the long ``fuzz`` profile, and atheris where it installs.

Run it as ``fuzz/run [--minutes N]``, ``python -m fuzz.run`` or ``python fuzz/run.py``
(see :mod:`fuzz.run`). Nothing here imports ``jaiabot_sensors`` at import time:
the atheris harnesses must instrument it before its first import.
"""

from __future__ import annotations

from pathlib import Path

#: The repository.
ROOT = Path(__file__).resolve().parent.parent
FUZZ_DIR = ROOT / "fuzz"
#: Hypothesis's example database: failing and interesting examples, kept between runs.
DATABASE_DIR = FUZZ_DIR / ".hypothesis" / "examples"
#: atheris corpora, one directory per harness (seeded from specs/vectors/*.json).
CORPUS_DIR = FUZZ_DIR / "corpus"
#: Inputs that crashed an atheris harness.
CRASH_DIR = FUZZ_DIR / "crashes"
TESTS_DIR = ROOT / "tests"
VECTORS_DIR = ROOT / "specs" / "vectors"
